"""Small dense linear algebra, unrolled for batch-major code.

Batched LAPACK calls on many tiny matrices are slow on CPU; a Cholesky solve of a
fixed small size written out entry by entry fuses into elementwise code that
vectorizes over the batch (and is just as good on a GPU).
"""

from __future__ import annotations

import jax.numpy as jnp


def spd_solve(a, b):
    """Solve ``a x = b`` for symmetric positive definite ``a`` (..., m, m), ``b`` (..., m)."""
    m = a.shape[-1]
    low = [[None] * m for _ in range(m)]
    for i in range(m):
        for j in range(i + 1):
            acc = a[..., i, j]
            for k in range(j):
                acc = acc - low[i][k] * low[j][k]
            if i == j:
                low[i][i] = jnp.sqrt(jnp.maximum(acc, jnp.finfo(a.dtype).tiny))
            else:
                low[i][j] = acc / low[j][j]
    y = [None] * m
    for i in range(m):
        acc = b[..., i]
        for k in range(i):
            acc = acc - low[i][k] * y[k]
        y[i] = acc / low[i][i]
    x = [None] * m
    for i in reversed(range(m)):
        acc = y[i]
        for k in range(i + 1, m):
            acc = acc - low[k][i] * x[k]
        x[i] = acc / low[i][i]
    return jnp.stack(x, -1)
