"""Drawing helpers shared by the plots: figures, workspace axes, an arm, axis labels.

matplotlib is imported inside the functions, so importing `jaxkin.plot` stays cheap.
"""

from __future__ import annotations

import numpy as np

from .._errors import JaxkinError

# links as thick lines, joints as white dots ringed in the link colour
ARM_STYLE = {"marker": "o", "markersize": 5, "markerfacecolor": "white", "linewidth": 2.5}
KIND = {"R": "revolute", "P": "prismatic"}


def new_figure(show: bool, figsize):
    """A figure; registered with pyplot only when it is to be shown."""
    if show:
        import matplotlib.pyplot as plt

        return plt.figure(figsize=figsize, layout="constrained")
    from matplotlib.figure import Figure

    # not registered with pyplot: nothing to close, no "too many figures" warning
    return Figure(figsize=figsize, layout="constrained")


def finish(fig, show: bool):
    if show:
        import matplotlib.pyplot as plt

        plt.show()
    return fig


def workspace_axes(fig, spec, dim: int):
    """Axes for positions in meters: 2-D with equal aspect, or 3-D."""
    ax = fig.add_subplot(spec, projection="3d" if dim == 3 else None)
    label_workspace(ax, dim)
    return ax


def label_workspace(ax, dim: int):
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if dim == 3:
        ax.set_zlabel("z (m)")
    ax.grid(True, alpha=0.3)


def check_axes(ax, dim: int):
    if dim == 3 and getattr(ax, "name", "") != "3d":
        raise JaxkinError("ax: a spatial chain needs 3-D axes (projection='3d')")
    if dim == 2 and getattr(ax, "name", "") == "3d":
        raise JaxkinError("ax: a planar chain needs 2-D axes, got 3-D axes")


def plot_points(ax, pts: np.ndarray, *args, **kwargs):
    """`ax.plot` of (m, 2) or (m, 3) points; returns the one line."""
    (line,) = ax.plot(*np.moveaxis(pts, -1, 0), *args, **kwargs)
    return line


def draw_base(ax, base: np.ndarray):
    return plot_points(
        ax, base[None], "s", color="black", markersize=10, label="base (fixed)", zorder=5
    )


def fit_limits(ax, pts: np.ndarray, margin: float = 0.08):
    """Equal scales on every axis, framing all `pts` (..., d) with a margin."""
    pts = pts.reshape(-1, pts.shape[-1])
    lo, hi = pts.min(0), pts.max(0)
    span = max(float((hi - lo).max()), 1e-3)
    if pts.shape[-1] == 2:
        pad = margin * span
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal", adjustable="box")
        return
    mid, half = (lo + hi) / 2.0, span / 2.0 * (1.0 + margin)
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1, 1, 1))


def legend_below(ax, ncols: int = 2):
    """A legend under the axes, where it hides none of the workspace."""
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncols=ncols, fontsize="small")


def joint_labels(chain) -> list[str]:
    """Legend labels: "joint 1 (revolute)", with the joint's name for a loaded chain."""
    names = getattr(chain, "joint_names", ()) or ("",) * chain.dof
    return [
        f"joint {i + 1}{': ' + name if name else ''} ({KIND[kind]})"
        for i, (name, kind) in enumerate(zip(names, chain.joints, strict=True))
    ]


_UNITS = {
    "position": ("joint angle (rad)", "joint position (m)", "joint position (rad; m if prismatic)"),
    "velocity": (
        "joint velocity (rad/s)",
        "joint velocity (m/s)",
        "joint velocity (rad/s; m/s if prismatic)",
    ),
    "torque": ("joint torque (N m)", "joint force (N)", "joint torque (N m; N if prismatic)"),
}


def joint_axis_label(joints: str | None, quantity: str) -> str:
    """The y label of a joint panel, with the units the joint types call for."""
    revolute, prismatic, mixed = _UNITS[quantity]
    if joints and set(joints) == {"R"}:
        return revolute
    if joints and set(joints) == {"P"}:
        return prismatic
    return mixed


def time_label(timed: bool) -> str:
    return "time (s)" if timed else "sample index (no times given)"
