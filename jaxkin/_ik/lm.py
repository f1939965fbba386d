"""The Levenberg-Marquardt iteration, written once: the damped step, the active set at
the joint limits, the damping schedule and the end of an attempt.

The schedule (`damping`, `stalled`, the constants) serves both solvers. The step is
written on entries: a Jacobian is a list of m rows of n arrays (``jac[i][k]``), a
residual a list of m arrays, q a list of n arrays, all of one shape (or scalars). The
fused GPU kernel (`jaxkin._ik.fused`) calls it on the per-thread vectors of its block;
the XLA work queue (`jaxkin._ik.queue`) on slots-last arrays ((m, n, lanes) Jacobians,
whose slices are the entries), with J J^T and, through `keep`, the factorization's
columns stored. `tests/test_ik_fused.py` checks that both give the same answers and
iteration counts.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jax import lax

from .._math.linalg import spd_solve_entries

#: the damping of a fresh attempt, relative to the mean eigenvalue of J J^T (1000 random
#: reachable poses, restarts=32, float32: 30.6 iterations per target for the Panda and
#: 30.4 for a UR5 at 0.3, against 35.2 and 39.1 at 1e-2, 32.0 and 31.0 at 0.1, 32.3 and
#: 32.6 at 1)
LAM_START = 0.3
#: the damping is multiplied by LAM_DOWN after a step that lowers the cost (down to
#: LAM_MIN), by LAM_UP after one that does not
LAM_DOWN, LAM_UP, LAM_MIN = 0.3, 4.0, 1e-9
#: damping above this lowers no cost: the attempt sits in a local minimum
LAM_STUCK = 1e10
#: an accepted step that lowers the cost |e|^2 by less than this fraction ends the attempt
FLAT = 1e-12
#: the progress test: at the first accepted step WINDOW or more iterations after the last
#: check, an attempt's cost must have fallen below RATIO times its cost at that check, or
#: the attempt ends (a fresh seed converges sooner than an attempt crawling towards a
#: local minimum or along a limit); rejected steps while the damping adapts defer it, up
#: to 2 WINDOW iterations
WINDOW, RATIO = 4, 0.5


def wrapping(lo, hi, periodic):
    """Whether a joint wraps round instead of stopping at its limits: a joint whose
    kinematics repeat every turn (`periodic`, `jaxkin._model.chain.Chain.periodic`) and
    whose range holds a whole turn, so that every angle has an equal one inside it (a UR
    arm's +-2 pi joints). Elementwise on lo, hi (traced or not)."""
    return periodic & (hi - lo >= 2 * np.pi)


def into_limits(q, lo, hi, wrap):
    """q moved into [lo, hi]: a wrapping joint (`wrapping`) by whole turns, the others
    clipped. Elementwise (q (..., n) against (n,) bounds, or entries against scalars)."""
    turn = 2 * np.pi
    over = jnp.ceil((q - hi) / turn)
    under = jnp.ceil((lo - q) / turn)
    turned = jnp.where(q > hi, q - turn * over, jnp.where(q < lo, q + turn * under, q))
    return jnp.clip(jnp.where(wrap, turned, q), lo, hi)


def held_bounds(lo, hi, wrap):
    """The bounds the active set tests (`propose`): none for a wrapping joint."""
    return jnp.where(wrap, -jnp.inf, lo), jnp.where(wrap, jnp.inf, hi)


def step(jac, e, lam, eps, keep=None):
    """The damped Gauss-Newton step in task space, dq = J^T (J J^T + lam s I)^-1 e, with
    s = trace(J J^T) / m + eps (equal to (J^T J + lam s I)^-1 J^T e; m <= 6, so the
    solve is tiny and unrolled). Returns the n entries of dq. `keep`: as in
    `spd_solve_entries`. `jac` and `e` may be (m, n, ...) and (m, ...) arrays (their
    slices are the entries): then the damped J J^T is stored as one array."""
    m, n = len(e), len(jac[0])
    if hasattr(jac, "ndim"):
        # slots-last arrays: J J^T as one (m, m, ...) array, stored (one loop, where its
        # m (m + 1) / 2 entries were as many loops)
        full = _sum(jac[:, None, k] * jac[None, :, k] for k in range(n))
        damp = lam * (_sum(full[i, i] for i in range(m)) / m + eps)
        eye = np.eye(m, dtype=full.dtype).reshape((m, m) + (1,) * (full.ndim - 2))
        full = lax.optimization_barrier(full + damp * eye)
        a = [[full[i, j] for j in range(i + 1)] for i in range(m)]
    else:
        a = [[_sum(jac[i][k] * jac[j][k] for k in range(n)) for j in range(i + 1)]
             for i in range(m)]  # fmt: skip
        damp = lam * (_sum(a[i][i] for i in range(m)) / m + eps)
        for i in range(m):
            a[i][i] = a[i][i] + damp
    y = spd_solve_entries(a, e, keep)
    return [_sum(jac[i][k] * y[i] for i in range(m)) for k in range(n)]


def propose(jac, e, lam, eps, q=None, lo=None, hi=None, held_by="step", keep=None):
    """The step to try: `step`, or with limits (`q`, `lo`, `hi` given: n entries each)
    the active-set step: joints at a limit that the step pushes outwards are held there
    and the others solve for the rest (plain clipping stalls there). `held_by`:
    what the outward test looks at, the step ("step") or the descent direction J^T e
    ("gradient", one solve less; `jaxkin._ik.config.Settings`). `keep`: as in `step`.
    `jac`, `e` and `q` may also be (m, n, ...), (m, ...) and (n, ...) arrays, whose
    slices are their entries (the XLA queue's slots-last layout)."""
    n = len(jac[0])
    if q is None:
        return step(jac, e, lam, eps, keep)
    if held_by == "gradient":
        dq = [_sum(jac[i][k] * e[i] for i in range(len(e))) for k in range(n)]
    else:
        dq = step(jac, e, lam, eps, keep)
    held = [((q[k] <= lo[k]) & (dq[k] < 0)) | ((q[k] >= hi[k]) & (dq[k] > 0)) for k in range(n)]
    if hasattr(jac, "ndim"):  # an (m, n, ...) array: one select, not m n of them
        free_jac = jnp.where(jnp.stack(held)[None], 0.0, jac)
    else:
        free_jac = [[jnp.where(held[k], 0.0, row[k]) for k in range(n)] for row in jac]
    free = step(free_jac, e, lam, eps, keep)
    return [jnp.where(held[k], 0.0, free[k]) for k in range(n)]


def _sum(terms):
    """The terms added in order, the first not added to 0 (as `dot_short`)."""
    terms = iter(terms)
    total = next(terms)
    for t in terms:
        total = total + t
    return total


def damping(lam, better, fresh):
    """The damping after a trial step: LAM_START for a fresh attempt, lowered after a step
    that lowered the cost (`better`), raised after one that did not."""
    lowered = jnp.maximum(lam * LAM_DOWN, LAM_MIN)
    return jnp.where(fresh, LAM_START, jnp.where(better, lowered, lam * LAM_UP))


def stalled(lam, better, h, h_try, flat=FLAT):
    """Whether an attempt ends after a trial step (its damping `lam` already updated):
    no damping lowers the cost, or the accepted step lowered it by `flat` h or less."""
    return (lam > LAM_STUCK) | (better & (jnp.abs(h - h_try) <= flat * h))


def slow(it, taken, h, mark, checked):
    """The progress test after an attempt's `it`-th trial step (`taken`: accepted), its
    cost now `h`, and `mark` at its last check, iteration `checked`: (whether the attempt
    ends, the new mark, the new iteration of the last check)."""
    check = (taken & (it - checked >= WINDOW)) | (it - checked >= 2 * WINDOW)
    crawl = check & ~(h < RATIO * mark)  # NaN h: slow
    return crawl, jnp.where(check, h, mark), jnp.where(check, it, checked)
