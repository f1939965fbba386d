"""Numerical inverse kinematics: gradient descent (as taught) and Levenberg-Marquardt.

The whole batch is one jitted computation, a work queue (`_queue`): a number of slots
iterate in lockstep, each on one target; a slot moves on to the target's next random
seed when an attempt stalls, and to the next target when its target is done (solved,
or out of seeds), so restarts cost only the targets that need them and a batch costs
about its total work. `_plan` sizes the queue per backend: on a CPU the seeds of a
target run one after another; on an accelerator a small batch runs them side by side.
With several devices each runs its own queue over its block of the batch. On one GPU,
LM on a spatial chain runs instead in a fused kernel (`jaxkin._ik_fused`): every seed of
every target an item, each solved in registers, one launch for the batch. Derivatives
of the answers come from the solved condition (`jaxkin._ik_grad`), never from the loop.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from . import _ik_fused
from . import _validate as v
from ._errors import JaxkinError
from ._ik_grad import implicit_solution
from ._kinematics import _check_chain
from ._linalg import spd_solve
from ._so3 import log as so3_log

METHODS = ("lm", "gd")


@dataclasses.dataclass(frozen=True)
class IKResult:
    """The outcome of `jk.ik` (a pytree), batch shape (...) of the targets.

    Attributes:
        q: (..., n) the solution, or the closest configuration found.
        success: (...) bool: errors under `tol` and, with `limits=True`, joints within
            their limits; computed from the final errors, never claimed by the solver.
        pos_error: (...) meters, |target position - end-effector position|.
        rot_error: (...) radians, the angle between target and end-effector
            orientation (0 for position targets).
        iterations: (...) int, iterations used (all seeds together).
    """

    q: jax.Array
    success: jax.Array
    pos_error: jax.Array
    rot_error: jax.Array
    iterations: jax.Array


jax.tree_util.register_dataclass(
    IKResult, data_fields=["q", "success", "pos_error", "rot_error", "iterations"], meta_fields=[]
)


# -- targets and residuals ---------------------------------------------------------------


def _target_kind(chain, target) -> tuple[str, int]:
    """("position" | "pose", number of trailing target axes)."""
    if chain.planar:
        v.check_last_dim(
            target, "target", (2, 3), "(a planar position (x, y) or pose (x, y, theta))"
        )
        return ("position" if target.shape[-1] == 2 else "pose"), 1
    if target.ndim >= 2 and target.shape[-2:] == (4, 4):
        return "pose", 2
    if target.ndim >= 1 and target.shape[-1] == 3:
        return "position", 1
    raise JaxkinError(
        "target: expected shape (..., 3) (a position) or (..., 4, 4) (a homogeneous pose) "
        f"for a spatial chain, got shape {tuple(target.shape)}"
    )


def _wrap(angle):
    return jnp.arctan2(jnp.sin(angle), jnp.cos(angle))


def residual(chain, kind: str, target, q):
    """The error e = target - f(q) and its Jacobian J, with e(q + dq) ~ e(q) - J dq.

    Batched over leading axes. Planar pose errors wrap the angle to (-pi, pi]; spatial
    pose errors use the rotation vector log(R_target R^T) (world frame).
    Returns e (..., m) and J (..., m, n), m = 2 | 3 (planar) or 3 | 6 (spatial).
    """
    pose, jac = chain._ee_pose_jacobian(q)
    if chain.planar:
        pos_err = target[..., :2] - pose[..., :2]
        if kind == "position":
            return pos_err, jac[..., :2, :]
        ang = _wrap(target[..., 2] - pose[..., 2])
        return jnp.concatenate([pos_err, ang[..., None]], -1), jac
    if kind == "position":
        return target - pose[..., :3, 3], jac[..., :3, :]
    pos_err = target[..., :3, 3] - pose[..., :3, 3]
    # R_target R^T as a broadcast product (batched tiny `dot`s are slow on CPU)
    rel = jnp.sum(target[..., :3, None, :3] * pose[..., None, :3, :3], -1)
    rot_err = so3_log(rel)
    return jnp.concatenate([pos_err, rot_err], -1), jac


def _split_errors(chain, kind, e, safe=False):
    """(pos_error, rot_error) norms of a residual; `safe`: with a zero gradient at zero
    error (the solver's loop, never differentiated, uses the plain norm)."""
    npos = 2 if chain.planar else 3
    norm = _safe_norm if safe else _norm
    pos = norm(e[..., :npos])
    if kind == "position":
        # derived from pos, so that a sharded batch keeps its layout (a constant would not)
        return pos, jnp.where(jnp.isfinite(pos), pos * 0, 0.0)
    return pos, norm(e[..., npos:])


def _norm(x):
    return jnp.sqrt(jnp.sum(x * x, -1))


def _safe_norm(x):
    h = jnp.sum(x * x, -1)
    zero = h == 0  # NaN stays NaN (a non-finite target must not pass as solved)
    return jnp.where(zero, 0.0, jnp.sqrt(jnp.where(zero, 1.0, h)))


def _position_error(chain, target, q):
    return residual(chain, "position", target, q)[0]


def _pose_error(chain, target, q):
    return residual(chain, "pose", target, q)[0]


ERRORS = {"position": _position_error, "pose": _pose_error}


# -- seeds and limits --------------------------------------------------------------------


def _seed_box(chain):
    """Finite (lower, upper) bounds to draw random seeds from: the limits where finite;
    an unlimited side lies a span (pi for revolute joints, the chain's reach for
    prismatic ones) beyond the other limit, or at -span / +span if both are open."""
    lim = chain.limits
    span = jnp.where(jnp.asarray(chain.revolute), jnp.pi, _reach(chain)).astype(lim.dtype)
    lo_ok, hi_ok = jnp.isfinite(lim[:, 0]), jnp.isfinite(lim[:, 1])
    lo = jnp.where(lo_ok, lim[:, 0], jnp.where(hi_ok, lim[:, 1] - 2 * span, -span))
    hi = jnp.where(hi_ok, lim[:, 1], jnp.where(lo_ok, lim[:, 0] + 2 * span, span))
    return lo, hi


def _reach(chain):
    if chain.planar:
        return jnp.maximum(jnp.sum(chain.link_lengths), 1.0)
    return jnp.maximum(jnp.sum(jnp.linalg.norm(chain.A_pos, axis=-1)), 1.0)


def default_q0(chain):
    """(n,) the middle of the limits where both are finite, else 0 clipped into them."""
    lim = chain.limits
    both = jnp.isfinite(lim[:, 0]) & jnp.isfinite(lim[:, 1])
    mid = jnp.where(both, 0.5 * (lim[:, 0] + lim[:, 1]), 0.0)
    return jnp.clip(mid, lim[:, 0], lim[:, 1])


# -- the solver kernel (one target) ------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _Options:
    method: str
    kind: str
    restarts: int
    limits: bool
    fixed_step: bool
    #: solve in the fused kernel (`jaxkin._ik_fused`); part of the jit cache's key
    fused: bool = False


def _solve(opts: _Options, chain, target, q0, keys, tol_pos, tol_rot, max_iters, step):
    """Solve a flat batch: target (B, ...), q0 (B, n), keys (B,).

    Returns (q (B, n), e (B, m) the residuals at q, iterations (B,)).
    """
    n = chain.dof
    dt = q0.dtype
    if opts.restarts:
        box_lo, box_hi = (b.astype(dt) for b in _seed_box(chain))
        draw = lambda k: jax.random.uniform(k, (opts.restarts, n), dt, box_lo, box_hi)  # noqa: E731
        seeds = jnp.concatenate([q0[:, None], jax.vmap(draw)(keys)], 1)  # (B, K+1, n)
    else:
        seeds = q0[:, None]
    size, n_seeds = seeds.shape[:2]
    if opts.fused:  # every seed of every target an item of one kernel
        interpret = jax.default_backend() == "cpu"  # the tests' way to run it
        q, e, its = _ik_fused.solve(
            opts, chain, target, seeds, tol_pos, tol_rot, max_iters, interpret=interpret,
            held_by=_HELD_BY,
        )  # fmt: skip
        return _pick(chain, opts, q, e, its, tol_pos, tol_rot)
    groups, lanes = _plan(size, n_seeds)
    if groups > 1:
        # seeds side by side: target b becomes `groups` items, item j trying the seeds
        # j, j + groups, ... in turn (the last seed repeated to fill the rows)
        per = -(-n_seeds // groups)
        fill = jnp.repeat(seeds[:, -1:], groups * per - n_seeds, 1)
        seeds = jnp.concatenate([seeds, fill], 1).reshape(size, per, groups, n)
        seeds = seeds.transpose(0, 2, 1, 3).reshape(size * groups, per, n)
        target = jnp.repeat(target, groups, 0)
    q, e, its = _queue(opts, chain, target, seeds, lanes, tol_pos, tol_rot, max_iters, step)
    if groups == 1:
        return q, e, its
    q, e, its = (x.reshape((size, groups) + x.shape[1:]) for x in (q, e, its))
    return _pick(chain, opts, q, e, its, tol_pos, tol_rot)


def _pick(chain, opts, q, e, its, tol_pos, tol_rot):
    """Per target, the first attempt that converged, else the one of least cost:
    q (B, G, n), e (B, G, m), its (B, G) -> (q (B, n), e (B, m), its (B,))."""
    size = q.shape[0]
    pos, rot = _split_errors(chain, opts.kind, e)
    ok = (pos <= tol_pos) & (rot <= tol_rot)
    cost = jnp.where(ok, -1.0, jnp.sum(e * e, -1))
    best = jnp.argmin(jnp.where(jnp.isnan(cost), jnp.inf, cost), 1)
    pick = lambda x: jnp.take_along_axis(x, best.reshape((size, 1) + (1,) * (x.ndim - 2)), 1)[:, 0]  # noqa: E731
    return pick(q), pick(e), jnp.sum(its, 1)


def _queue(opts: _Options, chain, target, seeds, lanes, tol_pos, tol_rot, max_iters, step):
    """The work queue over items: target (B, ...), seeds (B, S, n) tried in turn.

    Returns (q (B, n), e (B, m), iterations (B,)) as `_solve`.
    """
    dt = seeds.dtype
    lo, hi = chain.limits[:, 0].astype(dt), chain.limits[:, 1].astype(dt)
    last_seed = seeds.shape[1] - 1
    q0 = seeds[:, 0]
    project = (lambda q: jnp.clip(q, lo, hi)) if opts.limits else (lambda q: q)
    eps = jnp.finfo(dt).eps

    def evaluate(q, target):
        e, jac = residual(chain, opts.kind, target, q)
        e, jac = e.astype(dt), jac.astype(dt)
        return e, jac, jnp.sum(e * e, -1)

    def converged(e):
        pos, rot = _split_errors(chain, opts.kind, e)
        return (pos <= tol_pos) & (rot <= tol_rot)

    def first_lam(jac):
        if opts.method == "lm":  # damping, relative to the mean eigenvalue of J J^T
            return jnp.full(jac.shape[:1], 1e-2, dt)
        # the gradient step; 1 / (2 |J|_F^2) <= 1 / (2 sigma_max^2) is safe at the start
        return 0.5 / (jnp.sum(jac * jac, (-2, -1)) + eps)

    def lm_step(jac, e, lam):
        # damped Gauss-Newton in task space: dq = J^T (J J^T + lam s I)^-1 e, equal to
        # (J^T J + lam s I)^-1 J^T e; m <= 6, so the solve is tiny and unrolled
        jjt = _mtm(jac)
        m = jjt.shape[-1]
        scale = jnp.trace(jjt, axis1=-2, axis2=-1) / m + eps
        a = jjt + (lam * scale)[:, None, None] * jnp.eye(m, dtype=dt)
        return _jt_e(jac, spd_solve(a, e))

    def propose(s):
        e, jac, q = s["e"], s["jac"], s["q"]
        if opts.method == "lm":
            dq = lm_step(jac, e, s["lam"])
            if opts.limits:
                # active set: joints at a limit that the step pushes outwards are held
                # there and the others solve for the rest (plain clipping stalls there)
                if _HELD_BY == "gradient":
                    dq = _jt_e(jac, e)  # the descent direction of |e|^2 (KKT's sign test)
                held = ((q <= lo) & (dq < 0)) | ((q >= hi) & (dq > 0))
                free = lm_step(jnp.where(held[:, None, :], 0.0, jac), e, s["lam"])
                dq = jnp.where(held, 0.0, free)
            return dq
        # gradient descent on h = |e|^2: grad h = -2 J^T e; q <- q - alpha grad h
        grad = -2.0 * _jt_e(jac, e)
        return -(step if opts.fixed_step else s["lam"])[..., None] * grad

    def attempt_over(s):
        return s["stuck"] | (s["it_seed"] >= max_iters)

    # A work queue: `lanes` slots iterate in lockstep; a slot whose target is finished
    # (converged, or out of seeds) writes its answer and takes the next target. A
    # batch then costs about its total work, not lanes x the slowest element's work.
    size = q0.shape[0]
    # every seed gets max_iters steps; moving on to a seed costs one evaluation more
    budget = (max_iters + 1) * (last_seed + 1)
    # the slots start empty and load their first targets in the loop's first iteration,
    # so the kernel appears once in the compiled program, not twice
    e_shape, jac_shape, _ = jax.eval_shape(evaluate, q0[:lanes], target[:lanes])
    zeros = jnp.zeros(lanes, jnp.int32)
    state = dict(
        idx=jnp.arange(lanes), q=q0[:lanes], e=jnp.zeros(e_shape.shape, dt),
        jac=jnp.zeros(jac_shape.shape, dt), h=jnp.full(lanes, jnp.inf, dt),
        lam=jnp.ones(lanes, dt), stuck=jnp.zeros(lanes, bool), it=zeros, it_seed=zeros,
        seed=zeros, best_q=q0[:lanes], best_h=jnp.full(lanes, jnp.inf, dt),
        best_e=jnp.zeros(e_shape.shape, dt), next=jnp.int32(lanes),
        load=jnp.ones(lanes, bool), out_q=jnp.zeros_like(q0),
        out_e=jnp.zeros((size,) + e_shape.shape[1:], dt), out_it=jnp.zeros(size, jnp.int32),
    )  # fmt: skip

    def finished(s):
        last = (s["seed"] >= last_seed) & attempt_over(s)
        done = converged(s["e"]) | last | (s["it"] >= budget)
        return (s["idx"] < size) & ~s["load"] & done

    def body(s):
        # 1. slots whose target is finished store the answer and take the next target
        fin = finished(s)
        ok = converged(s["e"])
        slot = jnp.where(fin, s["idx"], size)  # out of range: dropped
        out_q = s["out_q"].at[slot].set(_where(ok, s["q"], s["best_q"]), mode="drop")
        out_e = s["out_e"].at[slot].set(_where(ok, s["e"], s["best_e"]), mode="drop")
        out_it = s["out_it"].at[slot].set(s["it"], mode="drop")
        nxt = s["next"] + jnp.cumsum(fin) - 1
        idx = jnp.where(fin, jnp.minimum(nxt, size), s["idx"])
        refill = (fin & (idx < size)) | s["load"]  # a new target in the slot
        # 2. slots whose attempt stalled move on to their next seed
        reseed = ~fin & attempt_over(s) & (s["seed"] < last_seed)
        seed = jnp.where(refill, 0, jnp.where(reseed, s["seed"] + 1, s["seed"]))
        fresh = refill | reseed
        safe = jnp.minimum(idx, size - 1)
        tgt = target[safe]
        q_new = seeds[safe, seed]
        # 3. everyone else takes a step; one evaluation serves both cases
        q_try = project(jnp.where(fresh[:, None], q_new, s["q"] + propose(s)))
        e_try, jac_try, h_try = evaluate(q_try, tgt)
        if opts.fixed_step:
            better = jnp.isfinite(h_try)  # the course's loop takes every step
        else:
            better = h_try < s["h"]  # False for NaN
        accept = fresh | better
        if opts.method == "lm":
            lam = jnp.where(accept, jnp.maximum(s["lam"] * 0.3, 1e-9), s["lam"] * 4.0)
            stuck = lam > 1e10  # no damping lowers the cost: a local minimum
        else:
            # Barzilai-Borwein step sizes (s's / s'y), halved after a step that fails to
            # lower the cost: plain gradient steps that adapt to ill-conditioning
            ds = q_try - s["q"]
            dg = 2.0 * (_jt_e(jac_try, e_try) - _jt_e(s["jac"], s["e"]))
            sy = -jnp.sum(ds * dg, -1)
            bb = jnp.sum(ds * ds, -1) / jnp.where(sy > 0, sy, 1.0)
            lam = jnp.where(
                accept, jnp.minimum(jnp.where(sy > 0, bb, 2 * s["lam"]), 1e6), s["lam"] * 0.5
            )
            stuck = lam < 1e-12
        # no significant progress ends the attempt too
        flat = accept & (jnp.abs(s["h"] - h_try) <= 1e-12 * s["h"])
        q = _where(accept, q_try, s["q"])
        e = _where(accept, e_try, s["e"])
        h = jnp.where(accept, h_try, s["h"])
        best_h = jnp.where(refill, jnp.inf, s["best_h"])
        improved = h < best_h  # False for NaN
        return dict(
            idx=idx,
            q=q,
            e=e,
            jac=_where(accept, jac_try, s["jac"]),
            h=h,
            lam=jnp.where(fresh, first_lam(jac_try), lam),
            stuck=~fresh & (stuck | flat),
            # loading a new target is not one of its iterations (nor is it for the
            # targets loaded before the loop), so results do not depend on the slot
            it=jnp.where(refill, 0, s["it"] + 1),
            it_seed=jnp.where(fresh, 0, s["it_seed"] + 1),
            seed=seed,
            best_q=_where(improved, q, _where(refill, q, s["best_q"])),
            best_h=jnp.where(improved, h, best_h),
            best_e=_where(improved, e, _where(refill, e, s["best_e"])),
            next=s["next"] + jnp.sum(fin, dtype=jnp.int32),
            load=jnp.zeros_like(s["load"]),
            out_q=out_q,
            out_e=out_e,
            out_it=out_it,
        )

    def busy(s):
        return jnp.any(s["idx"] < size)

    s = jax.lax.while_loop(busy, body, state)
    return s["out_q"], s["out_e"], s["out_it"]


def _lane_count(size: int) -> int:
    """Slots of the work queue on a CPU: an eighth of the batch, at least 256 (or the batch).

    Fewer slots waste less work on the tail but run more, shorter loop iterations.
    """
    return min(size, max(256, -(-size // 8)))


#: the most slots of the accelerator plan (on an H200 a loop iteration of the Panda's
#: solver took ~90 us at 2000 slots and ~310 us at 66000; bench/README.md, "On a GPU")
_WIDE = 1 << 17
#: "cpu" or "accelerator" to force a plan (tests, bench); None: by the default backend
_PLAN_FOR = None
#: experiment (bench_ik.py --held): what the active set tests, the LM step ("step") or
#: the descent direction J^T e ("gradient", one solve less per iteration, slightly lower
#: success on the CPU; bench/README.md)
_HELD_BY = "step"
#: the fused kernel (`jaxkin._ik_fused`): None by backend (on one GPU, for LM on a spatial
#: chain), True to force it (run by Pallas' interpreter on a CPU: tests), False for XLA
_FUSED = None


def _plan_kind() -> str:
    return _PLAN_FOR or ("cpu" if jax.default_backend() == "cpu" else "accelerator")


def _plan(size: int, n_seeds: int) -> tuple[int, int]:
    """(groups, lanes): how many seeds of a target run side by side, and the slots.

    On a CPU the seeds run one after another (a target stops at its first success, so
    restarts cost only the targets that need them). An accelerator runs a few thousand
    slots in the time of one, and a loop iteration costs launches and a synchronization
    whatever its width: there a small batch runs its seeds side by side, so that it takes
    about max_iters iterations instead of up to (restarts + 1) max_iters. The answers
    then may differ from the CPU's (another seed may win) but meet the same tolerances.
    """
    if _plan_kind() == "cpu":
        return 1, _lane_count(size)
    groups = max(1, min(n_seeds, _WIDE // max(size, 1)))
    items = size * groups
    return groups, min(items, max(_WIDE, -(-items // 8)))


# Batched products of tiny matrices as broadcast products and short sums: XLA's CPU
# backend runs batched `dot`s of 6x7 matrices several times slower than these fused loops.
def _mtm(jac):
    """J J^T for (B, m, n) -> (B, m, m)."""
    return jnp.sum(jac[:, :, None, :] * jac[:, None, :, :], -1)


def _jt_e(jac, e):
    """J^T e for (B, m, n), (B, m) -> (B, n)."""
    return jnp.sum(jac * e[:, :, None], 1)


def _where(mask, new, old):
    """Per batch element: `new` where `mask` (B,), else `old` (B, ...)."""
    return jnp.where(mask.reshape(mask.shape + (1,) * (new.ndim - 1)), new, old)


@partial(jax.jit, static_argnames=("opts", "chunk_size"))
def _solve_batch(opts, chain, target, q0, keys, tol_pos, tol_rot, max_iters, step, chunk_size):
    """`_solve` over chunks; the answers carry the implicit derivative of `_ik_grad`.

    Returns (q (B, n), pos_error (B,), rot_error (B,), iterations (B,)).
    """
    # the loop is never differentiated: derivatives come from the optimality condition
    sg = jax.lax.stop_gradient
    q, e, its = _solve_chunks(
        opts, sg(chain), sg(target), sg(q0), keys, sg(tol_pos), sg(tol_rot), max_iters,
        sg(step), chunk_size,
    )  # fmt: skip
    pos, rot = _split_errors(chain, opts.kind, e)
    converged = (pos <= tol_pos) & (rot <= tol_rot)
    q, e = implicit_solution(ERRORS[opts.kind], opts.limits, chain, target, q, e, converged)
    pos, rot = _split_errors(chain, opts.kind, e, safe=True)
    return q, pos, rot, its


def _solve_chunks(opts, chain, target, q0, keys, tol_pos, tol_rot, max_iters, step, chunk_size):
    solve = partial(
        _solve, opts, chain, tol_pos=tol_pos, tol_rot=tol_rot, max_iters=max_iters, step=step
    )
    size = q0.shape[0]
    # One work queue per device (when the batch divides): the queue takes its next target
    # by index, so one queue over a batch laid across devices (jk.shard_batch) would make
    # XLA gather the batch to every device. vmapped blocks are partitioned by XLA along
    # the blocks, so each device solves its own rows; the answers do not change.
    groups = jax.device_count()
    if groups > 1 and size % groups == 0:
        blocks = jax.vmap(solve)
    else:  # one block, solved as it is (no vmap over a single block)
        groups = 1

        def blocks(*parts):
            return tuple(out[None] for out in solve(*(p[0] for p in parts)))

    return _solve_blocks(blocks, groups, target, q0, keys, chunk_size)


def _solve_blocks(solve, groups, target, q0, keys, chunk_size):
    """`solve` over `groups` consecutive blocks of the batch (it maps (groups, c, ...)
    arrays to (groups, c, ...) answers), each block in chunks of ceil(chunk_size / groups)
    rows, one chunk after the other (bounded memory); a block's last chunk repeats its
    final element, and the padding is dropped from the answers."""
    size = q0.shape[0]
    per = size // groups
    c = max(1, per if chunk_size is None else min(per, -(-chunk_size // groups)))  # 0: empty
    chunks = -(-per // c)
    pad = chunks * c - per

    def split(x):  # (size, ...) -> (chunks, groups, c, ...)
        x = x.reshape((groups, per) + x.shape[1:])
        if pad:
            x = jnp.concatenate([x, jnp.repeat(x[:, -1:], pad, 1)], 1)
        return jnp.swapaxes(x.reshape((groups, chunks, c) + x.shape[2:]), 0, 1)

    def join(x):  # (chunks, groups, c, ...) -> (size, ...), padding dropped
        x = jnp.swapaxes(x, 0, 1).reshape((groups, chunks * c) + x.shape[3:])[:, :per]
        return x.reshape((size,) + x.shape[2:])

    parts = (split(target), split(q0), split(keys))
    if chunks == 1:
        out = tuple(o[None] for o in solve(*(p[0] for p in parts)))
    else:
        out = jax.lax.map(lambda a: solve(*a), parts)
    return tuple(join(x) for x in out)


# -- the public function -----------------------------------------------------------------


def _default_tol(method: str, dtype) -> float:
    if method == "gd":
        return 1e-3
    return 1e-6 if np.dtype(dtype) == np.float64 else 1e-4


def _parse_tol(tol, method, dtype):
    if tol is None:
        t = _default_tol(method, dtype)
        return t, t
    try:
        arr = None if v.is_tracer(tol) else np.asarray(tol, dtype=float)
    except (TypeError, ValueError):
        arr = None
    if (
        arr is None
        or arr.shape not in ((), (2,))
        or not np.all(arr > 0)
        or not np.all(np.isfinite(arr))
    ):
        raise JaxkinError(
            f"tol: expected a positive number or a pair (position m, rotation rad), got {tol!r}"
        )
    return (float(arr), float(arr)) if arr.shape == () else (float(arr[0]), float(arr[1]))


def _parse_step(step, method):
    if step is None:
        return None
    if method != "gd":
        raise JaxkinError("step: only method='gd' takes a step size")
    try:
        value = float(step)
    except (TypeError, ValueError):
        value = float("nan")
    if v.is_tracer(step) or not np.isfinite(value) or not value > 0:
        raise JaxkinError(f"step: expected a positive finite number (a step size), got {step!r}")
    return value


def _parse_key(key):
    if key is None:
        return jax.random.key(0)
    dtype = getattr(key, "dtype", None)
    if dtype is not None and jax.dtypes.issubdtype(dtype, jax.dtypes.prng_key) and key.shape == ():
        return key
    if dtype is not None and np.dtype(dtype) == np.uint32 and tuple(key.shape) == (2,):
        # a legacy jax.random.PRNGKey: as a typed key, so both kinds share one compile
        return jax.random.wrap_key_data(key)
    raise JaxkinError(
        f"key: expected a jax.random key (jax.random.key(seed)), got {v.describe(key)}"
    )


def _positive_int(x, name, minimum=1):
    if isinstance(x, bool) or not isinstance(x, int | np.integer) or x < minimum:
        raise JaxkinError(f"{name}: expected an integer >= {minimum}, got {x!r}")
    return int(x)


def ik(
    chain,
    target,
    q0=None,
    *,
    method="lm",
    restarts=0,
    key=None,
    tol=None,
    max_iters=None,
    step=None,
    limits=True,
    chunk_size=None,
) -> IKResult:
    """Inverse kinematics of the end effector, batched over targets.

    **Arguments:**

    - `chain`: a chain from `jk.planar` or `jk.load`.
    - `target`: planar (..., 2) position or (..., 3) pose [x, y, theta]; spatial (..., 3)
      position or (..., 4, 4) pose, in the base frame (m, rad).
    - `q0`: (..., n) initial guesses, broadcast against the target's batch; default the
      middle of the limits, or zeros.
    - `method`: ``"lm"`` (Levenberg-Marquardt: damped Gauss-Newton, adaptive damping)
      or ``"gd"`` (gradient descent on h = |e|^2, the method courses teach).
    - `restarts`: K random seeds per target drawn from `key` within the limits (within
      [-pi, pi] for unlimited revolute joints), tried in turn after `q0` whenever an
      attempt stalls; the best configuration is kept.
    - `key`: a `jax.random` key for the seeds; default `jax.random.key(0)`. Seeds depend
      on the key and the target's position in the batch only.
    - `tol`: the success threshold, a number or a pair (position m, rotation rad);
      default 1e-6 (float64) or 1e-4 (float32) for "lm" and 1e-3 for "gd". Each
      element stops iterating once its errors are under `tol`.
    - `max_iters`: iterations per seed; default 100 ("lm") or 2000 ("gd").
    - `step`: the gradient-descent step size alpha; default adaptive (a safe first step
      1 / (2 |J|_F^2), then Barzilai-Borwein step sizes, halved after a step that does not
      lower the cost). With a fixed `step`, every step is taken, as in the course.
    - `limits`: keep joints within `chain.limits` (steps are projected onto them) and
      count a solution outside them as a failure.
    - `chunk_size`: solve C targets at a time (bounded memory, same results).

    **On a GPU:** LM on a spatial chain runs as one fused kernel (`jaxkin._ik_fused`):
    every seed of every target is solved side by side and the first converged seed (in
    the order q0, then the random seeds) is kept, so `iterations` counts all seeds. The
    answers meet the same tolerances as on a CPU but may be another seed's. The kernel
    compiles in about a minute for each batch shape; JAX's persistent compilation cache
    (`jax.config.update("jax_compilation_cache_dir", path)`) keeps it for later runs.
    The environment variable ``JAXKIN_IK_KERNEL=xla`` turns it off (the XLA solver:
    compiles in seconds, runs 3.5 to 13x slower on an H100; bench/README.md).

    **Returns:** an `IKResult` with batch shape (...): `q (..., n)`, `success`,
    `pos_error` (m), `rot_error` (rad) and `iterations`. An unreachable target gives the
    closest configuration found with `success=False`; a NaN or inf target gives
    `success=False` and finite `q`.

    **Differentiation:** `jax.grad`, `jax.jacobian` (`jacfwd`, `jacrev`) and `jax.jvp`
    differentiate the returned solution q* with respect to `target` and every float array
    of `chain` (link lengths, offsets, base; `A_rot`, `A_pos`, `axes`, `refs`; `limits`),
    under `jit` and `vmap`, by implicit differentiation of the solved condition
    e(q*, target, chain) = 0, never through the iterations: a derivative costs a few
    kinematics evaluations at q*, whatever `max_iters`. With A = de/dq (m x n) and
    B = de/dtheta dtheta at q*, the derivative is the damped pseudo-inverse
    ``dq* = -(A^T A + mu I)^-1 A^T B = -A^T (A A^T + mu I)^-1 B``, with
    mu = 16 eps |A|_F^2 / min(m, n) (eps of the dtype) where the solve converged:

    - square (n = m) and full rank: -A^-1 B, the derivative of the solution;
    - redundant (n > m): the minimum-norm solution -A^T (A A^T)^-1 B, the derivative of
      the solution that changes least; it says nothing about motion in the null space
      (which solution a solver picks there depends on `q0`);
    - over-determined (n < m, e.g. a pose target for a 2-joint arm) or not converged
      (`success=False`): the least-squares derivative of the Gauss-Newton fixed point,
      A held at q* and the curvature terms e . d2e/dq2 dropped, with mu = sqrt(eps)
      |A|_F^2 / min(m, n) where the solve did not converge. It is finite but, for a
      target out of reach, not the derivative of the closest configuration.

    With `limits=True`, joints that end exactly at a limit are held there: they move only
    with their own limit (derivative 1 with respect to it, 0 with respect to everything
    else) and the other joints solve for the rest. `pos_error` and `rot_error` get the
    first-order change of the residual, ``de = B + A dq*`` (zero where the linearized
    condition is solvable). A non-finite target gets zero derivatives. Derivatives with
    respect to `q0`, `tol` and `step` are zero; `success` and `iterations` have none.
    First derivatives only: a second derivative (`jax.hessian`) would miss how q* moves
    inside the rule, and is not supported.
    """
    _check_chain(chain)
    if method not in METHODS:
        raise JaxkinError(f"method: expected one of {METHODS}, got {method!r}")
    target = v.as_float(target, "target")
    kind, tail = _target_kind(chain, target)
    if kind == "pose" and not chain.planar:
        _check_rigid(target)
    batch = target.shape[: target.ndim - tail]
    if q0 is None:
        q0 = default_q0(chain)
    q0 = v.joint_config(chain, q0, "q0")
    v.check_finite(q0, "q0")
    batch = _broadcast(batch, q0.shape[:-1])
    restarts = _positive_int(restarts, "restarts", minimum=0)
    if max_iters is None:
        max_iters = 100 if method == "lm" else 2000
    max_iters = _positive_int(max_iters, "max_iters")
    if chunk_size is not None:
        chunk_size = _positive_int(chunk_size, "chunk_size")
    dt = jnp.result_type(target, q0, chain.limits)
    tol_pos, tol_rot = _parse_tol(tol, method, dt)
    step = _parse_step(step, method)
    fixed_step = step is not None
    key = _parse_key(key)
    if not isinstance(limits, bool | np.bool_):
        raise JaxkinError(f"limits: expected True or False, got {v.describe(limits)}")
    opts = _Options(method, kind, restarts, bool(limits), fixed_step)
    opts = dataclasses.replace(opts, fused=_ik_fused.available(opts, chain, force=_FUSED))

    size = int(np.prod(batch, dtype=np.int64))
    flat_t = jnp.broadcast_to(target, batch + target.shape[target.ndim - tail :]).astype(dt)
    flat_t = flat_t.reshape((size,) + target.shape[target.ndim - tail :])
    flat_q = jnp.broadcast_to(q0, batch + (chain.dof,)).astype(dt).reshape((size, chain.dof))
    keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(size))
    q, pos, rot, its = _solve_batch(
        opts, chain, flat_t, flat_q, keys,
        jnp.asarray(tol_pos, dt), jnp.asarray(tol_rot, dt), jnp.int32(max_iters),
        jnp.asarray(step if fixed_step else 0.0, dt), chunk_size,
    )  # fmt: skip
    success = (pos <= tol_pos) & (rot <= tol_rot)
    if limits:
        lim = chain.limits.astype(dt)
        success = success & jnp.all((q >= lim[:, 0]) & (q <= lim[:, 1]), -1)
    q = q.reshape(batch + (chain.dof,))
    return IKResult(
        q=q,
        success=success.reshape(batch),
        pos_error=pos.reshape(batch),
        rot_error=rot.reshape(batch),
        iterations=its.reshape(batch),
    )


def _check_rigid(target):
    """(..., 4, 4) spatial pose targets must be rigid transforms (where finite and concrete:
    a NaN target is left to come back with success=False)."""
    if v.is_tracer(target) or not target.size:
        return
    t = np.asarray(target, np.float64).reshape(-1, 4, 4)
    t = t[np.all(np.isfinite(t), axis=(-2, -1))]
    if not len(t):
        return
    tol = 1e-3 if np.dtype(target.dtype).itemsize < 8 else 1e-6
    r = t[:, :3, :3]
    ortho = float(np.abs(np.swapaxes(r, -1, -2) @ r - np.eye(3)).max())
    last = float(np.abs(t[:, 3] - [0.0, 0.0, 0.0, 1.0]).max())
    if ortho > tol or last > tol or np.any(np.linalg.det(r) < 0):
        raise JaxkinError(
            "target: expected (..., 4, 4) rigid transforms (an orthonormal rotation with "
            f"det +1 and last row (0, 0, 0, 1)), got max |R^T R - I| = {ortho:.3g}, "
            f"max |last row - (0, 0, 0, 1)| = {last:.3g}"
        )


def _broadcast(a, b):
    try:
        return jnp.broadcast_shapes(a, b)
    except ValueError:
        raise JaxkinError(
            f"q0: batch shape {b} does not broadcast against the target's batch shape {a}"
        ) from None
