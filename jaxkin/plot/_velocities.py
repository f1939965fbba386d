"""`sample_velocities`: end-effector velocities J(q) qdot drawn along the path."""

from __future__ import annotations

import numpy as np

from . import _arm
from ._inputs import check_chain, ee_jacobian, frame_points, motion
from ._trajectory import snapshot_indices, when


def _nice(x: float) -> float:
    """The largest of 1, 2, 3 or 5 times a power of ten that is at most `x`."""
    power = 10.0 ** np.floor(np.log10(x))
    return float(max(m for m in (1.0, 2.0, 3.0, 5.0) if m * power <= x * (1 + 1e-9)) * power)


def sample_velocities(chain, Q, qd=None, *, t=None, every=None, show=False):
    """The end-effector path with velocity arrows J(q) qdot, checked against the path.

    Left: the path, the arm at the start and the end (grey), and at every `every`-th
    sample an arrow of the end-effector velocity ``v = J(q) qdot`` (`jk.jacobian`),
    drawn to scale as the displacement over a fixed time (given in the legend), so it
    is tangent to the path. Right: the x and y (and z) components of that velocity over
    time, as lines, and the derivative of the end-effector path itself
    (``np.gradient`` of the `jk.fk` positions over `t`), as dots. They coincide.

    **Arguments:**

    - `chain`: a chain from `jk.planar` or `jk.load`.
    - `Q`: (T, n) joint values (rad, m for P joints), T >= 2, or a
      `jk.traj.Trajectory` (its `t` and `qd` are then used).
    - `qd`: (T, n) joint velocities (rad/s, m/s). Default: derived from `Q` by
      finite differences over `t` (``np.gradient``: central inside, one-sided at the
      ends).
    - `t`: (T,) sample times in seconds; default the Trajectory's, or sample indices
      (velocities are then per sample).
    - `every`: an arrow at every `every`-th sample (and the last); default 11 evenly spread
      samples.
    - `show`: open the figure in a window (`plt.show()`).

    **Returns:** the matplotlib Figure.
    """
    check_chain(chain)
    m = motion(chain, Q, t, qd, min_steps=2)
    qd = np.gradient(m.q, m.t, axis=0) if m.qd is None else m.qd
    pts = frame_points(chain, m.q)  # (T, n+2, d)
    ee, dim = pts[:, -1], pts.shape[-1]
    v_jac = np.einsum("tij,tj->ti", ee_jacobian(chain, m.q)[:, :dim], qd)
    v_path = np.gradient(ee, m.t, axis=0)
    arrows = snapshot_indices(len(m.q), every, count=10)
    per = "/s" if m.timed else " per sample"
    time_unit = "s" if m.timed else "samples"

    # an arrow shows where the tip goes in `dt` at that speed: the longest is shorter
    # than the gap between arrows (so they do not run into each other) and 1/5 of the view
    extent = max(float(np.ptp(pts.reshape(-1, dim), axis=0).max()), 1e-3)
    gaps = np.linalg.norm(np.diff(ee[arrows], axis=0), axis=-1)
    room = min(extent / 5.0, 0.9 * float(np.median(gaps)) or extent)
    vmax = float(np.linalg.norm(v_jac[arrows], axis=-1).max())
    dt = _nice(room / vmax) if vmax > 0 else 1.0

    fig = _arm.new_figure(show, (12, 5))
    grid = fig.add_gridspec(1, 2)
    ws = _arm.workspace_axes(fig, grid[0], dim)
    for k, shade in ((0, "0.75"), (len(m.q) - 1, "0.45")):
        line = _arm.plot_points(
            ws, pts[k], color=shade, label=f"arm at {when(m, k)}", zorder=1, **_arm.ARM_STYLE
        )
        line.set_gid("arm")
    _arm.draw_base(ws, pts[0, 0])
    _arm.plot_points(ws, ee, "-", color="C1", lw=1.5, label="end-effector path", gid="ee_path")
    x, v = ee[arrows], v_jac[arrows]
    label = f"velocity J(q) q\u0307 (arrow = motion in {dt:g} {time_unit})"
    if dim == 2:
        ws.quiver(
            *x.T,
            *v.T,
            angles="xy",
            scale_units="xy",
            scale=1.0 / dt,
            color="C3",
            width=0.007,
            headwidth=4,
            headlength=5,
            label=label,
            zorder=4,
            gid="velocity",
        )
    else:
        ws.quiver(
            *x.T, *(v * dt).T, color="C3", arrow_length_ratio=0.25, label=label, gid="velocity"
        )
    _arm.fit_limits(ws, np.concatenate([pts.reshape(-1, dim), x + v * dt]))
    ws.set_title("End-effector velocity along the path")
    _arm.legend_below(ws)

    ax = fig.add_subplot(grid[1])
    for c, name in enumerate("xyz"[:dim]):
        ax.plot(
            m.t,
            v_jac[:, c],
            "-",
            color=f"C{c}",
            label=f"$v_{name}$ = J(q) q\u0307",
            gid=f"v_jac_{name}",
        )
        ax.plot(
            m.t,
            v_path[:, c],
            "o",
            color=f"C{c}",
            markersize=3,
            mfc="none",
            label=f"$v_{name}$ = d/dt of the path",
            gid=f"v_path_{name}",
        )
    gap = float(np.abs(v_jac - v_path).max())
    ax.set_title(
        f"From the Jacobian (lines) and from differentiating the path (dots)\n"
        f"largest gap {gap:.2g} m{per} (finite differences are not exact)"
    )
    ax.set_xlabel(_arm.time_label(m.timed))
    ax.set_ylabel(f"end-effector velocity (m{per})")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small", ncols=dim)
    fig.suptitle(f"{chain.joints} arm: velocities from the Jacobian, tangent to the path")
    return _arm.finish(fig, show)
