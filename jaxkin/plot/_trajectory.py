"""`trajectory`: arm snapshots along a motion, its end-effector path and its joint values."""

from __future__ import annotations

import numpy as np

from . import _arm
from ._inputs import check_chain, frame_points, motion, positive_int


def snapshot_indices(steps: int, every: int | None, count: int = 8) -> np.ndarray:
    """Every `every`-th sample and the last (default: `count` + 1 evenly spread samples)."""
    if every is None:
        return np.unique(np.linspace(0, steps - 1, count + 1).round().astype(int))
    every = positive_int(every, "every")
    return np.unique(np.r_[np.arange(0, steps, every), steps - 1])


def when(m, k: int) -> str:
    return f"t = {m.t[k]:.3g} s" if m.timed else f"sample {k}"


def draw_snapshots(ax, pts: np.ndarray, snaps: np.ndarray, m):
    """The arm at the samples `snaps`, light (early) to dark (late), and the base."""
    from matplotlib import colormaps

    colors = colormaps["Blues"](np.linspace(0.3, 1.0, len(snaps)))
    for j, (k, color) in enumerate(zip(snaps, colors, strict=True)):
        label = None
        if j == 0:
            label = f"arm at {when(m, k)} (start)"
        elif j == len(snaps) - 1:
            label = f"arm at {when(m, k)} (end)"
        line = _arm.plot_points(ax, pts[k], color=color, label=label, zorder=2, **_arm.ARM_STYLE)
        line.set_gid("arm")
    _arm.draw_base(ax, pts[0, 0]).set_gid("base")


def trajectory(chain, Q, *, every=None, t=None, ax=None, show=False):
    """Snapshots of the arm along a motion, the end-effector path and the joint values.

    The course's ``visualize_trajectory``. Left: the arm (links as lines, joints as
    dots, the base as a black square) every `every`-th sample, light to dark in time,
    and the path of the end effector; planar chains in the x-y plane, spatial chains in
    3-D (lines through the frame origins of `jk.fk`). Right: each joint's value over
    time, in radians (meters for prismatic joints).

    **Arguments:**

    - `chain`: a chain from `jk.planar` or `jk.load`.
    - `Q`: (T, n) joint values (rad, m for P joints), or a `jk.traj.Trajectory`
      (its `t` is then used).
    - `every`: draw the arm at every `every`-th sample (and the last); default 9 evenly
      spread samples.
    - `t`: (T,) sample times in seconds; default the Trajectory's, or sample indices.
    - `ax`: draw only the arm panel into these axes (3-D axes for a spatial chain).
    - `show`: open the figure in a window (`plt.show()`).

    **Returns:** the matplotlib Figure.
    """
    check_chain(chain)
    m = motion(chain, Q, t)
    pts = frame_points(chain, m.q)  # (T, n+2, d)
    dim = pts.shape[-1]
    snaps = snapshot_indices(len(m.q), every)
    if ax is None:
        fig = _arm.new_figure(show, (12, 5))
        grid = fig.add_gridspec(1, 2)
        ws = _arm.workspace_axes(fig, grid[0], dim)
        joint_ax = fig.add_subplot(grid[1])
        fig.suptitle(f"{chain.joints} arm: {len(m.q)} samples, arm drawn at {len(snaps)} of them")
    else:
        _arm.check_axes(ax, dim)
        fig, ws, joint_ax = ax.figure, ax, None
        _arm.label_workspace(ws, dim)

    draw_snapshots(ws, pts, snaps, m)
    path = _arm.plot_points(ws, pts[:, -1], "-", color="C1", lw=1.5, label="end-effector path")
    path.set_gid("ee_path")
    _arm.fit_limits(ws, pts)
    ws.set_title("Arm along the motion (light = early, dark = late)")
    _arm.legend_below(ws)

    if joint_ax is not None:
        for i, label in enumerate(_arm.joint_labels(chain)):
            joint_ax.plot(m.t, m.q[:, i], label=label, gid="joint")
        what = "angles" if set(chain.joints) == {"R"} else "positions"
        joint_ax.set_title(f"Joint {what} over time")
        joint_ax.set_xlabel(_arm.time_label(m.timed))
        joint_ax.set_ylabel(_arm.joint_axis_label(chain.joints, "position"))
        joint_ax.grid(True, alpha=0.3)
        joint_ax.legend(loc="best", fontsize="small")
    return _arm.finish(fig, show)
