"""Straight workspace paths and the warm-started IK that follows them.

A path runs from pose `a` to pose `b` in the goal's own format: planar (2,) positions
or (3,) poses [x, y, theta]; spatial (3,) positions or (4, 4) poses. Positions move on
the segment between them, a planar angle by the shorter way round, a spatial rotation
along the geodesic R(s) = exp(s phi) R_a with phi = log(R_b R_a^T) (world frame), so
the angular velocity is phi ds/dt, the same axis throughout.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .. import _validate as v
from .._errors import JaxkinError
from .._ik import ik, residual
from .._kinematics import end_effector
from .._linalg import spd_solve
from .._so3 import log as so3_log

# keywords of jk.ik that a path may set (q0 is the warm start; a path is one batch)
IK_OPTIONS = ("method", "restarts", "key", "tol", "max_iters", "step", "limits")


def goal_kind(chain, goal, name: str) -> tuple[str, int]:
    """("position" | "pose", number of trailing axes of one goal)."""
    if chain.planar:
        v.check_last_dim(goal, name, (2, 3), "(a planar position (x, y) or pose (x, y, theta))")
        return ("position" if goal.shape[-1] == 2 else "pose"), 1
    if goal.ndim >= 2 and goal.shape[-2:] == (4, 4):
        return "pose", 2
    if goal.ndim >= 1 and goal.shape[-1] == 3:
        return "position", 1
    raise JaxkinError(
        f"{name}: expected shape (..., 3) (a position) or (..., 4, 4) (a homogeneous pose) "
        f"for a spatial chain, got shape {tuple(goal.shape)}"
    )


def task_rows(chain, kind: str) -> slice:
    """The rows of the end-effector Jacobian that a goal of this kind constrains."""
    if kind == "pose":
        return slice(None)
    return slice(0, 2 if chain.planar else 3)


def parse_ik_options(ik_opts: dict):
    """(hashable static options, key or None) from `**ik_opts`."""
    unknown = sorted(set(ik_opts) - set(IK_OPTIONS))
    if unknown:
        raise JaxkinError(
            f"ik_opts: unknown option(s) {unknown}; jk.ik options a path accepts: {IK_OPTIONS}"
        )
    key = ik_opts.get("key")
    static = []
    for name in sorted(set(ik_opts) - {"key"}):
        value = ik_opts[name]
        if hasattr(value, "tolist") and not v.is_tracer(value):
            value = value.tolist()
        if isinstance(value, list):
            value = tuple(value)
        try:
            hash(value)
        except TypeError:
            raise JaxkinError(
                f"{name}: expected a plain (static) value for jk.ik, got {v.describe(value)}"
            ) from None
        static.append((name, value))
    return tuple(static), key


def _wrap(angle):
    return jnp.arctan2(jnp.sin(angle), jnp.cos(angle))


def _hat(w):
    z = jnp.zeros_like(w[..., 0])
    rows = [
        jnp.stack([z, -w[..., 2], w[..., 1]], -1),
        jnp.stack([w[..., 2], z, -w[..., 0]], -1),
        jnp.stack([-w[..., 1], w[..., 0], z], -1),
    ]
    return jnp.stack(rows, -2)


def so3_exp(w):
    """(..., 3) rotation vectors -> (..., 3, 3) rotations (Rodrigues), finite gradients at 0."""
    th2 = jnp.sum(w * w, -1)
    small = th2 < jnp.finfo(w.dtype).eps
    th = jnp.sqrt(jnp.where(small, 1.0, th2))
    a = jnp.where(small, 1.0 - th2 / 6.0, jnp.sin(th) / th)
    b = jnp.where(small, 0.5 - th2 / 24.0, (1.0 - jnp.cos(th)) / jnp.where(small, 1.0, th2))
    k = _hat(w)
    eye = jnp.eye(3, dtype=w.dtype)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


def start_goal(chain, kind: str, q):
    """The end-effector pose at `q` (n,) in the goal format of `kind`."""
    pose = end_effector(chain, q)
    if kind == "pose":
        return pose
    return pose[..., :2] if chain.planar else pose[..., :3, 3]


def _lerp(a, b, s):
    # exact at both ends: s = 0 gives a, s = 1 gives b
    return (1.0 - s) * a + s * b


def point_at(chain, kind: str, a, b, s):
    """The target at path parameter s (a scalar) between goals a and b."""
    if kind == "position":
        return _lerp(a, b, s)
    if chain.planar:
        theta = a[2] + s * _wrap(b[2] - a[2])
        return jnp.concatenate([_lerp(a[:2], b[:2], s), theta[None]])
    phi = so3_log(b[:3, :3] @ a[:3, :3].T)
    rot = jnp.where(s >= 1.0, b[:3, :3], so3_exp(s * phi) @ a[:3, :3])
    pos = _lerp(a[:3, 3], b[:3, 3], s)
    top = jnp.concatenate([rot, pos[:, None]], 1)
    return jnp.concatenate([top, b[3:]], 0)


def tangent(chain, kind: str, a, b):
    """d target / ds between goals a and b, in the coordinates of the Jacobian rows."""
    if kind == "position":
        return b - a
    if chain.planar:
        return jnp.concatenate([b[:2] - a[:2], _wrap(b[2] - a[2])[None]])
    phi = so3_log(b[:3, :3] @ a[:3, :3].T)
    return jnp.concatenate([b[:3, 3] - a[:3, 3], phi])


def solve_along(chain, kind: str, targets, q_start, key, opts):
    """IK at every target in turn, each warm-started from the answer before.

    The warm start is the previous answer moved along the path by a midpoint (RK2) step
    of the velocity field dq = J^+ dx (dx the target increment), kept only when it lands
    closer to the target than the previous answer itself (so a step past a singularity
    falls back to the plain warm start). For a redundant chain this keeps the path on
    the min-norm flow that `joint_rates` reports, to second order in the step.

    `targets` (T, ...), `q_start` (n,). Returns the `IKResult` of every step, (T, ...).
    """
    kwargs = dict(opts)
    if key is not None:
        kwargs["key"] = key
    dt = jnp.result_type(q_start, targets)
    prev = jnp.concatenate([targets[:1], targets[:-1]], 0)
    dx = jax.vmap(lambda a, b: tangent(chain, kind, a, b))(prev, targets)

    def step(q, inputs):
        target, d = inputs
        e0, jac = residual(chain, kind, target, q)
        mid = q + 0.5 * _pinv_apply(jac.astype(dt), d)
        _, jac_mid = residual(chain, kind, target, mid)
        pred = q + _pinv_apply(jac_mid.astype(dt), d)
        e1, _ = residual(chain, kind, target, pred)
        better = jnp.sum(e1 * e1) < jnp.sum(e0 * e0)  # False for NaN
        res = ik(chain, target, jnp.where(better, pred, q), **kwargs)
        return res.q, res

    _, res = jax.lax.scan(step, q_start.astype(dt), (targets, dx))
    return res


def _pinv_apply(jac, y):
    """J^+ y for one (m, n) Jacobian of full rank (min-norm, or least squares)."""
    m, n = jac.shape
    if n >= m:
        return jac.T @ spd_solve(jac @ jac.T, y)
    return spd_solve(jac.T @ jac, jac.T @ y)


def joint_rates(chain, kind: str, q, xd, xdd):
    """Joint velocity and acceleration that move the end effector at (xd, xdd).

    qd = J^+ xd, and qdd its exact time derivative along the path,
    J^+ xdd + d/dt(J^+(q)) xd: for a redundant chain this is the min-norm velocity
    field that a warm-started IK path follows (each solver step lies in J's row space).
    One sample: q (n,), xd and xdd (m,).
    """
    rows = task_rows(chain, kind)

    def rate(q, y):
        jac = chain._ee_pose_jacobian(q)[1][rows]
        return _pinv_apply(jac.astype(y.dtype), y)

    qd = rate(q, xd)
    _, dqd = jax.jvp(lambda p: rate(p, xd), (q,), (qd,))
    return qd, rate(q, xdd) + dqd
