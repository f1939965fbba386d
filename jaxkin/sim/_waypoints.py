"""Teach and repeat: joint waypoints and workspace points, replayed from where the arm is.

`repeat_waypoints` moves through joint waypoints (`jk.traj.through_waypoints`);
`play_through_workspace_waypoints` moves to the first point in joint space, then
draws straight workspace segments through the others
(`jk.traj.through_workspace_points`, IK at every sample). Both start from the
arm's current configuration `start` and replay the trajectory on the simulator
(`jk.sim.replay`) or, with ``use_simulator=False``, on a HEBI arm. Both take
W segments for W points, so point k is reached at sample (k + 1) M,
M = round(segment_duration * rate_hz) (200 for 2 s at 100 Hz), T = W M + 1.
"""

from __future__ import annotations

import inspect

import jax.numpy as jnp
import numpy as np

from .. import _validate as v
from .._errors import JaxkinError
from .._hw import hebi
from .._model.chain import check_chain

#: options of the HEBI player (use_simulator=False); see `jaxkin._hw.hebi`
_HARDWARE_OPTIONS = ("family", "names", "timeout", "max_start_error")
#: builder arguments these functions set themselves
_FIXED = ("segment_duration", "start", "q_start", "full_output")


def _keyword_only(fn) -> list[str]:
    params = inspect.signature(fn).parameters.values()
    return [p.name for p in params if p.kind is inspect.Parameter.KEYWORD_ONLY]


def _takes_var_keywords(fn) -> bool:
    params = inspect.signature(fn).parameters.values()
    return any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params)


def rest_configuration(chain):
    """The configuration an arm is assumed to rest in when `start` is not given.

    q = 0 for a `jk.planar` chain; MuJoCo's ``qpos0`` (``chain.refs``) for a
    `jk.load` chain; either clipped into the joint limits.

    **Returns:** (n,) array.
    """
    check_chain(chain)
    refs = getattr(chain, "refs", None)
    limits = jnp.asarray(chain.limits)
    q = jnp.zeros(chain.dof, limits.dtype) if refs is None else jnp.asarray(refs, limits.dtype)
    return jnp.clip(q, limits[..., 0], limits[..., 1])


def _points(x, name: str, sizes: tuple[int, ...], what: str):
    x = v.as_float(x, name)
    if x.ndim != 2 or x.shape[0] < 1 or x.shape[1] not in sizes:
        want = " or ".join(f"(W, {s})" for s in sizes)
        raise JaxkinError(f"{name}: expected shape {want} {what}, got shape {tuple(x.shape)}")
    v.check_finite(x, name)
    return x


def _start(chain, start):
    if start is None:
        return None
    start = v.joint_config(chain, start, "start")
    if start.ndim != 1:
        raise JaxkinError(
            f"start: expected shape ({chain.dof},), one configuration, got {tuple(start.shape)}"
        )
    v.check_finite(start, "start")
    return start


def _split(kw: dict, use_simulator, builder):
    """(builder options, player options) from the `**kw` of the public functions."""
    if not isinstance(use_simulator, bool | np.bool_):
        raise JaxkinError(f"use_simulator: expected True or False, got {v.describe(use_simulator)}")
    from ._replay import replay

    sim = _keyword_only(replay)
    player, other = (sim, _HARDWARE_OPTIONS) if use_simulator else (_HARDWARE_OPTIONS, sim)
    mine = [k for k in _keyword_only(builder) if k not in _FIXED]
    traj_kw, play_kw = {}, {}
    for k, value in kw.items():
        if k in _FIXED:
            raise JaxkinError(f"{k}: set by this function, not an option")
        if k in player:
            play_kw[k] = value
        elif k in other:
            raise JaxkinError(
                f"{k}: an option of the "
                + ("HEBI arm, used only with use_simulator=False" if use_simulator else
                   "simulator (jk.sim.replay), not of the HEBI arm (use_simulator=False), "
                   "whose modules run their own position control")
            )  # fmt: skip
        elif k in mine or _takes_var_keywords(builder):
            traj_kw[k] = value  # the builder checks its own options (jk.ik's, say)
        else:
            raise JaxkinError(
                f"{k}: not an option; expected one of {mine} (the trajectory) or {list(player)}"
                + (" (jk.sim.replay)" if use_simulator else " (the HEBI arm)")
            )
    return traj_kw, play_kw


def _run(chain, build, start, use_simulator: bool, play_kw: dict):
    """Build the trajectory from `start` (found if None) and replay it."""
    if use_simulator:
        from ._replay import replay

        if start is None:
            start = rest_configuration(chain)
        return replay(chain, build(start), **play_kw)
    hw = dict(play_kw)
    max_start_error = hw.pop("max_start_error", hebi.MAX_START_ERROR)
    group = hebi.connect(
        hw.get("family"),
        hw.get("names"),
        timeout=hw.get("timeout", hebi.LOOKUP_TIMEOUT),
        dof=chain.dof,
    )
    if start is None:
        start = hebi.current_position(group)
    return hebi.play(chain, build(start), group, max_start_error=max_start_error)


