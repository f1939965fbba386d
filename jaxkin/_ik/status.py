"""`IKStatus`: why a target's solve ended as it did, one code per target.

Computed after the solve from the answer, the target and the chain (never from the
solver's own bookkeeping), in this order: a non-finite target is NONFINITE; a success
is CONVERGED; a target that lies outside the chain's proven reach (`Chain.reach_bound`)
is BEYOND_REACH; an answer with a joint at one of its limits is LIMIT_BLOCKED (at a
local minimum of the error a joint at its limit is one the descent would push out);
anything else is STALLED (a local minimum, or the seeds and iterations ran out).
"""

from __future__ import annotations

import enum

import jax.numpy as jnp
import numpy as np


class IKStatus(enum.IntEnum):
    """The codes of `IKResult.status` (int8)."""

    #: the errors are within `tol` (and the joints within their limits): `success`
    CONVERGED = 0
    #: a local minimum of the error, or out of seeds and iterations
    STALLED = 1
    #: the target lies outside a proven bound of the chain's reach
    BEYOND_REACH = 2
    #: not converged, with a joint at one of its limits
    LIMIT_BLOCKED = 3
    #: the target (or its weights) holds a NaN or an infinity
    NONFINITE = 4


def status(opts, chain, target, q, success, tol_pos, finite, weights=None):
    """(...) int8 codes of flat answers of a solve with options `opts`
    (`jaxkin._ik.solve.Options`): target (B, ...), q (B, n), success (B,), `finite` (B,)
    whether the target's entries are finite; `weights` (B, m) or None (a target with a
    freed position axis is never called beyond reach)."""
    kind, limits = opts.kind, opts.limits
    anchor, radius = chain.reach_bound()
    pos = chain.position(target) if kind == "pose" else target
    gap = jnp.sqrt(jnp.sum((pos - anchor.astype(pos.dtype)) ** 2, -1))
    far = gap > radius.astype(pos.dtype) + tol_pos  # (B, *ee_shape)
    far = jnp.any(far, tuple(range(1, far.ndim)))
    if weights is not None:
        per_ee = chain.position_dim if kind == "position" else chain.task_dim
        k = int(np.prod(chain.ee_shape, dtype=int))
        per = weights.reshape(weights.shape[:1] + (k, per_ee))
        far = far & jnp.all(per[..., : chain.position_dim] > 0, (1, 2))
    code = jnp.full(success.shape, IKStatus.STALLED, jnp.int8)
    if limits:
        lim = chain.limits.astype(q.dtype)
        at = (q <= lim[:, 0]) | (q >= lim[:, 1])
        code = jnp.where(jnp.any(at, -1), jnp.int8(IKStatus.LIMIT_BLOCKED), code)
    code = jnp.where(far, jnp.int8(IKStatus.BEYOND_REACH), code)
    code = jnp.where(success, jnp.int8(IKStatus.CONVERGED), code)
    return jnp.where(finite, code, jnp.int8(IKStatus.NONFINITE))
