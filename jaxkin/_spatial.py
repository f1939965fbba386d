"""Spatial serial chains of hinge (R) and slide (P) joints, as loaded by `jk.load`.

Frame k (k < n) sits at the anchor of joint k with the orientation of the body
that joint k moves (after it moves); frame n is the end effector (a body or a
site). Between frames, a fixed transform ``(A_rot[k], A_pos[k])`` takes frame
k-1 (the base for k = 0) to the frame just before joint k acts; a hinge then
turns about its unit axis ``axes[k]`` (in that frame) by ``q_k - refs[k]``, a
slide moves along it by the same amount. This is MuJoCo's ``mj_kinematics``
restricted to the path from base to end effector.

The kernel keeps 3x3 rotations as nested lists of batch-shaped arrays and
unrolls the joints, so the compiled code is a chain of fused, batch-major
elementwise operations (no small matrix products, no scan).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np


@dataclasses.dataclass(frozen=True)
class SpatialChain:
    """A spatial serial chain (a pytree: names and joint types static, geometry arrays).

    Attributes (n joints):
        A_rot: (n+1, 3, 3) fixed rotation from frame k-1 to the frame before joint k
            (k = n: to the end effector).
        A_pos: (n+1, 3) the matching translation, meters.
        axes: (n, 3) unit joint axes in the frame before each joint.
        refs: (n,) joint reference values (MuJoCo's ``qpos0``); the fixed transforms
            hold at ``q = refs``.
        limits: (n, 2) lower and upper bounds (rad or m), +-inf when unlimited.
        joints: "R" (hinge) and "P" (slide) letters, one per joint.
        joint_names, frame_bodies: names of the joints and of the body of each frame.
        ee, base: the names given to `jk.load`.
        source: the model's file path or XML text (used by the simulator).
    """

    A_rot: jax.Array
    A_pos: jax.Array
    axes: jax.Array
    refs: jax.Array
    limits: jax.Array
    joints: str = dataclasses.field(metadata={"static": True}, default="")
    joint_names: tuple = dataclasses.field(metadata={"static": True}, default=())
    frame_bodies: tuple = dataclasses.field(metadata={"static": True}, default=())
    ee: str = dataclasses.field(metadata={"static": True}, default="")
    base: str = dataclasses.field(metadata={"static": True}, default="")
    source: str = dataclasses.field(metadata={"static": True}, default="", repr=False)

    planar = False
    #: length of a twist / Jacobian row block: (vx, vy, vz, wx, wy, wz)
    task_dim = 6

    @property
    def dof(self) -> int:
        return len(self.joints)

    @property
    def revolute(self) -> np.ndarray:
        return np.array([j == "R" for j in self.joints])

    def __repr__(self) -> str:
        return (
            f"SpatialChain(joints={self.joints!r}, ee={self.ee!r}, base={self.base!r}, "
            f"joint_names={self.joint_names})"
        )

    def _frames(self, q):
        """(..., n+1, 4, 4) homogeneous poses of all frames."""
        rots, poss = _spatial_frames(self, q)
        return jnp.stack([_homogeneous(r, p) for r, p in zip(rots, poss, strict=True)], -3)

    def _end_effector(self, q):
        rots, poss = _spatial_frames(self, q)
        return _homogeneous(rots[-1], poss[-1])

    def _jacobians(self, q):
        """(..., n+1, 6, n) geometric Jacobians (rows v, omega; world frame)."""
        rots, poss = _spatial_frames(self, q)
        n = self.dof
        zero = jnp.zeros_like(poss[0][0])
        z = []  # world joint axes: z_j = R_j a_j (a hinge leaves its own axis fixed)
        for j in range(n):
            a = [self.axes[..., j, c] for c in range(3)]
            z.append([sum(rots[j][r][c] * a[c] for c in range(3)) for r in range(3)])
        frames = []
        for i in range(n + 1):
            cols = []
            for j in range(n):
                if j > i:
                    cols.append([zero] * 6)
                elif self.joints[j] == "R":
                    d = [poss[i][c] - poss[j][c] for c in range(3)]
                    cols.append(_cross(z[j], d) + [z[j][c] + zero for c in range(3)])
                else:
                    cols.append([z[j][c] + zero for c in range(3)] + [zero] * 3)
            frames.append(jnp.stack([jnp.stack(row, -1) for row in zip(*cols, strict=True)], -2))
        return jnp.stack(frames, -3)


jax.tree_util.register_dataclass(
    SpatialChain,
    data_fields=["A_rot", "A_pos", "axes", "refs", "limits"],
    meta_fields=["joints", "joint_names", "frame_bodies", "ee", "base", "source"],
)


def _entries(m):
    """A (..., 3, 3) array as a nested list of (...)-shaped entries."""
    return [[m[..., r, c] for c in range(3)] for r in range(3)]


def _matmul(a, b):
    return [[sum(a[r][k] * b[k][c] for k in range(3)) for c in range(3)] for r in range(3)]


def _matvec(a, x):
    return [sum(a[r][k] * x[k] for k in range(3)) for r in range(3)]


def _cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _homogeneous(rot, pos):
    zero = jnp.zeros_like(pos[0] + rot[0][0])
    rows = [jnp.stack([rot[r][0], rot[r][1], rot[r][2], pos[r]], -1) for r in range(3)]
    shape = jnp.broadcast_shapes(*(x.shape for x in rows))
    rows = [jnp.broadcast_to(x, shape) for x in rows]
    last = jnp.stack([zero, zero, zero, zero + 1.0], -1)
    return jnp.stack(rows + [jnp.broadcast_to(last, shape)], -2)


def _spatial_frames(chain: SpatialChain, q):
    """Lists of n+1 rotations (nested 3x3 lists) and positions (3-lists) of (...)-shaped arrays."""
    dt = jnp.result_type(q, chain.A_pos)
    q = q.astype(dt)
    rots, poss = [], []
    rot = pos = None
    for k, kind in enumerate(chain.joints):
        a_rot = _entries(chain.A_rot[..., k, :, :].astype(dt))
        a_pos = [chain.A_pos[..., k, c].astype(dt) for c in range(3)]
        axis = [chain.axes[..., k, c].astype(dt) for c in range(3)]
        theta = q[..., k] - chain.refs[..., k].astype(dt)
        if kind == "R":
            # A R(axis, theta) = C1 + C0 cos(theta) + C2 sin(theta)   (Rodrigues)
            c, s = jnp.cos(theta), jnp.sin(theta)
            aat = [[axis[r] * axis[col] for col in range(3)] for r in range(3)]
            skew = [[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]]
            c1 = _matmul(a_rot, aat)
            c2 = _matmul(a_rot, skew)
            local = [
                [c1[r][col] + (a_rot[r][col] - c1[r][col]) * c + c2[r][col] * s for col in range(3)]
                for r in range(3)
            ]
        else:
            local = a_rot
        if rot is None:
            pos_k = a_pos
            rot_k = local
        else:
            pos_k = [p + d for p, d in zip(pos, _matvec(rot, a_pos), strict=True)]
            rot_k = _matmul(rot, local)
        if kind == "P":
            pos_k = [p + d * theta for p, d in zip(pos_k, _matvec(rot_k, axis), strict=True)]
        rot, pos = rot_k, pos_k
        rots.append(rot)
        poss.append(pos)
    a_rot = _entries(chain.A_rot[..., -1, :, :].astype(dt))
    a_pos = [chain.A_pos[..., -1, c].astype(dt) for c in range(3)]
    poss.append([p + d for p, d in zip(pos, _matvec(rot, a_pos), strict=True)])
    rots.append(_matmul(rot, a_rot))
    # give every entry the full batch shape
    shape = jnp.broadcast_shapes(q.shape[:-1], chain.A_pos.shape[:-2])
    rots = [[[jnp.broadcast_to(x, shape) for x in row] for row in r] for r in rots]
    poss = [[jnp.broadcast_to(x, shape) for x in p] for p in poss]
    return rots, poss
