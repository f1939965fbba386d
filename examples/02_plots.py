"""Plots of a motion: the arm along a joint-space line, and its end-effector velocities.

Run it with `python examples/02_plots.py [--out DIR]`. It moves the course's RRR arm (three
unit links) along a straight line in joint space and writes three pictures into DIR
(default: a new temporary folder), printing their paths:

- trajectory.png: the arm drawn along the motion, the path of its tip, the joint angles;
- velocities.png: the tip's velocity J(q) qdot as arrows along the path, and its x and y
  components next to the derivative of the path itself (they coincide);
- motion.gif: the arm moving.

`JAXKIN_QUICK=1` uses fewer samples. The figures are drawn off screen (no window opens).
"""

import argparse
import os
import tempfile
from pathlib import Path

import numpy as np

import jaxkin as jk

np.set_printoptions(precision=4, suppress=True)
quick = os.environ.get("JAXKIN_QUICK") == "1"
parser = argparse.ArgumentParser(description="Write the plots of a joint-space line.")
parser.add_argument("--out", type=Path, help="folder for the pictures (default: a temporary one)")
args = parser.parse_args()
out = args.out or Path(tempfile.mkdtemp(prefix="jaxkin_plots_"))
out.mkdir(parents=True, exist_ok=True)

# --- The arm and a joint-space line -------------------------------------------------------
arm = jk.planar([1.0, 1.0, 1.0])
q_start = np.array([0.0, 0.0, 0.0])
q_end = np.array([np.pi / 2, -np.pi / 3, np.pi / 4])  # radians
steps, duration = (20, 2.0) if quick else (60, 2.0)
Q = np.asarray(jk.traj.linear_joint(q_start, q_end, steps))  # (steps, 3): every joint at once
t = np.linspace(0.0, duration, steps)  # seconds: the line takes `duration` at constant speed
print(f"joint-space line: {steps} samples over {duration} s")
print("tip at the start (m):", np.asarray(jk.end_effector(arm, q_start))[:2])
print("tip at the end (m):", np.asarray(jk.end_effector(arm, q_end))[:2])

# --- The motion: arm snapshots, the tip's path, the joint angles --------------------------
# A straight line in joint space is not straight in the workspace: the tip moves on a curve.
fig = jk.plot.trajectory(arm, Q, t=t)
fig.savefig(out / "trajectory.png", dpi=100)
print("wrote", out / "trajectory.png")

# --- Velocities: J(q) qdot is tangent to the path -----------------------------------------
# The joint speeds are constant on this line: qdot = (q_end - q_start) / duration.
qd = np.broadcast_to((q_end - q_start) / duration, Q.shape)
fig = jk.plot.sample_velocities(arm, Q, qd, t=t)
fig.savefig(out / "velocities.png", dpi=100)
print("wrote", out / "velocities.png")

# The same check in numbers: J(q) qdot against the derivative of the tip's path.
tips = np.asarray(jk.end_effector(arm, Q))[:, :2]
v_jac = np.einsum("tij,tj->ti", np.asarray(jk.jacobian(arm, Q))[:, :2], qd)
v_path = np.gradient(tips, t, axis=0)  # central differences, one-sided at the two ends
gap = np.abs(v_jac - v_path)
print(f"largest |J qdot - d/dt path| inside the path (m/s): {gap[1:-1].max():.2e}")
print(f"largest |J qdot - d/dt path| at the ends (m/s): {gap[[0, -1]].max():.2e}")
print("tip speed at the start (m/s):", v_jac[0])

# --- An animation -------------------------------------------------------------------------
jk.plot.animate(arm, Q, out / "motion.gif", t=t, fps=15)
print("wrote", out / "motion.gif")
