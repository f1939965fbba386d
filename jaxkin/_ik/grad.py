"""Derivatives of IK solutions by implicit differentiation, not through the iterations.

The solver returns q* with e(q*, target, chain) ~ 0. Differentiating that condition,
A dq + B = 0 with A = de/dq and B = de/dtheta dtheta (theta: the target and every array
of the chain), gives one rule for every shape of A (m task rows, n joints):

    dq = -(A^T A + mu I)^-1 A^T B  =  -A^T (A A^T + mu I)^-1 B,

the damped pseudo-inverse -A^+ B: A^-1 B for a square A, the minimum-norm solution for
n > m (the derivative of the least-change solution; nothing about motion in the null
space), the least-squares solution for n < m (the derivative of the Gauss-Newton fixed
point, the Jacobian held at q*). The system solved is the smaller of n x n and m x m.

The rule is a `custom_jvp`, linear in the tangents, so reverse mode comes from JAX's
transposition, and its cost is a few kernel evaluations at q*, whatever `max_iters` was.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from .._math.linalg import damped_pinv


@partial(jax.custom_jvp, nondiff_argnums=(0, 1))
def implicit_solution(error, limited, chain, target, q, e, converged, active=None):
    """`(q, e)` unchanged, with the implicit derivative of the solution attached.

    **Arguments:**

    - `error`: ``error(chain, target, q) -> e (B, m)``, the solver's residual
      (target - f(q)), a static function.
    - `limited`: whether the solve kept the joints within `chain.limits` (static).
    - `chain`: the chain, whose float arrays are differentiated.
    - `target`: (B, ...) flat batch of targets (a pytree: a `Goal` with its weights).
    - `q`: (B, n) the solver's answers (their own tangents are ignored: pass them
      through `stop_gradient`).
    - `e`: (B, m) the residuals at `q`.
    - `converged`: (B,) bool, the errors are under the tolerance.
    - `active`: (n,) bool or None: joints that did not move (False) keep a zero derivative.

    **Returns:** `(q, e)`. Their tangents: `dq` by the rule of this module; `de = B + A dq`,
    the first-order change of the residual (zero where the linearized condition is
    solvable, the leftover of the least-squares fit elsewhere).
    """
    return q, e


@implicit_solution.defjvp
def _implicit_jvp(error, limited, primals, tangents):
    chain, target, q, e, converged, active = primals
    dchain, dtarget = tangents[0], tangents[1]
    dt = q.dtype
    n = q.shape[-1]
    # a non-finite target (success=False) gets a zero derivative; its rows are evaluated
    # at a finite stand-in so no NaN enters the linear map (0 * NaN in the transpose)
    ok = jnp.all(jnp.isfinite(e), -1) & jnp.all(jnp.isfinite(q), -1)
    target = jax.tree_util.tree_map(
        lambda t: jnp.where(ok.reshape(ok.shape + (1,) * (t.ndim - 1)), t, _stand_in(t)), target
    )
    q = jnp.where(ok[:, None], q, 0.0)

    def err(c, t, qq):
        return error(c, t, qq).astype(dt)

    # B: the residual's change with the target and the chain at fixed q
    _, b = jax.jvp(lambda c, t: err(c, t, q), (chain, target), (dchain, dtarget))

    # A = de/dq, one forward-mode column per joint (n <= a few dozen)
    def column(d):
        return jax.jvp(lambda qq: err(chain, target, qq), (q,), (jnp.broadcast_to(d, q.shape),))[1]

    a = jax.vmap(column, out_axes=-1)(jnp.eye(n, dtype=dt))  # (B, m, n)

    pinned = jnp.zeros(q.shape, bool) if active is None else jnp.broadcast_to(~active, q.shape)
    dq_pin = jnp.zeros_like(q)
    if limited:
        # joints held at a limit by the solver stay there: they move with their limit only
        # (zero derivative with respect to everything else), the others solve for the rest
        lim = chain.limits.astype(dt)
        dlim = dchain.limits.astype(dt)
        at_lo, at_hi = q <= lim[:, 0], q >= lim[:, 1]
        pinned = pinned | at_lo | at_hi
        dq_pin = jnp.where(at_lo, dlim[:, 0], jnp.where(at_hi, dlim[:, 1], 0.0))
        if active is not None:
            dq_pin = jnp.where(active, dq_pin, 0.0)
        b = b + jnp.sum(a * dq_pin[:, None, :], -1)
    if limited or active is not None:
        a = jnp.where(pinned[:, None, :], 0.0, a)

    # damping relative to the mean squared singular value: at machine precision where the
    # solve converged (the pseudo-inverse itself); larger where it did not, which bounds
    # the derivative near the singular configurations of unreachable targets
    eps = jnp.finfo(dt).eps
    rel = jnp.where(converged, 16 * eps, jnp.sqrt(eps)).astype(dt)
    dq_free = -damped_pinv(a, b, rel, _floor(a.dtype))
    de = b + jnp.sum(a * dq_free[:, None, :], -1)
    dq = jnp.where(pinned, dq_pin, dq_free)
    dq = jnp.where(ok[:, None], dq, 0.0)
    de = jnp.where(ok[:, None], de, 0.0)
    return (primals[2], primals[3]), (dq, de)


def _stand_in(target):
    """A finite target of the same shape: the identity pose for 4x4 targets, else zeros."""
    if target.shape[-2:] == (4, 4):
        return jnp.broadcast_to(jnp.eye(4, dtype=target.dtype), target.shape)
    return jnp.zeros_like(target)


def _floor(dtype) -> float:
    """The damping's floor: keeps a zero Jacobian (every joint pinned) finite in both modes."""
    return float(np.sqrt(np.finfo(dtype).tiny))
