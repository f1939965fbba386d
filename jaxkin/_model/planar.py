"""Planar serial chains of revolute (R) and prismatic (P) joints.

Frame i (i < n) sits at joint i+1 and turns with link i+1; frame n is the tip.
An R joint turns its frame by ``q_i + offsets[i]``; a P joint slides its frame
by ``q_i`` along the incoming x axis turned by ``offsets[i]``; then link i+1
runs ``link_lengths[i]`` along the frame's x axis.

The kernels need no 3x3 or 4x4 products and no scan: the frame angles are a
running sum of the joint turns, the positions a running sum of link vectors,
both taken as products with constant triangular matrices over a joint-major
layout; sines and cosines come from the vectorizable `jaxkin._math.trig.sincos` (see
``bench/bench_fk.py``).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .. import _validate as v
from .._errors import JaxkinError
from .._math.trig import sincos, wrap
from .chain import Chain


@dataclasses.dataclass(frozen=True)
class PlanarChain(Chain):
    """A planar serial chain (a pytree: `joints` is static, the rest are arrays).

    Attributes (n joints):
        link_lengths: (n,) meters.
        offsets: (n,) radians, added to each joint's angle (R) or slide direction (P).
        base: (3,) the root pose [x, y, theta].
        limits: (n, 2) lower and upper joint bounds (rad or m); +-inf when unlimited.
        link_masses, joint_masses: (n,) kg, used by the simulator only.
        ee_mass: () kg at the tip, used by the simulator only.
        joints: the joint types, a string of "R" and "P".
    """

    link_lengths: jax.Array
    offsets: jax.Array
    base: jax.Array
    limits: jax.Array
    link_masses: jax.Array
    joint_masses: jax.Array
    ee_mass: jax.Array
    joints: str = dataclasses.field(metadata={"static": True}, default="")

    #: rows of a twist / Jacobian block: (vx, vy, omega)
    task_dim = 3
    position_dim = 2
    pose_shape = (3,)
    wrench_sizes = (2, 3)

    def __repr__(self) -> str:
        return f"PlanarChain(joints={self.joints!r}, link_lengths={np.asarray(self.link_lengths)})"

    # -- kernels: q is (..., n), already checked ------------------------------------------

    def _frames(self, q):
        """(..., n+1, 3) poses [x, y, theta] of all frames."""
        x, y, th = _planar_frames(self, q)
        return jnp.stack([jnp.stack(x, -1), jnp.stack(y, -1), jnp.stack(th, -1)], -1)

    def _jacobians(self, q):
        """(..., n+1, 3, n) geometric Jacobians (rows vx, vy, omega) of all frames."""
        x, y, th = _planar_frames(self, q)
        return jnp.stack([_frame_jacobian(self, x, y, th, i) for i in range(self.dof + 1)], -3)

    def _ee_pose_jacobian(self, q):
        """The end-effector pose (..., 3) and its Jacobian (..., 3, n), sharing one fk."""
        x, y, th = _planar_frames(self, q)
        pose = jnp.stack([x[-1], y[-1], th[-1]], -1)
        return pose, _frame_jacobian(self, x, y, th, self.dof)

    # -- the rest of the chain interface (`jaxkin._model.chain.Chain`) ---------------------

    def position(self, pose):
        return pose[..., :2]

    def base_position(self) -> np.ndarray:
        return np.asarray(self.base)[:2]

    def twist_rows(self, pose, dpose):
        return dpose  # [x, y, theta] are the twist's own coordinates

    def pose_difference(self, a, b):
        d = a - b
        return d.at[..., 2].set(wrap(d[..., 2]))

    def target_kind(self, target, name="target"):
        v.check_last_dim(target, name, (2, 3), "(a planar position (x, y) or pose (x, y, theta))")
        return ("position" if target.shape[-1] == 2 else "pose"), 1

    def target_error(self, kind, target, pose):
        pos_err = target[..., :2] - pose[..., :2]
        if kind == "position":
            return pos_err
        return jnp.concatenate([pos_err, wrap(target[..., 2] - pose[..., 2])[..., None]], -1)

    def interpolate(self, kind, a, b, s):
        if kind == "position":
            return _lerp(a, b, s)
        theta = a[2] + s * wrap(b[2] - a[2])  # the shorter way round
        return jnp.concatenate([_lerp(a[:2], b[:2], s), theta[None]])

    def path_tangent(self, kind, a, b):
        if kind == "position":
            return b - a
        return jnp.concatenate([b[:2] - a[:2], wrap(b[2] - a[2])[None]])

    def reach(self):
        return jnp.maximum(jnp.sum(self.link_lengths), 1.0)

    def reach_bound(self):
        # from the base: every link, and every slide's longest travel (unlimited: none)
        slides = jnp.asarray(~self.revolute)
        travel = jnp.max(jnp.abs(self.limits), -1)
        radius = jnp.sum(jnp.abs(self.link_lengths)) + jnp.sum(jnp.where(slides, travel, 0.0))
        return jnp.asarray(self.base)[:2], radius

    def mujoco_model(self, *, gravity=True, torque_limit=None):
        import mujoco

        from .mjcf import planar_mjcf

        xml = planar_mjcf(self, gravity=gravity, torque_limit=torque_limit)
        names = [f"joint{i + 1}" for i in range(self.dof)]
        return mujoco.MjModel.from_xml_string(xml), names


def _lerp(a, b, s):
    # exact at both ends: s = 0 gives a, s = 1 gives b
    return (1.0 - s) * a + s * b


def _frame_jacobian(chain, x, y, th, i):
    """(..., 3, n) Jacobian of frame i from the kernel's lists of frame coordinates."""
    zero = jnp.zeros_like(x[0])
    cols = []
    for j, kind in enumerate(chain.joints):
        if j > i:  # joint j is downstream of frame i
            cols.append((zero, zero, zero))
        elif kind == "R":
            # omega = 1 about z; v = z x (p_i - p_j)
            cols.append((-(y[i] - y[j]), x[i] - x[j], zero + 1.0))
        else:
            cols.append((jnp.cos(th[j]), jnp.sin(th[j]), zero))
    return jnp.stack([jnp.stack(c, -1) for c in zip(*cols, strict=True)], -2)


