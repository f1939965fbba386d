"""The XLA work queue: a batch of IK problems solved in lockstep slots.

A number of slots (`jaxkin._ik.plan`) iterate in lockstep, each on one target; a slot
moves on to the target's next random seed when an attempt stalls, and to the next target
when its target is done (solved, or out of seeds), so restarts cost only the targets
that need them and a batch costs about its total work. The damping schedule and the
end of an attempt come from `jaxkin._ik.lm`, whose step this module takes in array form
((B, m, n) broadcast products: the per-entry form of `lm.step` on (B,) columns ran the
Panda's IK 2x slower on a CPU, 231-414 ms against 115-125 ms for 1000 targets);
gradient descent (the course's method) is here.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .._math.linalg import dot_short, spd_solve
from . import lm
from .residual import converged as within_tol
from .residual import residual


def queue(opts, chain, target, seeds, lanes, tol_pos, tol_rot, max_iters, step):
    """The work queue over items: target (B, ...), seeds (B, S, n) tried in turn.

    Returns (q (B, n), e (B, m), iterations (B,)) as `jaxkin._ik.solve.solve`.
    """
    dt = seeds.dtype
    lo, hi = chain.limits[:, 0].astype(dt), chain.limits[:, 1].astype(dt)
    last_seed = seeds.shape[1] - 1
    q0 = seeds[:, 0]
    project = (lambda q: jnp.clip(q, lo, hi)) if opts.limits else (lambda q: q)
    eps = jnp.finfo(dt).eps
    held_by = opts.settings.held_by

    def evaluate(q, target):
        e, jac = residual(chain, opts.kind, target, q)
        e, jac = e.astype(dt), jac.astype(dt)
        return e, jac, dot_short(e, e)

    def converged(e):
        return within_tol(chain, opts.kind, e, tol_pos, tol_rot)

    def first_lam(jac):
        if opts.method == "lm":
            return jnp.full(jac.shape[:1], lm.LAM_START, dt)
        # the gradient step; 1 / (2 |J|_F^2) <= 1 / (2 sigma_max^2) is safe at the start
        flat = jac.reshape(jac.shape[0], -1)
        return 0.5 / (dot_short(flat, flat) + eps)

    def lm_step(jac, e, lam):
        # `lm.step` in array form: dq = J^T (J J^T + lam s I)^-1 e (see `jaxkin._ik.lm`).
        # Every sum is a chain of additions in order (as `dot_short`), which rounds alike at
        # every batch size, so a target's answer does not depend on its chunk.
        cols = jnp.moveaxis(jac, -1, 0)  # (n, B, m): one (B, m) column per joint
        jjt = cols[0][:, :, None] * cols[0][:, None, :]
        for col in cols[1:]:
            jjt = jjt + col[:, :, None] * col[:, None, :]  # J J^T (B, m, m)
        m = jjt.shape[-1]
        diag = jnp.diagonal(jjt, axis1=-2, axis2=-1)
        scale = dot_short(diag, jnp.ones_like(diag)) / m + eps
        a = jjt + (lam * scale)[:, None, None] * jnp.eye(m, dtype=dt)
        return _jt_e(jac, spd_solve(a, e))

    def propose(s):
        e, jac, q = s["e"], s["jac"], s["q"]
        if opts.method == "lm":
            dq = lm_step(jac, e, s["lam"])
            if opts.limits:  # `lm.propose`'s active set, in array form
                if held_by == "gradient":
                    dq = _jt_e(jac, e)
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
        out_q = s["out_q"].at[slot].set(where(ok, s["q"], s["best_q"]), mode="drop")
        out_e = s["out_e"].at[slot].set(where(ok, s["e"], s["best_e"]), mode="drop")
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
            lam = lm.damping(s["lam"], better, fresh)
            stuck = lm.stalled(lam, better, s["h"], h_try)
        else:
            # Barzilai-Borwein step sizes (s's / s'y), halved after a step that fails to
            # lower the cost: plain gradient steps that adapt to ill-conditioning
            ds = q_try - s["q"]
            dg = 2.0 * (_jt_e(jac_try, e_try) - _jt_e(s["jac"], s["e"]))
            sy = -dot_short(ds, dg)
            bb = dot_short(ds, ds) / jnp.where(sy > 0, sy, 1.0)
            lam = jnp.where(
                accept, jnp.minimum(jnp.where(sy > 0, bb, 2 * s["lam"]), 1e6), s["lam"] * 0.5
            )
            stuck = lam < 1e-12
            # no significant progress ends the attempt too
            stuck = stuck | (accept & (jnp.abs(s["h"] - h_try) <= lm.FLAT * s["h"]))
        q = where(accept, q_try, s["q"])
        e = where(accept, e_try, s["e"])
        h = jnp.where(accept, h_try, s["h"])
        best_h = jnp.where(refill, jnp.inf, s["best_h"])
        improved = h < best_h  # False for NaN
        return dict(
            idx=idx,
            q=q,
            e=e,
            jac=where(accept, jac_try, s["jac"]),
            h=h,
            lam=jnp.where(fresh, first_lam(jac_try), lam),
            stuck=~fresh & stuck,
            # loading a new target is not one of its iterations (nor is it for the
            # targets loaded before the loop), so results do not depend on the slot
            it=jnp.where(refill, 0, s["it"] + 1),
            it_seed=jnp.where(fresh, 0, s["it_seed"] + 1),
            seed=seed,
            best_q=where(improved, q, where(refill, q, s["best_q"])),
            best_h=jnp.where(improved, h, best_h),
            best_e=where(improved, e, where(refill, e, s["best_e"])),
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


# Batched products of tiny matrices as broadcast products and short sums: XLA's CPU
# backend runs batched `dot`s of 6x7 matrices several times slower than these fused loops.
def _jt_e(jac, e):
    """J^T e for (B, m, n), (B, m) -> (B, n)."""
    return dot_short(jac, e[:, :, None], 1)


def where(mask, new, old):
    """Per batch element: `new` where `mask` (B,), else `old` (B, ...)."""
    return jnp.where(mask.reshape(mask.shape + (1,) * (new.ndim - 1)), new, old)
