"""`jk.sim.replay`: run a trajectory (or a batch of them) on the simulated arm, on MJX."""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from .. import _validate as v
from .._errors import JaxkinError
from .._model.chain import check_chain
from ..traj._log import Replay
from ..traj._trajectory import Trajectory
from . import _controllers as ctl
from . import _step
from ._model import arm_model, import_mjx

#: seconds, the longest physics step that the default number of substeps allows
MAX_PHYSICS_DT = 0.002

#: how many times the replay kernel was traced (a test reads it to see the cache work)


def default_substeps(tick_s: float) -> int:
    """Physics substeps per control tick so that a step is at most `MAX_PHYSICS_DT`."""
    return max(1, math.ceil(tick_s / MAX_PHYSICS_DT - 1e-9))


def replay(
    chain,
    trajectory,
    *,
    controller="position",
    gravity=True,
    torque_limit=None,
    substeps=None,
    tau=None,
) -> Replay:
    """Replay a joint trajectory on the simulated arm (MuJoCo MJX), under jit.

    The arm starts at rest at the trajectory's first sample ``q[0]`` (so a profile
    whose velocity jumps at the start, like ``"linear"``, shows the jolt). At every
    tick k (the trajectory's rate) the command of row k is held for `substeps` physics
    steps: the position servo recomputes its torque at every step (a servo's fast
    inner loop), the other controllers compute one torque from the state measured at
    the tick and hold it; torques are clipped at the limits before they are applied.
    One `jax.lax.scan` runs the ticks (the substeps inside); a batch runs under
    `jax.vmap`. The compiled kernel is cached by the model, the controller, the
    substeps and the shapes: a second call with a new trajectory or torque limits does
    not recompile, but new geometry does (link lengths, for one: MJX keeps some of a
    model's geometry, such as the geoms' bounding radii, as static data).

    **Arguments:**

    - `chain`: a `PlanarChain` (simulated as built by `jaxkin._model.mjcf.planar_mjcf`:
      uniform rods of `link_masses`, point masses `joint_masses` and `ee_mass`, joint
      damping 0.1 N m s/rad, armature 1e-3 kg m^2, an arm in the x-y plane) or a chain
      from `jk.load` (the file's own model, its actuators replaced by torque motors).
    - `trajectory`: a `jk.traj.Trajectory` with (T, n) fields, or a batch of them of
      equal length and rate stacked on leading axes ((..., T, n); ``t`` (..., T) or
      (T,)). T >= 2 samples, evenly spaced in ``t``. The control rate is the
      trajectory's static ``rate_hz`` (Hz; set by the `jk.traj` constructors), so the
      replay runs under an outer `jax.jit` or `jax.vmap`, where ``t`` is traced and
      taken as given; a concrete ``t`` must step by 1 / ``rate_hz``. A `Trajectory`
      built without ``rate_hz`` has its rate read from its spacing, so its ``t`` must be
      concrete.
    - `controller`: ``"position"`` (a PD servo, gains from the arm's inertia at the
      start), ``"computed_torque"`` (mass matrix and bias forces plus PD) or
      ``"torque"`` (open loop, the torques `tau` or the trajectory's inverse dynamics);
      see `jaxkin.sim._controllers` for the laws and the bandwidth (rate / 20 Hz).
    - `gravity`: True: the arm hangs in a vertical plane (planar: 9.81 m/s^2 along -y;
      loaded: the file's gravity); False: no gravity (a horizontal arm).
    - `torque_limit`: N m (N for P joints), a scalar or (n,), >= 0, inf for none;
      default None: unlimited.
    - `substeps`: physics steps per control tick; default the fewest that keep a step
      at most 2 ms (5 at 100 Hz).
    - `tau`: (..., T, n) torques for ``controller="torque"``, one row per tick (the
      batch axes as the trajectory's); default None: inverse dynamics of the
      trajectory's q, qd, qdd on the simulated model.

    **Returns:** a `Replay` (time-major; a batch stacks every field on the same leading
    axes): row k holds the command of tick k and the state measured just before the
    physics steps that command drives, and the clipped torque applied during them (for
    the servo, their mean over the tick's substeps).
    ``ee`` and ``ee_cmd`` are the end-effector positions from `chain`'s kinematics
    (planar (…, T, 2), spatial (…, T, 3)). Fields come back in the trajectory's dtype.
    """
    _check_simulated_chain(chain)
    traj = _check_trajectory(chain, trajectory)
    t, q_cmd, qd_cmd, qdd_cmd, tick_s = traj
    n = chain.dof
    if controller not in ctl.CONTROLLERS:
        raise JaxkinError(
            f"controller: expected one of {list(ctl.CONTROLLERS)}, got {v.describe(controller)}"
        )
    if not isinstance(gravity, bool | np.bool_):
        raise JaxkinError(f"gravity: expected True or False, got {v.describe(gravity)}")
    limit = _check_limit(torque_limit, n)
    if substeps is None:
        substeps = default_substeps(tick_s)
    elif isinstance(substeps, bool) or not isinstance(substeps, int | np.integer) or substeps < 1:
        raise JaxkinError(f"substeps: expected a positive int, got {v.describe(substeps)}")
    tau_in = _check_tau(tau, controller, q_cmd.shape)

    mx, d0, qadr, dadr = _simulator(chain, bool(gravity), tick_s / int(substeps))
    spread = _spread(q_cmd)
    if spread is not None:
        # `mjx.put_model` commits the model to one device, and jax does not mix arrays
        # committed to different devices in one computation: copy it to every device
        mx, d0 = _put((mx, d0), spread, ())
    dt = np.dtype(d0.qpos.dtype)
    servo = controller == "position"
    closed = controller == "computed_torque"
    if tau_in is not None:
        tau_in = tau_in.astype(q_cmd.dtype)
    elif controller == "torque":  # open loop: the commanded motion's inverse dynamics
        tau_in = _inverse_dynamics(mx, d0, q_cmd, qd_cmd, qdd_cmd, qadr=qadr, dadr=dadr)
    else:
        tau_in = jnp.zeros_like(q_cmd)
    rep = _kernel(
        mx,
        d0,
        chain,
        t,
        q_cmd,
        qd_cmd,
        qdd_cmd,
        tau_in,
        limit.astype(dt),
        np.asarray(ctl.bandwidth(1.0 / tick_s), dt),
        np.array((servo, closed)),
        substeps=int(substeps),
        qadr=qadr,
        dadr=dadr,
    )
    if spread is None:
        return rep
    # the fields that are broadcasts (t, tau_limit) come out of the kernel replicated; a
    # batch comes back in one layout, split along its leading axis like the trajectories
    return _put(rep, spread, spread.spec[:1])


