"""`jk.ik`: inverse kinematics of the end effector, batched over targets.

The argument checks and the options are here; the solve is `jaxkin._ik.solve`.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from .. import _device
from .. import _validate as v
from .._errors import JaxkinError
from .._model.chain import check_chain
from . import checks, config, fused, plan
from .parts import solve_parts
from .residual import Goal, within
from .result import IKResult
from .seeds import default_q0, target_words
from .solve import Options, solve_batch
from .status import status as ik_status

METHODS = ("lm", "gd")
#: the most iterations one target may be given, (max_iters + 1) * (restarts + 2) (its
#: seeds and the polish of the best one, `jaxkin._ik.queue`): the solver counts them in
#: int32, and the accelerator plan's side-by-side seeds (filled up to a whole number per
#: item) may run up to twice as many in all
MAX_BUDGET = 2**30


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


@functools.cache
def _default_key():
    """jax.random.key(0), made once and concretely, also when first asked for under an
    outer trace (a later first call compiles no op for it)."""
    with jax.ensure_compile_time_eval():
        return jax.random.key(0)


def _parse_key(key):
    if key is None:
        return _default_key()
    dtype = getattr(key, "dtype", None)
    shape = tuple(getattr(key, "shape", ()))
    typed = dtype is not None and jax.dtypes.issubdtype(dtype, jax.dtypes.prng_key)
    if typed and shape == ():
        return key
    legacy = _is_uint32(dtype) and shape[-1:] == (2,)  # jax.random.PRNGKey's raw data
    if typed or (legacy and len(shape) > 1):
        batch = shape if typed else shape[:-1]
        raise JaxkinError(
            f"key: expected one jax.random key, got a batch of keys of shape {batch} (the "
            "seeds of target i come from the key and i)"
        )
    if legacy:
        # a legacy jax.random.PRNGKey: as a typed key, so both kinds share one compile
        return jax.random.wrap_key_data(key)
    raise JaxkinError(
        f"key: expected one jax.random key (jax.random.key(seed)), got {v.describe(key)}"
    )


def _is_uint32(dtype) -> bool:
    try:
        return dtype is not None and np.dtype(dtype) == np.uint32
    except TypeError:
        return False


def _parse_max_iters(max_iters, method, restarts):
    """max_iters (default by `method`), within the budget `MAX_BUDGET` with `restarts`."""
    most = MAX_BUDGET // (restarts + 2) - 1
    if most < 1:
        raise JaxkinError(f"restarts: expected at most {MAX_BUDGET // 2 - 2}, got {restarts}")
    if max_iters is None:
        max_iters = 100 if method == "lm" else 2000
    else:
        max_iters = _positive_int(max_iters, "max_iters")
    if max_iters > most:
        raise JaxkinError(
            f"max_iters: expected at most {most} with restarts={restarts} (a target's "
            f"(max_iters + 1) * (restarts + 2) iterations must not exceed 2**30), got {max_iters}"
        )
    return max_iters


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
    weights=None,
    active=None,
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
      [-pi, pi] for unlimited revolute joints), tried after `q0` whenever an attempt
      stalls: with "lm", an attempt whose error has not halved within about 4 iterations
      is given up (a fresh seed converges sooner), and a target that no seed solves gets
      its best iterate polished until no step lowers the error by more than rounding;
      the first seed (in the order q0, then the random ones) that converges is kept, else
      the best configuration. On a CPU the last targets' seeds run side by side on the
      slots that would idle, with the same answers.
    - `key`: a `jax.random` key for the seeds; default `jax.random.key(0)`. Seeds depend
      on the key and the target's position in the batch only.
    - `tol`: the success threshold, a number or a pair (position m, rotation rad);
      default 1e-6 (float64) or 1e-4 (float32) for "lm" and 1e-3 for "gd". Each
      element stops iterating once its errors are under `tol`.
    - `max_iters`: the most iterations per seed (a cap; "lm" usually stops far sooner);
      default 100 ("lm") or 2000 ("gd").
    - `step`: the gradient-descent step size alpha; default adaptive (a safe first step
      1 / (2 |J|_F^2), then Barzilai-Borwein step sizes, halved after a step that does not
      lower the cost). With a fixed `step`, every step is taken, as in the course.
    - `limits`: keep joints within `chain.limits` (steps are projected onto them) and
      count a solution outside them as a failure. An R joint whose limits hold a whole
      turn (a UR arm's +-2 pi) wraps round by 2 pi instead of stopping at a limit (the
      pose is the same): on 1000 random UR5 poses a first seed converged 90 % of the time
      against 54 % when it stopped (bench/README.md). A leader of coupled joints never
      wraps, since its followers need not repeat every turn.
    - `chunk_size`: solve C targets at a time (bounded memory), with the same answers,
      bit for bit, as one call: a target's seeds are drawn by its index in the whole
      batch, and the solver sums in order, so its rounding does not depend on the chunk.
    - `weights`: (..., m) per residual row, or for a tree (..., k, m) per end effector
      (m = 3 or 6 for spatial position or pose targets: x, y, z, then rotation about x,
      y, z; planar 2 or 3), non-negative, broadcast against the batch; traced (new
      values do not recompile). The solver minimizes the weighted errors; for pose
      targets the rows are taken in the target's frame (a tool whose spin about its z
      axis is free: weight 0 on the last row). A zero weight frees that axis: it is not
      judged by `tol`, `success`, `pos_error` or `rot_error`. Default: all 1 (world-frame
      rows, as without weights).
    - `active`: (n,) bool, traced: joints marked False stay exactly at `q0` (their seeds
      too); the others solve. A joint whose lower and upper limits are equal is locked at
      that value anyway.

    **On a CPU:** called outside any jit, a batch is solved padded to its bucket (the next
    power of two, at least 8; above 4096 targets the next multiple of a quarter of the
    power of two below), whose extra rows are never solved: every batch size of a bucket
    runs one compiled solver (a new size in it costs ~0.1 s, not a compile), with the same
    answers. A batch of up to 4096 targets (a work queue of at most 512 slots) compiles
    with XLA's splitting of fusions across threads off: at this size the parts cost more
    in waiting than they save (UR5, 1000 targets: 12 against 13.5 ms on 2 cores, and half
    the CPU time). Inside a jit of your own, the program is compiled with your jit's
    options: there, pass
    ``compiler_options={"xla_disable_hlo_passes": "cpu-parallel-task-assigner"}`` to
    ``jax.jit`` for the same effect.

    **On a GPU:** LM on a spatial chain runs as one fused kernel (`jaxkin._ik.fused`):
    a target's seeds run side by side on 8 lanes and stop at the lowest seed that
    converges, which is the answer (as on a CPU), so `iterations` counts the work of all
    lanes; called outside any jit, `pos_error`, `rot_error` and `success` come from the
    kernel's own residual at the answer (its last evaluation there). Every batch size
    launches the same kernel (a large batch in turns), which XLA compiles once and keeps
    in a file: beside JAX's persistent compilation cache
    (`jax.config.update("jax_compilation_cache_dir", path)`, which keeps whole compiled
    programs for later runs) where that is set, else for the process. The environment
    variable ``JAXKIN_IK_KERNEL=xla`` turns the kernel off
    (the XLA solver; bench/README.md, "On a GPU"). A top-level call is one program of
    its batch size (the padding, the solve, the slicing), whose solve of the padded batch
    is lowered once for every size (`jax.export`): a new size costs XLA's compile of that
    program, not the kernel's (0.6 s on an H100's host). Targets and `q0` that lie on
    the GPU are checked in it (rigid poses, a finite q0), and the call returns once their
    verdict is in, with the answer ready: a `JaxkinError` comes from the same call, as
    on a CPU. It polls for them (a thread woken by the GPU took ~0.2 ms more on the
    cloud hosts measured); inside your own jit nothing waits.

    **Returns:** an `IKResult` with batch shape (...): `q (..., n)`, `success`,
    `pos_error` (m), `rot_error` (rad) ((..., k) for a tree's k end effectors),
    `iterations` and `status` (a `jk.IKStatus` code). An unreachable target gives the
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
    check_chain(chain)
    parts = chain.parts()
    if len(parts) > 1:  # a tree whose end effectors share no joint
        return solve_parts(
            ik, chain, target, q0, parts=parts, method=method, restarts=restarts, key=key, tol=tol,
            max_iters=max_iters, step=step, limits=limits, chunk_size=chunk_size,
            weights=weights, active=active,
        )  # fmt: skip
    if method not in METHODS:
        raise JaxkinError(f"method: expected one of {METHODS}, got {method!r}")
    target = v.as_float(target, "target")
    kind, tail = chain.target_kind(target)
    batch = target.shape[: target.ndim - tail]
    if q0 is not None:
        q0 = v.joint_config(chain, q0, "q0")
        batch = _broadcast(batch, q0.shape[:-1])
    pending = checks.start(chain, target, kind, q0)  # rigid poses, a finite q0
    restarts = _positive_int(restarts, "restarts", minimum=0)
    max_iters = _parse_max_iters(max_iters, method, restarts)
    if chunk_size is not None:
        chunk_size = _positive_int(chunk_size, "chunk_size")
    dt = _result_type(target, chain.limits, *(() if q0 is None else (q0,)))
    tol_pos, tol_rot = _parse_tol(tol, method, dt)
    step = _parse_step(step, method)
    fixed_step = step is not None
    key = _parse_key(key)
    if not isinstance(limits, bool | np.bool_):
        raise JaxkinError(f"limits: expected True or False, got {v.describe(limits)}")
    per_ee = chain.position_dim if kind == "position" else chain.task_dim
    weights = _parse_weights(weights, batch, chain.ee_shape + (per_ee,))
    if weights is not None:
        w_batch = weights.shape[: weights.ndim - 1 - len(chain.ee_shape)]
        batch = _broadcast(batch, w_batch, "weights")
    active = _parse_active(active, chain.dof)
    chosen = config.current()
    plain = weights is None and active is None
    use_fused = plain and fused.available(method, fixed_step, chain, chosen.kernel)
    size = math.prod(batch)
    top = _device.top_level()
    task_rows = per_ee * math.prod(chain.ee_shape)  # the residual's rows
    scalar = _device.scalar
    args = (
        key, scalar(tol_pos, dt), scalar(tol_rot, dt), scalar(max_iters, np.int32),
        scalar(step if fixed_step else 0.0, dt), active,
    )  # fmt: skip

    def solve(use_fused):
        settings = config.resolve(chosen, use_fused, task_rows)
        opts = Options(method, kind, restarts, bool(limits), fixed_step, settings)
        rows = plan.padded(settings, size, restarts + 1) if top and chunk_size is None else None
        if rows is not None and jax.device_count() > 1:
            rows = None  # a batch laid across devices is solved as it is
        options = plan.compile_options(settings, rows or min(size, chunk_size or size))
        run = _program(options if top else ())
        if rows is None:
            pending.dispatch()  # the checks' program, ahead of the solve
            return run(opts, chain, target, q0, weights, *args, None, chunk_size=chunk_size,
                       batch=batch, tail=tail)  # fmt: skip
        layout = (chain.dof, chain.ee_shape) if _packs(opts) else None
        if _packs(opts) and _one_program():  # on a GPU: one program a batch size
            res, stats = _jitted(_whole, options, pending.out_shardings())(
                opts, chain, target, q0, weights, *args, scalar(size, np.int32),
                dtype=np.dtype(dt), batch=batch, tail=tail, rows=rows, check=pending.spec,
                layout=layout,
            )  # fmt: skip
            pending.found(stats)
            return res
        # a bucket's program: the batch flattened and padded to `rows` (and the checks'
        # numbers), solved, then sliced
        launch = plan.launch_options(settings)
        (flat_t, flat_q, flat_w), stats = _flatten(
            chain, target, q0, weights, dtype=np.dtype(dt), batch=batch, tail=tail, rows=rows,
            check=pending.spec, options=launch, out=pending.out_shardings(),
        )  # fmt: skip
        pending.found(stats)
        flat = run(opts, chain, flat_t, flat_q, flat_w, *args, scalar(size, np.int32),
                   chunk_size=None, batch=(rows,), tail=tail)  # fmt: skip
        return _unpad(flat, size=size, batch=batch, layout=layout, options=launch)

    if use_fused and top and chosen.kernel is None:  # the kernel by default
        result = _device.kernel_or_xla(solve, stacklevel=2)  # warns at jk.ik's caller
    else:
        result = solve(use_fused)
    pending.finish()  # an accelerator's checks, read while the solve runs
    if use_fused and top:
        _device.settle(result)  # a short solve returns ready (a caller reads it at once)
    return result


def _run(opts, chain, target, q0, weights, key, tol_pos, tol_rot, max_iters, step, active,
         count, *, chunk_size, batch, tail):  # fmt: skip
    """The solve of checked arguments as one program (no eager operation left to compile
    op by op on a first call): the batch flattened, `solve_batch`, `success` and
    `status`, the `IKResult` in the batch's shape. `count` (traced) or None: the batch
    is `_flatten`'s, padded, of which the first `count` targets are solved; on the fused
    kernel its answers come as one array (`_pack`)."""
    dt = tol_pos.dtype
    size = math.prod(batch)
    if count is None:
        flat = _flat_rows(chain, target, q0, weights, dtype=dt, batch=batch, tail=tail, rows=size)
        flat_t, flat_q, flat_w = flat
    else:  # flattened and padded by `_flatten`
        flat_t, flat_q, flat_w = target, q0, weights
    keys = target_words(key, jnp.arange(size))  # a target's seeds: its index and the key
    q, pos, rot, its = solve_batch(
        opts, chain, Goal(flat_t, flat_w), flat_q, keys, tol_pos, tol_rot, max_iters, step,
        chunk_size, active, count,
    )  # fmt: skip
    success = within(chain, pos, rot, tol_pos, tol_rot)
    if opts.limits:
        lim = chain.limits.astype(dt)
        success = success & jnp.all((q >= lim[:, 0]) & (q <= lim[:, 1]), -1)
    finite = jnp.all(jnp.isfinite(flat_t), tuple(range(1, flat_t.ndim)))
    if flat_w is not None:
        finite = finite & jnp.all(jnp.isfinite(flat_w), -1)
    code = ik_status(opts, chain, flat_t, q, success, tol_pos, finite, flat_w)
    if count is not None and _packs(opts):
        return _pack(q, pos, rot, its, code, success)
    return IKResult(
        q=q.reshape(batch + (chain.dof,)),
        success=success.reshape(batch),
        pos_error=pos.reshape(batch + chain.ee_shape),
        rot_error=rot.reshape(batch + chain.ee_shape),
        iterations=its.reshape(batch),
        status=code.reshape(batch),
    )


#: whether a padded solve on the fused kernel is one program a batch size (`_whole`);
#: None: on a GPU (where its launches pace a short solve), not elsewhere (a CPU's
#: interpreted kernel compiles slowly: the tests ask for it where they check it)
ONE_PROGRAM: bool | None = None


def _one_program() -> bool:
    return ONE_PROGRAM if ONE_PROGRAM is not None else jax.default_backend() == "gpu"


def _whole(opts, chain, target, q0, weights, key, tol_pos, tol_rot, max_iters, step, active,
           count, *, dtype, batch, tail, rows, check, layout):  # fmt: skip
    """One program of a batch size: `_flat_and_stats`, the padded solve of `rows` rows
    (`_padded_solve`: exported once for every size, so its kernel is lowered once), and
    `_first_rows`; (IKResult, the checks' numbers)."""
    flat, stats = _flat_and_stats(
        chain, target, q0, weights, dtype=dtype, batch=batch, tail=tail, rows=rows, check=check
    )
    solve_args = (chain, *flat, key, tol_pos, tol_rot, max_iters, step, active, count)
    leaves, tree = jax.tree_util.tree_flatten(solve_args)
    avals = tuple((x.shape, x.dtype) for x in leaves)
    packed = _padded_solve(opts, rows, tail, tree, avals).call(*solve_args)
    return _first_rows(packed, size=math.prod(batch), batch=batch, layout=layout), stats


@functools.cache
def _padded_solve(opts, rows, tail, tree, avals):
    """`_run` of a padded batch of `rows` rows (the arguments' pytree `tree` and their
    (shape, dtype) `avals`), as a `jax.export.Exported`: lowered once, then called inside
    the program of every batch size that pads to `rows` (a Pallas kernel is otherwise
    lowered again inside every program that calls it, ~0.7 s on a GPU's host)."""
    run = functools.partial(_run, opts, chunk_size=None, batch=(rows,), tail=tail)
    args = jax.tree_util.tree_unflatten(tree, [jax.ShapeDtypeStruct(*a) for a in avals])
    triton = jax.export.DisabledSafetyCheck.custom_call("__gpu$xla.gpu.triton")
    return jax.export.export(jax.jit(run), disabled_checks=[triton])(*args)


def _flat_rows(chain, target, q0, weights, *, dtype, batch, tail, rows):
    """(target (rows, ...), q0 (rows, n), weights (rows, w) or None) in `dtype`: the
    targets' `batch` flattened, q0 (default `default_q0`) and weights broadcast against
    it, padded to `rows` by repeating the last target (never solved: see `_run`)."""
    if q0 is None:
        q0 = default_q0(chain)
    size = math.prod(batch)
    one = target.shape[target.ndim - tail :]
    flat_t = jnp.broadcast_to(target, batch + one).astype(dtype).reshape((size,) + one)
    flat_q = jnp.broadcast_to(q0, batch + (chain.dof,)).astype(dtype)
    flat_q = flat_q.reshape((size, chain.dof))
    flat_w = None
    if weights is not None:
        tail_w = weights.shape[weights.ndim - 1 - len(chain.ee_shape) :]
        flat_w = jnp.broadcast_to(weights, batch + tail_w).astype(dtype)
        flat_w = flat_w.reshape((size, math.prod(tail_w)))

    return _pad(flat_t, rows), _pad(flat_q, rows), _pad(flat_w, rows)


def _pad(x, rows):
    """(size, ...) -> (rows, ...), the last row repeated (x None: None)."""
    if x is None or rows == x.shape[0]:
        return x
    return jnp.concatenate([x, jnp.repeat(x[-1:], rows - x.shape[0], 0)])


def _flatten(chain, target, q0, weights, *, options=(), out=None, **static):
    """`_flat_rows` as a program of its own, for a padded solve, and the `checks.stats`
    of the same arguments for `static["check"]` (a `checks.Pending.spec`; None: none),
    one program fewer to launch; compiled with XLA's `options` and the shardings `out`
    of its (rows, stats) (`_jitted`; `checks.Pending.out_shardings`)."""
    return _jitted(_flat_and_stats, options, out)(chain, target, q0, weights, **static)


def _flat_and_stats(chain, target, q0, weights, *, dtype, batch, tail, rows, check):
    size = math.prod(batch)
    flat = _flat_rows(chain, target, q0, weights, dtype=dtype, batch=batch, tail=tail, rows=size)
    # the checks' numbers of the flat rows, before the padding: a target's poses are then
    # q0's rows (one reduction for both), and their dtype the solve's (no less precise)
    found = None if check is None else checks.stats(chain, flat[0], flat[1], check)
    return tuple(_pad(x, rows) for x in flat), found


def _unpad(result, *, size, batch, layout=None, options=()):
    """The first `size` rows of a padded solve's `IKResult` (or of its `_pack`, whose
    `layout` is (n, ee_shape)), in the batch's shape."""
    return _jitted(_first_rows, options)(result, size=size, batch=batch, layout=layout)


def _first_rows(result, *, size, batch, layout):
    if layout is not None:
        result = _unpack(result, *layout)
    return jax.tree_util.tree_map(lambda x: x[:size].reshape(batch + x.shape[1:]), result)


def _packs(opts) -> bool:
    """Whether a padded solve with `opts` returns its answers as one array (`_pack`): on
    the fused GPU kernel, whose top-level call is paced by its programs' launches. The
    slicing program then reads one array, and XLA makes 4 kernels of it instead of 6."""
    return opts.settings.kernel == "fused"


def _pack(q, pos, rot, its, code, success):
    """Flat answers (B, ...) as one (B, n + 2 k + 3) array of q's dtype: q, pos_error and
    rot_error (k each: the end effectors), iterations, status, success; exact (iteration
    counts up to 2^24 in float32, as the fused kernel's own float tile holds them)."""
    size, dt = q.shape[0], q.dtype
    cols = [x.reshape(size, -1).astype(dt) for x in (q, pos, rot, its, code, success)]
    return jnp.concatenate(cols, 1)


def _unpack(packed, n, ee_shape):
    """`_pack`'s array as the `IKResult` of flat rows."""
    size, k = packed.shape[0], math.prod(ee_shape)
    col = lambda i, m=1: packed[:, i : i + m]  # noqa: E731
    return IKResult(
        q=col(0, n),
        success=col(n + 2 * k + 2)[:, 0] > 0,
        pos_error=col(n, k).reshape((size,) + ee_shape),
        rot_error=col(n + k, k).reshape((size,) + ee_shape),
        iterations=col(n + 2 * k)[:, 0].astype(jnp.int32),
        status=col(n + 2 * k + 1)[:, 0].astype(jnp.int8),
    )


def _program(options):
    """`_run` jitted with XLA's compile `options` ((name, value) pairs, from
    `jaxkin._ik.plan.compile_options`; JAX takes them only on a top-level jit)."""
    return _jitted(_run, options)


#: the static arguments of `jk.ik`'s programs
_STATIC = {
    _run: ("opts", "chunk_size", "batch", "tail"),
    _flat_and_stats: ("dtype", "batch", "tail", "rows", "check"),
    _first_rows: ("size", "batch", "layout"),
    _whole: ("opts", "dtype", "batch", "tail", "rows", "check", "layout"),
}


@functools.cache
def _jitted(f, options, out=None):
    """`f` jitted with its `_STATIC` arguments, XLA's compile `options` and the
    `out_shardings` `out` (None: JAX's choice)."""
    shardings = {} if out is None else {"out_shardings": out}
    return jax.jit(f, static_argnames=_STATIC[f], compiler_options=dict(options) or None,
                   **shardings)  # fmt: skip


def _result_type(*arrays):
    """`jnp.result_type` of `arrays`, worked out once per dtypes (and x64 setting) where
    none is weakly typed (~10 us a call of JAX's type lattice otherwise)."""
    if any(getattr(a, "weak_type", False) for a in arrays):  # a JAX array's or tracer's
        return jnp.result_type(*arrays)
    return _promoted(tuple(a.dtype for a in arrays), jax.config.jax_enable_x64)


@functools.lru_cache(maxsize=64)
def _promoted(dtypes, x64):
    # arrays, not dtypes: a float64 dtype asked of JAX without x64 warns, an array does not
    return jnp.result_type(*(np.empty((), d) for d in dtypes))


def _broadcast(a, b, name="q0"):
    try:
        return jnp.broadcast_shapes(a, b)
    except ValueError:
        raise JaxkinError(
            f"{name}: batch shape {b} does not broadcast against the target's batch shape {a}"
        ) from None


def _parse_weights(weights, batch, tail):
    """weights as a float array (..., *tail) with non-negative entries (checked where
    concrete), or None."""
    if weights is None:
        return None
    weights = v.as_float(weights, "weights")
    if weights.ndim < len(tail) or tuple(weights.shape[weights.ndim - len(tail) :]) != tail:
        raise JaxkinError(
            f"weights: expected shape (..., {', '.join(map(str, tail))}) (one weight per "
            f"residual row of a target), got shape {tuple(weights.shape)}"
        )
    if not v.is_tracer(weights):
        w = np.asarray(weights)
        if np.any(w < 0):
            raise JaxkinError(f"weights: expected non-negative weights, got min {w.min()}")
    return weights


def _parse_active(active, n):
    """active as an (n,) bool array, or None."""
    if active is None:
        return None
    dtype = getattr(active, "dtype", None)
    if dtype is None:
        active = np.asarray(active)
        dtype = active.dtype
    if np.dtype(dtype) != np.bool_ or tuple(np.shape(active)) != (n,):
        raise JaxkinError(
            f"active: expected ({n},) bools (one per joint: False keeps it at q0), got "
            f"{v.describe(active)}"
        )
    return jnp.asarray(active)
