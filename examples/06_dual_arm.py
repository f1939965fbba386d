"""A dual-arm robot reaching two targets at once: Baxter as a kinematic tree.

Run it with `python examples/06_dual_arm.py` (it needs example-robot-data, a test
dependency: `pip install example-robot-data`). `jk.load` with a list of end effectors
gives a tree whose joints are those on the paths from the base to each gripper (14: two
arms of 7, no joint shared). `jk.ik` takes one target per end effector, (k, 4, 4), and
succeeds only when both grippers are within `tol`; `pos_error` and `rot_error` come
back per gripper. The targets are the grippers' poses at a configuration within the
limits, so they are reachable; the solve starts from the middle of the limits.

Two options shape the solve: `weights` (one per residual row and end effector, the rows
of a pose taken in the target's own frame) with a 0 frees an axis, here the right
gripper's spin about its own z axis, which `success` then ignores; `active` locks
joints, here the left wrist's last joint, which stays exactly at its starting value.
"""

import os
import sysconfig

import numpy as np

import jaxkin as jk

np.set_printoptions(precision=6, suppress=True)
URDF = os.path.join(
    sysconfig.get_paths()["purelib"],
    "cmeel.prefix/share/example-robot-data/robots/baxter_description/urdf/baxter.urdf",
)

robot = jk.load(URDF, ee=["left_gripper", "right_gripper"])
print(f"{robot.dof} joints: {', '.join(robot.joint_names)}")
print(f"end effectors: {list(robot.ee_names)}")

# the goal configuration: a fraction of the way from the middle of each joint's range
# towards its upper limit (left arm) or lower limit (right arm)
lim = np.asarray(robot.limits)
mid, half = lim.mean(1), 0.5 * (lim[:, 1] - lim[:, 0])
left = np.array([n.startswith("left") for n in robot.joint_names])
q_goal = mid + np.where(left, 0.4, -0.3) * half * np.cos(np.arange(robot.dof))
targets = np.asarray(jk.end_effector(robot, q_goal))  # (2, 4, 4), one pose per gripper

# the right gripper's spin about its own z axis is free (weight 0 on that rotation row)
spun = targets.copy()
c, s = np.cos(1.0), np.sin(1.0)
spun[1, :3, :3] = spun[1, :3, :3] @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
weights = np.array([[1, 1, 1, 1, 1, 1], [1, 1, 1, 1, 1, 0.0]])
# the left wrist's last joint is locked at its starting value (the middle of its range),
# and the left target is the one reached with it there
locked = np.array([n == "left_w2" for n in robot.joint_names])
q0 = mid
targets_locked = np.asarray(jk.end_effector(robot, np.where(locked, q0, q_goal)))
spun[0] = targets_locked[0]
print(f"targets (2, 4, 4):\n{spun}")
res = jk.ik(robot, spun, q0, restarts=8, weights=weights, active=~locked)
print(f"success: {bool(res.success)}")
print(f"left_w2 stayed at q0: {float(res.q[locked][0]) == float(q0[locked][0])}")
print(f"pos_error (mm): {1e3 * np.asarray(res.pos_error)}")
print(f"rot_error (deg): {np.rad2deg(np.asarray(res.rot_error))}")
print(f"q (rad): {np.asarray(res.q)}")
reached = np.asarray(jk.end_effector(robot, res.q))
print(f"gripper positions reached (m):\n{reached[:, :3, 3]}")
