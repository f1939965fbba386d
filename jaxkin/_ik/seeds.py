"""Starting points: the default q0 and the box that random restarts are drawn from."""

from __future__ import annotations

import jax.numpy as jnp


def seed_box(chain):
    """Finite (lower, upper) bounds to draw random seeds from: the limits where finite;
    an unlimited side lies a span (pi for revolute joints, the chain's reach for
    prismatic ones) beyond the other limit, or at -span / +span if both are open."""
    lim = chain.limits
    span = jnp.where(jnp.asarray(chain.revolute), jnp.pi, chain.reach()).astype(lim.dtype)
    lo_ok, hi_ok = jnp.isfinite(lim[:, 0]), jnp.isfinite(lim[:, 1])
    lo = jnp.where(lo_ok, lim[:, 0], jnp.where(hi_ok, lim[:, 1] - 2 * span, -span))
    hi = jnp.where(hi_ok, lim[:, 1], jnp.where(lo_ok, lim[:, 0] + 2 * span, span))
    return lo, hi


def default_q0(chain):
    """(n,) the middle of the limits where both are finite, else 0 clipped into them."""
    lim = chain.limits
    both = jnp.isfinite(lim[:, 0]) & jnp.isfinite(lim[:, 1])
    mid = jnp.where(both, 0.5 * (lim[:, 0] + lim[:, 1]), 0.0)
    return jnp.clip(mid, lim[:, 0], lim[:, 1])
