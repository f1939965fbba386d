"""Levenberg-Marquardt IK of a spatial chain as one fused GPU kernel (Pallas, Triton).

Every (target, seed) pair is an item. A kernel program takes a block of items (one per
GPU thread) and runs all their iterations in registers: forward kinematics, Jacobian,
residual, the damped solve, the active set at the joint limits, the accept test; it
writes only each item's answer. The XLA program of `jaxkin._ik.queue` runs the same
iteration as many fused kernels per loop step (121 in the CPU's optimized program), each
reading and writing its intermediates in memory, plus a device-to-host read of the
loop's condition per step; here a whole solve is one launch (on an H100, 13x faster at
2000 targets and 3.5x at 1e6: bench/README.md, "On a GPU", run 3).

The algorithm is the work queue's (`jaxkin._ik.queue`) for an item with one seed, with
the schedule of `jaxkin._ik.lm`: start at the seed (projected into the limits), take up
to `max_iters` LM steps, stop at convergence, at a local minimum or when the cost stops
decreasing; the accepted point is always the best one seen. `jaxkin._ik.solve.pick`
then keeps, per target, the first seed that converged (else the one of least cost), as
for seeds run side by side in XLA.

Everything is written on lists of per-item vectors (``(block,)`` arrays), so the same
functions run inside the kernel and, for the tests, as plain jax code on whole batches.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .._math.so3 import log_entries
from .._model.spatial import SpatialChain, joint_constants
from . import lm

# layout of the constants vector: per joint, the table c1, c0, c2 (27), the fixed shift
# (3), the slide direction w (3), the axis (3), the reference (1), the limits (2)
_TABLE, _POS, _W, _AXIS, _REF, _LO, _HI, _PER_JOINT = 0, 27, 30, 33, 36, 37, 38, 39
#: after the joints: the end transform (rotation 9, row-major, then shift 3), then the
#: tolerances (position, rotation) and max_iters (as a float)
_END = 12


def constants(chain, dt, tol_pos, tol_rot, max_iters):
    """The chain and the solver's scalars as one (C,) vector of dtype `dt`."""
    n = chain.dof
    table, w = joint_constants(chain, dt)
    joints = jnp.concatenate(
        [
            table.reshape(n, 27),
            chain.A_pos[:n].astype(dt),
            w,
            chain.axes.astype(dt),
            chain.refs.astype(dt)[:, None],
            chain.limits.astype(dt),
        ],
        1,
    )
    end = jnp.concatenate([chain.A_rot[n].astype(dt).reshape(9), chain.A_pos[n].astype(dt)])
    scalars = jnp.stack([tol_pos, tol_rot, max_iters]).astype(dt)
    return jnp.concatenate([joints.reshape(-1), end, scalars])


