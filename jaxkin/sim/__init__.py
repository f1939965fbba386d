"""Simulation on MuJoCo MJX: replay trajectories on a simulated arm.

Importing this module loads MuJoCo and MJX (``import jaxkin`` alone does not).
"""

from .._hw.hebi import replay_hebi as replay_hebi
from ..traj._log import Replay as Replay
from ._replay import replay as replay
from ._waypoints import play_through_workspace_waypoints as play_through_workspace_waypoints
from ._waypoints import repeat_waypoints as repeat_waypoints
from ._waypoints import rest_configuration as rest_configuration

__all__ = [
    "Replay",
    "play_through_workspace_waypoints",
    "repeat_waypoints",
    "replay",
    "replay_hebi",
    "rest_configuration",
]
