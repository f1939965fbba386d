"""Replay a waypoint motion on the simulated 2-link arm, with two controllers.

Run it with `python examples/04_replay.py` (`JAXKIN_QUICK=1` for short segments). The arm
is `jk.planar([1, 1])` with 1 kg/m rods, hanging in a vertical plane (gravity along -y),
simulated on MuJoCo MJX at 100 Hz control, 5 physics substeps per tick. The motion goes
through three joint waypoints, 2 s per segment, with quintic time scaling. It is
replayed with the position servo (a PD loop, no gravity compensation) and with computed
torque (mass matrix and bias forces plus PD); both share one compiled kernel.
"""

import os

import numpy as np

import jaxkin as jk

np.set_printoptions(precision=4, suppress=True)
QUICK = os.environ.get("JAXKIN_QUICK") == "1"

arm = jk.planar([1.0, 1.0])  # link_masses default: 1 kg per meter
waypoints = np.array([[-1.2, 0.5], [-0.4, 1.3], [0.3, 0.6]])  # rad, one row per waypoint
segment = 0.5 if QUICK else 2.0  # seconds per waypoint-to-waypoint motion
traj = jk.traj.through_waypoints(
    waypoints, segment_duration=segment, rate_hz=100.0, profile="quintic"
)
print(f"waypoints (rad):\n{waypoints}")
print(f"trajectory: {traj.steps} samples at 100 Hz, {float(traj.t[-1]):.2f} s")

for controller in ("position", "computed_torque"):
    rep = jk.sim.replay(arm, traj, controller=controller)
    joint_err = float(np.abs(np.asarray(rep.q - rep.q_cmd)).max())
    tip_err = float(np.linalg.norm(np.asarray(rep.ee - rep.ee_cmd), axis=-1).max())
    peak = np.abs(np.asarray(rep.tau)).max(axis=0)
    print(
        f"{controller}: max joint error {joint_err:.5f} rad, max tip error {tip_err:.5f} m, "
        f"peak torque {peak[0]:.3f} {peak[1]:.3f} N m"
    )
