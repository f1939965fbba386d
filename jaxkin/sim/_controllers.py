"""Control laws of the simulated arm.

Each reads the measured joint state and returns joint torques (N m, N for P joints),
clipped at the limits before they are applied.

- ``"position"``: a PD servo, ``Kp (q_cmd - q) + Kd (qd_cmd - qd)``, like the position
  mode of a smart actuator, whose own loop runs much faster than the commands arrive:
  it runs at every physics substep on the command of the current tick (held). Per
  joint, ``Kp = m w^2`` and ``Kd = 2 m w``, with ``m`` the diagonal of the mass matrix
  (armature included) at the trajectory's first sample: critically damped at ``w`` for
  that joint's own inertia. Nothing compensates gravity, so a vertical arm sags by about
  ``g(q) / Kp``. The log holds the mean torque of the tick's substeps. As an explicit
  PD at the physics step ``h``, it stays stable while the coupling of the joints,
  the largest eigenvalue of ``M^-1 diag(M)``, is below ``1 / (w h)`` (16 at the
  defaults; about 6 for a 2-link arm of equal rods).
- ``"computed_torque"``: ``M(q) (qdd_cmd + w^2 e + 2 w ed) + c(q, qd) - f_passive``,
  evaluated once per tick and held (zero-order hold): MuJoCo's mass matrix, bias forces
  (Coriolis, centrifugal, gravity) and passive forces (joint damping) of the state
  measured at the tick cancel the arm's dynamics, so each joint's error
  ``e = q_cmd - q`` decays as a critically damped unit mass at ``w``.
- ``"torque"``: held per tick; the torques come from the caller (`replay`'s ``tau``),
  or, when none are given, from inverse dynamics of the commanded motion (the same
  model terms at the commanded state, ``M qdd_cmd + c - f_passive``, worked out for
  every tick before the motion, the model's other joints (a gripper's, say) at rest
  where they start): open loop.

The bandwidth is ``w = 2 pi rate_hz * BANDWIDTH_FRACTION`` rad/s (5 Hz at a 100 Hz
control rate: ``w T = 0.31``, well inside the stable range of a sampled loop, yet
stiff enough that the arm is not limp: a 1 m, 1 kg/m two-link arm held horizontal
sags by about 10 mrad under the servo).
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
