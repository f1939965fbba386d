"""jaxkin: differentiable robot kinematics in JAX.

``import jaxkin as jk``. The simulator (MuJoCo) and the plots (matplotlib) load
only when used.

Submodules: ``jk.analytic`` (closed-form IK), ``jk.traj`` (trajectories),
``jk.sim`` (MuJoCo MJX replay), ``jk.plot`` (figures) and ``jk.io`` (waypoint
files). ``jk.sim``, ``jk.plot`` and ``jk.io`` are imported on first use.
"""

import importlib as _importlib

from . import analytic as analytic
from . import traj as traj
from ._errors import JaxkinError as JaxkinError
from ._ik.api import ik as ik
from ._ik.result import IKResult as IKResult
from ._ik.status import IKStatus as IKStatus
from ._kinematics import end_effector as end_effector
from ._kinematics import fk as fk
from ._kinematics import jacobian as jacobian
from ._kinematics import jacobians as jacobians
from ._kinematics import joint_torques as joint_torques
from ._model.load import load as load
from ._model.planar import PlanarChain as PlanarChain
from ._model.planar import planar as planar
from ._model.spatial import SpatialChain as SpatialChain
from ._model.tree import SpatialTree as SpatialTree
from ._shard import shard_batch as shard_batch

__version__ = "0.1.0"

_LAZY_SUBMODULES = ("io", "plot", "sim")


def __getattr__(name):
    # jk.sim needs MuJoCo and jk.plot matplotlib: load them only when asked for
    if name in _LAZY_SUBMODULES:
        return _importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'jaxkin' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY_SUBMODULES))


__all__ = [
    "IKResult",
    "IKStatus",
    "JaxkinError",
    "PlanarChain",
    "SpatialChain",
    "SpatialTree",
    "analytic",
    "end_effector",
    "fk",
    "ik",
    "jacobian",
    "jacobians",
    "joint_torques",
    "load",
    "io",
    "planar",
    "shard_batch",
    "plot",
    "sim",
    "traj",
]
