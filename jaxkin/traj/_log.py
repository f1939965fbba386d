"""The `Replay` container: what a simulated (or real) arm did under a trajectory."""

from __future__ import annotations

import dataclasses

import jax


@dataclasses.dataclass(frozen=True)
class Replay:
    """The log of a replayed trajectory (a pytree; time-major).

    Row k holds the command sent at tick k and the state measured just before the
    step that command drives, so ``q[k]`` is compared with ``q_cmd[k]``. A batch
    of replays stacks every field on a leading axis.

    Attributes:
        t: (T,) seconds, tick times.
        q_cmd: (T, n) commanded joint positions.
        q: (T, n) measured joint positions.
        qd: (T, n) measured joint velocities.
        tau: (T, n) newton-meters (newtons for prismatic joints), the torque
            actually applied during tick k, after clipping at the limits.
        ee: (T, d) the measured end-effector position (d = 2 planar, 3 spatial), meters.
        ee_cmd: (T, d) the commanded end-effector position, meters.
        tau_limit: (n,) the torque limit of each joint (inf where unlimited), so a
            plot can mark where `tau` saturates.
    """

    t: jax.Array
    q_cmd: jax.Array
    q: jax.Array
    qd: jax.Array
    tau: jax.Array
    ee: jax.Array
    ee_cmd: jax.Array
    tau_limit: jax.Array


jax.tree_util.register_dataclass(
    Replay,
    data_fields=["t", "q_cmd", "q", "qd", "tau", "ee", "ee_cmd", "tau_limit"],
    meta_fields=[],
)
