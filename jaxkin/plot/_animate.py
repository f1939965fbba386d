"""`animate`: a GIF of the arm moving along a motion."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .._errors import JaxkinError
from . import _arm
from ._inputs import check_chain, frame_points, motion, positive_int
from ._trajectory import when


def frame_indices(steps: int, every: int | None, max_frames: int = 40) -> np.ndarray:
    """Every `every`-th sample (default: at most `max_frames` frames), always with the last."""
    every = -(-steps // max_frames) if every is None else positive_int(every, "every")
    return np.unique(np.r_[np.arange(0, steps, every), steps - 1])


def animate(chain, Q, path, *, fps=15, every=None, t=None, dpi=80):
    """Write a GIF of the arm moving along `Q` (drawn by matplotlib, written by Pillow).

    Each frame shows the arm (base, links, joints), the end-effector path so far
    (solid) and the whole path (dotted), with the time in the title. Planar chains
    are drawn in the x-y plane, spatial chains in 3-D.

    **Arguments:**

    - `chain`: a chain from `jk.planar` or `jk.load`.
    - `Q`: (T, n) joint values (rad, m for P joints), or a `jk.traj.Trajectory`.
    - `path`: where to write the GIF (a ``.gif`` file name; the folder must exist).
    - `fps`: frames per second of the GIF.
    - `every`: one frame every `every` samples (and the last); default at most 40
      frames, which keeps writing to about a second.
    - `t`: (T,) sample times in seconds, shown in the frames; default the
      Trajectory's, or sample indices.
    - `dpi`: pixels per inch of the 5 x 5 inch frames.

    **Returns:** the matplotlib Figure, showing the last frame.
    """
    check_chain(chain)
    m = motion(chain, Q, t)
    path = Path(os.fspath(path)) if isinstance(path, str | os.PathLike) else None
    if path is None or path.suffix.lower() != ".gif" or not path.parent.is_dir():
        raise JaxkinError("path: expected a .gif file name in an existing folder")
    if isinstance(fps, bool) or not isinstance(fps, int | float) or not 0 < fps <= 100:
        raise JaxkinError(f"fps: expected a number of frames per second in (0, 100], got {fps!r}")
    frames = frame_indices(len(m.q), every)
    pts = frame_points(chain, m.q)  # (T, n+2, d)
    ee, dim = pts[:, -1], pts.shape[-1]

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image

    fig = _arm.new_figure(False, (5, 5))
    fig.set_dpi(dpi)
    canvas = FigureCanvasAgg(fig)
    ax = _arm.workspace_axes(fig, fig.add_gridspec(1, 1)[0], dim)
    _arm.plot_points(ax, ee, ":", color="C1", lw=1, label="end-effector path")
    _arm.draw_base(ax, pts[0, 0])
    done = _arm.plot_points(ax, ee[:1], "-", color="C1", lw=2, label="path so far")
    arm = _arm.plot_points(ax, pts[0], color="C0", label="arm", **_arm.ARM_STYLE)
    _arm.fit_limits(ax, pts)
    _arm.legend_below(ax)
    title = ax.set_title(f"{chain.joints} arm at {when(m, frames[-1])}")

    # Blitting: draw what does not move once, then only the arm, the path so far and
    # the title on each frame (a full redraw per frame is ~10x slower).
    moving = (done, arm, title)
    for artist in moving:
        artist.set_animated(True)
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for k in frames:
        canvas.restore_region(background)
        _set_points(done, ee[: k + 1])
        _set_points(arm, pts[k])
        title.set_text(f"{chain.joints} arm at {when(m, k)}")
        for artist in moving:
            fig.draw_artist(artist)
        images.append(Image.fromarray(np.array(canvas.buffer_rgba())).convert("RGB"))
    images[0].save(
        path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0
    )
    for artist in moving:
        artist.set_animated(False)
    return fig


def _set_points(line, p: np.ndarray):
    if p.shape[-1] == 2:
        line.set_data(*p.T)
    else:
        line.set_data_3d(*p.T)
