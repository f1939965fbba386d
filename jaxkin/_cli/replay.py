"""``jaxkin replay``: replay a waypoint file on the simulated planar arm and plot it.

    jaxkin replay --waypoints FILE [--workspace] --out DIR [--links 1,1] [--controller C]
                  [--segment S] [--profile P] [--rate HZ]

Joint waypoints (W, n) drive a planar arm of n unit links (or ``--links``) through
`jk.sim.repeat_waypoints`; with ``--workspace`` the rows are tip positions (W, 2) and the
arm draws straight lines through them (`jk.sim.play_through_workspace_waypoints`). DIR
gets ``replay.png`` (commanded vs simulated paths, joints, torques), ``replay.gif`` (the
arm moving) and ``replay.npz`` (the whole log: t, q_cmd, q, qd, tau, ee, ee_cmd).

Every option is checked before anything is computed or printed, the number of samples
too: W segments of M = round(segment * rate) samples, W M + 1 in all, whose log must
fit in this machine's memory.
"""

from __future__ import annotations

import math
import os
import sys
import time

import numpy as np

from .. import _validate as v
from .._errors import JaxkinError
from ..traj import PROFILES
from .main import writing

CONTROLLERS = ("position", "computed_torque")
LOG = ("t", "q_cmd", "q", "qd", "tau", "ee", "ee_cmd")


def add_parser(sub) -> None:
    p = sub.add_parser(
        "replay",
        help="replay a waypoint file on the simulated arm and plot it",
        description=(
            "Replay joint waypoints (or, with --workspace, tip positions) from a .npz, .csv or "
            "MATLAB .mat file on the simulated planar arm (MuJoCo MJX), starting from rest at "
            "q = 0, and write replay.png, replay.gif and replay.npz into --out."
        ),
    )
    p.add_argument("--waypoints", required=True, metavar="FILE", help=".npz, .csv or .mat file")
    p.add_argument(
        "--workspace", action="store_true", help="rows are tip positions (x, y) in meters"
    )
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the plots and the log")
    p.add_argument(
        "--links",
        metavar="L1,L2,...",
        help="link lengths in m (default: unit links, one per joint; 2 with --workspace)",
    )
    p.add_argument("--controller", choices=CONTROLLERS, default="computed_torque")
    p.add_argument("--segment", type=float, default=2.0, help="seconds per segment (default 2)")
    p.add_argument("--rate", type=float, default=100.0, help="control rate in Hz (default 100)")
    p.add_argument(
        "--profile",
        choices=PROFILES,
        default="linear",
        help=f"time scaling: {', '.join(PROFILES)} (default linear)",
    )
    p.set_defaults(func=run)


def _links(text, n):
    if text is None:
        return [1.0] * n
    try:
        links = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise JaxkinError(f"--links: expected comma-separated lengths in m, got {text!r}") from None
    if not links or not all(np.isfinite(links)) or min(links) <= 0:
        raise JaxkinError(f"--links: expected positive lengths in m, got {text!r}")
    return links


def _check_samples(args, segments: int, joints: int) -> None:
    """--segment and --rate give W segments of M = round(segment * rate) sample intervals,
    T = W M + 1 samples (as `jk.traj` lays them out): at least one per segment, and few
    enough that the log (float32: t, and q_cmd, q, qd, tau of `joints`, ee and ee_cmd
    of 2 values a sample) fits in memory, a bound below what the replay needs."""
    per = args.segment * args.rate
    per = round(per) if math.isfinite(per) else math.inf
    if per < 1:
        raise JaxkinError(
            f"--rate: {args.rate:g} Hz for --segment {args.segment:g} s is less than one "
            "sample per segment; expected segment * rate >= 0.5"
        )
    samples = segments * per + 1
    need = samples * 4.0 * (1 + 4 * joints + 4)
    have = v.memory_bytes()
    if need > have:
        raise JaxkinError(
            f"--rate: {args.rate:g} Hz over {segments} segment(s) of {args.segment:g} s makes "
            f"{samples:.3g} samples, whose log alone takes {need / 2**30:.3g} GiB, more than "
            f"the {have / 2**30:.3g} GiB of memory here; lower --rate or --segment"
        )


def run(args) -> int:
    import jax.numpy as jnp

    from .. import io, sim
    from .._model.planar import planar

    if os.path.exists(args.out) and not os.path.isdir(args.out):
        raise JaxkinError(f"--out: expected a folder, got the file {args.out!r}")
    for name, value in (("--segment", args.segment), ("--rate", args.rate)):
        if not np.isfinite(value) or value <= 0:
            raise JaxkinError(f"{name}: expected a positive number, got {value}")
    way = io.load_waypoints(args.waypoints, dof=2 if args.workspace else None)
    n = 2 if args.workspace else way.shape[1]
    links = _links(args.links, n)
    if args.workspace and args.links is not None and len(links) < 2:
        raise JaxkinError("--links: drawing in the plane needs at least 2 links")
    if not args.workspace and len(links) != way.shape[1]:
        raise JaxkinError(
            f"--links: {len(links)} lengths for waypoints of {way.shape[1]} joints "
            f"in {args.waypoints}"
        )
    _check_samples(args, len(way), len(links))
    arm = planar(links)
    opts = dict(controller=args.controller, rate_hz=args.rate, profile=args.profile)
    os.makedirs(args.out, exist_ok=True)
    what = "tip positions" if args.workspace else "joint waypoints"
    print(
        f"replaying {len(way)} {what} on a {arm.joints} arm (links {links} m), "
        f"{args.segment:g} s per segment at {args.rate:g} Hz, {args.controller} control; "
        "compiling the simulator takes a while on a CPU ...",
        file=sys.stderr,
        flush=True,
    )
    start = time.perf_counter()
    way = jnp.asarray(way)
    if args.workspace:
        rep = sim.play_through_workspace_waypoints(arm, way, args.segment, **opts)
    else:
        rep = sim.repeat_waypoints(arm, way, args.segment, **opts)
    elapsed = time.perf_counter() - start
    log = {k: np.asarray(getattr(rep, k)) for k in LOG}
    _write_outputs(args.out, rep, arm, log)
    err = np.abs(log["q"] - log["q_cmd"]).max()
    tip = np.linalg.norm(log["ee"] - log["ee_cmd"], axis=-1).max()
    print(
        f"{len(log['t'])} ticks ({log['t'][-1]:.2f} s) simulated in {elapsed:.1f} s; "
        f"max |q - q_cmd| {err:.3g} rad, max tip error {tip:.3g} m, "
        f"peak |tau| {np.abs(log['tau']).max():.3g} N m"
    )
    names = ("replay.png", "replay.gif", "replay.npz")
    print("wrote " + ", ".join(os.path.join(args.out, name) for name in names))
    return 0


def _write_outputs(out: str, rep, arm, log: dict) -> None:
    """replay.npz (the log), replay.png and replay.gif in the folder `out`; an OSError
    (a full disk) names the file."""
    from .. import plot

    path = os.path.join(out, "replay.npz")
    with writing(path):
        np.savez(path, **log)
    path = os.path.join(out, "replay.png")
    with writing(path):
        plot.replay(rep, chain=arm).savefig(path, dpi=100)
    path = os.path.join(out, "replay.gif")
    every = max(1, len(log["t"]) // 120)  # about 120 frames
    with writing(path):
        plot.animate(arm, log["q"], path, t=log["t"], every=every)
