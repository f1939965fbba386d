"""fk at huge joint angles (up to 1e9 rad and beyond), float32 and float64.

The references are independent of jaxkin's sine: NumPy's (libm) sin and cos in float64
of the very angles jaxkin forms (the float32 sums of the joint values), and C MuJoCo's
`mj_kinematics` for a loaded chain. Before the range check in `jaxkin._math.trig.sincos`,
the float32 2R tip at q = 1e9 landed thousands of meters from the base.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import jaxkin as jk
from jaxkin._math.trig import POLY_RANGE, sincos
from jaxkin._model.load import compile_model

ARM5 = "tests/models/arm5.xml"
ANGLES = [0.3, -2.0, 5e3, 1e5, -3.3e6, 1e8, 1e9, -1e9, 2.5e12, 3e38]


def _cast(chain, dtype):
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), chain)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_sincos_matches_numpy_at_any_angle(dtype):
    x = np.array(ANGLES + ([-1.7e308, 1e300] if dtype == np.float64 else []), dtype)
    s, c = (np.asarray(a, np.float64) for a in sincos(jnp.asarray(x)))
    eps = np.finfo(dtype).eps
    np.testing.assert_allclose(s, np.sin(x.astype(np.float64)), rtol=0, atol=2 * eps)
    np.testing.assert_allclose(c, np.cos(x.astype(np.float64)), rtol=0, atol=2 * eps)
    # the polynomial path still serves ordinary angles, and agrees with libm there
    small = np.linspace(-POLY_RANGE, POLY_RANGE, 101, endpoint=False).astype(dtype)
    s, _ = sincos(jnp.asarray(small))
    np.testing.assert_allclose(np.asarray(s), np.sin(small.astype(np.float64)), atol=2 * eps)


def test_sincos_non_finite_and_batched():
    s, c = sincos(jnp.array([np.nan, np.inf, -np.inf, 1.0], jnp.float32))
    assert np.isnan(np.asarray(s[:3])).all() and np.isnan(np.asarray(c[:3])).all()
    np.testing.assert_allclose(float(s[3]), np.sin(1.0), atol=1e-7)
    # under vmap the batch is checked whole: one huge row does not spoil the others
    x = jnp.array([[0.5, 1.0], [1e9, 2.0]], jnp.float32)
    vs, vc = jax.vmap(sincos)(x)
    xs = np.asarray(x, np.float64)
    np.testing.assert_allclose(np.asarray(vs), np.sin(xs), atol=3e-7)
    np.testing.assert_allclose(np.asarray(vc), np.cos(xs), atol=3e-7)
    # the derivative is (cos x, -sin x) of the same values, at huge angles too
    ds = jax.vmap(jax.grad(lambda t: sincos(t)[0]))(x[1])
    np.testing.assert_allclose(np.asarray(ds), np.cos(xs[1]), atol=3e-7)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_planar_fk_at_huge_angles_matches_numpy(dtype):
    arm = jk.planar(np.array([1.0, 0.5], dtype))
    q = np.array([[a, b] for a in ANGLES[:-1] for b in (0.25, -1e9)], dtype)
    th = np.cumsum(q, axis=-1, dtype=dtype).astype(np.float64)  # the angles jaxkin forms
    tip = np.asarray(jk.end_effector(arm, q), np.float64)
    ref = np.stack(
        [np.cos(th) @ [1.0, 0.5], np.sin(th) @ [1.0, 0.5]],
        axis=-1,
    )
    atol = 8 * np.finfo(dtype).eps
    np.testing.assert_allclose(tip[:, :2], ref, rtol=0, atol=atol)
    assert np.hypot(tip[:, 0], tip[:, 1]).max() <= 1.5 + atol


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_spatial_fk_at_huge_angles_matches_mujoco(dtype):
    chain = _cast(jk.load(ARM5, ee="tool"), dtype)
    model = compile_model(ARM5)
    revolute = np.array([k == "R" for k in chain.joints])
    big = np.array([1e9, -3e7, 0.0, 2.5e12, 1e5])
    q = np.where(revolute, big, 0.05).astype(dtype)
    frames = np.asarray(jk.fk(chain, q), np.float64)
    # MuJoCo, given the angles jaxkin turns by (q - ref rounded in `dtype`)
    refs = np.asarray(chain.refs)
    theta = (q - refs.astype(dtype)).astype(np.float64)
    d = mujoco.MjData(model)
    for k, name in enumerate(chain.joint_names):
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        d.qpos[model.jnt_qposadr[j]] = theta[k] + model.qpos0[model.jnt_qposadr[j]]
    mujoco.mj_kinematics(model, d)
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tool")
    tol = 2e-6 if dtype == np.float32 else 1e-9
    np.testing.assert_allclose(frames[-1, :3, 3], d.site_xpos[sid], rtol=0, atol=tol)
    np.testing.assert_allclose(frames[-1, :3, :3], d.site_xmat[sid].reshape(3, 3), rtol=0, atol=tol)
    rot = frames[:, :3, :3]
    np.testing.assert_allclose(
        rot @ np.swapaxes(rot, -1, -2), np.broadcast_to(np.eye(3), rot.shape), atol=tol
    )