jax.tree_util.register_dataclass(
    PlanarChain,
    data_fields=[
        "link_lengths",
        "offsets",
        "base",
        "limits",
        "link_masses",
        "joint_masses",
        "ee_mass",
    ],
    meta_fields=["joints"],
)


def _planar_frames(chain: PlanarChain, q):
    """Frame coordinates (x, y, theta), each an (n+1, ...) array: x[i] is frame i.

    The angles are running sums of the joint turns and the positions running sums
    of the link vectors. Both sums are products with constant 0/1 triangular
    matrices, taken joint-major (joints first, the flattened batch last): on XLA's
    CPU backend this beats unrolled per-joint columns (whose fusions recompute the
    sines and cosines of every earlier joint) and ``cumsum`` (a slow reduce-window),
    as ``python bench/bench_fk.py --kernels`` measures.
    """
    dt = jnp.result_type(q, chain.link_lengths)
    base = chain.base.astype(dt)
    lengths = chain.link_lengths.astype(dt)
    offsets = chain.offsets.astype(dt)
    q = q.astype(dt)
    n = chain.dof
    revolute = chain.revolute
    batch = jnp.broadcast_shapes(
        q.shape[:-1], lengths.shape[:-1], offsets.shape[:-1], base.shape[:-1]
    )

    def rows(a, k):  # (..., k) -> (k, m), the batch flattened and last
        return jnp.broadcast_to(a, batch + (k,)).reshape(-1, k).T

    def column(a):  # a (..., k) chain array -> (k, 1), or (k, m) when the chain is batched
        return a[:, None] if a.ndim == 1 else rows(a, a.shape[-1])

    hi = jax.lax.Precision.HIGHEST  # exact float32 sums on GPUs too (no TF32)
    # th_i = base angle + offsets up to i + the R joints' q up to i
    lower = np.tril(np.ones((n, n)))
    turns = jnp.asarray(lower * revolute, dt)
    qflat = jnp.broadcast_to(q, batch + (n,)).reshape(-1, n)
    # contracting q's joint axis yields the joint-major (n, m) layout without a transpose
    th = jax.lax.dot_general(turns, qflat, (((1,), (1,)), ((), ())), precision=hi)
    th = th + column(base[..., 2:3] + jnp.cumsum(offsets, axis=-1))
    s, c = sincos(th)
    # link i runs along frame i's x axis; a P joint also slides that far before it
    slide = rows(jnp.where(revolute, 0.0, q), n)
    reach = column(lengths) if revolute.all() else column(lengths) + slide
    before = jnp.asarray(np.tril(np.ones((n + 1, n)), -1), dt)  # p_i sums links j < i
    x = jnp.matmul(before, reach * c, precision=hi) + column(base[..., 0:1])
    y = jnp.matmul(before, reach * s, precision=hi) + column(base[..., 1:2])
    if not revolute.all():
        zero = jnp.zeros_like(x[:1])
        x = x + jnp.concatenate([slide * c, zero])
        y = y + jnp.concatenate([slide * s, zero])
    th = jnp.concatenate([th, th[-1:]])  # the tip keeps the last frame's angle

    def unflatten(a):
        return a.reshape((n + 1,) + batch)

    return unflatten(x), unflatten(y), unflatten(th)


