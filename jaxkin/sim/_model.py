"""The simulated arm: the chain's MuJoCo model (`Chain.mujoco_model`, built in
`jaxkin._model.mjcf`) at the replay's time step, and the MJX import."""

from __future__ import annotations

import contextlib
import io


def arm_model(chain, *, gravity=True, torque_limit=None, timestep=0.002):
    """The `mujoco.MjModel` that `replay` simulates for a chain.

    **Arguments:**

    - `chain`: a `PlanarChain` (see `jaxkin._model.mjcf.planar_mjcf`) or a `SpatialChain`
      from `jk.load` (see `jaxkin._model.mjcf.loaded_model`).
    - `gravity`, `torque_limit`: as for `planar_mjcf`.
    - `timestep`: seconds per physics step.

    **Returns:** `(model, qpos_adr, dof_adr)`: the model and the (n,) indices of the
    chain's joints in ``qpos`` and ``qvel``; motor i drives chain joint i.
    """
    import mujoco

    model, names = chain.mujoco_model(gravity=gravity, torque_limit=torque_limit)
    model.opt.timestep = timestep
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) for name in names]
    return (
        model,
        tuple(int(model.jnt_qposadr[j]) for j in ids),
        tuple(int(model.jnt_dofadr[j]) for j in ids),
    )


def import_mjx():
    """`mujoco.mjx`, without the note it prints when the optional Warp backend is absent."""
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx
    return mjx