def _spread(x):
    """`x`'s `NamedSharding` when it is laid across several devices (`jk.shard_batch`),
    else None."""
    sharding = getattr(x, "sharding", None)
    if isinstance(sharding, jax.sharding.NamedSharding) and len(sharding.device_set) > 1:
        return sharding
    return None


def _put(tree, sharding, spec):
    """`tree`'s arrays laid out on `sharding`'s mesh by `spec`."""
    target = jax.sharding.NamedSharding(sharding.mesh, jax.sharding.PartitionSpec(*spec))
    return jax.tree.map(
        lambda a: jax.device_put(a, target) if isinstance(a, jax.Array) else a, tree
    )


#: the latest simulators built, by chain values and options (a model takes ~10 ms to build)
_SIMULATORS: dict = {}


def _simulator(chain, gravity: bool, timestep: float):
    """(mjx model, initial data, qpos and qvel indices) of the chain's arm, cached.

    Its motors are unlimited: the kernel clips the torques itself, so that a change of
    limits (which MJX keeps as static flags) does not recompile.
    """
    leaves = jax.tree_util.tree_leaves(chain)
    key = (
        jax.tree_util.tree_structure(chain),
        tuple((np.asarray(x).dtype.str, np.asarray(x).tobytes()) for x in leaves),
        gravity,
        timestep,
        jax.config.jax_enable_x64,
        jax.default_backend(),
    )
    hit = _SIMULATORS.get(key)
    if hit is None:
        model, qadr, dadr = arm_model(chain, gravity=gravity, timestep=timestep)
        mjx = import_mjx()
        try:
            mx = mjx.put_model(model)
        except NotImplementedError as exc:
            raise JaxkinError(f"chain: MJX cannot simulate this chain's model: {exc}") from None
        hit = (mx, mjx.make_data(mx), qadr, dadr)
        if len(_SIMULATORS) >= 16:
            _SIMULATORS.pop(next(iter(_SIMULATORS)))
        _SIMULATORS[key] = hit
    return hit


