"""Simulation on MuJoCo MJX: replay trajectories on a simulated arm.

Importing this module loads MuJoCo and MJX (``import jaxkin`` alone does not).
"""

from ._replay_result import Replay as Replay

__all__ = ["Replay"]
