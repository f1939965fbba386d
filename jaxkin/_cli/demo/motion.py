"""`jaxkin demo`, second half: trajectories, the simulated arm, and the pictures.

Each section follows the demo's pattern (compute, compare with an independent
reference, return a `report.Section`) and, when ``ctx.out`` is set, writes its figures there
(PNGs and GIFs, listed in ``Section.values["files"]``). The simulated arm is the
course's 2-DOF arm: unit links, 1 kg rods hanging in a vertical plane, at 100 Hz.
"""

from __future__ import annotations

import os

import jax.numpy as jnp
import numpy as np

from ... import traj
from ..._model.planar import planar
from .report import Context, Section, float_dtype, num, sci, vec

RATE_HZ = 100.0
SEGMENT_S = 2.0


def _save(ctx: Context, fig, name: str, files: list[str]) -> None:
    if ctx.out is None:
        return
    path = os.path.join(ctx.out, name)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    files.append(path)


def _line_distance(points, a, b):
    """Distance of each point (T, 2) from the straight line through a and b, and the
    fraction of the way from a to b of its projection."""
    d = (b - a) / np.linalg.norm(b - a)
    rel = points - a
    along = rel @ d
    off = np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0])
    return off, along / np.linalg.norm(b - a)


def _tip_xy(q):
    """(..., 2) the tip of a planar arm of unit links at q (..., n): NumPy, summed angles."""
    theta = np.cumsum(q, -1)
    return np.stack([np.cos(theta).sum(-1), np.sin(theta).sum(-1)], -1)


def joint_line(ctx: Context) -> Section:
    """The course's joint-space line: RRR from [pi/4, pi/2, pi/2] to [0, pi/2, 0]."""
    arm = planar([1.0, 1.0, 1.0])
    q_a = np.array([np.pi / 4, np.pi / 2, np.pi / 2])
    q_b = np.array([0.0, np.pi / 2, 0.0])
    steps = 100
    Q = np.asarray(traj.linear_joint(jnp.asarray(q_a, float_dtype()), q_b, steps), np.float64)
    # independent: a straight line has equal steps, (q_b - q_a) / (steps - 1) each
    step = np.diff(Q, axis=0)
    dev = float(np.abs(step - (q_b - q_a) / (steps - 1)).max())
    ends = float(max(np.abs(Q[0] - q_a).max(), np.abs(Q[-1] - q_b).max()))
    tol = 10 * float(np.finfo(float_dtype()).eps) * np.pi
    files: list[str] = []
    if ctx.out is not None:
        from ... import plot

        t = np.arange(steps) / (steps - 1) * SEGMENT_S
        _save(ctx, plot.trajectory(arm, Q, t=t), "joint_line.png", files)
    rows = [
        (
            f"joint {j + 1}",
            num(q_a[j]),
            num(q_b[j]),
            num(step[:, j].mean()),
            sci(dev),
        )
        for j in range(3)
    ]
    return Section(
        title="A straight line in joint space: RRR, [pi/4, pi/2, pi/2] to [0, pi/2, 0], 100 steps",
        intro=(
            "jk.traj.linear_joint interpolates every joint linearly, so each joint moves by "
            "the same amount at every step; the tip, however, follows a curve (see "
            "joint_line.png)."
        ),
        headers=("joint", "start (rad)", "end (rad)", "step (rad)", "max |step - mean|"),
        rows=rows,
        check=f"every step equals (end - start) / 99 within {sci(tol)}; ends exact",
        ok=bool(dev <= tol and ends <= tol),
        values={"Q": Q, "max_step_deviation": dev, "files": files},
    )


def workspace_line(ctx: Context) -> Section:
    """The course's workspace line: RRR from [pi/4, pi/2, pi/2] to the point [1, 2]."""
    arm = planar([1.0, 1.0, 1.0])
    q_a = jnp.asarray([np.pi / 4, np.pi / 2, np.pi / 2], float_dtype())
    goal = np.array([1.0, 2.0])
    steps = 100
    Q, res = traj.linear_workspace(arm, q_a, goal, steps, full_output=True)
    Q = np.asarray(Q, np.float64)
    tip = _tip_xy(Q)  # by an independent NumPy fk
    off, frac = _line_distance(tip, tip[0], goal)
    dq = np.abs(np.diff(Q, axis=0)).max()
    tol = 1e-3  # the IK tolerance of float32 position targets is 1e-4 m
    monotone = bool(np.all(np.diff(frac) > 0))
    ok = bool(np.all(res.success)) and off.max() <= tol and monotone and dq < 0.2
    files: list[str] = []
    if ctx.out is not None:
        from ... import plot

        t = np.arange(steps) / (steps - 1) * SEGMENT_S
        _save(ctx, plot.trajectory(arm, Q, t=t), "workspace_line.png", files)
        plot.animate(arm, Q, os.path.join(ctx.out, "workspace_line.gif"), t=t, every=3)
        files.append(os.path.join(ctx.out, "workspace_line.gif"))
    shown = [0, 25, 50, 75, 99]
    rows = [(str(k), vec(Q[k]), vec(tip[k]), sci(off[k]), num(frac[k])) for k in shown]
    return Section(
        title="A straight line in the workspace: RRR from [pi/4, pi/2, pi/2] to the point [1, 2]",
        intro=(
            "jk.traj.linear_workspace moves the tip in 100 equal steps from where it is to "
            "[1, 2] m and solves IK at every step, warm-started from the step before, so the "
            "joints move continuously. The tip is checked with a NumPy fk of the answers: its "
            "distance from the straight line, and the fraction of the way it has travelled."
        ),
        headers=("step", "q (rad)", "tip (m)", "off the line (m)", "fraction of the way"),
        rows=rows,
        check=(
            f"every step solved; tip within {sci(tol)} m of the line (max {sci(off.max())}); "
            f"progress monotone: {monotone}; largest joint step {num(dq)} rad (no jumps)"
        ),
        ok=ok,
        values={"Q": Q, "tip": tip, "max_off_line": float(off.max()), "files": files},
    )


