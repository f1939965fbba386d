"""Trajectories: straight lines in joint space and in the workspace, time scaling, waypoints.

Run it with `python examples/03_trajectories.py`. On the course's RRR arm (three unit
links) it

- moves from q = [pi/4, pi/2, pi/2] to [0, pi/2, 0] on a straight joint-space line;
- moves the tip from where it is to the point [1, 2] on a straight workspace line, by IK at
  every step (warm-started from the step before), and measures how straight it is;
- compares the time-scaling profiles (peak velocity, acceleration, jerk of s(t));
- plays a motion through joint waypoints at 100 Hz and checks it against joint limits.

`JAXKIN_QUICK=1` uses fewer samples. Numbers are float32, JAX's default.
"""

import os

import numpy as np

import jaxkin as jk

np.set_printoptions(precision=4, suppress=True)
quick = os.environ.get("JAXKIN_QUICK") == "1"
steps = 30 if quick else 100
arm = jk.planar([1.0, 1.0, 1.0])
q_start = np.array([np.pi / 4, np.pi / 2, np.pi / 2], np.float32)

# --- A straight line in joint space -------------------------------------------------------
# Every joint moves linearly from start to end; the tip does not move on a straight line.
q_end = np.array([0.0, np.pi / 2, 0.0], np.float32)
Q = np.asarray(jk.traj.linear_joint(q_start, q_end, steps))  # (steps, 3)
curvature = np.abs(np.diff(Q, 2, 0)).max()  # zero on a straight line, up to rounding
print(f"joint line: {Q.shape[0]} samples, max |second difference| = {curvature:.2e} rad")
print("joint line first and last (rad):", Q[0], Q[-1])


def distance_from_line(p, a, b):
    """Distances (m) of points p (..., 2) from the straight line through a and b."""
    d = (b - a) / np.linalg.norm(b - a)
    rel = p - a
    return np.abs(d[0] * rel[..., 1] - d[1] * rel[..., 0])


tips = np.asarray(jk.end_effector(arm, Q))[:, :2]
print(f"joint line: tip strays up to {distance_from_line(tips, tips[0], tips[-1]).max():.4f} m "
      "from the straight line between its ends")  # fmt: skip

# --- A straight line in the workspace -----------------------------------------------------
# The tip goes from where it is to the goal in equal steps; IK solves every step, starting
# from the previous answer, so the joints move continuously.
goal = np.array([1.0, 2.0], np.float32)
Qw, res = jk.traj.linear_workspace(arm, q_start, goal, steps, full_output=True)
tips = np.asarray(jk.end_effector(arm, Qw))[:, :2]
start_tip = tips[0]
print("workspace line: tip from", start_tip, "to", tips[-1], "goal", goal)
print(f"workspace line: {Qw.shape[0]} samples, all reached: {bool(np.asarray(res.success).all())}")
print(f"workspace line: max distance of the tip from the line = "
      f"{distance_from_line(tips, start_tip, goal).max():.2e} m")  # fmt: skip
print(
    f"workspace line: largest joint step = {np.abs(np.diff(np.asarray(Qw), axis=0)).max():.4f} rad"
)

# An unreachable goal is flagged, not hidden: eagerly it raises JaxkinError; with
# full_output=True each step's success comes back with the closest configuration found.
_, far = jk.traj.linear_workspace(arm, q_start, np.array([3.0, 2.0], np.float32), steps,
                                  full_output=True)  # fmt: skip
ok = np.asarray(far.success)
print(f"unreachable goal [3, 2]: {int((~ok).sum())} of {ok.size} steps not reached, "
      f"first at step {int(np.argmin(ok))}")  # fmt: skip
try:
    jk.traj.linear_workspace(arm, q_start, np.array([3.0, 2.0], np.float32), steps)
except jk.JaxkinError as exc:
    print("raised:", str(exc).split(":")[0], "...")

# --- Time scaling -------------------------------------------------------------------------
# How s in [0, 1] is traversed in T = 2 s. Peak |acceleration| limits the force a motor
# must give (F = m a); a jump in acceleration is an unbounded jerk.
T = 2.0
t = np.linspace(0.0, T, 201 if quick else 2001, dtype=np.float32)
# check_limits also counts what the jumps demand when the motion starts and stops at rest
# at this sample rate: the linear profile's velocity steps are accelerations v / dt
print(f"profile     peak sdot  peak sddot  from rest at {1 / float(t[1] - t[0]):.0f} Hz: "
      "peak acc  peak jerk")  # fmt: skip
for kind in ("linear", "trapezoid", "cubic", "quintic", "min_jerk"):
    s, sd, sdd = jk.traj.time_scaling(kind, t, T)
    rep = jk.traj.check_limits(jk.traj.Trajectory(t, s[:, None], sd[:, None], sdd[:, None]))
    print(f"{kind:<10} {float(sd.max()):10.4f} {float(abs(sdd).max()):11.4f} "
          f"{float(rep.acceleration[0]):28.2f} {float(rep.jerk[0]):10.1f}")  # fmt: skip
print(f"trapezoid closed form (blend 1/4): peak sdot {1 / (0.75 * T):.4f}, "
      f"peak sddot {1 / (0.25 * 0.75 * T**2):.4f}")  # fmt: skip

# --- Through waypoints at a control rate --------------------------------------------------
# From the arm's configuration through three waypoints, 2 s per segment at 100 Hz
# (200 sample intervals per segment, the last waypoint included: 3 * 200 + 1 samples).
waypoints = np.array([[0.0, 0.5, -0.5], [1.0, -0.5, 0.2], [0.3, 0.3, 0.3]], np.float32)
limits = dict(velocity=2.0, acceleration=3.0, jerk=50.0)  # rad/s, rad/s^2, rad/s^3
print("waypoint motion, limits (rad/s, rad/s^2, rad/s^3):", limits)
print("profile     samples  duration  waypoint miss  peak vel  peak acc  peak jerk  exceeds")
reports = {}
for profile in ("linear", "trapezoid", "quintic"):
    tr = jk.traj.through_waypoints(waypoints, start=q_start, profile=profile)
    rep = reports[profile] = jk.traj.check_limits(tr, **limits)
    miss = max(np.abs(np.asarray(tr.q)[200 * (k + 1)] - waypoints[k]).max() for k in range(3))
    over = [name for name in limits if np.asarray(getattr(rep, name + "_mask")).any()]
    peaks = [float(np.asarray(getattr(rep, name)).max()) for name in limits]
    print(f"{profile:<10} {tr.q.shape[0]:8d} {float(tr.t[-1]):8.2f} s {miss:12.1e}  "
          + "".join(f"{p:9.3f} " for p in peaks) + " " + (", ".join(over) or "none"))  # fmt: skip
# The linear profile starts and stops with a velocity step: one sample period to reach it
print("linear:", reports["linear"].summary())

# The same through workspace points: straight tip segments, IK at every sample.
points = np.array([[1.0, 2.0], [2.0, 0.5]], np.float32)
tr = jk.traj.through_workspace_points(
    arm, points, q_start, rate_hz=50.0 if quick else 100.0, profile="quintic"
)
tips = np.asarray(jk.end_effector(arm, tr.q))[:, :2]
m = (tr.q.shape[0] - 1) // 2
print(f"workspace points: {tr.q.shape[0]} samples; tip at the points:", tips[[m, 2 * m]])
print(f"workspace points: max distance from the second segment = "
      f"{distance_from_line(tips[m:], points[0], points[1]).max():.2e} m")  # fmt: skip
