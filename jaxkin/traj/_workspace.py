"""The warm-started IK that follows a straight workspace path, and its joint rates.

A path runs from goal `a` to goal `b` in the goal's own format (a chain's target kinds);
the chain interpolates it (`Chain.interpolate`, `Chain.path_tangent`): positions on the
segment between them, a planar angle by the shorter way round, a spatial rotation along
the geodesic R(s) = exp(s phi) R_a with phi = log(R_b R_a^T) (world frame), so the
angular velocity is phi ds/dt, the same axis throughout.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .. import _validate as v
from .._errors import JaxkinError
from .._ik.api import ik
from .._ik.residual import residual
from .._math.linalg import damped_pinv

# keywords of jk.ik that a path may set (q0 is the warm start; a path is one batch)
IK_OPTIONS = ("method", "restarts", "key", "tol", "max_iters", "step", "limits")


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
    dx = jax.vmap(lambda a, b: chain.path_tangent(kind, a, b))(prev, targets)

    def step(q, inputs):
        target, d = inputs
        e0, jac = residual(chain, kind, target, q)
        mid = q + 0.5 * damped_pinv(jac.astype(dt), d)
        _, jac_mid = residual(chain, kind, target, mid)
        pred = q + damped_pinv(jac_mid.astype(dt), d)
        e1, _ = residual(chain, kind, target, pred)
        better = jnp.sum(e1 * e1) < jnp.sum(e0 * e0)  # False for NaN
        res = ik(chain, target, jnp.where(better, pred, q), **kwargs)
        return res.q, res

    _, res = jax.lax.scan(step, q_start.astype(dt), (targets, dx))
    return res


def joint_rates(chain, kind: str, q, xd, xdd):
    """Joint velocity and acceleration that move the end effector at (xd, xdd).

    qd = J^+ xd, and qdd its exact time derivative along the path,
    J^+ xdd + d/dt(J^+(q)) xd: for a redundant chain this is the min-norm velocity
    field that a warm-started IK path follows (each solver step lies in J's row space).
    One sample: q (n,), xd and xdd (m,).
    """

    def rate(q, y):
        jac = chain.task_jacobian(kind, chain._ee_pose_jacobian(q)[1])
        return damped_pinv(jac.astype(y.dtype), y)

    qd = rate(q, xd)
    _, dqd = jax.jvp(lambda p: rate(p, xd), (q,), (qd,))
    return qd, rate(q, xdd) + dqd
