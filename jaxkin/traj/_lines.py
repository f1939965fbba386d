"""Straight lines in joint space and in the workspace."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from .. import _validate as v
from .._errors import JaxkinError
from .._kinematics import end_effector
from .._model.chain import check_chain
from . import _workspace as ws


def check_steps(steps, name: str = "steps") -> int:
    if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 2:
        raise JaxkinError(
            f"{name}: expected an integer >= 2 (the samples, both ends included), got {steps!r}"
        )
    return int(steps)


def check_fits(name: str, samples: int, bytes_per_sample: int, what: str):
    """Raise unless `samples` samples of `bytes_per_sample` bytes fit in this machine's
    memory: a larger output fails to allocate (or aborts the process when first used)."""
    need = samples * bytes_per_sample
    have = v.memory_bytes()
    if need > have:
        raise JaxkinError(
            f"{name}: {what} asks for {samples} samples ({need / 2**30:.3g} GiB of output), "
            f"more than this machine's memory ({have / 2**30:.3g} GiB)"
        )


def broadcast_batch(name: str, *shapes):
    try:
        return jnp.broadcast_shapes(*shapes)
    except ValueError:
        raise JaxkinError(
            f"{name}: batch shape {shapes[-1]} does not broadcast against {shapes[:-1]}"
        ) from None


def linear_joint(q_start, q_end, steps):
    """A straight line in joint space, both ends included.

    **Arguments:**

    - `q_start`, `q_end`: (..., n) joint values (rad or m), broadcast against each other.
    - `steps`: the number of samples, an int >= 2; refused (`JaxkinError`) when the
      output would not fit in this machine's memory.

    **Returns:** (..., steps, n): row k is ``(1 - k / (steps - 1)) q_start +
    k / (steps - 1) q_end``, exactly `q_start` first and `q_end` last.
    """
    steps = check_steps(steps)
    q_start = v.as_float(q_start, "q_start")
    q_end = v.as_float(q_end, "q_end")
    for name, q in (("q_start", q_start), ("q_end", q_end)):
        if q.ndim == 0:
            raise JaxkinError(f"{name}: expected shape (..., n), got a scalar")
    if q_start.shape[-1] != q_end.shape[-1]:
        raise JaxkinError(
            f"q_end: expected {q_start.shape[-1]} joints like q_start, got shape "
            f"{tuple(q_end.shape)} (q_start has {tuple(q_start.shape)})"
        )
    batch = broadcast_batch("q_end", q_start.shape[:-1], q_end.shape[:-1])
    v.check_finite(q_start, "q_start")
    v.check_finite(q_end, "q_end")
    dt = jnp.result_type(q_start, q_end)
    rows = int(np.prod(batch, dtype=np.int64)) * q_start.shape[-1]
    check_fits("steps", steps, rows * jnp.dtype(dt).itemsize, f"steps={steps}")
    s = jnp.linspace(0.0, 1.0, steps, dtype=dt)[:, None]
    a, b = q_start[..., None, :].astype(dt), q_end[..., None, :].astype(dt)
    return (1.0 - s) * a + s * b


@partial(jax.jit, static_argnames=("kind", "steps", "opts"))
def _workspace_line(chain, q_start, goal, key, *, kind, steps, opts):
    """Flat batch: q_start (B, n), goal (B, ...). Returns (IKResult, targets), (B, steps)."""

    def one(q0, g):
        a = chain.goal(kind, end_effector(chain, q0))
        s = jnp.linspace(0.0, 1.0, steps, dtype=g.dtype)
        targets = jax.vmap(lambda si: chain.interpolate(kind, a.astype(g.dtype), g, si))(s)
        return ws.solve_along(chain, kind, targets, q0, key, opts), targets

    if q_start.shape[0] == 1:  # the common single path compiles faster without `vmap`
        return jax.tree_util.tree_map(lambda x: x[None], one(q_start[0], goal[0]))
    return jax.vmap(one)(q_start, goal)


def raise_unreached(res, targets_of, name: str, what):
    """Raise JaxkinError for the first unreached step of a concrete result (B, T)."""
    if v.is_tracer(res.success):
        return
    ok = np.asarray(res.success)
    if ok.all():
        return
    b, i = np.argwhere(~ok)[0]
    err = float(np.asarray(res.pos_error)[b, i])
    rot = float(np.asarray(res.rot_error)[b, i])
    where = f"batch element {b}, " if ok.shape[0] > 1 else ""
    target = np.round(np.asarray(targets_of(b, i)), 6).tolist()
    raise JaxkinError(
        f"{name}: {where}{what(i)} could not be reached: IK ends {err:.3g} m "
        f"(and {rot:.3g} rad) from the target {target} ({int((~ok).sum())} of {ok.size} "
        "samples failed). Pass full_output=True to get the closest path and the "
        "per-sample IKResult (success mask) instead of this error."
    )


def linear_workspace(chain, q_start, goal, steps, *, full_output=False, **ik_opts):
    """A straight end-effector line from the pose at `q_start` to `goal`, solved by IK.

    The goal is interpolated in `steps` equal steps of the path parameter: positions on
    the segment, a planar angle the shorter way round, a spatial rotation along the
    geodesic. Each step is solved by `jk.ik` warm-started from the step before (a
    `lax.scan`), so the joint path is continuous; step 0 is `q_start` itself.

    Unreachable steps are not hidden. Called eagerly, a failed step raises `JaxkinError`
    naming the first failing step and its target. Under `jit` or `vmap` success cannot be
    checked on the host: pass ``full_output=True`` to get the per-step `IKResult` (its
    `success` mask) with the closest configurations found.

    **Arguments:**

    - `chain`: a chain from `jk.planar` or `jk.load`.
    - `q_start`: (..., n) the starting configuration (rad or m).
    - `goal`: planar (..., 2) position or (..., 3) pose [x, y, theta]; spatial (..., 3)
      position or (..., 4, 4) pose; batch axes broadcast against `q_start`'s.
    - `steps`: the number of samples, an int >= 2, both ends included.
    - `full_output`: also return the `IKResult` of every step, and never raise on failure.
    - `**ik_opts`: passed to `jk.ik`: `method`, `restarts`, `key`, `tol`, `max_iters`,
      `step`, `limits`. Random restarts only start when the warm start fails, and may
      jump to another IK branch.

    **Returns:** Q (..., steps, n); with ``full_output=True``, ``(Q, IKResult)`` with the
    result fields of shape (..., steps).
    """
    check_chain(chain)
    steps = check_steps(steps)
    q_start = v.joint_config(chain, q_start, "q_start")
    goal = v.as_float(goal, "goal")
    kind, tail = chain.target_kind(goal, "goal")
    v.check_finite(q_start, "q_start")
    v.check_finite(goal, "goal")
    opts, key = ws.parse_ik_options(ik_opts)
    gshape = goal.shape[goal.ndim - tail :]
    batch = broadcast_batch("goal", q_start.shape[:-1], goal.shape[: goal.ndim - tail])
    size = int(np.prod(batch, dtype=np.int64))
    dt = jnp.result_type(q_start, goal, chain.limits)
    flat_q = jnp.broadcast_to(q_start, batch + (chain.dof,)).reshape(size, chain.dof).astype(dt)
    flat_g = jnp.broadcast_to(goal, batch + gshape).reshape((size,) + gshape).astype(dt)
    res, targets = _workspace_line(chain, flat_q, flat_g, key, kind=kind, steps=steps, opts=opts)
    if not full_output:
        raise_unreached(res, lambda b, i: targets[b, i], "goal", lambda i: f"step {i} of {steps}")
    res = jax.tree_util.tree_map(lambda x: x.reshape(batch + x.shape[1:]), res)
    return (res.q, res) if full_output else res.q
