"""Figures of motions, velocities and replays (matplotlib).

``jk.plot.trajectory``, ``sample_velocities``, ``replay`` and ``animate``. Each returns
its matplotlib Figure (not registered with pyplot, so nothing needs closing; pass
``show=True`` to open a window). matplotlib is imported by the functions when they
draw, not by this module.
"""

from ._animate import animate as animate
from ._replay import replay as replay
from ._trajectory import trajectory as trajectory
from ._velocities import sample_velocities as sample_velocities

__all__ = ["animate", "replay", "sample_velocities", "trajectory"]
