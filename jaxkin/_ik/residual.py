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
    Returns e (..., m) and J (..., m, n), m = 2 | 3 (planar) or 3 | 6 (spatial) per end
    effector.
    """
    pose, jac = chain._ee_pose_jacobian(q)
    return chain.target_error(kind, target, pose), chain.task_jacobian(kind, jac)


def split_errors(chain, kind, e, safe=False):
    """(pos_error, rot_error) norms (..., *ee_shape) of a residual e (..., m), one pair per
    end effector; `safe`: with a zero gradient at zero error (the solver's loop, never
    differentiated, uses the plain norm)."""
    npos = chain.position_dim
    per_ee = npos if kind == "position" else chain.task_dim
    e = e.reshape(e.shape[:-1] + chain.ee_shape + (per_ee,))
    norm = _safe_norm if safe else _norm
    pos = norm(e[..., :npos])
    if kind == "position":
        # derived from pos, so that a sharded batch keeps its layout (a constant would not)
        return pos, jnp.where(jnp.isfinite(pos), pos * 0, 0.0)
    return pos, norm(e[..., npos:])


def within(chain, pos, rot, tol_pos, tol_rot):
    """(...) bool: every end effector's errors (..., *ee_shape) are within the tolerances."""
    ok = (pos <= tol_pos) & (rot <= tol_rot)
    return jnp.all(ok, tuple(range(ok.ndim - len(chain.ee_shape), ok.ndim)))


def converged(chain, kind, e, tol_pos, tol_rot):
    """(...) bool: the residuals e (..., m) are within the tolerances."""
    return within(chain, *split_errors(chain, kind, e), tol_pos, tol_rot)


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
