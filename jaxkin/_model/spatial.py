"""Spatial serial chains of hinge (R) and slide (P) joints, as loaded by `jk.load`.

Frame k (k < n) sits at the anchor of joint k with the orientation of the body
that joint k moves (after it moves); frame n is the end effector (a body or a
site). Between frames, a fixed transform ``(A_rot[k], A_pos[k])`` takes frame
k-1 (the base for k = 0) to the frame just before joint k acts; a hinge then
turns about its unit axis ``axes[k]`` (in that frame) by ``q_k - refs[k]``, a
slide moves along it by the same amount. This is MuJoCo's ``mj_kinematics``
restricted to the path from base to end effector.

The kernel keeps the (flattened) batch axis last, so every step is a fused
elementwise loop over contiguous batch-length rows (no small matrix products),
and runs the joints as a `lax.scan`, so each frame is computed once and stored
(see `_spatial_frames` and ``bench/bench_kernels.py``).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .. import _validate as v
from .._errors import JaxkinError
from .._math.linalg import dot_short, stored
from .._math.so3 import exp as so3_exp
from .._math.so3 import log as so3_log
from .._math.so3 import log_entries, vee
from .._math.trig import sincos
from .chain import Chain


class RigidPoses:
    """The checks of pose targets shared by spatial chains and trees (`Chain`'s
    `check_target`, `target_stats`, `judge_target_stats`): (..., 4, 4) rigid transforms
    (`check_rigid`); position targets take none."""

    def check_target(self, target, kind, name="target"):
        if kind == "pose":
            check_rigid(target, name)

    def target_stats(self, target, kind):
        return rigid_rows(target) if kind == "pose" else None

    def judge_target_stats(self, stats, kind, dtype, name="target"):
        if kind == "pose":  # the maxima of (|R^T R - I|, |last row - e4|, -det R)
            judge_rigid(np.asarray(stats, np.float64) * [1.0, 1.0, -1.0], dtype, name)


@dataclasses.dataclass(frozen=True)
class SpatialChain(RigidPoses, Chain):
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
        unroll: how much of the joint scan to unroll (`scan_unroll`; static, so part of
            the compile key); None: by the backend. For experiments
            (``dataclasses.replace(chain, unroll=True)``).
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
    unroll: int | bool | None = dataclasses.field(
        metadata={"static": True}, default=None, repr=False
    )

    #: rows of a twist / Jacobian block: (vx, vy, vz, wx, wy, wz)
    task_dim = 6
    position_dim = 3
    pose_shape = (4, 4)
    wrench_sizes = (3, 6)

    def __repr__(self) -> str:
        return (
            f"SpatialChain(joints={self.joints!r}, ee={self.ee!r}, base={self.base!r}, "
            f"joint_names={self.joint_names})"
        )

    def _frames(self, q):
        """(..., n+1, 4, 4) homogeneous poses of all frames."""
        (xs,), ee = _spatial_frames(self, q, ("x",))
        frames = _homogeneous(jnp.concatenate([xs, ee[None]]))  # (n+1, 4, 4, B)
        return _batch_first(frames, q.shape[:-1])

    def _end_effector(self, q):
        _, ee = _spatial_frames(self, q)
        return _batch_first(_homogeneous(ee), q.shape[:-1])

    def _jacobians(self, q):
        """(..., n+1, 6, n) geometric Jacobians (rows v, omega; world frame)."""
        (lines,), ee = _spatial_frames(self, q, ("lines",))
        points = jnp.concatenate([lines[:, 3:], ee[None, :, 3]])  # (n+1, 3, B)
        return _batch_first(_geometric_jacobian(self, lines, points, 0), q.shape[:-1])

    def _ee_pose_jacobian(self, q):
        """The end-effector pose (..., 4, 4) and its Jacobian (..., 6, n), sharing one fk."""
        (lines,), ee = _spatial_frames(self, q, ("lines",))
        jac = _geometric_jacobian(self, lines, ee[None, :, 3], self.dof)[0]
        pose = _homogeneous(ee)
        return _batch_first(pose, q.shape[:-1]), _batch_first(jac, q.shape[:-1])

    def _residual_last(self, kind, target, q):
        # the kernel's own batch-last rows, with no transposes
        (lines,), ee = _spatial_frames(self, q, ("lines",))
        jac = _geometric_jacobian(self, lines, ee[None, :, 3], self.dof)[0]
        return pose_rows(kind, target, ee), jac[self.task_rows(kind)]

    # -- the rest of the chain interface (`jaxkin._model.chain.Chain`) ---------------------

    def position(self, pose):
        return pose[..., :3, 3]

    def base_position(self) -> np.ndarray:
        return np.zeros(3)

    def twist_rows(self, pose, dpose):
        return twist_rows(pose, dpose)

    def target_kind(self, target, name="target"):
        if target.ndim >= 2 and target.shape[-2:] == (4, 4):
            return "pose", 2
        if target.ndim >= 1 and target.shape[-1] == 3:
            return "position", 1
        raise JaxkinError(
            f"{name}: expected shape (..., 3) (a position) or (..., 4, 4) (a homogeneous "
            f"pose) for a spatial chain, got shape {tuple(target.shape)}"
        )

    def target_error(self, kind, target, pose):
        return pose_error(kind, target, pose)

    def interpolate(self, kind, a, b, s):
        return interpolate(kind, a, b, s)

    def path_tangent(self, kind, a, b):
        return path_tangent(kind, a, b)

    def reach(self):
        return jnp.maximum(jnp.sum(jnp.linalg.norm(self.A_pos, axis=-1)), 1.0)

    def reach_bound(self):
        # from the first joint's anchor (fixed whatever q): the distances between the
        # following anchors and the end effector, and every slide's longest travel
        slides = jnp.asarray(~self.revolute)
        travel = jnp.max(jnp.abs(self.limits - self.refs[:, None]), -1)
        radius = jnp.sum(jnp.linalg.norm(self.A_pos[1:], axis=-1))
        return self.A_pos[0], radius + jnp.sum(jnp.where(slides, travel, 0.0))

    def mujoco_model(self, *, gravity=True, torque_limit=None):
        from .mjcf import loaded_model

        model = loaded_model(self, gravity=gravity, torque_limit=torque_limit)
        return model, list(self.joint_names)


def twist_rows(pose, dpose):
    """(..., 6) Jacobian rows (v, omega) from (..., 4, 4) poses and their derivatives."""
    rot = pose[..., :3, :3]
    w = dpose[..., :3, :3] @ jnp.swapaxes(rot, -1, -2)  # skew(omega) for an exact derivative
    return jnp.concatenate([dpose[..., :3, 3], vee(w)], -1)


def pose_error(kind, target, pose):
    """(..., 3) position or (..., 6) pose residual target - pose of (..., 4, 4) poses: the
    position rows, then log(R_target R^T) (world frame) for a pose target."""
    pos_err = target[..., :3, 3] - pose[..., :3, 3] if kind == "pose" else target - pose[..., :3, 3]
    if kind == "position":
        return pos_err
    # R_target R^T as a broadcast product (batched tiny `dot`s are slow on CPU)
    rel = dot_short(target[..., :3, None, :3], pose[..., None, :3, :3])
    return jnp.concatenate([pos_err, so3_log(rel)], -1)


def pose_rows(kind, target, ee):
    """`pose_error` with the batch last: the rows (3 or 6, B) of targets (B, 3) or
    (B, 4, 4) against end-effector frames [R | p] (3, 4, B), computed on contiguous (B,)
    entries (on (B, 3, 3) blocks, XLA's CPU loops run over the short axes)."""
    if kind == "position":
        return target.T - ee[:, 3]
    t = target[:, :3, :].reshape(target.shape[0], 12).T  # (12, B): the rows [R | p]
    pos_err = [t[4 * i + 3] - ee[i, 3] for i in range(3)]
    rel = [[sum(t[4 * i + k] * ee[j, k] for k in range(3)) for j in range(3)] for i in range(3)]
    return jnp.stack(pos_err + log_entries(rel, keep=stored))


def interpolate(kind, a, b, s):
    """One target (a (3,) position or a (4, 4) pose) a fraction s of the way from a to b
    (a geodesic for the rotation, world frame), exact at s = 0 and 1."""
    if kind == "position":
        return (1.0 - s) * a + s * b  # exact at both ends
    # the geodesic R(s) = exp(s phi) R_a, phi = log(R_b R_a^T) (world frame)
    phi = so3_log(b[:3, :3] @ a[:3, :3].T)
    rot = jnp.where(s >= 1.0, b[:3, :3], so3_exp(s * phi) @ a[:3, :3])
    pos = (1.0 - s) * a[:3, 3] + s * b[:3, 3]
    return jnp.concatenate([jnp.concatenate([rot, pos[:, None]], 1), b[3:]], 0)


def path_tangent(kind, a, b):
    """d interpolate(kind, a, b, s) / ds: (3,) or (6,) (v, omega)."""
    if kind == "position":
        return b - a
    phi = so3_log(b[:3, :3] @ a[:3, :3].T)
    return jnp.concatenate([b[:3, 3] - a[:3, 3], phi])


def check_rigid(target, name):
    """(..., 4, 4) spatial pose targets must be rigid transforms (where finite and concrete:
    a NaN target is left to come back with success=False).

    Host data (NumPy, a JAX array on the CPU) is checked on the host: in the targets' own
    precision, on contiguous rows of entries, R^T R - I from 6 column dot products and
    det R as a triple product (`_rigid_stats`; 1e6 float32 poses, 2-core Xeon: 0.10 s,
    against 0.44 s as batched float64 matrix products); up to `SMALL_BATCH` poses, as
    those matrix products (`_small_stats`: 16 poses in 40-80 against 120-150 us, where the
    rows' 45 operations cost more than their arithmetic; 2-core AMD EPYC). A JAX array on
    an accelerator is checked where it lies, by one small jitted program, so that only 3
    numbers come to the host, not the targets.
    """
    if v.is_tracer(target) or not target.size:
        return
    if isinstance(target, jax.Array) and target.dtype.kind == "f" and not _on_cpu(target):
        stats = np.asarray(_device_rigid_stats(target), np.float64)
    elif target.size <= 16 * SMALL_BATCH:
        stats = _small_stats(np.asarray(target).reshape(-1, 4, 4))
    else:
        t = np.asarray(target).reshape(-1, 16)
        if t.dtype.kind != "f":
            t = t.astype(np.float64)
        rows = np.ascontiguousarray(t.T)  # (16, B): each entry contiguous
        # a pose with a NaN or an infinity has a sum that is not finite (float64: no overflow)
        finite = np.isfinite(rows.sum(0, dtype=np.float64))
        stats = _rigid_stats(rows, None if finite.all() else finite)
    judge_rigid(stats, target.dtype, name)


def judge_rigid(stats, dtype, name):
    """Raise unless `stats` ((3,): `_rigid_stats` of targets of `dtype`) are a rigid
    transform's, within the dtype's tolerance."""
    ortho, last, det = (float(x) for x in np.asarray(stats, np.float64))
    tol = 1e-3 if np.dtype(dtype).itemsize < 8 else 1e-6
    if ortho > tol or last > tol or det < 0:
        raise JaxkinError(
            f"{name}: expected (..., 4, 4) rigid transforms (an orthonormal rotation with "
            f"det +1 and last row (0, 0, 0, 1)), got max |R^T R - I| = {ortho:.3g}, "
            f"max |last row - (0, 0, 0, 1)| = {last:.3g}, min det R = {det:.3g}"
        )


def _rigid_stats(rows, finite):
    """(max |R^T R - I|, max |last row - (0, 0, 0, 1)|, min det R) of host poses given as
    rows (16, B) of their entries, row-major; `finite` (B,) bool or None (all): the others
    are left out (taken as the identity).

    Each pose's three numbers come first, elementwise (`_rigid_rows`), then one reduction
    over the poses (min det as -max -det). On the host, 1e6 float32 poses in 26-37 ms
    (2-core AMD EPYC), as with a reduction per number."""
    if finite is not None:  # NumPy warns on inf - inf: the poses replaced, not the numbers
        rows = np.where(finite[None], rows, np.eye(4, dtype=rows.dtype).reshape(16, 1))
    return _maxima(np.stack(_rigid_rows(rows, np)), np)


def _maxima(numbers, xp):
    """(3,) the maxima of `_rigid_rows`' [ortho, last, -det] (3, B), with min det R."""
    top = xp.max(numbers, 1)
    return top * xp.asarray([1.0, 1.0, -1.0], top.dtype)


def _rigid_rows(rows, xp, finite=None):
    """[ortho, last, -det] (B,) each: each pose's |R^T R - I| and |last row - (0, 0, 0,
    1)| (largest entries) and -det R, of `_rigid_stats`'s `rows`, elementwise; `finite`
    (B,) bool or None: the numbers of the others those of the identity. Traced, XLA makes
    two kernels of these and their reduction with q0's check (`jaxkin._ik.checks.stats`),
    against 7 with a reduction per number and the poses replaced; a top-level `jk.ik` on
    a GPU launches each kernel from the host (bench/README.md, runs 14 to 17)."""
    col = [[rows[4 * i + j] for i in range(3)] for j in range(3)]  # col[j][i] = R_ij
    ortho = last = None
    for a in range(3):
        for b in range(a, 3):
            dot = col[a][0] * col[b][0] + col[a][1] * col[b][1] + col[a][2] * col[b][2]
            err = abs(dot - (a == b))
            ortho = err if ortho is None else xp.maximum(ortho, err)
    x, y, z = col
    det = (x[0] * (y[1] * z[2] - y[2] * z[1]) - x[1] * (y[0] * z[2] - y[2] * z[0])
           + x[2] * (y[0] * z[1] - y[1] * z[0]))  # fmt: skip
    for i in range(4):  # entry by entry: a reduction over them would be a GPU kernel
        err = abs(rows[12 + i] - (i == 3))
        last = err if last is None else xp.maximum(last, err)
    out = [ortho, last, -det]
    if finite is None:
        return out
    return [xp.where(finite, v, ident) for v, ident in zip(out, (0.0, 0.0, -1.0), strict=True)]


#: the most poses that `check_rigid` checks as batched matrix products (best of 5 on a
#: 2-core AMD EPYC, float32: 64 poses in 60 against 115 us as rows; 256 in 135 against 124)
SMALL_BATCH = 128


def _small_stats(poses):
    """`_rigid_stats` of (B, 4, 4) host poses by batched float64 matrix products."""
    finite = np.isfinite(poses.reshape(-1, 16).sum(1, dtype=np.float64))
    m = np.asarray(poses[finite] if not finite.all() else poses, np.float64)
    r = m[:, :3, :3]
    ortho = np.abs(np.matmul(r.transpose(0, 2, 1), r) - np.eye(3)).max(initial=0.0)
    last = np.abs(m[:, 3] - np.array([0.0, 0.0, 0.0, 1.0])).max(initial=0.0)
    return np.array([ortho, last, np.linalg.det(r).min(initial=1.0)])


def rigid_rows(target):
    """`_rigid_rows` of (..., 4, 4) float targets, traced (NaN or inf poses left out):
    3 (P,) arrays for the P poses."""
    rows = target.reshape(-1, 16).T
    return _rigid_rows(rows, jnp, v.finite_columns(rows))


def rigid_stats(target):
    """`_rigid_stats` of (..., 4, 4) float targets, traced (NaN or inf poses left out):
    the maxima of `rigid_rows`."""
    return _maxima(jnp.stack(rigid_rows(target)), jnp)


#: `rigid_stats` where the targets lie
_device_rigid_stats = jax.jit(rigid_stats)


def _on_cpu(x) -> bool:
    return all(d.platform == "cpu" for d in x.devices())


jax.tree_util.register_dataclass(
    SpatialChain,
    data_fields=["A_rot", "A_pos", "axes", "refs", "limits"],
    meta_fields=["joints", "joint_names", "frame_bodies", "ee", "base", "source", "unroll"],
)


def _batch_first(x, batch):
    """(..., B) with the flat batch last -> (*batch, ...)."""
    return jnp.moveaxis(x, -1, 0).reshape(batch + x.shape[:-1])


def _at(x, i, axis, keep=False):
    """Entry i of x along axis: `lax.index_in_dim`, far cheaper to trace than x[..., i, ...]."""
    return jax.lax.index_in_dim(x, i, axis, keepdims=keep)


def _homogeneous(x):
    """(..., 3, 4, B) rows [R | p] -> (..., 4, 4, B), with the row (0, 0, 0, 1) below."""
    last = jnp.broadcast_to(_unit_row(x.dtype), x.shape[:-3] + (1, 4, x.shape[-1]))
    return jnp.concatenate([x, last], -3)


def _unit_row(dtype):
    """The row (0, 0, 0, 1) as a (1, 4, 1) literal: no scatter to compile."""
    row = np.zeros((1, 4, 1), dtype)
    row[0, 3, 0] = 1.0
    return row


def _compose(x, t):
    """[R | p] (3, 4, B) times [[L, l], [0, 1]] given as t = [L | l] (3, 4, B or 1).

    Written as four broadcast products: one elementwise loop over (3, 4, B), no
    small matrix products (which XLA's CPU backend runs slowly when batched).
    """
    last = _at(x, 3, 1, keep=True) * _unit_row(x.dtype)
    return sum(_at(x, m, 1, keep=True) * _at(t, m, 0, keep=True) for m in range(3)) + last


def joint_constants(chain, dt):
    """Per joint, the local transform [L | l] = c1 + c0 cos(t) + c2 sin(t) | A_pos + w t.

    A hinge: A R(a, t) = A a a^T + (A - A a a^T) cos t + A [a]x sin t (Rodrigues), w = 0;
    a slide: L = A, w = A a. Returns the table (n, 3, 3, 3) of c1, c0, c2 (one array,
    so one compiled kernel) and w (n, 3), computed with elementwise products (no tiny
    dots) and differentiable in the chain's geometry.
    """
    return joint_constants_of(chain.A_rot[:-1], chain.axes, chain.revolute, dt)


def joint_constants_of(a_rot, axes, hinge, dt):
    """`joint_constants` of the joints' fixed rotations (n, 3, 3), unit axes (n, 3) and
    hinge flags (n,) bool (static)."""
    a_rot = a_rot.astype(dt)
    ax = axes.astype(dt)
    hinge = np.asarray(hinge)
    r0, r1, r2 = (_at(a_rot, m, 2) for m in range(3))  # columns (n, 3)
    x, y, z = (_at(ax, m, 1, keep=True) for m in range(3))  # (n, 1)
    a_ax = r0 * x + r1 * y + r2 * z  # (n, 3): A a
    c1 = a_ax[:, :, None] * ax[:, None, :]
    c2 = jnp.stack([r1 * z - r2 * y, r2 * x - r0 * z, r0 * y - r1 * x], -1)  # column j: A (a x e_j)
    h = hinge[:, None, None]
    table = jnp.stack(
        [jnp.where(h, c1, a_rot), jnp.where(h, a_rot - c1, 0.0), jnp.where(h, c2, 0.0)], 1
    )
    return table, jnp.where(hinge[:, None], 0.0, a_ax)


def _geometric_jacobian(chain, lines, points, first):
    """Jacobians (f, 6, n, B) of the points (f, 3, B); point i is moved by joints 0..first+i.

    `lines` (n, 6, B) holds each joint's world axis z_j and anchor p_j. A hinge adds the
    column (z_j x (p - p_j), z_j), a slide (z_j, 0).
    """
    n = chain.dof
    f = points.shape[0]
    z = [_at(lines, i, 1)[None] for i in range(3)]  # (1, n, B)
    d = [_at(points, i, 1)[:, None] - _at(lines, 3 + i, 1)[None] for i in range(3)]  # (f, n, B)
    lin = [z[1] * d[2] - z[2] * d[1], z[2] * d[0] - z[0] * d[2], z[0] * d[1] - z[1] * d[0]]
    ang = [jnp.broadcast_to(zi, lin[0].shape) for zi in z]
    hinge = np.asarray(chain.revolute)[None, :, None]
    if not hinge.all():
        lin = [jnp.where(hinge, li, zi) for li, zi in zip(lin, ang, strict=True)]
        ang = [jnp.where(hinge, zi, 0.0) for zi in ang]
    rows = lin + ang
    moved = (np.arange(n)[None, :] <= np.arange(first, first + f)[:, None])[:, :, None]
    if not moved.all():
        rows = [jnp.where(moved, r, 0.0) for r in rows]
    return jnp.stack(rows, 1)


def scan_unroll(chain) -> int | bool:
    """Steps of the joint scan unrolled into one loop iteration: the chain's ``unroll``
    (1: none; True: all), or by the default backend: none on a CPU (see
    `_spatial_frames`), all on an accelerator, where every loop step costs kernel launches
    and unrolled steps fuse into one kernel (measured in bench/README.md, "On a GPU")."""
    if chain.unroll is not None:
        return chain.unroll
    return 1 if jax.default_backend() == "cpu" else True


def _spatial_frames(chain: SpatialChain, q, out=()):
    """The joint recursion, batch axis last: per-joint outputs and the end-effector frame.

    **Arguments:**

    - `chain`: the chain; `q`: (..., n) joint values.
    - `out`: what to keep per joint: ``"x"`` its frame [R | p] (3, 4, B), ``"lines"`` its
      world axis and anchor (z, p) (6, B).

    **Returns:** a tuple with one (n, ...) array per entry of `out`, and the end
    effector's [R | p] (3, 4, B), B being the flattened batch.

    The recursion is a `lax.scan` over the joints, so every joint's frame is stored
    once and read by the next step. Unrolled, XLA's CPU fusion recomputed the chain of
    products inside each consumer fusion (in the optimized HLO: every output row
    re-ran the whole chain, and sin/cos ran once per matrix entry), which made the
    Panda's pose and Jacobian 10-20x slower at batch 1e3-1e4 and its compile 3-5x
    longer (``bench/bench_kernels.py``). Each step is one elementwise loop over (3, 4, B) rows.
    On an accelerator the scan is unrolled (`scan_unroll`): there each loop step costs
    kernel launches, and the Panda's IK at batch 2000 took 6.9 ms unrolled against 7.8 ms
    as a loop on an H200 (the same at 1e6; bench/README.md, "On a GPU").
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
    theta = q.astype(dt).reshape((-1, n)).T - chain.refs.astype(dt)[:, None]  # (n, B)
    size = theta.shape[1]
    a_pos = chain.A_pos.astype(dt)
    table, w = joint_constants(chain, dt)
    sin, cos = sincos(theta)  # once for all joints, stored: not recomputed per entry
    slides = "P" in chain.joints

    def step(x, xs):
        c = [_at(xs["table"], i, 0)[..., None] for i in range(3)]  # c1, c0, c2: (3, 3, 1)
        rot = c[0] + c[1] * xs["cos"] + c[2] * xs["sin"]
        shift = xs["pos"][:, None]
        shift = (
            shift + xs["w"][:, None] * xs["theta"] if slides else jnp.broadcast_to(shift, (3, size))
        )
        x = _compose(x, jnp.concatenate([rot, shift[:, None]], 1))
        ys = []
        for kind in out:
            if kind == "x":
                ys.append(x)
            else:
                z = sum(_at(x, m, 1) * _at(xs["axis"], m, 0) for m in range(3))
                ys.append(jnp.concatenate([z, _at(x, 3, 1)]))
        return x, tuple(ys)

    xs = dict(table=table, pos=a_pos[:n], sin=sin, cos=cos)
    if slides:
        xs.update(w=w, theta=theta)
    if "lines" in out:
        xs["axis"] = chain.axes.astype(dt)
    x0 = jnp.broadcast_to(np.eye(3, 4, dtype=dt)[..., None], (3, 4, size))
    x, ys = jax.lax.scan(step, x0, xs, unroll=scan_unroll(chain))
    end = jnp.concatenate([chain.A_rot[n].astype(dt), a_pos[n][:, None]], 1)
    return ys, _compose(x, end[..., None])