def _compose(x, t):
    """[R | p] x [L | l] as (rot 3x3 lists, pos 3 list) pairs."""
    (r, p), (lr, lp) = x, t
    rot = [[sum(r[i][k] * lr[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
    pos = [p[i] + sum(r[i][k] * lp[k] for k in range(3)) for i in range(3)]
    return rot, pos


def pose_jacobian(c, joints, q):
    """The end-effector pose and geometric Jacobian from per-item joint values.

    `c(i)`: entry i of `constants`; `joints`: the chain's "R"/"P" letters; `q`: n
    vectors. Returns ((rot, pos), jac) with jac 6 rows (v, omega) of n vectors.
    """
    x = None
    lines = []
    for k, kind in enumerate(joints):
        base = k * _PER_JOINT
        table = [[[c(base + _TABLE + 9 * s + 3 * i + j) for j in range(3)] for i in range(3)]
                 for s in range(3)]  # fmt: skip
        theta = q[k] - c(base + _REF)
        shift = [c(base + _POS + i) for i in range(3)]
        if kind == "R":
            sin, cos = jnp.sin(theta), jnp.cos(theta)
            rot = [[table[0][i][j] + table[1][i][j] * cos + table[2][i][j] * sin
                    for j in range(3)] for i in range(3)]  # fmt: skip
        else:
            rot = table[0]
            shift = [shift[i] + c(base + _W + i) * theta for i in range(3)]
        x = (rot, shift) if x is None else _compose(x, (rot, shift))
        axis = [c(base + _AXIS + i) for i in range(3)]
        z = [sum(x[0][i][m] * axis[m] for m in range(3)) for i in range(3)]
        lines.append((z, x[1]))
    end0 = len(joints) * _PER_JOINT
    end = ([[c(end0 + 3 * i + j) for j in range(3)] for i in range(3)],
           [c(end0 + 9 + i) for i in range(3)])  # fmt: skip
    rot, pos = _compose(x, end)
    jac = [[None] * len(joints) for _ in range(6)]
    for k, (kind, (z, p)) in enumerate(zip(joints, lines, strict=True)):
        if kind == "R":
            d = [pos[i] - p[i] for i in range(3)]
            lin = [z[1] * d[2] - z[2] * d[1], z[2] * d[0] - z[0] * d[2], z[0] * d[1] - z[1] * d[0]]
            ang = z
        else:
            lin, ang = z, [0.0 * z[0]] * 3
        for i in range(3):
            jac[i][k], jac[3 + i][k] = lin[i], ang[i]
    return (rot, pos), jac


def residual(c, joints, kind, t, q):
    """(e, jac) as `jaxkin._ik.residual.residual`: t is 3 position vectors, or 12 pose entries
    (the rows [R | p] of the target, row-major)."""
    (rot, pos), jac = pose_jacobian(c, joints, q)
    if kind == "position":
        return [t[i] - pos[i] for i in range(3)], jac[:3]
    tr = [[t[4 * i + j] for j in range(3)] for i in range(3)]
    pos_err = [t[4 * i + 3] - pos[i] for i in range(3)]
    rel = [[sum(tr[i][k] * rot[j][k] for k in range(3)) for j in range(3)] for i in range(3)]
    return pos_err + log_entries(rel), jac


def _where(mask, new, old):
    return [jnp.where(mask, a, b) for a, b in zip(new, old, strict=True)]


def solve_items(c, joints, kind, limits, t, q0, recheck=True, held_by="step"):
    """Solve items: `t` target vectors, `q0` seed vectors (n). Returns (q, e, iterations).

    `c(i)` gives the constants (`constants`). Each item runs `jaxkin._ik.queue`'s LM iteration
    on its own seed; the loop stops when no item is active. `recheck`: evaluate the
    residual again at the answer (see below; not needed inside one GPU kernel).
    `held_by`: what the active set tests (`jaxkin._ik.config.Settings`, an experiment).
    """
    n = len(joints)
    dt = jnp.result_type(q0[0])
    eps = float(jnp.finfo(dt).eps)
    lo = [c(k * _PER_JOINT + _LO) for k in range(n)]
    hi = [c(k * _PER_JOINT + _HI) for k in range(n)]
    end = n * _PER_JOINT + _END
    tol_pos, tol_rot, max_iters = c(end), c(end + 1), c(end + 2).astype(jnp.int32)
    npos = 3

    def project(q):
        return [jnp.clip(q[k], lo[k], hi[k]) for k in range(n)] if limits else q

    def evaluate(q):
        e, jac = residual(c, joints, kind, t, q)
        return e, jac, sum(ei * ei for ei in e)

    def converged(e):
        pos = jnp.sqrt(sum(ei * ei for ei in e[:npos]))
        ok = pos <= tol_pos
        if kind == "pose":
            ok = ok & (jnp.sqrt(sum(ei * ei for ei in e[npos:])) <= tol_rot)
        return ok

    def propose(q, e, jac, lam):
        if not limits:
            return lm.propose(jac, e, lam, eps)
        return lm.propose(jac, e, lam, eps, q, lo, hi, held_by)

    # the items start unevaluated and evaluate their seeds in the loop's first step, so
    # the kinematics appear once in the kernel (its compile time grows with its size)
    zeros = jnp.zeros_like(q0[0])
    e = [zeros] * (3 if kind == "position" else 6)
    one = jnp.ones_like(zeros, jnp.int32)
    state = (
        q0,
        e,
        [[zeros] * n for _ in e],
        zeros + jnp.inf,
        zeros + lm.LAM_START,
        one,
        one,
        0 * one,
    )

    def body(s):
        q, e, jac, h, lam, fresh, active, it = s
        fresh, active = fresh > 0, active > 0
        dq = propose(q, e, jac, lam)
        q_try = project([jnp.where(fresh, q[k], q[k] + dq[k]) for k in range(n)])
        e_try, jac_try, h_try = evaluate(q_try)
        better = h_try < h  # False for NaN
        accept = (better | fresh) & active
        lam = lm.damping(lam, better, fresh)
        stalled = ~fresh & lm.stalled(lam, better, h, h_try)
        q = _where(accept, q_try, q)
        e = _where(accept, e_try, e)
        jac = [_where(accept, new, old) for new, old in zip(jac_try, jac, strict=True)]
        h = jnp.where(accept, h_try, h)
        it = it + (active & ~fresh).astype(jnp.int32)
        go = active & ~converged(e) & ~stalled & (it < max_iters)
        return q, e, jac, h, lam, 0 * it, go.astype(jnp.int32), it

    def busy(s):
        return jnp.max(s[6]) > 0

    q, e, _, _, _, _, _, it = jax.lax.while_loop(busy, body, state)
    if recheck:
        # where XLA (on a CPU) splits the loop body into several kernels, it may compute a
        # step twice, and an ill-conditioned solve (held joints, tiny damping) can round
        # the copies apart: the residual returned is then evaluated again at the q
        # returned. One kernel computes each value once and needs no second look.
        e = residual(c, joints, kind, t, q)[0]
    return q, e, it


def solve(opts, chain, target, seeds, tol_pos, tol_rot, max_iters, interpret=False):
    """All seeds of all targets as items of one kernel: target (B, ...), seeds (B, S, n).

    `opts.settings` gives the block (items per program, one per thread) and the warps.
    Returns (q (B, S, n), e (B, S, m), iterations (B, S)).
    """
    from jax.experimental import pallas as pl  # only where the kernel runs

    size, n_seeds, n = seeds.shape
    dt = seeds.dtype
    m = 3 if opts.kind == "position" else 6
    blk = opts.settings.block
    blocks = -(-size // blk)
    pad = blocks * blk - size
    # component-major within a block: each block's rows are contiguous and each row is one
    # vector of the block's items, so no stride depends on the batch size and every batch
    # size lowers to the same kernel (only the grid, a launch parameter, changes)
    t = target.reshape(size, 3) if opts.kind == "position" else target[:, :3, :].reshape(size, 12)
    rows = t.shape[1]
    t = jnp.pad(t.astype(dt), ((0, pad), (0, 0)), mode="edge")
    t = t.reshape(blocks, blk, rows).transpose(0, 2, 1)
    s = jnp.pad(seeds, ((0, pad), (0, 0), (0, 0)), mode="edge")
    s = s.reshape(blocks, blk, n_seeds, n).transpose(0, 2, 3, 1)
    consts = constants(chain, dt, tol_pos, tol_rot, max_iters)
    joints, kind, limits = chain.joints, opts.kind, opts.limits
    held_by = opts.settings.held_by

    def kernel(c_ref, t_ref, s_ref, q_ref, e_ref, it_ref):
        values = [c_ref[i] for i in range(consts.shape[0])]  # loaded once, not per step
        c = values.__getitem__
        q, e, it = solve_items(
            c, joints, kind, limits, [t_ref[i, :] for i in range(rows)],
            [s_ref[k, :] for k in range(n)], recheck=interpret, held_by=held_by,
        )  # fmt: skip
        for k in range(n):
            q_ref[k, :] = q[k]
        for i in range(m):
            e_ref[i, :] = e[i]
        it_ref[0, :] = it

    params = {}
    if not interpret:
        from jax.experimental.pallas import triton as plt

        params["compiler_params"] = plt.CompilerParams(num_warps=opts.settings.warps, num_stages=1)
    per_item = lambda width: pl.BlockSpec((None, None, width, blk), lambda j, b: (b, j, 0, 0))  # noqa: E731
    q, e, it = pl.pallas_call(
        kernel,
        grid=(n_seeds, blocks),
        in_specs=[
            pl.BlockSpec(consts.shape, lambda j, b: (0,)),
            pl.BlockSpec((None, rows, blk), lambda j, b: (b, 0, 0)),
            per_item(n),
        ],
        out_specs=[per_item(n), per_item(m), per_item(1)],
        out_shape=[
            jax.ShapeDtypeStruct((blocks, n_seeds, n, blk), dt),
            jax.ShapeDtypeStruct((blocks, n_seeds, m, blk), dt),
            jax.ShapeDtypeStruct((blocks, n_seeds, 1, blk), jnp.int32),
        ],
        interpret=interpret,
        **params,
    )(consts, t, s)

    def items(x):  # (blocks, seeds, width, blk) -> (size, seeds, width)
        return x.transpose(0, 3, 1, 2).reshape(blocks * blk, n_seeds, -1)[:size]

    return items(q), items(e), items(it)[..., 0]


def available(method, fixed_step, chain, kernel=None) -> bool:
    """Whether the fused kernel serves this solve. It applies to LM on a spatial chain;
    `kernel` (`jaxkin._ik.config.Settings.kernel`): "fused" wherever it applies, "xla"
    never, None where it applies and the device is one NVIDIA GPU that Pallas' Triton
    backend supports (compute capability 8.0, Ampere, or newer)."""
    if method != "lm" or fixed_step or not isinstance(chain, SpatialChain) or kernel == "xla":
        return False
    if kernel == "fused":
        return True
    if jax.default_backend() != "gpu" or jax.device_count() != 1:
        return False
    return _capability() >= 8.0 and _triton()


def _capability() -> float:
    """The CUDA compute capability of the first device (0 where it has none: ROCm, CPU)."""
    try:
        return float(jax.devices()[0].compute_capability)
    except (AttributeError, TypeError, ValueError):
        return 0.0


def _triton() -> bool:
    try:
        from jax.experimental.pallas import triton  # noqa: F401
    except ImportError:  # pragma: no cover - a jax without Pallas' GPU backend
        return False
    return True
