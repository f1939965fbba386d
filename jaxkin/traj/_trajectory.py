"""The `Trajectory` container: samples of a joint motion at a fixed rate."""

from __future__ import annotations

import dataclasses

import jax


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """A joint motion sampled at a fixed rate (a pytree; time-major).

    A batch of trajectories of equal length stacks every field on a leading axis
    (``t (B, T)``, ``q (B, T, n)``, ...), as `jax.vmap` returns them.

    Attributes:
        t: (T,) seconds, sample times, starting at 0, spaced 1 / rate_hz.
        q: (T, n) joint positions (radians or meters) at `t`.
        qd: (T, n) joint velocities (per second), the exact derivative of the
            time-scaled path at `t` (not a finite difference of `q`); for a workspace
            path (`through_workspace_points`), J^+ times the tip's path velocity.
        qdd: (T, n) joint accelerations (per second squared), likewise.
    """

    t: jax.Array
    q: jax.Array
    qd: jax.Array
    qdd: jax.Array

    @property
    def steps(self) -> int:
        """T, the number of samples."""
        return self.q.shape[-2]

    @property
    def dof(self) -> int:
        """n, the number of joints."""
        return self.q.shape[-1]


jax.tree_util.register_dataclass(Trajectory, data_fields=["t", "q", "qd", "qdd"], meta_fields=[])