# All three controllers share one compiled kernel, chosen by traced flags: an MJX step
# takes seconds to compile on a CPU, and a session that compares controllers should pay
# for it once. (One kernel per controller, static flags and no branch per tick, was 1-2 %
# faster on an H100 and compiled 12 s longer per controller on a CPU; bench/README.md,
# "On a GPU", run 3.) The open loop's inverse dynamics is a program of its own
# (`_inverse_dynamics`), run first: inside the kernel it took 9 s more to compile.


def _kernel_fn(
    mx, d0, chain, t, q_cmd, qd_cmd, qdd_cmd, tau_in, limit, omega, flags, *, substeps, qadr, dadr
):
    """The `Replay` of a batch (..., T, n) of commands (see `replay`)."""
    lead, (steps, n) = q_cmd.shape[:-2], q_cmd.shape[-2:]
    dt, out = d0.qpos.dtype, q_cmd.dtype

    def flat(a):
        return jnp.reshape(a, (-1, steps, n)).astype(dt)

    def one(start, q_cmd, qd_cmd, qdd_cmd, tau_in):
        return _replay_one(
            mx, start, q_cmd, qd_cmd, qdd_cmd, tau_in, limit, omega, flags,
            substeps=substeps, qadr=qadr, dadr=dadr,
        )  # fmt: skip

    cmd = flat(q_cmd)
    # the arm rests at the first sample before the motion starts, as a real one does; each
    # trajectory's own copy of every field (vmap's outputs), so that the scan's carry is
    # batched from its first tick: JAX then batches the loop's body once, not twice (2 s
    # of tracing for arm5)
    starts = jax.vmap(lambda q: _at(d0, q, jnp.zeros_like(q), _index(qadr), _index(dadr)))(
        cmd[:, 0]
    )
    logs = jax.vmap(one)(starts, cmd, flat(qd_cmd), flat(qdd_cmd), flat(tau_in))
    q, qd, tau = (jnp.reshape(x, lead + (steps, n)).astype(out) for x in logs)
    return Replay(
        t=jnp.broadcast_to(t, lead + (steps,)).astype(out),
        q_cmd=q_cmd,
        q=q,
        qd=qd,
        tau=tau,
        ee=_ee(chain, q).astype(out),
        ee_cmd=_ee(chain, q_cmd).astype(out),
        tau_limit=jnp.broadcast_to(limit.astype(out), lead + (n,)),
    )


_kernel = jax.jit(_kernel_fn, static_argnames=("substeps", "qadr", "dadr"))


def _replay_one(mx, start, q_cmd, qd_cmd, qdd_cmd, tau_in, limit, omega, flags, *, substeps,
                qadr, dadr):  # fmt: skip
    """One trajectory from the data `start` (at rest at ``q_cmd[0]``): (q, qd, tau), each
    (T, n).

    `flags` = (servo, closed): servo: the PD servo runs at every physics step; closed: a
    torque from the model (mass matrix and bias at the measured state, with PD feedback)
    is held for the tick; neither: `tau_in`'s row is held for the tick.

    Every physics step is `_step.finish` after `_step.stages`: the closed loop's mass
    matrix and bias at a tick's first step, and the servo's gains at the very first, are
    the step's own (one copy of MuJoCo's stages in the loop, not two).
    """
    servo, closed = flags[0], flags[1]
    # static slices where the indices are a contiguous run (the usual case): they fuse
    # with their neighbours, where a gather or scatter is a kernel of its own on a GPU
    qadr, dadr, act = _index(qadr), _index(dadr), _index(range(len(dadr)))
    zero = jnp.zeros_like(q_cmd[0])

    def tick(carry, cmd):
        d, kp, kd = carry
        qc, qdc, qddc, fed, first_tick = cmd

        def substep(i, inner):  # the servo's own loop runs at the physics rate
            d, held, total, kp, kd = inner
            dd = _step.stages(mx, d)
            q, qd = dd.qpos[qadr], dd.qvel[dadr]
            mass, bias = _model_terms(mx, dd, dadr)
            at_tick = i == 0
            law = ctl.computed_torque(mass, bias, omega, q, qd, qc, qdc, qddc)
            held = jnp.where(at_tick & closed, jnp.clip(law, -limit, limit), held)
            new_kp, new_kd = ctl.pd_gains(jnp.diagonal(mass), omega)  # the start's, kept
            kp = jnp.where(at_tick & first_tick, new_kp, kp)
            kd = jnp.where(at_tick & first_tick, new_kd, kd)
            pd = ctl.position(kp, kd, q, qd, qc, qdc)
            u = jnp.where(servo, jnp.clip(pd, -limit, limit), held)
            d = _step.finish(mx, dd.replace(ctrl=dd.ctrl.at[act].set(u)))
            return d, held, total + u, kp, kd

        q, qd = d.qpos[qadr], d.qvel[dadr]
        init = (d, jnp.clip(fed, -limit, limit), jnp.zeros_like(q), kp, kd)
        d, held, total, kp, kd = jax.lax.fori_loop(0, substeps, substep, init)
        return (d, kp, kd), (q, qd, jnp.where(servo, total / substeps, held))

    first = jnp.arange(q_cmd.shape[0]) == 0
    _, log = jax.lax.scan(tick, (start, zero, zero), (q_cmd, qd_cmd, qdd_cmd, tau_in, first))
    return log


