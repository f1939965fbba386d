"""The `Trajectory` container: samples of a joint motion at a fixed rate."""

from __future__ import annotations

import dataclasses
import numbers

import jax

from .. import _validate as v
from .._errors import JaxkinError
from ._profiles import check_positive


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """A joint motion sampled at a fixed rate (a pytree; time-major).

    A batch of trajectories of equal length stacks every field on a leading axis
    (``t (B, T)``, ``q (B, T, n)``, ...), as `jax.vmap` returns them; `rate_hz` is
    shared by the batch.

    Attributes:
        t: (T,) seconds, sample times, starting at 0, spaced 1 / rate_hz.
        q: (T, n) joint positions (radians or meters) at `t`.
        qd: (T, n) joint velocities (per second), the exact derivative of the
            time-scaled path at `t` (not a finite difference of `q`); for a workspace
            path (`through_workspace_points`), J^+ times the tip's path velocity.
        qdd: (T, n) joint accelerations (per second squared), likewise.
        rate_hz: samples per second (a positive Python float), or None when unknown.
            Static metadata, not an array: it is part of the pytree's structure, so it
            stays a concrete number under `jax.jit` and `jax.vmap` (where `t` is
            traced), and `jk.sim.replay` reads the control rate from it. The
            `jk.traj` constructors set it; a `Trajectory` built by hand without it has
            its rate read from a concrete `t`.
    """

    t: jax.Array
    q: jax.Array
    qd: jax.Array
    qdd: jax.Array
    rate_hz: float | None = None

    def __post_init__(self):
        if self.rate_hz is not None:
            object.__setattr__(self, "rate_hz", _check_rate(self.rate_hz))

    @property
    def steps(self) -> int:
        """T, the number of samples."""
        return self.q.shape[-2]

    @property
    def dof(self) -> int:
        """n, the number of joints."""
        return self.q.shape[-1]


def _check_rate(rate_hz) -> float:
    """`rate_hz` as a positive finite Python float: a static number, not an array."""
    what = "samples per second, a static Python number"
    if not isinstance(rate_hz, numbers.Real):
        got = v.describe(rate_hz)
        raise JaxkinError(f"rate_hz: expected a positive finite number ({what}), got {got}")
    return check_positive(rate_hz, "rate_hz", what)


jax.tree_util.register_dataclass(
    Trajectory, data_fields=["t", "q", "qd", "qdd"], meta_fields=["rate_hz"]
)
