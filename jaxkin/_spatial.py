"""Spatial serial chains of hinge (R) and slide (P) joints, as loaded by `jk.load`.

Frame k (k < n) sits at the anchor of joint k with the orientation of the body
that joint k moves (after it moves); frame n is the end effector (a body or a
site). Between frames, a fixed transform ``(A_rot[k], A_pos[k])`` takes frame
k-1 (the base for k = 0) to the frame just before joint k acts; a hinge then
turns about its unit axis ``axes[k]`` (in that frame) by ``q_k - refs[k]``, a
slide moves along it by the same amount. This is MuJoCo's ``mj_kinematics``
restricted to the path from base to end effector.

The kernel unrolls the joints and keeps the (flattened) batch axis last, so
the compiled code is a short chain of fused elementwise loops over contiguous
batch-length rows: no small matrix products, no scan (see ``bench/bench_fk.py``).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ._errors import JaxkinError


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
        frames = _homogeneous(jnp.stack(rots), jnp.stack(poss))  # (n+1, 4, 4, B)
        return _batch_first(frames, q.shape[:-1])

    def _end_effector(self, q):
        rots, poss = _spatial_frames(self, q)
        return _batch_first(_homogeneous(rots[-1], poss[-1]), q.shape[:-1])

    def _jacobians(self, q):
        """(..., n+1, 6, n) geometric Jacobians (rows v, omega; world frame)."""
        rots, poss = _spatial_frames(self, q)
        jac = _geometric_jacobian(self, rots, jnp.stack(poss), poss[: self.dof])
        return _batch_first(jac, q.shape[:-1])

    def _ee_pose_jacobian(self, q):
        """The end-effector pose (..., 4, 4) and its Jacobian (..., 6, n), sharing one fk."""
        rots, poss = _spatial_frames(self, q)
        jac = _geometric_jacobian(self, rots, poss[-1][None], poss[: self.dof])[0]
        pose = _homogeneous(rots[-1], poss[-1])
        return _batch_first(pose, q.shape[:-1]), _batch_first(jac, q.shape[:-1])


jax.tree_util.register_dataclass(
    SpatialChain,
    data_fields=["A_rot", "A_pos", "axes", "refs", "limits"],
    meta_fields=["joints", "joint_names", "frame_bodies", "ee", "base", "source"],
)


def _batch_first(x, batch):
    """(..., B) with the flat batch last -> (*batch, ...)."""
    return jnp.moveaxis(x, -1, 0).reshape(batch + x.shape[:-1])


def _matmul(a, b):
    """(3, 3, B) @ (3, 3, B | 1): three broadcast products, no reduction."""
    return sum(a[:, k][:, None, :] * b[k][None, :, :] for k in range(3))


def _matvec(a, x):
    """(3, 3, B) @ (3,) or (3, B) -> (3, B)."""
    return sum(a[:, k] * x[k] for k in range(3))


def _cross(a, b):
    """Cross product along axis -2: (..., 3, B)."""
    a0, a1, a2 = a[..., 0, :], a[..., 1, :], a[..., 2, :]
    b0, b1, b2 = b[..., 0, :], b[..., 1, :], b[..., 2, :]
    return jnp.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], -2)


def _homogeneous(rot, pos):
    """(..., 3, 3, B) and (..., 3, B) -> (..., 4, 4, B)."""
    top = jnp.concatenate([rot, pos[..., None, :]], -2)  # (..., 3, 4, B)
    last = jnp.zeros(top.shape[:-3] + (1, 4, top.shape[-1]), top.dtype).at[..., 0, 3, :].set(1.0)
    return jnp.concatenate([top, last], -3)


def _geometric_jacobian(chain, rots, points, joint_pos):
    """Jacobians (frames, 6, n, B) of the points (frames, 3, B) moved by all joints.

    A hinge j adds (z_j x (p - p_j), z_j), a slide (z_j, 0), for joints upstream of
    the point only: with world axis z_j = R_j a_j (a hinge leaves its own axis fixed).
    """
    n = chain.dof
    z = jnp.stack([_matvec(rots[j], chain.axes[j]) for j in range(n)])  # (n, 3, B)
    pj = jnp.stack(joint_pos)  # (n, 3, B)
    f = points.shape[0]
    d = points[:, None] - pj[None]  # (f, n, 3, B)
    zb = jnp.broadcast_to(z[None], d.shape)
    hinge = np.asarray(chain.revolute)[None, :, None, None]
    # frame i < n is moved by joints 0..i; the end effector (last) by all of them
    first = chain.dof + 1 - f
    mask = (np.arange(n)[None, :] <= np.arange(first, first + f)[:, None])[:, :, None, None]
    lin = jnp.where(mask, jnp.where(hinge, _cross(zb, d), zb), 0.0)
    ang = jnp.where(mask & hinge, zb, 0.0)
    return jnp.moveaxis(jnp.concatenate([lin, ang], -2), 1, -2)  # (f, 6, n, B)


def _spatial_frames(chain: SpatialChain, q):
    """Rotations (3, 3, B) and positions (3, B) of the n+1 frames, batch axis last.

    The batch axis is last so that every slice the kernel takes is contiguous and
    every operation is a fused elementwise loop over the batch; 3x3 products are
    written as three broadcast products rather than small matrix multiplications,
    which XLA's CPU backend runs slowly when batched.
    """
    ranks = {"A_rot": 3, "A_pos": 2, "axes": 2, "refs": 1, "limits": 2}
    stacked = [
        f"{k} {tuple(getattr(chain, k).shape)}"
        for k, r in ranks.items()
        if getattr(chain, k).ndim != r
    ]
    if stacked:
        raise JaxkinError(
            "chain: a stacked batch of spatial chains is not supported directly "
            f"({', '.join(stacked)}); map over the chains with jax.vmap"
        )
    n = chain.dof
    dt = jnp.result_type(q, chain.A_pos)
    qt = q.astype(dt).reshape((-1, n)).T  # (n, B)
    a_rot = chain.A_rot.astype(dt)
    a_pos = chain.A_pos.astype(dt)
    axes = chain.axes.astype(dt)
    refs = chain.refs.astype(dt)
    size = qt.shape[1]
    rots, poss = [], []
    rot = pos = None
    for k, kind in enumerate(chain.joints):
        theta = qt[k] - refs[k]
        if kind == "R":
            # A R(axis, theta) = C1 + (A - C1) cos(theta) + C2 sin(theta)   (Rodrigues)
            x, y, z = axes[k]
            skew = jnp.stack(
                [jnp.stack([0 * x, -z, y]), jnp.stack([z, 0 * x, -x]), jnp.stack([-y, x, 0 * x])]
            )
            c1 = a_rot[k] @ jnp.outer(axes[k], axes[k])
            c2 = a_rot[k] @ skew
            c, s = jnp.cos(theta), jnp.sin(theta)
            local = c1[..., None] + (a_rot[k] - c1)[..., None] * c + c2[..., None] * s
        else:
            local = jnp.broadcast_to(a_rot[k][..., None], (3, 3, size))
        if rot is None:
            pos = jnp.broadcast_to(a_pos[k][:, None], (3, size))
            rot = local
        else:
            pos = pos + _matvec(rot, a_pos[k])
            rot = _matmul(rot, local)
        if kind == "P":
            pos = pos + _matvec(rot, axes[k]) * theta
        rots.append(rot)
        poss.append(pos)
    poss.append(pos + _matvec(rot, a_pos[n]))
    rots.append(_matmul(rot, a_rot[n][..., None]))
    return rots, poss