@partial(jax.jit, static_argnames=("qadr", "dadr"))
def _inverse_dynamics(mx, d0, q_cmd, qd_cmd, qdd_cmd, *, qadr, dadr):
    """(..., T, n) torques ``M qdd_cmd + c - f_passive`` at the commanded states of
    (..., T, n) commands, in the model's dtype; the model's other joints (a gripper's, say)
    at rest where they start. A trajectory's ticks run in turn (`lax.map`), the
    trajectories side by side (`vmap`): a vmap over the ticks too made XLA's compile of
    MJX's stages three times as long on a CPU."""
    steps, n = q_cmd.shape[-2:]
    qadr, dadr = _index(qadr), _index(dadr)

    def one(cmd):
        qc, qdc, qddc = cmd
        mass, bias = _model_terms(mx, _step.stages(mx, _at(d0, qc, qdc, qadr, dadr)), dadr)
        return ctl.computed_torque(mass, bias, 0.0, qc, qdc, qc, qdc, qddc)

    dt = d0.qpos.dtype
    rows = tuple(jnp.reshape(a, (-1, steps, n)).astype(dt) for a in (q_cmd, qd_cmd, qdd_cmd))
    torques = jax.vmap(lambda *motion: jax.lax.map(one, motion))(*rows)
    return jnp.reshape(torques, q_cmd.shape)


def _at(d, q, qd, qadr, dadr):
    """`d` with the chain's joints at positions `q` and velocities `qd`."""
    return d.replace(qpos=d.qpos.at[qadr].set(q), qvel=d.qvel.at[dadr].set(qd))


def _model_terms(mx, dd, dadr):
    """(mass matrix (n, n), bias forces less passive ones (n,)) of the chain's joints,
    from `_step.stages`' data."""
    block = (dadr, dadr) if isinstance(dadr, slice) else np.ix_(dadr, dadr)
    return import_mjx().full_m(mx, dd)[block], (dd.qfrc_bias - dd.qfrc_passive)[dadr]


def _index(idx):
    """`idx` (static ints) as a slice when it is a contiguous increasing run, else an array."""
    idx = np.asarray(idx, dtype=int)
    if len(idx) and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return idx


def _ee(chain, q):
    """(..., d) end-effector positions from the chain's own kinematics."""
    return chain.position(chain._end_effector(q))


# -- host-side checks ------------------------------------------------------------------------


def _check_simulated_chain(chain):
    check_chain(chain)
    leaves = jax.tree_util.tree_leaves(chain)
    if any(map(v.is_tracer, leaves)):
        raise JaxkinError("chain: replay builds a MuJoCo model from it, so it must be concrete")