def repeat_waypoints(chain, waypoints, segment_duration=2.0, use_simulator=True, start=None, **kw):
    """Move an arm from `start` through joint waypoints, one segment each, and log it.

    The trajectory is `jk.traj.through_waypoints` from `start` through every
    waypoint (W segments of `segment_duration` seconds, sampled at `rate_hz`,
    default 100 Hz), replayed by `jk.sim.replay` or on a HEBI arm.

    **Arguments:**

    - `chain`: a chain from `jk.planar` or `jk.load`.
    - `waypoints`: (W, n) joint positions (rad or m), time-major (``.T`` of the
      course's n x W matrices; see `jk.io.load_waypoints`).
    - `segment_duration`: seconds per waypoint-to-waypoint motion.
    - `use_simulator`: True: the MuJoCo MJX arm; False: a HEBI arm through
      ``hebi-py`` (pass `family=` and `names=`, one module per joint; optional
      `timeout=` seconds for the lookup and `max_start_error=`).
    - `start`: (n,) the arm's current configuration. Default: on the simulator,
      the chain's rest configuration (`rest_configuration`: q = 0, or the
      loaded model's ``qpos0``, clipped into the limits); on hardware, the
      position the modules report.
    - `**kw`: the options of `jk.sim.replay` (`controller`, `gravity`,
      `torque_limit`, `substeps`) go to it (or, with ``use_simulator=False``,
      the HEBI options above); `rate_hz`, `profile` and `blend` go to
      `jk.traj.through_waypoints`.

    **Returns:**

    A `Replay` of the whole motion.
    """
    check_chain(chain)
    waypoints = _points(waypoints, "waypoints", (chain.dof,), "(one row per waypoint)")
    start = _start(chain, start)
    from ..traj import through_waypoints

    traj_kw, play_kw = _split(kw, use_simulator, through_waypoints)

    def build(q0):
        return through_waypoints(waypoints, segment_duration=segment_duration, start=q0, **traj_kw)

    return _run(chain, build, start, bool(use_simulator), play_kw)


def _concat(first, rest):
    """One trajectory: `first` up to its last sample, then `rest` (which starts there, at
    `first`'s rate)."""
    t = jnp.concatenate([first.t[:-1], rest.t + first.t[-1]])
    q, qd, qdd = (
        jnp.concatenate([getattr(first, f)[:-1], getattr(rest, f)]) for f in ("q", "qd", "qdd")
    )
    return type(first)(t=t, q=q, qd=qd, qdd=qdd, rate_hz=first.rate_hz)


def _approach_then_draw(chain, points, q0, segment_duration, traj_kw):
    """A joint-space move from q0 to IK(points[0]), then straight segments through the rest."""
    from .._ik.api import ik
    from ..traj import through_waypoints, through_workspace_points

    ik_names = _keyword_only(ik)
    res = ik(
        chain,
        points[0],
        q0,
        **{"restarts": 8, **{k: val for k, val in traj_kw.items() if k in ik_names}},
    )
    if not bool(res.success):
        raise JaxkinError(
            f"points: points[0] = {np.asarray(points[0]).tolist()} is not reached by jk.ik "
            f"from start (error {float(res.pos_error):.3g} m); expected a reachable point"
        )
    joint_kw = {k: val for k, val in traj_kw.items() if k in _keyword_only(through_waypoints)}
    first = through_waypoints(res.q[None], segment_duration=segment_duration, start=q0, **joint_kw)
    if points.shape[0] == 1:
        return first
    rest = through_workspace_points(
        chain, points[1:], res.q, segment_duration=segment_duration, **traj_kw
    )
    return _concat(first, rest)


def play_through_workspace_waypoints(
    chain, points, segment_duration=2.0, use_simulator=True, start=None, *, approach="joint", **kw
):
    """Draw straight workspace segments through points, from the arm's configuration, and log it.

    The arm first moves from `start` to the first point, then along straight
    end-effector segments (`jk.traj.through_workspace_points`, IK at every
    sample) through the other points, `segment_duration` seconds per segment
    (W segments in all, sampled at `rate_hz`, default 100 Hz: point k is
    reached at sample (k + 1) M, M = round(segment_duration * rate_hz)). The
    motion is replayed by `jk.sim.replay` or on a HEBI arm.

    **Arguments:**

    - `chain`: a chain from `jk.planar` or `jk.load`.
    - `points`: (W, 2) positions or (W, 3) poses ``[x, y, theta]`` for a planar
      chain; (W, 3) positions or (W, 4, 4) poses for a spatial one; meters, radians.
    - `segment_duration`, `use_simulator`, `start`: as in `repeat_waypoints`.
    - `approach`: how the arm gets from `start` to ``points[0]``: ``"joint"``
      (default: a joint-space move to the `jk.ik` solution nearest `start`; the
      rest configuration of a planar arm is stretched out, a singular pose that a
      straight workspace line cannot leave) or ``"workspace"`` (a straight
      workspace segment too: `through_workspace_points` from `start` for all W).
    - `**kw`: as in `repeat_waypoints`; `rate_hz`, `profile`, `blend` and the
      options of `jk.ik` go to `jk.traj.through_workspace_points`.

    **Returns:**

    A `Replay` of the whole motion; ``ee_cmd`` passes through every point.
    """
    check_chain(chain)
    points = v.as_float(points, "points")
    _, tail = chain.target_kind(points, "points")
    if points.ndim != 1 + tail or points.shape[0] < 1:
        raise JaxkinError(
            "points: expected one or more targets, one per row (W, ...), got shape "
            f"{tuple(points.shape)}"
        )
    v.check_finite(points, "points")
    if approach not in ("joint", "workspace"):
        raise JaxkinError(f"approach: expected 'joint' or 'workspace', got {v.describe(approach)}")
    start = _start(chain, start)
    from ..traj import through_workspace_points

    traj_kw, play_kw = _split(kw, use_simulator, through_workspace_points)

    def build(q0):
        if approach == "joint":
            return _approach_then_draw(chain, points, q0, segment_duration, traj_kw)
        return through_workspace_points(
            chain, points, q0, segment_duration=segment_duration, **traj_kw
        )

    return _run(chain, build, start, bool(use_simulator), play_kw)
