"""Forward kinematics, Jacobians and joint torques: the first jaxkin example.

Run it with `python examples/01_fk_jacobians.py`. It builds a planar arm and a small
spatial arm (the MJCF test model in tests/models/arm5.xml), computes the poses of all
frames, the Jacobians three ways, and the torques that hold a force at the tip.

Numbers are float32, JAX's default; `JAX_ENABLE_X64=1 python examples/01_fk_jacobians.py`
runs everything in float64.
"""

from pathlib import Path

import numpy as np

import jaxkin as jk

np.set_printoptions(precision=4, suppress=True)

# --- A planar arm -------------------------------------------------------------------------
# Three revolute joints and unit links. The arm has n = 3 joints and n + 1 = 4 frames:
# frame i sits at joint i+1 and turns with link i+1; the last frame is the tip.
arm = jk.planar([1.0, 1.0, 1.0])
print(arm, "dof:", arm.dof)

# fk gives every frame's pose [x, y, theta]; at q = 0 the arm lies along x.
frames = jk.fk(arm, [0.0, 0.0, 0.0])  # (4, 3)
print("frames at q = 0 (x, y, theta):\n", np.asarray(frames))

q = np.array([0.3, -0.5, 0.8])
tip = jk.end_effector(arm, q)  # (3,) = the last row of fk
print("tip pose at q =", q, ":", np.asarray(tip))

# Batch axes lead: 5 configurations in, 5 tips out, no loop needed.
qs = np.linspace(0.0, 1.0, 5)[:, None] * q  # (5, 3)
print("tips along a joint-space line:\n", np.asarray(jk.end_effector(arm, qs)))

# --- Jacobians, three ways ----------------------------------------------------------------
# The tip Jacobian maps joint speeds to the tip's (vx, vy, omega). "analytic" is the closed
# form, "autodiff" differentiates fk with JAX, "fd" uses central differences. They agree up
# to the finite-difference error.
jac = {m: np.asarray(jk.jacobian(arm, q, method=m)) for m in ("analytic", "autodiff", "fd")}
print("tip Jacobian (rows vx, vy, omega):\n", jac["analytic"])
for m in ("autodiff", "fd"):
    print(f"max |analytic - {m}| = {np.abs(jac['analytic'] - jac[m]).max():.2e}")

# All frames at once: (n+1, 3, n). Joint j does not move frames before it, so those
# columns are zero.
print("Jacobians of all frames:", jk.jacobians(arm, q).shape)

# --- Joint torques from a wrench ----------------------------------------------------------
# To hold a force F = (fx, fy) at the tip, the joints apply tau = J^T F (N m).
force = np.array([0.0, 5.0])
tau = jk.joint_torques(arm, q, force)
print("torques for F =", force, ":", np.asarray(tau))

# The same torques by hand: each joint feels the moment of F about itself.
p = np.asarray(jk.fk(arm, q))[:, :2]  # frame positions; p[-1] is the tip
lever = p[-1] - p[:-1]
print("lever arm x F, by hand:  ", lever[:, 0] * force[1] - lever[:, 1] * force[0])

# --- A spatial arm from MJCF --------------------------------------------------------------
# jk.load reads MJCF or URDF through MuJoCo. `ee` names the end-effector body or site.
model = Path(__file__).resolve().parents[1] / "tests" / "models" / "arm5.xml"
robot = jk.load(model, ee="tool")
print(robot)

q5 = np.array([0.2, 0.4, 0.05, -0.3, 0.6])  # radians, except joint 3 (a slide, in meters)
poses = jk.fk(robot, q5)  # (6, 4, 4) homogeneous transforms in the world frame
print("tool position (m):", np.asarray(poses[-1, :3, 3]))

# Spatial Jacobians have rows (vx, vy, vz, wx, wy, wz) in the world frame. method="autodiff"
# works here too; it is left out only because it takes a few seconds longer.
jac5 = {m: np.asarray(jk.jacobian(robot, q5, method=m)) for m in ("analytic", "fd")}
print("tool Jacobian:\n", jac5["analytic"])
print(f"spatial max |analytic - fd| = {np.abs(jac5['analytic'] - jac5['fd']).max():.2e}")

# A wrench (fx, fy, fz, mx, my, mz) at the tool: 10 N downwards.
tau5 = jk.joint_torques(robot, q5, [0.0, 0.0, -10.0, 0.0, 0.0, 0.0])
print("torques for 10 N down at the tool (N m; N for the slide):", np.asarray(tau5))