def _peak_torque_move(profile: str):
    """The simulated 2-DOF arm's replay of one 1 s move under computed torque."""
    from ... import sim

    arm = planar([1.0, 1.0])
    # one 1 s move of both joints, from hanging down to level, at 100 Hz
    start = np.array([-np.pi / 2, 0.0])
    goal = np.array([[0.0, np.pi / 2]])
    tr = traj.through_waypoints(
        jnp.asarray(goal, float_dtype()), segment_duration=1.0, rate_hz=RATE_HZ, start=start,
        profile=profile,
    )  # fmt: skip
    return sim.replay(arm, tr, controller="computed_torque")


def profiles_and_torque(ctx: Context) -> Section:
    """Time scaling: the peak speed of each profile, and the torque it costs on the arm."""
    rows = []
    # independent: the closed-form peaks of s(t) on [0, 1]: max s' and max |s''|
    closed = {
        "linear": (1.0, None),
        "cubic": (1.5, 6.0),
        "quintic": (1.875, 10 / np.sqrt(3)),
        "min_jerk": (1.875, 10 / np.sqrt(3)),
    }
    t = np.linspace(0.0, 1.0, 2001)
    ok = True
    for kind, (v_ref, a_ref) in closed.items():
        s, sd, sdd = (np.asarray(x, np.float64) for x in traj.time_scaling(kind, t, 1.0))
        v_max, a_max = float(sd.max()), float(np.abs(sdd).max())
        ok &= abs(v_max - v_ref) < 1e-3 and (a_ref is None or abs(a_max - a_ref) < 1e-2)
        rows.append(
            (
                kind,
                num(v_max),
                num(v_ref),
                num(a_max),
                "-" if a_ref is None else num(a_ref),
            )
        )
    peaks = {}
    for kind in ("linear", "quintic"):
        rep = _peak_torque_move(kind)
        peaks[kind] = float(np.abs(np.asarray(rep.tau)).max())
    ok &= peaks["linear"] > 1.5 * peaks["quintic"]
    return Section(
        title="Time scaling: profiles, and the torque a 1 s move costs on the simulated arm",
        intro=(
            "s(t) runs from 0 to 1 in the segment's time T; the joints follow "
            "q = q_a + s (q_b - q_a). Peak speed s' and acceleration s'' (T = 1 s) are "
            "compared with their closed forms. The 'linear' profile (constant speed, the "
            "course's 'better than nothing') starts and stops with a jump in speed, so its "
            "acceleration is unbounded at the ends: on the simulated 2-DOF arm (computed "
            "torque control, gravity on) the same 1 s move from hanging down to level needs "
            f"a peak torque of {num(peaks['linear'])} N m with it, against "
            f"{num(peaks['quintic'])} N m with 'quintic' (F = m a, and F is limited)."
        ),
        headers=("profile", "max s' (1/s)", "closed form", "max |s''| (1/s^2)", "closed form"),
        rows=rows,
        check=(
            "peaks within 1e-3 (speed) and 1e-2 (acceleration) of the closed forms; the "
            "linear profile's peak torque more than 1.5x the quintic's"
        ),
        ok=bool(ok),
        values={"peak_torque": peaks},
    )


