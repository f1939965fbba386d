"""Trajectories: joint and workspace straight lines, time scaling, waypoint motions.

``jk.traj.linear_joint``, ``linear_workspace``, ``time_scaling``,
``through_waypoints``, ``through_workspace_points``, ``check_limits`` and the
`Trajectory` and `LimitReport` pytrees.
"""

from ._limits import LimitReport as LimitReport
from ._limits import check_limits as check_limits
from ._lines import linear_joint as linear_joint
from ._lines import linear_workspace as linear_workspace
from ._profiles import PROFILES as PROFILES
from ._profiles import time_scaling as time_scaling
from ._trajectory import Trajectory as Trajectory
from ._waypoints import through_waypoints as through_waypoints
from ._waypoints import through_workspace_points as through_workspace_points

__all__ = [
    "PROFILES",
    "LimitReport",
    "Trajectory",
    "check_limits",
    "linear_joint",
    "linear_workspace",
    "time_scaling",
    "through_waypoints",
    "through_workspace_points",
]
