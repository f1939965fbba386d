"""Trajectories: joint and workspace straight lines, time scaling, waypoint motions.

``jk.traj.linear_joint``, ``linear_workspace``, ``time_scaling``,
``through_waypoints``, ``through_workspace_points`` and the `Trajectory` pytree.
"""

from ._trajectory import Trajectory as Trajectory

__all__ = ["Trajectory"]
