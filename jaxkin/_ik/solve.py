"""The jitted solve: seeds, the work queue or the fused kernel, devices and chunks.

`solve_batch` is the one jitted entry of `jk.ik`. It stops gradients at the loop and
attaches the implicit derivative (`jaxkin._ik.grad`); `_solve_chunks` gives each device
its own block of the batch and each block its chunks; `solve` draws a target's seeds and
runs them through the XLA work queue (`jaxkin._ik.queue`, laid out by
`jaxkin._ik.plan`) or the fused GPU kernel (`jaxkin._ik.fused`); `pick` keeps, per
target, the first seed that converged.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp

from .._math.linalg import dot_short
from . import fused
from .config import Settings
from .grad import implicit_solution
from .plan import plan
from .queue import queue
from .residual import ERRORS, converged, residual, split_errors, unweighted
from .seeds import draw, seed_box


@dataclasses.dataclass(frozen=True)
class Options:
    """The static options of one solve (hashable: part of the jit cache's key)."""

    method: str
    kind: str
    restarts: int
    limits: bool
    fixed_step: bool
    #: how it runs (`jaxkin._ik.config.Settings`, resolved: plan and kernel chosen)
    settings: Settings = Settings(plan="cpu", kernel="xla")


def solve(opts: Options, chain, target, q0, keys, tol_pos, tol_rot, max_iters, step, batch,
          active=None, count=None):  # fmt: skip
    """Solve a flat batch: target a `Goal` (B, ...), q0 (B, n), keys (B,), a chunk of the
    `batch` targets of one call (static; the plan's seeds side by side depend on it);
    `active` (n,) bool or None: the joints that move (the others keep q0's values);
    `count` (traced) or None: the first `count` targets of a padded batch (the others are
    not solved).

    Returns (q (B, n), iterations (B,)).
    """
    n = chain.dof
    dt = q0.dtype
    if opts.settings.kernel == "fused":  # every target's seeds side by side in one kernel
        return _fused(opts, chain, target, q0, keys, tol_pos, tol_rot, max_iters, count)[:2]
    if opts.restarts:
        box_lo, box_hi = (b.astype(dt) for b in seed_box(chain))
        drawn = draw(keys, opts.restarts, box_lo, box_hi)
        seeds = jnp.concatenate([q0[:, None], drawn], 1)  # (B, K+1, n)
        if active is not None:
            seeds = jnp.where(active, seeds, q0[:, None])
    else:
        seeds = q0[:, None]
    size, n_seeds = seeds.shape[:2]
    groups, lanes = plan(opts.settings, size, n_seeds, batch)
    if groups > 1:
        # seeds side by side: target b becomes `groups` items, item j trying the seeds
        # j, j + groups, ... in turn (the last seed repeated to fill the rows)
        per = -(-n_seeds // groups)
        fill = jnp.repeat(seeds[:, -1:], groups * per - n_seeds, 1)
        seeds = jnp.concatenate([seeds, fill], 1).reshape(size, per, groups, n)
        seeds = seeds.transpose(0, 2, 1, 3).reshape(size * groups, per, n)
        target = jax.tree_util.tree_map(lambda x: jnp.repeat(x, groups, 0), target)
    q, its = queue(
        opts, chain, target, seeds, lanes, tol_pos, tol_rot, max_iters, step, active, count
    )
    if groups == 1:
        return q, its
    e = residual(chain, opts.kind, target, q)[0].astype(dt)
    q, e, its = (x.reshape((size, groups) + x.shape[1:]) for x in (q, e, its))
    goal = jax.tree_util.tree_map(lambda x: x.reshape((size, groups) + x.shape[1:]), target)
    return pick(chain, opts, q, e, its, tol_pos, tol_rot, goal)


def _fused(opts, chain, target, q0, keys, tol_pos, tol_rot, max_iters, count):
    """`fused.solve` of a `Goal` (interpreted on a CPU, the tests' way to run it): (q,
    iterations, pos_error, rot_error)."""
    interpret = jax.default_backend() == "cpu"
    return fused.solve(
        opts, chain, target.target, q0, keys, tol_pos, tol_rot, max_iters,
        interpret=interpret, count=count,
    )  # fmt: skip


def pick(chain, opts, q, e, its, tol_pos, tol_rot, goal=None):
    """Per target, the first attempt that converged, else the one of least cost:
    q (B, G, n), e (B, G, m) (weighted by `goal` (B, G, ...), if any), its (B, G) ->
    (q (B, n), its (B,))."""
    size = q.shape[0]
    ok = converged(chain, opts.kind, e, tol_pos, tol_rot, goal)
    cost = jnp.where(ok, -1.0, dot_short(e, e))
    best = jnp.argmin(jnp.where(jnp.isnan(cost), jnp.inf, cost), 1)
    pick = lambda x: jnp.take_along_axis(x, best.reshape((size, 1) + (1,) * (x.ndim - 2)), 1)[:, 0]  # noqa: E731
    return pick(q), jnp.sum(its, 1)


@partial(jax.jit, static_argnames=("opts", "chunk_size"))
def solve_batch(
    opts, chain, target, q0, keys, tol_pos, tol_rot, max_iters, step, chunk_size, active=None,
    count=None,
):  # fmt: skip
    """`solve` over devices and chunks; the answers carry the implicit derivative of
    `jaxkin._ik.grad`. `target`: a `Goal` (B, ...); `count` (traced) or None: a padded
    batch's real targets, the first `count` (one device, no chunks; `jk.ik` pads only a
    batch called outside any trace, so never one that is differentiated).

    Returns (q (B, n), pos_error (B, *ee_shape), rot_error (B, *ee_shape), iterations (B,)).
    """
    # the loop is never differentiated: derivatives come from the optimality condition
    sg = jax.lax.stop_gradient
    if count is not None and opts.settings.kernel == "fused":
        # the kernel's own errors at its answers settle them: no kinematics evaluated
        # again over the padded rows (12 of the solve's 18 kernels on a GPU), and no
        # derivative to attach (see `count`)
        q, its, pos, rot = _fused(opts, chain, target, q0, keys, tol_pos, tol_rot, max_iters,
                                  count)  # fmt: skip
        return q, pos, rot, its
    if count is None:
        q, its = _solve_chunks(
            opts, sg(chain), sg(target), sg(q0), keys, sg(tol_pos), sg(tol_rot), max_iters,
            sg(step), chunk_size, active,
        )  # fmt: skip
    else:
        q, its = solve(
            opts, sg(chain), sg(target), sg(q0), keys, sg(tol_pos), sg(tol_rot), max_iters,
            sg(step), q0.shape[0], active, count,
        )  # fmt: skip
    # the residuals at the answers, of the whole batch at once: the same rounding whatever
    # the chunks (inside the solver's loop, XLA may split a computation into kernels that
    # round apart)
    e = ERRORS[opts.kind](sg(chain), sg(target), q).astype(q.dtype)
    ok = converged(chain, opts.kind, e, tol_pos, tol_rot, target)
    q, e = implicit_solution(ERRORS[opts.kind], opts.limits, chain, target, q, e, ok, active)
    pos, rot = split_errors(chain, opts.kind, unweighted(chain, opts.kind, target, e), safe=True)
    return q, pos, rot, its


def _solve_chunks(
    opts, chain, target, q0, keys, tol_pos, tol_rot, max_iters, step, chunk_size, active
):
    size = q0.shape[0]
    solve_one = partial(
        solve, opts, chain, tol_pos=tol_pos, tol_rot=tol_rot, max_iters=max_iters, step=step,
        batch=size, active=active,
    )  # fmt: skip
    # One work queue per device (when the batch divides): the queue takes its next target
    # by index, so one queue over a batch laid across devices (jk.shard_batch) would make
    # XLA gather the batch to every device. vmapped blocks are partitioned by XLA along
    # the blocks, so each device solves its own rows; the answers do not change.
    groups = jax.device_count()
    if groups > 1 and size % groups == 0:
        blocks = jax.vmap(solve_one)
    else:  # one block, solved as it is (no vmap over a single block)
        groups = 1

        def blocks(*parts):
            first = jax.tree_util.tree_map(lambda p: p[0], parts)
            return tuple(out[None] for out in solve_one(*first))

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

    parts = jax.tree_util.tree_map(split, (target, q0, keys))
    if chunks == 1:
        out = tuple(o[None] for o in solve(*jax.tree_util.tree_map(lambda p: p[0], parts)))
    else:
        out = jax.lax.map(lambda a: solve(*a), parts)
    return tuple(join(x) for x in out)
