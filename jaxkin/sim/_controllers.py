"""Control laws of the simulated arm, evaluated once per control tick (zero-order hold).

All three take the state measured at the start of the tick and return joint torques
(N m, N for P joints) that are then clipped at the limits and held for the tick's
physics substeps, as a servo's amplifier holds its last command.

- ``"position"``: a PD servo, ``Kp (q_cmd - q) + Kd (qd_cmd - qd)``, like the position
  mode of a smart actuator. Per joint, ``Kp = m w^2`` and ``Kd = 2 m w`` with ``m`` the
  diagonal of the mass matrix (armature included) at the trajectory's first sample:
  critically damped at the closed-loop bandwidth ``w`` for that joint's own inertia.
  Nothing compensates gravity, so a vertical arm sags by about ``g(q) / Kp``.
- ``"computed_torque"``: ``M(q) (qdd_cmd + w^2 e + 2 w ed) + c(q, qd) - f_passive``:
  MuJoCo's mass matrix and bias forces (Coriolis, centrifugal, gravity) of the current
  state and the joint damping cancel the arm's dynamics, so each joint's error
  ``e = q_cmd - q`` decays as a critically damped unit mass at ``w``.
- ``"torque"``: the torques come from the caller (`replay`'s ``tau``), or, when none are
  given, from inverse dynamics of the commanded motion (the same model terms at the
  commanded state): open loop, with no feedback at all.

The bandwidth is ``w = 2 pi rate_hz * BANDWIDTH_FRACTION`` rad/s (5 Hz at a 100 Hz
control rate: ``w T = 0.31``, well inside the stable range of a sampled PD loop, yet
stiff enough that the arm is not limp).
"""

from __future__ import annotations

import math

import jax.numpy as jnp

CONTROLLERS = ("position", "computed_torque", "torque")

#: closed-loop bandwidth as a fraction of the control rate
BANDWIDTH_FRACTION = 1 / 20


def bandwidth(rate_hz: float) -> float:
    """rad/s, the closed-loop natural frequency used at a control rate of `rate_hz`."""
    return 2 * math.pi * rate_hz * BANDWIDTH_FRACTION


def pd_gains(mass_diag, omega):
    """(Kp, Kd), each (n,): critically damped PD gains for joint inertias `mass_diag`."""
    return mass_diag * omega**2, 2.0 * mass_diag * omega


def position(kp, kd, q, qd, q_cmd, qd_cmd):
    """PD servo torques (n,) toward the commanded position and velocity."""
    return kp * (q_cmd - q) + kd * (qd_cmd - qd)


def computed_torque(mass, bias, omega, q, qd, q_cmd, qd_cmd, qdd_cmd):
    """Computed-torque law: (n,) torques from the (n, n) mass matrix and (n,) bias."""
    accel = qdd_cmd + omega**2 * (q_cmd - q) + 2.0 * omega * (qd_cmd - qd)
    return jnp.matmul(mass, accel, precision="highest") + bias
