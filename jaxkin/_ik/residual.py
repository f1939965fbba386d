"""Residuals of IK targets: the error e = target - f(q), its Jacobian, and its norms.

The chain computes the error rows (`Chain.target_error`); this module pairs them with
the end-effector Jacobian and splits them into position and rotation errors.
"""

from __future__ import annotations

import jax.numpy as jnp

from .._math.linalg import dot_short


def residual(chain, kind: str, target, q):
    """The error e = target - f(q) and its Jacobian J, with e(q + dq) ~ e(q) - J dq.

    Batched over leading axes. Planar pose errors wrap the angle to (-pi, pi]; spatial
    pose errors use the rotation vector log(R_target R^T) (world frame).
    Returns e (..., m) and J (..., m, n), m = 2 | 3 (planar) or 3 | 6 (spatial).
    """
    pose, jac = chain._ee_pose_jacobian(q)
    return chain.target_error(kind, target, pose), jac[..., chain.task_rows(kind), :]


def split_errors(chain, kind, e, safe=False):
    """(pos_error, rot_error) norms of a residual; `safe`: with a zero gradient at zero
    error (the solver's loop, never differentiated, uses the plain norm)."""
    npos = chain.position_dim
    norm = _safe_norm if safe else _norm
    pos = norm(e[..., :npos])
    if kind == "position":
        # derived from pos, so that a sharded batch keeps its layout (a constant would not)
        return pos, jnp.where(jnp.isfinite(pos), pos * 0, 0.0)
    return pos, norm(e[..., npos:])


def _norm(x):
    return jnp.sqrt(dot_short(x, x))


def _safe_norm(x):
    h = dot_short(x, x)
    zero = h == 0  # NaN stays NaN (a non-finite target must not pass as solved)
    return jnp.where(zero, 0.0, jnp.sqrt(jnp.where(zero, 1.0, h)))


def _position_error(chain, target, q):
    return residual(chain, "position", target, q)[0]


def _pose_error(chain, target, q):
    return residual(chain, "pose", target, q)[0]


#: the error function of each target kind, for the implicit derivatives
ERRORS = {"position": _position_error, "pose": _pose_error}
