"""jaxkin: differentiable robot kinematics in JAX.

``import jaxkin as jk``. The simulator (MuJoCo) and the plots (matplotlib) load
only when used.
"""

from . import analytic as analytic
from ._errors import JaxkinError as JaxkinError
from ._ik import IKResult as IKResult
from ._ik import ik as ik
from ._kinematics import end_effector as end_effector
from ._kinematics import fk as fk
from ._kinematics import jacobian as jacobian
from ._kinematics import jacobians as jacobians
from ._kinematics import joint_torques as joint_torques
from ._load import load as load
from ._planar import PlanarChain as PlanarChain
from ._planar import planar as planar
from ._spatial import SpatialChain as SpatialChain

__version__ = "0.1.0"

__all__ = [
    "IKResult",
    "JaxkinError",
    "PlanarChain",
    "SpatialChain",
    "analytic",
    "end_effector",
    "fk",
    "ik",
    "jacobian",
    "jacobians",
    "joint_torques",
    "load",
    "planar",
]
