"""`mjx.step` in two parts, so that a controller reads the model terms the step computes.

A replay's controller needs the mass matrix and the bias forces at the measured state,
which the step's own first stages compute anyway (`stages`); the controller's torque then
enters only the rest of the step (`finish`), since nothing before the actuation reads
``ctrl``. One step so written holds one copy of MuJoCo's position and velocity stages
instead of two, and XLA compiles each copy for seconds on a CPU (arm5's replay kernel:
16 against 8 s; bench/README.md).

``finish(m, stages(m, d))`` is ``mjx.step(m, d)`` (mujoco-mjx 3.17's
``forward.forward`` followed by the integrator) but for the sensors, which never act on
the motion and which a replay does not read; `tests/test_sim_step.py` checks it against
``mjx.step`` for the integrators and with constraints active.
"""

from __future__ import annotations

from ._model import import_mjx


def stages(m, d):
    """The position and velocity stages of a step at `d`'s state: kinematics, the mass
    matrix ``qM``, the constraints, ``qfrc_bias`` and ``qfrc_passive``."""
    mjx = import_mjx()
    return mjx.fwd_velocity(m, mjx.fwd_position(m, d))


def finish(m, d):
    """The rest of the step from `stages`' data: actuation (``ctrl`` read here),
    acceleration, the constraint solver and the integrator of ``m.opt.integrator``."""
    mjx = import_mjx()
    d = mjx.fwd_acceleration(m, mjx.fwd_actuation(m, d))
    if d._impl.efc_J.size == 0:  # no constraint rows: as mjx.forward does
        d = d.replace(qacc=d.qacc_smooth)
    else:
        d = mjx.solve(m, d)
    integrators = {
        mjx.IntegratorType.EULER: mjx.euler,
        mjx.IntegratorType.RK4: mjx.rungekutta4,
        mjx.IntegratorType.IMPLICITFAST: mjx.implicit,
    }
    integrate = integrators.get(m.opt.integrator)
    if integrate is None:
        raise NotImplementedError(f"integrator {m.opt.integrator} is not implemented in MJX")
    return integrate(m, d)
