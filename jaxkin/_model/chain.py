"""The chain interface: what every robot model gives the rest of jaxkin.

Kinematics, IK, trajectories, the simulator and the plots ask a model only what this
class lists; none of them tests which kind of model it is. A model (`PlanarChain`,
`SpatialChain`, a kinematic tree) subclasses `Chain`, is a frozen dataclass registered
as a pytree (geometry as arrays, structure static), and implements every method below.

Shapes: n joints, F = n + 1 frames; a pose is ``pose_shape`` ((3,) planar [x, y,
theta], (4, 4) spatial); a twist or Jacobian row block has ``task_dim`` rows (planar
(vx, vy, omega), spatial (v, omega) in the base frame); a position has
``position_dim`` entries. A target is a position or a pose ("position" / "pose" kind).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .._errors import JaxkinError


class Part(NamedTuple):
    """One independent part of a model (`Chain.parts`).

    Attributes:
        tree: the part as a model of its own (its joints, limits and end effectors).
        joints: (n_p,) int, where the part's joints sit in the whole model's q.
        ees: (k_p,) int, where the part's end effectors sit in the whole model's end
            effectors (a serial chain: [0]).
    """

    tree: Chain
    joints: np.ndarray
    ees: np.ndarray


class Chain:
    """Base of every model. Attributes every model has: ``joints`` (a string of "R" and
    "P", static), ``limits`` ((n, 2) array, +-inf where unlimited); class constants
    ``task_dim``, ``position_dim``, ``pose_shape``, ``wrench_sizes``."""

    task_dim: int
    position_dim: int
    pose_shape: tuple[int, ...]
    #: lengths a wrench may have: a force, or a force and a moment
    wrench_sizes: tuple[int, int]
    #: the end-effector axes of a pose, a target, a Jacobian or an error norm: () for a
    #: serial chain's one end effector, (k,) for a tree's k end effectors
    ee_shape: tuple[int, ...] = ()

    @property
    def dof(self) -> int:
        return len(self.joints)

    @property
    def frame_count(self) -> int:
        """F, the number of frames of `_frames`; the end effectors are the last
        ``prod(ee_shape)`` of them."""
        return self.dof + 1

    def draw_order(self) -> tuple[int, ...]:
        """The frames a plot joins with one line, base first (-1 stands for the base); the
        last is the end effector whose path is drawn. A serial chain: every frame in turn."""
        return tuple(range(-1, self.frame_count))

    def parts(self) -> tuple[Part, ...]:
        """The model split into parts that share no joint, each solvable by IK on its own
        (a tree's groups of end effectors, `SpatialTree.parts`); a serial chain is one
        part, itself."""
        return (Part(self, np.arange(self.dof), np.arange(math.prod(self.ee_shape))),)

    @property
    def revolute(self) -> np.ndarray:
        """(n,) bool, True for R joints (static)."""
        return np.array([j == "R" for j in self.joints])

    @property
    def periodic(self) -> np.ndarray:
        """(n,) bool, True for joints whose every kinematic quantity repeats when the joint
        turns by 2 pi (static): the R joints. IK wraps such a joint round where its
        limits hold a whole turn (`jaxkin._ik.lm.wrapping`)."""
        return self.revolute

    # -- kinematics kernels: q (..., n), already checked --------------------------------

    def _frames(self, q):
        """(..., F, *pose_shape) poses of all frames."""
        raise NotImplementedError

    def _jacobians(self, q):
        """(..., F, task_dim, n) geometric Jacobians of all frames."""
        raise NotImplementedError

    def _end_effector(self, q):
        """(..., *pose_shape) the end-effector pose."""
        return self._frames(q)[(..., -1) + (slice(None),) * len(self.pose_shape)]

    def _ee_pose_jacobian(self, q):
        """The end-effector pose and its (..., task_dim, n) Jacobian, sharing one fk."""
        raise NotImplementedError

    def _residual_last(self, kind: str, target, q):
        """`target_error` (m, B) and `task_jacobian` (m, n, B) of targets (B, ...) at
        q (B, n), the batch last: the layout of the IK work queue (`jaxkin._ik.queue`).
        This default transposes them; a chain whose kernels keep the batch last gives
        them directly."""
        pose, jac = self._ee_pose_jacobian(q)
        e = self.target_error(kind, target, pose)
        return e.T, jnp.transpose(self.task_jacobian(kind, jac), (1, 2, 0))

    # -- poses ----------------------------------------------------------------------------

    def position(self, pose):
        """(..., position_dim) the positions of (..., *pose_shape) poses."""
        raise NotImplementedError

    def base_position(self) -> np.ndarray:
        """(position_dim,) where the chain is attached (the first point a plot draws)."""
        raise NotImplementedError

    def twist_rows(self, pose, dpose):
        """(..., task_dim) Jacobian rows from poses and their derivatives along one
        direction (finite differences and autodiff)."""
        raise NotImplementedError

    def pose_difference(self, a, b):
        """a - b for poses, angles wrapped where a pose holds one (finite differences)."""
        return a - b

    # -- targets --------------------------------------------------------------------------

    def target_kind(self, target, name: str = "target") -> tuple[str, int]:
        """("position" | "pose", the number of trailing axes of one target); a
        `JaxkinError` naming `name` for any other shape."""
        raise NotImplementedError

    def check_target(self, target, kind: str, name: str = "target") -> None:
        """Host-side checks of concrete targets beyond their shape (default: none)."""

    def target_stats(self, target, kind: str):
        """`check_target`'s checks as a few numbers per pose, traced: k (P,) arrays of
        the P poses of `target`, whose maxima over P `judge_target_stats` judges, or None
        where there is nothing to check. A check of targets on an accelerator computes
        them there (`jaxkin._ik.checks`), and only the k maxima come to the host."""
        return None

    def judge_target_stats(self, stats, kind: str, dtype, name: str = "target") -> None:
        """Raise as `check_target` would, from the maxima (k,) of `target_stats` (a NumPy
        array) of targets of `dtype`."""

    def target_error(self, kind: str, target, pose):
        """The residual rows e (..., m) = target - pose, whose derivative along q is
        ``-task_jacobian(kind, jacobian)``: per end effector (in the order of `ee_shape`)
        its position_dim position rows, then for a pose its rotation rows (task_dim in
        all)."""
        raise NotImplementedError

    def task_rows(self, kind: str) -> slice:
        """The rows of one end effector's Jacobian that a target of this kind constrains."""
        return slice(None) if kind == "pose" else slice(0, self.position_dim)

    def task_jacobian(self, kind: str, jac):
        """(..., m, n) the Jacobian of the residual rows of `target_error` (same order,
        with the sign of -de/dq), from the (..., *ee_shape, task_dim, n) Jacobian of
        `_ee_pose_jacobian`."""
        return jac[..., self.task_rows(kind), :]

    def goal(self, kind: str, pose):
        """A pose in the format of a target of `kind` (a position or the pose itself)."""
        return pose if kind == "pose" else self.position(pose)

    def interpolate(self, kind: str, a, b, s):
        """The target a fraction s (a scalar, exact at 0 and 1) of the straight way from
        target a to target b (a geodesic for orientations)."""
        raise NotImplementedError

    def path_tangent(self, kind: str, a, b):
        """d interpolate(a, b, s) / ds in the coordinates of the Jacobian rows."""
        raise NotImplementedError

    def reach(self):
        """A scalar at least 1 and at least the chain's reach from its base (meters): the
        span of random seeds of unlimited slides."""
        raise NotImplementedError

    def reach_bound(self):
        """(anchor (*ee_shape, position_dim), radius (*ee_shape,)): every end-effector
        position lies within radius (meters) of its anchor, whatever q; a proven bound, not
        a tight one (default: none, an infinite radius). `IKStatus.BEYOND_REACH` uses it."""
        return jnp.zeros(self.ee_shape + (self.position_dim,)), jnp.full(self.ee_shape, jnp.inf)

    # -- simulation -----------------------------------------------------------------------

    def mujoco_model(self, *, gravity=True, torque_limit=None):
        """(`mujoco.MjModel`, joint names): the arm as MuJoCo simulates it, with one motor
        (gear 1) per joint in the chain's order, clipped at `torque_limit` (n,), and
        the names of the chain's joints in that model."""
        raise NotImplementedError


def check_chain(chain) -> None:
    """A `JaxkinError` unless `chain` is a model (from `jk.planar` or `jk.load`)."""
    if not isinstance(chain, Chain):
        raise JaxkinError(
            f"chain: expected a chain from jk.planar or jk.load, got {type(chain).__name__}"
        )
