"""The XLA work queue: a batch of IK problems solved in lockstep slots.

A number of slots (`jaxkin._ik.plan`) iterate in lockstep, each on one attempt (a target
and one of its seeds). A slot moves on to the target's next seed when an attempt ends
without converging, to the next target when its target is done, and, once no target is
left to start, to half of the untried seeds of a busy slot: restarts cost only the targets
that need them, the hardest targets run their seeds side by side at the end, and a batch
costs about its total work. LM gives up an attempt whose cost stops falling fast
(`jaxkin._ik.lm.slow`) and polishes the best iterate of a target that no seed solves.
The damped step, its active set, the damping schedule and the end of an attempt come
from `jaxkin._ik.lm`. Gradient descent (the course's method) is here.

Laid out for XLA's CPU backend, which fuses each value into every consumer and there
recomputes it: the Jacobian stays slots-last, (m, n, lanes), from the chain's kinematics
(`Chain._residual_last`) through the step (`lm.propose`, its factorization stored by
`jaxkin._math.linalg.stored`), so every operation runs over contiguous slots; and a trial
step is judged at the start of the next loop iteration, from the loop's state, not in
the iteration that evaluates it (where the select of the Jacobian recomputed the whole
residual for each of its m n entries). 1000 targets, restarts=32, 2-core Xeon: UR5 22 ->
16 ms a call, Panda 50 -> 24 ms (bench/README.md, "An eighth run").
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .._math.linalg import dot_short, stored
from .._math.trig import bounded_angles
from . import lm
from .residual import Goal, residual_last
from .residual import converged as within_tol


def queue(opts, chain, target, seeds, lanes, tol_pos, tol_rot, max_iters, step, active=None,
          count=None):  # fmt: skip
    """The work queue over items: target a `Goal` (B, ...), seeds (B, S, n) tried in turn;
    `active` (n,) bool or None: joints outside it keep their seed's value; `count` (a
    traced int32, default B): only the first `count` items are solved (a padded batch:
    the others are never taken, and their rows of the answers mean nothing).

    Returns (q (B, n), iterations (B,)); the residuals at q are left to the caller (one
    evaluation of the whole batch, which rounds alike whatever the chunks).
    """
    dt = seeds.dtype
    lo, hi = chain.limits[:, 0].astype(dt), chain.limits[:, 1].astype(dt)
    q0 = seeds[:, 0]
    if active is not None:
        # a locked joint (inactive, or lower == upper) gets a zero Jacobian column, so
        # every step leaves it; an inactive one is not projected either
        movable = (active & (lo < hi))[None, :, None]
    wrap = lm.wrapping(lo, hi, chain.periodic)
    held_lo, held_hi = lm.held_bounds(lo, hi, wrap)
    if opts.limits and active is not None:
        project = lambda q: jnp.where(active, lm.into_limits(q, lo, hi, wrap), q)  # noqa: E731
    elif opts.limits:
        project = lambda q: lm.into_limits(q, lo, hi, wrap)  # noqa: E731
    else:
        project = lambda q: q  # noqa: E731
    eps = jnp.finfo(dt).eps
    held_by = opts.settings.held_by

    def evaluate(q, goal):  # e (lanes, m), J (m, n, lanes) (the slots last), h (lanes,)
        e, jac = residual_last(chain, opts.kind, goal, q)
        e, jac = e.astype(dt), jac.astype(dt)
        if active is not None:
            jac = jnp.where(movable, jac, 0.0)
        return e.T, jac, dot_short(e, e, 0)

    def converged(e, goal):
        return within_tol(chain, opts.kind, e, tol_pos, tol_rot, goal)

    def at(i):  # the goals of the slots' targets (i: (lanes,) in range)
        return jax.tree_util.tree_map(lambda x: x[i], target)

    def first_lam(jac):
        if opts.method == "lm":
            return jnp.full(jac.shape[-1:], lm.LAM_START, dt)
        # the gradient step; 1 / (2 |J|_F^2) <= 1 / (2 sigma_max^2) is safe at the start
        flat = jac.reshape(-1, jac.shape[-1])
        return 0.5 / (dot_short(flat, flat, 0) + eps)

    def propose(s):
        e, jac, q = s["e"], s["jac"], s["q"]
        if opts.method == "lm":
            # `lm.propose` with the slots last: every operation runs over contiguous
            # slots, and `stored` entries keep XLA from recomputing the factorization in
            # every consumer (broadcast products on (B, m, n) ran this step ~4x slower)
            bounds = (q.T, held_lo, held_hi) if opts.limits else (None, None, None)
            dq = lm.propose(jac, e.T, s["lam"], eps, *bounds, held_by, keep=stored)
            return jnp.stack(dq, 1)
        # gradient descent on h = |e|^2: grad h = -2 J^T e; q <- q - alpha grad h
        grad = -2.0 * _jt_e(jac, e)
        return -(step if opts.fixed_step else s["lam"])[..., None] * grad

    # A work queue: `lanes` slots iterate in lockstep, each on one attempt (a target and
    # one of its seeds). A slot whose attempt ends takes the next seed of its sequence,
    # else the next target, else (the queue drained) half of the untried seeds of a busy
    # slot's sequence, so the last, hardest targets run their seeds side by side on the
    # slots that would idle. A batch then costs about its total work / lanes iterations.
    # Whatever the order the seeds run in, a target's answer is its lowest-numbered seed
    # that converged (else the best iterate of all its seeds, the lowest seed on ties),
    # known once every seed below it has ended: the answers do not depend on the slots.
    # With the progress test (LM), an attempt is given up once its cost stops falling
    # fast; a target that none of its seeds solves then gets one attempt more, number
    # `polish` = S, started from the best iterate of them all once they have all ended,
    # and run until no step lowers its cost by more than rounding (or max_iters): an
    # unreachable target still comes back with the closest configuration.
    size, n_seeds = seeds.shape[:2]
    target = target if isinstance(target, Goal) else Goal(target)
    progress = opts.method == "lm" and opts.settings.progress
    polish = n_seeds if progress else n_seeds + 1  # beyond every attempt without it
    attempts = n_seeds + progress
    none = attempts  # `win` of a target no attempt has solved yet
    e_shape, jac_shape, _ = jax.eval_shape(evaluate, q0[:lanes], at(jnp.arange(lanes)))
    m = e_shape.shape[-1]
    zeros = jnp.zeros(lanes, jnp.int32)
    inf = jnp.full(lanes, jnp.inf, dt)
    # the slots start empty and load their first targets in the loop's first iteration,
    # so the kernel appears once in the compiled program, not twice
    state = dict(
        # per slot: the target, its seed k, the stride of its seed sequence (k, k + d, ...)
        idx=jnp.full(lanes, size, jnp.int32), k=zeros, d=zeros + 1, load=jnp.ones(lanes, bool),
        q=q0[:lanes], e=jnp.zeros((lanes, m), dt), jac=jnp.zeros(jac_shape.shape, dt), h=inf,
        lam=jnp.ones(lanes, dt), mark=inf, checked=zeros, stuck=jnp.zeros(lanes, bool),
        it_seed=zeros, best_q=q0[:lanes], best_h=inf, next=jnp.int32(0),
        # per target: the lowest attempt that converged and its answer; the best iterate of
        # those that did not (its cost, attempt, q); each attempt's iterations (-1: running)
        win=jnp.full(size, none, jnp.int32), win_q=jnp.zeros_like(q0),
        fail_h=jnp.full(size, jnp.inf, dt), fail_k=jnp.full(size, none, jnp.int32),
        fail_q=jnp.zeros_like(q0), its=jnp.full((size, attempts), -1, jnp.int32),
        # per target: the lowest seed of those that ended last (the polish's starter)
        starter=jnp.full(size, none, jnp.int32),
        # per slot: the trial that the next iteration judges (fresh: it starts an attempt)
        fresh=jnp.zeros(lanes, bool), q_try=q0[:lanes], e_try=jnp.zeros((lanes, m), dt),
        jac_try=jnp.zeros(jac_shape.shape, dt), h_try=inf,
    )  # fmt: skip
    seed_ids = jnp.arange(attempts, dtype=jnp.int32)
    slot_ids = jnp.arange(lanes, dtype=jnp.int32)

    def body(s):
        s = judge(s)
        idx, k, d = s["idx"], s["k"], s["d"]
        running = (idx < size) & ~s["load"]
        safe = jnp.minimum(idx, size - 1)
        # 1. attempts that end: converged, given up, or made moot by a lower seed's answer
        ok = running & converged(s["e"], at(safe))
        moot = running & (k > s["win"][safe])
        ended = running & (ok | s["stuck"] | (s["it_seed"] >= max_iters) | moot)
        solved = ok & ~moot
        failed = ended & ~ok & ~moot
        drop = lambda mask: jnp.where(mask, idx, size)  # noqa: E731  (out of range: dropped)
        # a seed's iterations: its steps, and the evaluation that started it (not counted
        # for a target's first seed)
        its = s["its"].at[drop(ended), k].set(s["it_seed"] + (k > 0), mode="drop")
        win = s["win"].at[drop(solved)].min(k, mode="drop")
        first = solved & (win[safe] == k)
        win_q = s["win_q"].at[drop(first)].set(s["q"], mode="drop")
        # the best iterate of the failed seeds: least cost, then lowest seed
        key = jnp.where(jnp.isnan(s["best_h"]), jnp.inf, s["best_h"])
        before = s["fail_h"][safe]
        fail_h = s["fail_h"].at[drop(failed)].min(key, mode="drop")
        now = fail_h[safe]
        fail_k = s["fail_k"].at[drop(failed & (now < before))].set(none, mode="drop")
        tie = failed & (key == now)
        fail_k = fail_k.at[drop(tie)].min(k, mode="drop")
        best = tie & (fail_k[safe] == k)
        fail_q = s["fail_q"].at[drop(best)].set(s["best_q"], mode="drop")
        # a target is done when every attempt below its answer (all, without one) has
        # ended; it needs its polish when its seeds have all ended and none converged
        w = win[safe]
        row = its[safe] >= 0
        done = jnp.all(row | (seed_ids >= w[:, None]), 1)
        starter = s["starter"]
        if progress:
            seeds_ended = jnp.all(row | (seed_ids >= n_seeds), 1)
            due = ended & (k < polish) & seeds_ended & (w == none)
            starter = starter.at[drop(due)].min(k, mode="drop")
            due = due & (starter[safe] == k)  # one slot per target starts it
        else:
            due = jnp.zeros_like(ended)
        # 2. free slots: the polish, else the next seed of their sequence, else a new
        # target, else a steal
        free = s["load"] | ~running | ended
        own = free & running & ~done & (k + d < jnp.minimum(w, polish))
        k = jnp.where(due, polish, k)
        own = own | due
        need = free & ~own
        rank = jnp.cumsum(need, dtype=jnp.int32) - 1
        fresh_target = need & (s["next"] + rank < (size if count is None else count))
        taken = jnp.sum(fresh_target, dtype=jnp.int32)
        idx = jnp.where(fresh_target, s["next"] + rank, idx)
        k = jnp.where(own & ~due, k + d, jnp.where(fresh_target, 0, k))
        d = jnp.where(fresh_target, 1, d)
        # the slots holding an attempt whose sequence has seeds left below its target's
        # answer give every other one of them to a thief
        holding = ~need | fresh_target
        w = win[jnp.minimum(idx, size - 1)]
        victim = holding & (k + d < jnp.minimum(w, polish))
        vrank = jnp.cumsum(victim, dtype=jnp.int32) - 1
        thief = need & ~fresh_target
        trank = jnp.cumsum(thief, dtype=jnp.int32) - 1
        victims = jnp.full(lanes, lanes, jnp.int32).at[jnp.where(victim, vrank, lanes)]
        victims = victims.set(slot_ids, mode="drop")
        robbed = thief & (trank < jnp.sum(victim, dtype=jnp.int32))
        v = victims[jnp.where(robbed, trank, 0)]
        idx = jnp.where(robbed, idx[v], jnp.where(thief, size, idx))
        k = jnp.where(robbed, k[v] + d[v], k)
        split = victim & (vrank < jnp.sum(thief, dtype=jnp.int32))
        d = jnp.where(robbed, 2 * d[v], jnp.where(split, 2 * d, d))
        fresh = own | fresh_target | robbed
        # 3. fresh attempts evaluate their seed, everyone else takes a step; the trial is
        # judged at the start of the next iteration
        safe = jnp.minimum(idx, size - 1)
        start = seeds[safe, jnp.minimum(k, n_seeds - 1)]
        if progress:
            start = where(k == polish, fail_q[safe], start)
        q_try = project(jnp.where(fresh[:, None], start, s["q"] + propose(s)))
        e_try, jac_try, h_try = evaluate(q_try, at(safe))
        return dict(
            s, idx=idx, k=k, d=d, load=jnp.zeros_like(s["load"]), fresh=fresh, q_try=q_try,
            e_try=e_try, jac_try=jac_try, h_try=h_try, next=s["next"] + taken, win=win,
            win_q=win_q, fail_h=fail_h, fail_k=fail_k, fail_q=fail_q, its=its, starter=starter,
        )  # fmt: skip

    def judge(s):
        """The slots' state after their trial: taken if it lowers the cost (or starts an
        attempt), and the damping, the progress test and the end of the attempt."""
        fresh, k, h_try = s["fresh"], s["k"], s["h_try"]
        if opts.fixed_step:
            better = jnp.isfinite(h_try)  # the course's loop takes every step
        else:
            better = h_try < s["h"]  # False for NaN
        accept = fresh | better
        if opts.method == "lm":
            lam = lm.damping(s["lam"], better, fresh)
            # the polish runs until a step lowers the cost by no more than its rounding
            flat = jnp.where(k == polish, 4 * eps, lm.FLAT).astype(dt)
            stuck = lm.stalled(lam, better, s["h"], h_try, flat)
        else:
            # Barzilai-Borwein step sizes (s's / s'y), halved after a step that fails to
            # lower the cost: plain gradient steps that adapt to ill-conditioning
            ds = s["q_try"] - s["q"]
            dg = 2.0 * (_jt_e(s["jac_try"], s["e_try"]) - _jt_e(s["jac"], s["e"]))
            sy = -dot_short(ds, dg)
            bb = dot_short(ds, ds) / jnp.where(sy > 0, sy, 1.0)
            lam = jnp.where(
                accept, jnp.minimum(jnp.where(sy > 0, bb, 2 * s["lam"]), 1e6), s["lam"] * 0.5
            )
            stuck = lam < 1e-12
            # no significant progress ends the attempt too
            stuck = stuck | (accept & (jnp.abs(s["h"] - h_try) <= lm.FLAT * s["h"]))
        q = where(accept, s["q_try"], s["q"])
        h = jnp.where(accept, h_try, s["h"])
        it_seed = jnp.where(fresh, 0, s["it_seed"] + 1)
        mark, checked = s["mark"], s["checked"]
        if progress:
            crawl, mark, checked = lm.slow(it_seed, better, h, mark, checked)
            stuck = stuck | (crawl & (k < polish))
        improved = fresh | (h < s["best_h"])  # False for NaN
        return dict(
            s, q=q, e=where(accept, s["e_try"], s["e"]),
            jac=jnp.where(accept, s["jac_try"], s["jac"]), h=h,
            lam=jnp.where(fresh, first_lam(s["jac_try"]), lam), mark=jnp.where(fresh, h, mark),
            checked=jnp.where(fresh, 0, checked), stuck=~fresh & stuck, it_seed=it_seed,
            best_q=where(improved, q, s["best_q"]), best_h=jnp.where(improved, h, s["best_h"]),
        )  # fmt: skip

    def busy(s):
        return jnp.any(s["load"] | (s["idx"] < size))

    with bounded_angles():  # the loop's angles stay small; the answers are judged outside
        s = jax.lax.while_loop(busy, body, state)
    solved = s["win"] < none
    last = jnp.where(solved, s["win"], none - 1)
    its = jnp.sum(jnp.where(seed_ids <= last[:, None], s["its"], 0), 1)
    return where(solved, s["win_q"], s["fail_q"]), its


# Batched products of tiny matrices as broadcast products and short sums: XLA's CPU
# backend runs batched `dot`s of 6x7 matrices several times slower than these fused loops.
def _jt_e(jac, e):
    """J^T e for (m, n, B), (B, m) -> (B, n)."""
    return dot_short(jac, e.T[:, None], 0).T


def where(mask, new, old):
    """Per batch element: `new` where `mask` (B,), else `old` (B, ...)."""
    return jnp.where(mask.reshape(mask.shape + (1,) * (new.ndim - 1)), new, old)