def _check_trajectory(chain, trajectory):
    """(t (T,), q, qd, qdd (..., T, n), tick seconds), checked."""
    if not isinstance(trajectory, Trajectory):
        raise JaxkinError(
            f"trajectory: expected a jk.traj.Trajectory, got {type(trajectory).__name__}"
        )
    n = chain.dof
    q = v.as_float(trajectory.q, "trajectory")
    if q.ndim < 2 or q.shape[-1] != n:
        raise JaxkinError(
            f"trajectory: expected q of shape (..., T, {n}) for a chain of {n} joints, "
            f"got shape {tuple(q.shape)}"
        )
    if q.shape[-2] < 2:
        raise JaxkinError(f"trajectory: expected at least 2 samples, got {q.shape[-2]}")
    fields = {"q": q}
    for name in ("qd", "qdd"):
        arr = v.as_float(getattr(trajectory, name), f"trajectory.{name}").astype(q.dtype)
        if arr.shape != q.shape:
            raise JaxkinError(
                f"trajectory: expected {name} of the shape of q {tuple(q.shape)}, "
                f"got shape {tuple(arr.shape)}"
            )
        fields[name] = arr
    t = _check_times(trajectory, q.shape)
    for name, arr in (("t", t), *fields.items()):
        # a batch's arrays are checked where they live (a bool comes back, not the batch)
        if not v.is_tracer(arr) and not v.all_finite(arr):
            raise JaxkinError(f"trajectory: expected finite values, {name} has NaN or inf")
    first, tick = _control_tick(t, trajectory.rate_hz)
    return first.astype(q.dtype), fields["q"], fields["qd"], fields["qdd"], tick


def _check_times(trajectory, shape):
    """`trajectory.t` (..., T) as an array, for q of shape (..., T, n)."""
    t = v.as_float(trajectory.t, "trajectory.t")
    if t.shape[-1:] != shape[-2:-1]:
        raise JaxkinError(
            f"trajectory: expected t of shape (..., {shape[-2]}), got shape {tuple(t.shape)}"
        )
    if trajectory.rate_hz is None and v.is_tracer(t):
        raise JaxkinError(
            "trajectory: t must be concrete (replay reads the control rate from it) when the "
            "Trajectory has no rate_hz; build it with jk.traj or pass rate_hz= to replay it "
            "under jit or vmap"
        )
    return t


def _control_tick(t, rate):
    """(the first row of `t` (T,), the tick in seconds).

    The tick is 1 / `rate` (Hz) when the trajectory carries its rate, else the mean step
    of a concrete `t`; a concrete `t` must step by it evenly in every row. A traced `t`
    (under jit or vmap, with a rate) cannot be checked on the host and is taken as given.
    """
    rows = jnp.reshape(t, (-1, t.shape[-1]))
    if v.is_tracer(t):
        return rows[0], 1.0 / rate
    first = np.asarray(rows[0], np.float64)
    tick = 1.0 / rate if rate is not None else float((first[-1] - first[0]) / (len(first) - 1))
    lo, hi, top = (float(x) for x in _step_range(rows))
    # float32 times carry rounding of a few ulps of the largest time
    slack = 1e-6 * tick + 8 * float(np.finfo(np.dtype(t.dtype)).eps) * top
    if not tick > 0 or max(hi - tick, tick - lo) > slack:
        spacing = "evenly spaced and increasing" if rate is None else f"in steps of 1 / {rate} Hz"
        raise JaxkinError(
            f"trajectory: expected t {spacing}, the same in every row of a batch; got steps "
            f"from {lo} to {hi} s"
        )
    return first, tick


@jax.jit
def _step_range(rows):
    """(least step, largest step, largest |t|) of (R, T) sample times, on their device."""
    steps = jnp.diff(rows, axis=-1)
    return steps.min(), steps.max(), jnp.abs(rows).max()


def _check_limit(torque_limit, n):
    """(n,) float64 limits, inf where unlimited."""
    if torque_limit is None:
        return np.full(n, np.inf)
    lim = np.asarray(v.as_float(torque_limit, "torque_limit"), np.float64)
    if lim.ndim > 1 or (lim.ndim == 1 and lim.shape != (n,)):
        raise JaxkinError(f"torque_limit: expected a scalar or shape ({n},), got shape {lim.shape}")
    if np.any(np.isnan(lim)) or np.any(lim < 0):
        raise JaxkinError(f"torque_limit: expected values >= 0 (inf: none), got {lim.tolist()}")
    return np.broadcast_to(lim, (n,)).copy()


def _check_tau(tau, controller, shape):
    if tau is None:
        return None
    if controller != "torque":
        raise JaxkinError(f"tau: only used with controller='torque', got controller={controller!r}")
    arr = v.as_float(tau, "tau")
    if arr.shape != shape:
        raise JaxkinError(f"tau: expected the shape of trajectory.q {shape}, got {arr.shape}")
    if not v.is_tracer(arr) and not np.all(np.isfinite(np.asarray(arr))):
        raise JaxkinError("tau: expected finite values")
    return arr