def planar(
    link_lengths,
    joints=None,
    *,
    offsets=None,
    base=(0.0, 0.0, 0.0),
    limits=None,
    link_masses=None,
    joint_masses=None,
    ee_mass=0.0,
) -> PlanarChain:
    """A planar serial chain of R and P joints.

    **Arguments:**

    - `link_lengths`: (n,) link lengths in meters, finite and >= 0.
    - `joints`: a string of "R" and "P", one letter per joint; default all "R".
    - `offsets`: (n,) radians added to each joint's angle (R) or slide direction (P);
      default zeros.
    - `base`: (3,) the root pose [x, y, theta] (m, m, rad).
    - `limits`: (n, 2) lower and upper bounds per joint (rad for R, m for P);
      default unlimited (-inf, inf). Use +-inf for one-sided limits; lower <= upper,
      a lower limit below inf and an upper one above -inf (a range holding some value).
    - `link_masses`: (n,) kg, uniform rods (simulator only); default 1 kg per meter of link.
    - `joint_masses`: (n,) kg point masses at the joints (simulator only); default zeros.
    - `ee_mass`: kg point mass at the tip (simulator only).

    **Returns:** a `PlanarChain` with n joints and n+1 frames.
    """
    lengths = v.as_float(link_lengths, "link_lengths")
    if lengths.ndim != 1 or lengths.shape[0] == 0:
        raise JaxkinError(
            f"link_lengths: expected a non-empty 1-D array (n,), got shape {tuple(lengths.shape)}"
        )
    n = lengths.shape[0]
    v.check_finite(lengths, "link_lengths", nonnegative=True)
    if joints is None:
        joints = "R" * n
    if not isinstance(joints, str):
        raise JaxkinError(f"joints: expected a string of 'R' and 'P', got {v.describe(joints)}")
    joints = joints.upper()
    if len(joints) != n or set(joints) - {"R", "P"}:
        raise JaxkinError(
            f"joints: expected {n} letters, each 'R' or 'P' (one per link), got {joints!r}"
        )
    dt = lengths.dtype

    def vec(x, name, default):
        arr = jnp.full((n,), default, dt) if x is None else v.as_float(x, name).astype(dt)
        if arr.shape != (n,):
            raise JaxkinError(f"{name}: expected shape ({n},), got shape {tuple(arr.shape)}")
        v.check_finite(arr, name, nonnegative=name.endswith("masses"))
        return arr

    offsets = vec(offsets, "offsets", 0.0)
    # default: uniform rods of 1 kg per meter
    link_masses = lengths * 1.0 if link_masses is None else vec(link_masses, "link_masses", 0.0)
    joint_masses = vec(joint_masses, "joint_masses", 0.0)
    base = v.as_float(base, "base").astype(dt)
    if base.shape != (3,):
        raise JaxkinError(
            f"base: expected a pose [x, y, theta] of shape (3,), got shape {tuple(base.shape)}"
        )
    v.check_finite(base, "base")
    ee_mass = v.as_float(ee_mass, "ee_mass").astype(dt)
    if ee_mass.shape != ():
        raise JaxkinError(f"ee_mass: expected a scalar, got shape {tuple(ee_mass.shape)}")
    v.check_finite(ee_mass, "ee_mass", nonnegative=True)
    if limits is None:
        lim = jnp.tile(jnp.array([-jnp.inf, jnp.inf], dt), (n, 1))
    else:
        lim = v.as_float(limits, "limits").astype(dt)
        if lim.shape != (n, 2):
            raise JaxkinError(
                f"limits: expected shape ({n}, 2) (lower, upper), got shape {tuple(lim.shape)}"
            )
        if not v.is_tracer(lim):
            arr = np.asarray(lim)
            empty = (arr[:, 0] == np.inf) | (arr[:, 1] == -np.inf)  # no value lies within
            if np.any(np.isnan(arr)) or np.any(arr[:, 0] > arr[:, 1]) or np.any(empty):
                raise JaxkinError(
                    "limits: expected lower <= upper, no NaN, lower < inf and upper > -inf, "
                    f"got {arr.tolist()}"
                )
    return PlanarChain(lengths, offsets, base, lim, link_masses, joint_masses, ee_mass, joints)