def teach_and_repeat(ctx: Context) -> Section:
    """The course's teach and repeat: joint waypoints replayed on the simulated 2-DOF arm."""
    from ... import io, plot, sim

    arm = planar([1.0, 1.0])
    way = np.asarray(io.sample_waypoints("house_2dof"), np.float64)
    if ctx.quick:
        way = way[:3]
    rows, values, files = [], {}, []
    for controller in ("position", "computed_torque"):
        rep = sim.repeat_waypoints(
            arm, jnp.asarray(way, float_dtype()), SEGMENT_S, controller=controller
        )
        q, q_cmd = np.asarray(rep.q, np.float64), np.asarray(rep.q_cmd, np.float64)
        err = float(np.abs(q - q_cmd).max())
        # at every waypoint's tick (the end of each 2 s segment)
        at = np.arange(1, len(way) + 1) * int(round(SEGMENT_S * RATE_HZ))
        miss = float(np.linalg.norm(_tip_xy(q[at]) - _tip_xy(way), axis=-1).max())
        peak = float(np.abs(np.asarray(rep.tau)).max())
        rows.append((controller, str(len(q)), sci(err), sci(miss), num(peak)))
        values[controller] = {"max_error": err, "waypoint_miss": miss, "peak_torque": peak}
        if controller == "computed_torque":
            fig = plot.replay(rep, chain=arm)
            _save(ctx, fig, "teach_and_repeat.png", files)
    values["files"] = files
    ok = values["computed_torque"]["max_error"] <= values["position"]["max_error"]
    ok &= values["computed_torque"]["waypoint_miss"] < 1e-2
    n = len(way)
    return Section(
        title=f"Teach and repeat: {n} joint waypoints on the simulated 2-DOF arm",
        intro=(
            f"jk.sim.repeat_waypoints moves the arm from rest (q = 0) through {n} waypoints of "
            "the sample 'house_2dof' (jk.io.sample_waypoints), 2 s per segment at 100 Hz, on "
            "the MuJoCo MJX arm (unit links, 1 kg rods, gravity in the arm's plane). The "
            "servo-like 'position' controller lags; 'computed_torque' (mass matrix and bias "
            "forces plus PD) tracks closely. Errors are |q - q_cmd| (rad) over the motion, "
            "and the tip's distance from each waypoint's tip at that waypoint's tick (m, "
            "by a NumPy fk)."
        ),
        headers=(
            "controller",
            "ticks",
            "max |q - q_cmd| (rad)",
            "miss at waypoints (m)",
            "peak |tau| (N m)",
        ),
        rows=rows,
        check=(
            "computed torque tracks at least as well as the servo, and passes every "
            "waypoint within 1 cm"
        ),
        ok=bool(ok),
        values=values,
    )


def drawing(ctx: Context) -> Section:
    """Drawing a star through workspace points on the simulated 2-DOF arm."""
    from ... import io, plot, sim

    arm = planar([1.0, 1.0])
    points = np.asarray(io.sample_waypoints("star_xy"), np.float64)
    if ctx.quick:
        points = points[:3]
    rep = sim.play_through_workspace_waypoints(
        arm, jnp.asarray(points, float_dtype()), SEGMENT_S, controller="computed_torque"
    )
    ee, ee_cmd = np.asarray(rep.ee, np.float64), np.asarray(rep.ee_cmd, np.float64)
    m = int(round(SEGMENT_S * RATE_HZ))
    at = np.arange(1, len(points) + 1) * m
    miss_cmd = np.linalg.norm(_tip_xy(np.asarray(rep.q_cmd, np.float64)[at]) - points, axis=-1)
    miss = np.linalg.norm(_tip_xy(np.asarray(rep.q, np.float64)[at]) - points, axis=-1)
    # between two points the commanded tip keeps to the straight segment
    off = []
    for k in range(1, len(points)):
        seg = _tip_xy(np.asarray(rep.q_cmd, np.float64)[k * m : (k + 1) * m + 1])
        off.append(_line_distance(seg, points[k - 1], points[k])[0].max())
    off_max = float(max(off)) if off else 0.0
    track = float(np.linalg.norm(ee - ee_cmd, axis=-1).max())
    files: list[str] = []
    if ctx.out is not None:
        _save(ctx, plot.replay(rep, chain=arm), "drawing.png", files)
        path = os.path.join(ctx.out, "drawing.gif")
        plot.animate(
            arm, np.asarray(rep.q), path, t=np.asarray(rep.t), every=10 if ctx.quick else 8
        )
        files.append(path)
    rows = [
        (str(k + 1), vec(points[k]), sci(miss_cmd[k]), sci(miss[k])) for k in range(len(points))
    ]
    ok = bool(miss_cmd.max() < 1e-3 and miss.max() < 1e-2 and off_max < 1e-3)
    return Section(
        title=f"Drawing through {len(points)} workspace points on the simulated 2-DOF arm",
        intro=(
            "jk.sim.play_through_workspace_waypoints takes the arm to the first point of the "
            "sample 'star_xy', then draws straight lines from point to point (IK at every "
            "100 Hz sample, warm-started), 2 s per line, under computed-torque control. Misses "
            "are tip distances from each point at its tick, by a NumPy fk of the commanded and "
            f"the simulated joints; the commanded tip stays within {sci(off_max)} m of each "
            f"straight line, and the simulated tip within {sci(track)} m of the commanded one."
        ),
        headers=("point", "target (m)", "commanded miss (m)", "simulated miss (m)"),
        rows=rows,
        check="commanded tip within 1 mm of every point and line; simulated within 1 cm",
        ok=ok,
        values={
            "miss": miss,
            "miss_cmd": miss_cmd,
            "off_line": off_max,
            "track": track,
            "files": files,
        },
    )


SECTIONS = (joint_line, workspace_line, profiles_and_torque, teach_and_repeat, drawing)
