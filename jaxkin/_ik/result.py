"""`IKResult`: what `jk.ik` returns."""

from __future__ import annotations

import dataclasses

import jax


@dataclasses.dataclass(frozen=True)
class IKResult:
    """The outcome of `jk.ik` (a pytree), batch shape (...) of the targets.

    Attributes:
        q: (..., n) the solution, or the closest configuration found.
        success: (...) bool: errors under `tol` and, with `limits=True`, joints within
            their limits; computed from the final errors, never claimed by the solver.
        pos_error: (...) meters, |target position - end-effector position|.
        rot_error: (...) radians, the angle between target and end-effector
            orientation (0 for position targets).
        iterations: (...) int, iterations used (all seeds together).
        status: (...) int8, why the solve ended: a `jk.IKStatus` code (CONVERGED where
            `success`; else STALLED, BEYOND_REACH, LIMIT_BLOCKED or NONFINITE).
    """

    q: jax.Array
    success: jax.Array
    pos_error: jax.Array
    rot_error: jax.Array
    iterations: jax.Array
    status: jax.Array


jax.tree_util.register_dataclass(
    IKResult,
    data_fields=["q", "success", "pos_error", "rot_error", "iterations", "status"],
    meta_fields=[],
)
