"""`replay`: what a simulated (or real) arm did under a trajectory, next to the command."""

from __future__ import annotations

import numpy as np

from .._errors import JaxkinError
from . import _arm
from ._inputs import check_chain, replay_arrays


def _lines(ax, gid):
    return [line for line in ax.get_lines() if line.get_gid() == gid]


def replay(rep, *, chain=None, index=0, show=False):
    """The commanded and the actual motion of a replay, in four panels.

    Top left: the end-effector path, commanded (dashed) and actual (solid), with equal
    axes. Top right: joint positions, commanded (dashed) and actual (solid). Bottom
    left: joint velocities. Bottom right: joint torques, the limits ``+-tau_limit`` as
    dotted lines and an ``x`` on every sample where ``|tau| >= tau_limit``.

    **Arguments:**

    - `rep`: a `jk.sim.Replay`; a batch of them (fields with a leading batch axis) plots
      the one at `index`.
    - `chain`: the chain that was replayed (optional): joint types for the units and
      names for the legend.
    - `index`: which replay of a batch to plot.
    - `show`: open the figure in a window (`plt.show()`).

    **Returns:** the matplotlib Figure.
    """
    r = replay_arrays(rep, index)
    n = r["q"].shape[1]
    joints = None
    labels = [f"joint {i + 1}" for i in range(n)]
    if chain is not None:
        check_chain(chain)
        if chain.dof != n:
            raise JaxkinError(f"chain: has {chain.dof} joints, but rep has {n}")
        joints, labels = chain.joints, _arm.joint_labels(chain)
    t, dim = r["t"], r["ee"].shape[1]

    fig = _arm.new_figure(show, (12, 8.5))
    grid = fig.add_gridspec(2, 2)
    ws = _arm.workspace_axes(fig, grid[0, 0], dim)
    _arm.plot_points(ws, r["ee_cmd"], "--", color="0.4", label="commanded", gid="ee_cmd")
    _arm.plot_points(ws, r["ee"], "-", color="C1", lw=2, label="actual", gid="ee")
    _arm.plot_points(ws, r["ee_cmd"][:1], "o", color="black", label="start")
    _arm.fit_limits(ws, np.concatenate([r["ee"], r["ee_cmd"]]))
    err = float(np.linalg.norm(r["ee"] - r["ee_cmd"], axis=1).max())
    size = f"{1000 * err:.3g} mm" if err < 0.1 else f"{err:.3g} m"
    ws.set_title(f"End-effector path (largest error {size})")
    _arm.legend_below(ws, ncols=3)

    axes = [fig.add_subplot(grid[i, j]) for i, j in ((0, 1), (1, 0), (1, 1))]
    ax_q, ax_qd, ax_tau = axes
    for i in range(n):
        color = f"C{i}"
        ax_q.plot(t, r["q_cmd"][:, i], "--", color=color, gid="q_cmd")
        ax_q.plot(t, r["q"][:, i], "-", color=color, label=labels[i], gid="q")
        ax_qd.plot(t, r["qd"][:, i], "-", color=color, label=labels[i], gid="qd")
        ax_tau.plot(t, r["tau"][:, i], "-", color=color, label=labels[i], gid="tau")
        lim = r["tau_limit"][i]
        if np.isfinite(lim):
            for sign in (1, -1):
                ax_tau.axhline(sign * lim, color=color, ls=":", lw=1.5, gid=f"tau_limit_{i}")
            hit = np.abs(r["tau"][:, i]) >= lim
            ax_tau.plot(t[hit], r["tau"][hit, i], "x", color=color, gid=f"saturated_{i}")

    from matplotlib.lines import Line2D

    ax_q.legend(
        handles=[*_lines(ax_q, "q"), Line2D([], [], color="0.3", ls="--", label="commanded")],
        loc="best",
        fontsize="small",
    )
    ax_q.set_title("Joint positions: commanded (dashed) vs actual (solid)")
    ax_qd.set_title("Joint velocities (actual)")
    limited = np.isfinite(r["tau_limit"]).any()
    extra = [
        Line2D([], [], color="0.3", ls=":", label="torque limit"),
        Line2D([], [], color="0.3", ls="none", marker="x", label="at the limit"),
    ]
    ax_tau.legend(
        handles=_lines(ax_tau, "tau") + (extra if limited else []),
        loc="best",
        fontsize="small",
    )
    saturated = int(sum((np.abs(r["tau"]) >= r["tau_limit"]).sum(0)))
    ax_tau.set_title(
        f"Joint torques (x: {saturated} samples at the limit)"
        if limited
        else "Joint torques (no limits)"
    )
    for ax, quantity in zip(axes, ("position", "velocity", "torque"), strict=True):
        ax.set_xlabel("time (s)")
        ax.set_ylabel(_arm.joint_axis_label(joints, quantity))
        ax.grid(True, alpha=0.3)
    fig.suptitle("Replay: commanded vs actual motion")
    return _arm.finish(fig, show)
