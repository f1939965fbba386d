"""Starting points: the default q0, the box that random restarts are drawn from, and the
draw itself.

The seeds are a counter-based hash of (the key, the target's index in the whole batch,
the seed, the joint), not `jax.random` draws: the same numbers in any chunk, and a few
integer operations per entry, where `jax.random.uniform` over (targets, seeds, joints)
from `fold_in` keys took ~0.5 s of the solver's first compile (1000 Panda targets, 32
restarts, a 2-core Xeon).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def pcg(v):
    """The PCG hash of uint32 words (Jarzynski and Olano, "Hash Functions for GPU
    Rendering", JCGT 2020): a bijection of 32-bit words that mixes every bit."""
    state = v * np.uint32(747796405) + np.uint32(2891336453)
    shift = (state >> np.uint32(28)) + np.uint32(4)
    word = ((state >> shift) ^ state) * np.uint32(277803737)
    return (word >> np.uint32(22)) ^ word


def target_words(key, index):
    """(B,) uint32: one word per target from a `jax.random` key and the targets' indices
    (B,) in the whole batch."""
    word = pcg(index.astype(jnp.uint32))
    for part in jnp.ravel(jax.random.key_data(key)).astype(jnp.uint32):
        word = pcg(word ^ part)
    return word


def draw(words, count, lo, hi):
    """(B, count, n) seeds uniform in [lo, hi) (n,) from the targets' `words` (B,)."""
    n = lo.shape[0]
    counter = jnp.arange(1, count * n + 1, dtype=jnp.uint32).reshape(count, n)
    bits = pcg(words[:, None, None] ^ pcg(counter))
    unit = (bits >> np.uint32(8)).astype(lo.dtype) * np.float32(2.0**-24)  # [0, 1)
    return lo + unit * (hi - lo)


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
