"""Levenberg-Marquardt IK of a spatial chain as one fused GPU kernel (Pallas, Triton).

A kernel program takes a few targets and gives each a row of lanes (one GPU thread
each; `jaxkin._ik.config.Settings`: block, lanes). Lane l tries the target's seeds l,
l + lanes, ... in turn (seed 0 is q0; the others are drawn in the kernel from the
target's hash word, as `jaxkin._ik.seeds.draw` draws them), and runs every iteration in
registers: forward kinematics, Jacobian, residual, the damped solve, the active set at
the joint limits, the accept test. Seeds above a converged one are not tried, and a
target that no seed solves has its best iterate polished, as in the XLA work queue
(`jaxkin._ik.queue`), whose answer it gives: the lowest seed that converges. The kernel
writes only each target's answer and iteration count. The XLA program runs the same
iteration as many fused kernels per loop step (121 in the CPU's optimized program),
each reading and writing its intermediates in memory, plus a device-to-host read of the
loop's condition per step; here a whole solve is one launch (on an H100, 13x faster at
2000 targets and 3.5x at 1e6 with every seed run to its end: bench/README.md, "On a
GPU", run 3).

The kernel's arrays are laid out block by block (no stride depends on the batch size),
and every launch has the same shapes and grid (`Settings.programs` programs, each solving
up to `Settings.turns` blocks in turn, at most `Settings.launch` targets; a larger batch
is launched in turns), so every batch size launches the same kernel: one compile of it
(XLA keeps its compiled kernels in a file, `jaxkin._ik.plan.compile_options`).

Everything is written on lists of per-lane arrays (``(targets, lanes)``), so the same
functions run inside the kernel and, for the tests, as plain jax code on whole batches.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .. import _device
from .._fk_fused import tile
from .._math.linalg import stored
from .._math.so3 import log_entries
from .._model import unrolled
from .._model.spatial import SpatialChain
from . import kernel_cache, lm
from .seeds import pcg, seed_box


def constants(chain, dt, tol_pos, tol_rot, max_iters):
    """The chain and the solver's scalars as one (C,) vector of dtype `dt`: the chain
    (`jaxkin._model.unrolled.spatial_constants`), the tolerances (position, rotation) and
    max_iters (as a float), then the box that seeds are drawn from
    (`jaxkin._ik.seeds.seed_box`: n lower bounds, n upper bounds)."""
    scalars = jnp.stack([tol_pos, tol_rot, max_iters]).astype(dt)
    box = jnp.concatenate(seed_box(chain)).astype(dt)
    return jnp.concatenate([unrolled.spatial_constants(chain, dt), scalars, box])


def pose_jacobian(c, joints, q):
    """The end-effector pose and geometric Jacobian from per-item joint values.

    `c(i)`: entry i of `constants`; `joints`: the chain's "R"/"P" letters; `q`: n
    vectors. Returns ((rot, pos), jac) with jac 6 rows (v, omega) of n vectors.
    """
    frames, (rot, pos), axes = unrolled.spatial_frames(c, joints, q, axes=True)
    return (rot, pos), unrolled.spatial_jacobian(joints, frames, axes, pos)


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


def draw_seed(c, n, words, k):
    """The n entries of seed `k` (per lane; >= 1) from the targets' `words`, as
    `jaxkin._ik.seeds.draw` draws them: uniform in the seed box (`constants`)."""
    dt = jnp.result_type(c(0))
    box = n * unrolled.PER_JOINT + unrolled.END + 3
    out = []
    for j in range(n):
        lo, hi = c(box + j), c(box + n + j)
        counter = ((k - 1) * n + (j + 1)).astype(jnp.uint32)
        bits = pcg(words ^ pcg(counter))
        unit = (bits >> np.uint32(8)).astype(dt) * np.float32(2.0**-24)
        out.append(lo + unit * (hi - lo))
    return out


def solve_targets(c, joints, kind, limits, t, q0, words, n_seeds, lanes, progress=True,
                  held_by="gradient", once=None):  # fmt: skip
    """Solve targets, each on `lanes` lanes that try its seeds side by side: lane l tries
    seeds l, l + lanes, ... (seed 0 is `q0`, the others drawn from `words`, as
    `jaxkin._ik.seeds.draw` does), and seeds above one that converged are not tried.

    `c(i)`: entry i of `constants`; `t`: the target's rows (3 position or 12 pose entries,
    (T,) vectors); `q0`: n (T,) vectors; `words`: (T,) uint32. Each attempt runs the LM
    iteration of `jaxkin._ik.queue` (the same schedule, progress test and polish:
    `progress` as `jaxkin._ik.config.Settings.progress`). Returns (q n (T,) vectors,
    iterations (T,), [pos2, rot2] (T,) vectors): as the queue's, q of the lowest seed that
    converges (a lane stops once a lower seed has converged, and a target once every seed
    below its answer has ended), else the best iterate of all (the polished one, with
    `progress`); pos2 and rot2 the squared position and rotation errors at q (rot2 zero
    for a position target), of the residual the iteration evaluated there.

    `once`: None, or `jaxkin._math.linalg.stored`, for XLA (the tests run this code as
    plain jax, or the kernel interpreted): each trial point is then computed once, so that
    the residual kept with q is the one evaluated at q. XLA's CPU fusion may compute the
    step in each of two loops that round apart, and a polish's damped step amplifies the
    difference (up to 1e-5 in the residual kept with a polished answer); Triton computes
    each value once.
    """
    n = len(joints)
    dt = jnp.result_type(q0[0])
    eps = float(jnp.finfo(dt).eps)
    lo = [c(k * unrolled.PER_JOINT + unrolled.LO) for k in range(n)]
    hi = [c(k * unrolled.PER_JOINT + unrolled.HI) for k in range(n)]
    end = n * unrolled.PER_JOINT + unrolled.END
    tol_pos, tol_rot, max_iters = c(end), c(end + 1), c(end + 2).astype(jnp.int32)
    npos = 3
    # every per-lane value is a (T, lanes) array: a target's lanes are one row
    shape = (q0[0].shape[0], lanes)
    wide = lambda x: jnp.broadcast_to(x[:, None], shape)  # noqa: E731
    t, q0, words = [wide(x) for x in t], [wide(x) for x in q0], wide(words)
    lane = jax.lax.broadcasted_iota(jnp.int32, shape, 1)
    polish = n_seeds  # the attempt number of a target's polish
    none = n_seeds + 1  # above every attempt

    def per_target(reduce, x):  # a reduction over a target's lanes, given to every lane
        return wide(reduce(x, axis=1))

    def any_lane(x):
        return per_target(jnp.max, x.astype(jnp.int32)) > 0

    def of_lane(x, pick):  # (T,): x of lane `pick` (one per target)
        return jnp.sum(jnp.where(lane == pick, x, jnp.zeros_like(x)), axis=1)

    # a joint whose limits hold a whole turn wraps round (`lm.wrapping`): a spatial
    # chain's R joints repeat every turn
    wrap = [lm.wrapping(lo[k], hi[k], joints[k] == "R") for k in range(n)]
    held = [lm.held_bounds(lo[k], hi[k], wrap[k]) for k in range(n)]
    held_lo, held_hi = [b[0] for b in held], [b[1] for b in held]

    def project(q):
        return [lm.into_limits(q[k], lo[k], hi[k], wrap[k]) for k in range(n)] if limits else q

    def evaluate(q):
        e, jac = residual(c, joints, kind, t, q)
        return e, jac, sum(ei * ei for ei in e)

    def squares(e):  # [pos2, rot2]: the squared position and rotation errors
        rot2 = sum(ei * ei for ei in e[npos:]) if kind == "pose" else zeros
        return [sum(ei * ei for ei in e[:npos]), rot2]

    def converged(e):
        ok = jnp.sqrt(sum(ei * ei for ei in e[:npos])) <= tol_pos
        if kind == "pose":
            ok = ok & (jnp.sqrt(sum(ei * ei for ei in e[npos:])) <= tol_rot)
        return ok

    def propose(q, e, jac, lam):
        if not limits:
            return lm.propose(jac, e, lam, eps)
        return lm.propose(jac, e, lam, eps, q, held_lo, held_hi, held_by)

    def best_lane(h, k):  # the lane of least cost h, then of lowest attempt k
        low = per_target(jnp.min, h)
        first = per_target(jnp.min, jnp.where(h == low, k, none))
        return per_target(jnp.min, jnp.where((h == low) & (k == first), lane, lanes))

    # the lanes start unevaluated and evaluate their seeds in the loop's first step, so
    # the kinematics appear once in the kernel (its compile time grows with its size)
    zeros = jnp.zeros(shape, dt)
    ints = jnp.zeros(shape, jnp.int32)
    m = 3 if kind == "position" else 6
    state = dict(
        q=q0, e=[zeros] * m, jac=[[zeros] * n for _ in range(m)], h=zeros + jnp.inf,
        lam=zeros + lm.LAM_START, fresh=(lane < n_seeds).astype(jnp.int32),
        run=(lane < n_seeds).astype(jnp.int32), k=lane, it=ints, mark=zeros + jnp.inf,
        checked=ints, stuck=ints, best_q=q0, best_h=zeros + jnp.inf, best_k=ints + none,
        best_e=[zeros + jnp.inf] * 2, win=ints, total=ints, polished=ints,
    )  # fmt: skip

    def body(s):
        q, e, jac, h, k = s["q"], s["e"], s["jac"], s["h"], s["k"]
        fresh, run, stuck = s["fresh"] > 0, s["run"] > 0, s["stuck"] > 0
        # 1. attempts that end: converged, given up, or made moot by a lower seed's answer
        ok = run & ~fresh & converged(e)
        win = (s["win"] > 0) | ok
        first = per_target(jnp.min, jnp.where(win, k, none))  # the lowest converged seed
        ended = run & ~fresh & (ok | stuck | (s["it"] >= max_iters) | (k > first))
        # the best iterate of the lane's failed attempts: least cost, then lowest seed
        key = jnp.where(jnp.isnan(h), jnp.inf, h)
        best_h, best_k = s["best_h"], s["best_k"]
        keep = ended & ~ok & ((key < best_h) | ((key == best_h) & (k < best_k)))
        best_q = _where(keep, q, s["best_q"])
        best_e = _where(keep, squares(e), s["best_e"])
        best_h, best_k = jnp.where(keep, key, best_h), jnp.where(keep, k, best_k)
        # 2. the lane's next seed below the answer, else (every lane of a target that no
        # seed solved idle) the polish
        again = ended & (k + lanes < jnp.minimum(first, n_seeds))
        k = jnp.where(again, k + lanes, k)
        run = (run & ~ended) | again
        start = draw_seed(c, n, words, k)
        start = _where(k == 0, q0, start)
        polished = s["polished"] > 0
        if progress:
            due = ~any_lane(run) & (first == none) & ~polished
            src = best_lane(best_h, best_k)
            begin = due & (lane == 0)  # lane 0 runs it, from the target's best iterate
            start = _where(begin, [wide(of_lane(x, src)) for x in best_q], start)
            k = jnp.where(begin, polish, k)
            run, polished = run | begin, polished | due
            again = again | begin
        fresh = (fresh & run) | again
        # 3. fresh attempts evaluate their start, the others take a step
        dq = propose(q, e, jac, s["lam"])
        q_try = project([jnp.where(fresh, start[j], q[j] + dq[j]) for j in range(n)])
        if once is not None:
            q_try = once(q_try)
        e_try, jac_try, h_try = evaluate(q_try)
        better = h_try < h  # False for NaN
        accept = (better | fresh) & run
        lam = lm.damping(s["lam"], better, fresh)
        flat = jnp.where(k == polish, 4 * eps, lm.FLAT).astype(dt) if progress else lm.FLAT
        stuck = lm.stalled(lam, better, h, h_try, flat)
        q = _where(accept, q_try, q)
        e = _where(accept, e_try, e)
        jac = [_where(accept, new, old) for new, old in zip(jac_try, jac, strict=True)]
        h = jnp.where(accept, h_try, h)
        it = jnp.where(fresh, 0, s["it"] + run.astype(jnp.int32))
        # a target's iterations: every step of every lane, and the evaluations that start
        # its attempts after the first
        total = s["total"] + (run & (~fresh | (k > 0))).astype(jnp.int32)
        mark, checked = s["mark"], s["checked"]
        if progress:
            crawl, mark, checked = lm.slow(it, better, h, mark, checked)
            stuck = stuck | (crawl & (k < polish))
        return dict(
            q=q, e=e, jac=jac, h=h, lam=lam, fresh=ints,
            run=run.astype(jnp.int32), k=k, it=it, mark=jnp.where(fresh, h, mark),
            checked=jnp.where(fresh, 0, checked), stuck=(~fresh & stuck).astype(jnp.int32),
            best_q=best_q, best_h=best_h, best_k=best_k, best_e=best_e, win=win.astype(jnp.int32),
            total=total, polished=polished.astype(jnp.int32),
        )  # fmt: skip

    def busy(s):
        return jnp.max(s["run"]) > 0

    s = jax.lax.while_loop(busy, body, state)
    win = s["win"] > 0
    first = per_target(jnp.min, jnp.where(win, s["k"], none))
    solved = first < none
    pick = jnp.where(solved, per_target(jnp.min, jnp.where(win & (s["k"] == first), lane, lanes)),
                     best_lane(s["best_h"], s["best_k"]))  # fmt: skip

    def answer(now, best):  # per target, the picked lane's entries
        return [of_lane(jnp.where(solved, a, b), pick) for a, b in zip(now, best, strict=True)]

    errors = answer(squares(s["e"]), s["best_e"])
    return answer(s["q"], s["best_q"]), jnp.sum(s["total"], axis=1), errors


def launch_targets(settings, n_seeds) -> int:
    """The targets of one launch on a GPU: `launch_blocks` blocks of `block / lanes`
    targets each (`lanes_of`)."""
    per = max(1, settings.block // lanes_of(settings, n_seeds))
    return launch_blocks(settings, per) * per


def launch_blocks(settings, per) -> int:
    """The blocks of `per` targets that one launch holds: `settings.programs` programs of
    `settings.turns` blocks each, but at most `settings.launch` targets' worth (a block of
    one lane per target holds 128 targets, and the whole grid 2M)."""
    return max(1, min(settings.programs * settings.turns, settings.launch // per))


def lanes_of(settings, n_seeds):
    """The lanes per target: `settings.lanes` up to the seeds (a power of 2, as Triton's
    block shapes must be, that divides the block)."""
    want = min(settings.lanes, n_seeds, settings.block)
    return 1 << max(0, (want - 1).bit_length()) if want > 1 else 1


def solve(opts, chain, target, q0, words, tol_pos, tol_rot, max_iters, interpret=False,
          count=None):  # fmt: skip
    """Every target's seeds in one kernel: target (B, ...), q0 (B, n), words (B,) uint32
    (the seeds' hash words, `jaxkin._ik.seeds.target_words`); `count` (traced) or None:
    only the first `count` targets are solved (a padded batch: the others' answers are
    zeros).

    A program takes `block / lanes` targets (`opts.settings`: block, lanes, warps), one
    GPU thread per lane. Returns (q (B, n), iterations (B,), pos_error (B,), rot_error
    (B,)): the errors at q (m, rad; a position target's rotation error zero) of the
    kernel's last residual there, not differentiable (`jaxkin._ik.solve.solve_batch`).
    """
    from jax.experimental import pallas as pl  # only where the kernel runs

    size, n = q0.shape
    dt = q0.dtype
    n_seeds = opts.restarts + 1
    settings = opts.settings
    lanes = lanes_of(settings, n_seeds)
    per = max(1, settings.block // lanes)  # targets per program
    need = -(-size // per)  # blocks of targets
    # Every launch has the same shapes and grid: `programs` programs, each solving blocks
    # b, b + programs, ... of the launch's `launch_blocks` (the interpreter has no launch
    # to keep alike: there they fit the batch). A larger batch is launched in turns (a
    # loop of the program), and a launch's last blocks may be empty: none solves them.
    programs, turns = settings.programs, settings.turns
    if interpret:
        programs = min(programs, 1 << (need - 1).bit_length())
        turns = min(turns, -(-need // programs))
    held = min(programs * turns, launch_blocks(settings, per))  # blocks per launch
    launches = max(1, -(-need // held))
    pad = launches * held * per - size
    # each block's targets are rows of one array: the target's entries, q0 and the hash
    # word (as its two 16-bit halves, exact in any float) side by side (`width`, a power of
    # two), so a block is one load of a (per, width) tile, and the answers one store.
    # Triton's pass that picks the memory layouts (Coalesce) walks the whole kernel for
    # every load and store, about half a second each at this kernel's size, so their count
    # is the compile time's factor (28 before: bench/bench_triton.py, bench/README.md).
    # With the launch's shapes and grid fixed, every batch size launches the same kernel
    # (its Triton IR, grid and options: the key by which XLA keeps a compiled kernel).
    t = target.reshape(size, 3) if opts.kind == "position" else target[:, :3, :].reshape(size, 12)
    rows = t.shape[1]
    width = 1 << (rows + n + 1).bit_length()
    answers = 1 << (n + 2).bit_length()  # q, the iterations, pos2 and rot2, then zeros

    def blocked(x):  # (size, width) -> (launches, held, per, width)
        x = jnp.pad(x, ((0, pad), (0, 0)), mode="edge")
        return x.reshape(launches, held, per, x.shape[1])

    halves = jnp.stack([words >> 16, words & 0xFFFF], 1).astype(dt)
    x = jnp.concatenate([t.astype(dt), q0, halves, jnp.zeros((size, width - rows - n - 2), dt)], 1)
    x = blocked(x)
    # the targets left at each launch's start (a padded batch's `count`): the kernel solves
    # every block of them, up to its `held` (worked out in the kernel, where it is no
    # kernel launch of its own before the solve's)
    total = jnp.asarray(size if count is None else count, jnp.int32).reshape(1)
    left = total if launches == 1 else total - held * per * jnp.arange(launches, dtype=jnp.int32)
    consts = constants(chain, dt, tol_pos, tol_rot, max_iters)
    joints, kind, limits = chain.joints, opts.kind, opts.limits

    def kernel(n_ref, c_ref, x_ref, out_ref):
        if settings.hoist:  # loaded once, not per block (held in registers)
            const = [c_ref[i] for i in range(consts.shape[0])].__getitem__
        else:  # loaded where used
            const = c_ref.__getitem__
        first = pl.program_id(0)

        def block(i, carry):
            b = first + i * programs
            cols = [c[:, 0] for c in jax.lax.split(x_ref[b], (1,) * width, axis=1)]
            hi, lo = (c.astype(jnp.uint32) for c in cols[rows + n : rows + n + 2])
            q, it, errors = solve_targets(
                const, joints, kind, limits, cols[:rows], cols[rows : rows + n],
                (hi << 16) | lo, n_seeds, lanes, progress=settings.progress,
                held_by=settings.held_by, once=stored if interpret else None,
            )  # fmt: skip
            zero = jnp.zeros_like(q[0])
            out_ref[b] = tile(q + [it.astype(dt)] + errors + [zero] * (answers - n - 3))
            return carry

        blocks = jnp.clip((n_ref[0] + per - 1) // per, 0, held)  # the launch's
        mine = (blocks - first + programs - 1) // programs  # this program's
        jax.lax.fori_loop(0, mine, block, 0)

    params = {}
    if not interpret:
        from jax.experimental.pallas import triton as plgpu

        kernel_cache.install()  # one Triton compile for every batch size (jaxlib 0.10)
        params["compiler_params"] = plgpu.CompilerParams(num_warps=settings.warps, num_stages=1)
    whole = lambda shape: pl.BlockSpec(shape, lambda p: (0,) * len(shape))  # noqa: E731
    launch = pl.pallas_call(
        kernel,
        grid=(programs,),
        in_specs=[whole((1,)), whole(consts.shape), whole(x.shape[1:])],
        out_specs=whole((held, per, answers)),
        out_shape=jax.ShapeDtypeStruct((held, per, answers), dt),
        interpret=interpret,
        **params,
    )

    def one(args):
        left, x = args
        return launch(left.reshape(1), consts, x)

    parts = (left, x)
    if launches == 1:
        out = one(tuple(a[0] for a in parts))[None]
    else:
        out = jax.lax.map(one, parts)
    out = out.reshape(launches * held * per, answers)[:size]
    if count is not None:  # the padding's rows were never written: zeros
        out = jnp.where((jnp.arange(size) < count)[:, None], out, jnp.zeros((), dt))
    pos, rot = jnp.sqrt(out[:, n + 1]), jnp.sqrt(out[:, n + 2])
    return out[:, :n], out[:, n].astype(jnp.int32), pos, rot


def available(method, fixed_step, chain, kernel=None) -> bool:
    """Whether the fused kernel serves this solve. It applies to LM on a spatial chain;
    `kernel` (`jaxkin._ik.config.Settings.kernel`): "fused" wherever it applies, "xla"
    never, None where it applies and the device is one NVIDIA GPU that Pallas' Triton
    backend supports (compute capability 8.0, Ampere, or newer)."""
    if method != "lm" or fixed_step or not isinstance(chain, SpatialChain) or kernel == "xla":
        return False
    return _device.kernels_chosen(kernel == "fused" or _device.fused_kernels())
