"""Motions through waypoints, sampled at a control rate.

Sample layout (both functions): S segments of M = round(segment_duration * rate_hz)
sample intervals each, T = S M + 1 samples at t_i = i / rate_hz, so the last waypoint
is the last sample and waypoint k is sample k M (counting the start as waypoint 0 when
there is one). A segment therefore lasts exactly M / rate_hz seconds (2 s at 100 Hz:
200 intervals). The sample at a waypoint belongs to the segment that starts there
(its one-sided derivatives); the final sample ends the last segment.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from .. import _validate as v
from .._errors import JaxkinError
from .._kinematics import end_effector
from .._model.chain import check_chain
from . import _profiles as pr
from . import _workspace as ws
from ._lines import broadcast_batch, check_fits, raise_unreached
from ._trajectory import Trajectory


def _layout(segment_duration, rate_hz, segments: int, bytes_per_sample: int):
    """Host-side sample layout: (per-segment intervals M, segment index (T,), local time
    (T,) in seconds, sample time (T,)). Refused when T samples of `bytes_per_sample`
    (the outputs' bytes per sample, plus the layout's own 24) would not fit in memory."""
    duration = pr.check_positive(segment_duration, "segment_duration", "seconds per segment")
    rate = pr.check_positive(rate_hz, "rate_hz", "samples per second")
    m = round(duration * rate)
    if m < 1:
        raise JaxkinError(
            f"segment_duration: {duration} s at rate_hz={rate} is less than one sample "
            "interval; expected segment_duration * rate_hz >= 0.5"
        )
    check_fits(
        "rate_hz",
        segments * m + 1,
        bytes_per_sample + 24,
        f"segment_duration={duration} s at rate_hz={rate} over {segments} segment(s)",
    )
    i = np.arange(segments * m + 1)
    k = np.minimum(i // m, segments - 1)
    return m, k, (i - k * m) / rate, i / rate


def _scaled(profile, blend, m, rate, local, dt):
    """s, sdot, sddot (T,) of every sample, each segment lasting m / rate seconds.

    `profile` is an index into `PROFILES` (an array: one compile serves them all).
    """
    return pr._scaling(profile, jnp.asarray(local, dt), m / rate, blend)


@partial(jax.jit, static_argnames=("m", "rate"))
def _joint_motion(anchors, seg, local, t, profile, blend, *, m, rate):
    """One motion: anchors (S+1, n). Returns t, q, qd, qdd."""
    dt = anchors.dtype
    s, sd, sdd = _scaled(profile, blend, m, rate, local, dt)
    a, b = anchors[seg], anchors[seg + 1]
    q = (1.0 - s)[:, None] * a + s[:, None] * b
    return t.astype(dt), q, sd[:, None] * (b - a), sdd[:, None] * (b - a)


def _check_profile_args(profile, blend):
    """(profile index, blend) as arrays, so that profiles share one compiled function."""
    index = pr.PROFILES.index(pr.check_profile(profile, "profile"))
    return jnp.int32(index), jnp.asarray(pr.check_blend(blend))


def through_waypoints(
    waypoints, *, segment_duration=2.0, rate_hz=100.0, start=None, profile="linear", blend=0.25
):
    """A joint motion from `start` through every waypoint in turn, sampled at `rate_hz`.

    Each segment is a straight joint-space line traversed with the time scaling
    `profile` (see `time_scaling`). With `start`, the first segment runs from `start` to
    waypoint 0 and there are S = W segments; without it the motion starts at waypoint 0
    and S = W - 1. Each segment has M = round(segment_duration * rate_hz) sample
    intervals and lasts M / rate_hz seconds; the trajectory has T = S M + 1 samples at
    t = i / rate_hz, the final sample at the last waypoint included (2 s at 100 Hz from
    a start through 3 waypoints: 601 samples over 6 s). Waypoint k is sample k M exactly
    without a start and sample (k + 1) M with one, with q equal to it bit for bit.

    `qd` and `qdd` are the exact derivatives of the time-scaled segments. At a waypoint
    shared by two segments they are those of the segment that starts there (for
    ``"linear"`` the velocity jumps there; `check_limits` counts such jumps).

    **Arguments:**

    - `waypoints`: (..., W, n) joint configurations (rad or m).
    - `segment_duration`: seconds per segment (a positive number, static).
    - `rate_hz`: samples per second (a positive number, static). A layout whose output
      would not fit in this machine's memory is refused (`JaxkinError` naming `rate_hz`).
    - `start`: (..., n) the arm's current configuration, or None.
    - `profile`: ``"linear"``, ``"trapezoid"``, ``"cubic"``, ``"quintic"``,
      ``"min_jerk"`` or ``"step"``.
    - `blend`: the trapezoid's acceleration fraction, in (0, 0.5].

    **Returns:** a `Trajectory` with `t (..., T)` in seconds, `q`, `qd`, `qdd`
    (..., T, n) and the static `rate_hz` (Hz); batch axes are those of `waypoints` and
    `start` broadcast together.
    """
    profile, blend = _check_profile_args(profile, blend)
    w = v.as_float(waypoints, "waypoints")
    if w.ndim < 2:
        raise JaxkinError(f"waypoints: expected shape (..., W, n), got shape {tuple(w.shape)}")
    n = w.shape[-1]
    if n == 0:
        raise JaxkinError(f"waypoints: expected at least one joint, got shape {tuple(w.shape)}")
    v.check_finite(w, "waypoints")
    batch = w.shape[:-2]
    if start is not None:
        start = v.as_float(start, "start")
        if start.ndim == 0 or start.shape[-1] != n:
            raise JaxkinError(
                f"start: expected shape (..., {n}) like the waypoints' joints, got shape "
                f"{tuple(start.shape)}"
            )
        v.check_finite(start, "start")
        batch = broadcast_batch("start", batch, start.shape[:-1])
    segments = w.shape[-2] - (start is None)
    if segments < 1:
        raise JaxkinError(
            f"waypoints: expected at least {2 - (start is not None)} waypoint(s)"
            f"{'' if start is not None else ' without a start'}, got shape {tuple(w.shape)}"
        )
    itemsize = jnp.dtype(jnp.result_type(w, *([] if start is None else [start]))).itemsize
    size = int(np.prod(batch, dtype=np.int64))
    m, seg, local, t = _layout(segment_duration, rate_hz, segments, size * (3 * n + 1) * itemsize)
    rate = float(rate_hz)
    if start is not None:
        dt = jnp.result_type(w, start)
        start = jnp.broadcast_to(start, batch + (n,)).astype(dt)
        w = jnp.broadcast_to(w, batch + w.shape[-2:]).astype(dt)
        anchors = jnp.concatenate([start[..., None, :], w], -2)
    else:
        anchors = w
    flat = anchors.reshape((-1,) + anchors.shape[-2:])
    motion = partial(_joint_motion, m=m, rate=rate)
    out = jax.vmap(motion, (0, None, None, None, None, None))(flat, seg, local, t, profile, blend)
    tt, q, qd, qdd = (x.reshape(batch + x.shape[1:]) for x in out)
    return Trajectory(t=tt, q=q, qd=qd, qdd=qdd, rate_hz=rate)


@partial(jax.jit, static_argnames=("kind", "m", "rate", "opts"))
def _workspace_motion(chain, q_start, points, key, seg, local, t, profile, blend, *, kind, m,
                      rate, opts):  # fmt: skip
    """Flat batch: q_start (B, n), points (B, W, ...). Returns (t, q, qd, qdd, IKResult)."""
    dt = points.dtype

    def one(q0, pts):
        a = chain.goal(kind, end_effector(chain, q0)).astype(dt)
        anchors = jnp.concatenate([a[None], pts], 0)
        s, sd, sdd = _scaled(profile, blend, m, rate, local, dt)
        seg_a, seg_b = anchors[seg], anchors[seg + 1]
        targets = jax.vmap(lambda x, y, si: chain.interpolate(kind, x, y, si))(seg_a, seg_b, s)
        res = ws.solve_along(chain, kind, targets, q0, key, opts)
        dx = jax.vmap(lambda x, y: chain.path_tangent(kind, x, y))(seg_a, seg_b)
        qd, qdd = jax.vmap(lambda q, xd, xdd: ws.joint_rates(chain, kind, q, xd, xdd))(
            res.q, dx * sd[:, None], dx * sdd[:, None]
        )
        return t.astype(dt), res.q, qd, qdd, res, targets

    if q_start.shape[0] == 1:  # the common single motion compiles faster without `vmap`
        return jax.tree_util.tree_map(lambda x: x[None], one(q_start[0], points[0]))
    return jax.vmap(one)(q_start, points)


def through_workspace_points(
    chain,
    points,
    q_start,
    *,
    segment_duration=2.0,
    rate_hz=100.0,
    profile="linear",
    blend=0.25,
    full_output=False,
    **ik_opts,
):
    """A motion from the end-effector pose at `q_start` through workspace points, by IK.

    Each segment is a straight workspace line (as in `linear_workspace`) from the pose
    before to the next point, traversed with the time scaling `profile`; there are
    S = W segments, the first from the pose at `q_start`. The sample layout is that of
    `through_waypoints` with a start: T = S M + 1 samples, M = round(segment_duration *
    rate_hz), point k at sample (k + 1) M. Every sample is solved by `jk.ik`,
    warm-started from the sample before.

    `qd` = J^+ xd is the joint velocity that moves the end effector at the path's
    workspace velocity xd (J the end-effector Jacobian rows the points constrain, J^+ its
    pseudo-inverse: the min-norm solution for a redundant chain), and `qdd` its exact
    time derivative. They agree with finite differences of `q` to the IK tolerance plus
    O(1 / rate_hz^2); at a singularity they grow without bound (see `check_limits`).

    Unreachable samples are not hidden: called eagerly, a failed sample raises
    `JaxkinError` naming it; under `jit` or `vmap` pass ``full_output=True`` and read the
    per-sample `IKResult`'s `success`.

    **Arguments:**

    - `chain`: a chain from `jk.planar` or `jk.load`.
    - `points`: (..., W, d): planar d = 2 positions or 3 poses [x, y, theta]; spatial
      d = 3 positions, or (..., W, 4, 4) poses.
    - `q_start`: (..., n) the arm's current configuration.
    - `segment_duration`, `rate_hz`, `profile`, `blend`: as in `through_waypoints`.
    - `full_output`: also return the per-sample `IKResult` (shape (..., T)); never raise.
    - `**ik_opts`: passed to `jk.ik` (see `linear_workspace`).

    **Returns:** a `Trajectory` (`t (..., T)`, `q`, `qd`, `qdd` (..., T, n), the static
    `rate_hz`); with
    ``full_output=True``, ``(Trajectory, IKResult)``.
    """
    check_chain(chain)
    profile, blend = _check_profile_args(profile, blend)
    q_start = v.joint_config(chain, q_start, "q_start")
    pts = v.as_float(points, "points")
    kind, tail = chain.target_kind(pts, "points")
    if pts.ndim < tail + 1 or pts.shape[pts.ndim - tail - 1] < 1:
        raise JaxkinError(
            f"points: expected shape (..., W, {' x '.join(map(str, pts.shape[pts.ndim - tail :]))})"
            f" with W >= 1, got shape {tuple(pts.shape)}"
        )
    v.check_finite(q_start, "q_start")
    v.check_finite(pts, "points")
    opts, key = ws.parse_ik_options(ik_opts)
    one = pts.shape[pts.ndim - tail - 1 :]  # (W, ...)
    batch = broadcast_batch("q_start", pts.shape[: pts.ndim - tail - 1], q_start.shape[:-1])
    size = int(np.prod(batch, dtype=np.int64))
    dt = jnp.result_type(q_start, pts, chain.limits)
    flat_q = jnp.broadcast_to(q_start, batch + (chain.dof,)).reshape(size, chain.dof).astype(dt)
    flat_p = jnp.broadcast_to(pts, batch + one).reshape((size,) + one).astype(dt)
    m, seg, local, t = _layout(
        segment_duration, rate_hz, one[0], size * (3 * chain.dof + 1) * jnp.dtype(dt).itemsize
    )
    tt, q, qd, qdd, res, targets = _workspace_motion(
        chain, flat_q, flat_p, key, seg, local, t, profile, blend, kind=kind, m=m,
        rate=float(rate_hz), opts=opts,
    )  # fmt: skip
    if not full_output:
        raise_unreached(
            res,
            lambda b, i: targets[b, i],
            "points",
            lambda i: f"sample {i} (t = {t[i]:.4g} s, on the way to points[{seg[i]}])",
        )
    reshape = partial(jax.tree_util.tree_map, lambda x: x.reshape(batch + x.shape[1:]))
    traj = Trajectory(*reshape((tt, q, qd, qdd)), rate_hz=float(rate_hz))
    return (traj, reshape(res)) if full_output else traj
