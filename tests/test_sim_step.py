"""The replay's physics step in two parts (`jaxkin.sim._step`) is `mjx.step`.

Reference: `mjx.step` itself, on a one-joint arm written here whose joint starts past its
limit (so that the constraint solver runs) under the "implicitfast" integrator (the one
robot files often name). The Euler integrator without constraints is checked against C
MuJoCo by test_sim_replay's replays (1e-9).
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxkin.sim import _step
from jaxkin.sim._model import import_mjx

ARM = """
<mujoco>
  <option integrator="implicitfast"/>
  <worldbody>
    <body>
      <joint name="j" type="hinge" axis="0 1 0" range="-0.5 0.5" damping="0.1"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02" mass="1"/>
    </body>
  </worldbody>
  <actuator><motor joint="j"/></actuator>
</mujoco>
"""


def test_stages_then_finish_is_mjx_step():
    mjx = import_mjx()
    model = mujoco.MjModel.from_xml_string(ARM)
    mx = mjx.put_model(model)
    d = mjx.make_data(mx).replace(
        qpos=jnp.array([0.6]), qvel=jnp.array([0.5]), ctrl=jnp.array([0.2])
    )
    want, got = jax.jit(lambda d: (mjx.step(mx, d), _step.finish(mx, _step.stages(mx, d))))(d)
    assert float(want.qfrc_constraint[0]) < -1.0  # the limit pushes back: the solver ran
    for name in ("qpos", "qvel", "qacc", "qacc_warmstart", "qfrc_constraint", "time", "qfrc_bias"):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
    assert not np.array_equal(want.qpos, d.qpos)  # it stepped
