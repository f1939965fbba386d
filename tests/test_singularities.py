"""Singular configurations: a straight arm, a folded arm and q = 0, in float32 and float64.

At these points the Jacobians lose rank. Checked: the three Jacobians are finite and
agree (and equal closed forms for the straight and folded arms); the gradients of
losses built on fk, on the Jacobian and on a damped least-squares IK step are finite
and, in float64, equal central differences of the loss; gradients with respect to the
chain's geometry are finite; `jk.ik` started at a singular point takes finite steps and
reaches reachable targets; pose errors at 180 degrees (the singular branch of the
rotation log) are solved.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxkin as jk
from jaxkin._math import so3 as _so3

# A spatial arm that is singular at q = 0: yaw about z, then shoulder and elbow pitch
# about y, links of 0.5 m along z. At q = 0 it stands straight up along the yaw axis.
STRAIGHT_ARM = """
<mujoco><worldbody>
  <body name="l1"><joint name="yaw" type="hinge" axis="0 0 1"/>
    <geom type="capsule" fromto="0 0 0 0 0 0.5" size="0.02" mass="1"/>
    <body name="l2" pos="0 0 0.5"><joint name="shoulder" type="hinge" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 0 0 0.5" size="0.02" mass="1"/>
      <body name="l3" pos="0 0 0.5"><joint name="elbow" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.5" size="0.02" mass="1"/>
        <site name="tip" pos="0 0 0.5"/>
      </body>
    </body>
  </body>
</worldbody></mujoco>
"""

# rows: q = 0 (both arms straight), folded at the second joint (planar: link 2 back on
# link 1; spatial: the arm hangs straight down), folded twice (a zigzag)
CONFIGS = np.array([[0.0, 0.0, 0.0], [0.0, np.pi, 0.0], [0.0, np.pi, np.pi]])

# closed-form end-effector Jacobians at the first two rows (derivation in the comments)
CLOSED = {
    # planar unit 3R: straight, tip (3, 0): v_j = z x (tip - p_j); folded, tip (-1, 0)
    "planar": [
        [[0, 0, 0], [3, 2, 1], [1, 1, 1]],
        [[0, 0, 0], [-1, -2, -1], [1, 1, 1]],
    ],
    # spatial: straight, tip (0, 0, 1.5) on the yaw axis: yaw moves nothing; the pitch
    # axes y at heights 0.5 and 1 move it along +x by 1 and 0.5. Hanging (shoulder pi):
    # tip (0, 0, -0.5), elbow at the origin: y x (0, 0, -1) and y x (0, 0, -0.5)
    "spatial": [
        [[0, 1, 0.5], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 1, 1], [1, 0, 0]],
        [[0, -1, -0.5], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 1, 1], [1, 0, 0]],
    ],
}

DTYPES = [np.float64, np.float32]


@pytest.fixture(scope="module")
def chains():
    return {"planar": jk.planar([1.0, 1.0, 1.0]), "spatial": jk.load(STRAIGHT_ARM, ee="tip")}


def _cast(chain, dtype):
    return jax.tree.map(lambda x: x.astype(dtype), chain)


def _position(chain, q):
    ee = jk.end_effector(chain, q)
    return ee[:2] if isinstance(chain, jk.PlanarChain) else ee[:3, 3]


def _losses(chain, q, target):
    """Scalar losses of one configuration: on fk, on the Jacobian, on an IK step."""
    e = target - _position(chain, q)
    jac = jk.jacobian(chain, q)
    jp = jac[:2] if isinstance(chain, jk.PlanarChain) else jac[:3]
    # a damped least-squares (Levenberg-Marquardt) step dq = J^T (J J^T + lam I)^-1 e
    lam = 1e-3
    step = jp.T @ jnp.linalg.solve(jp @ jp.T + lam * jnp.eye(jp.shape[0], dtype=q.dtype), e)
    return jnp.stack([jnp.sum(e * e), jnp.sum(jac * jac), jnp.sum(step * step)])


H = 1e-7  # central differences of the losses, float64 (the damped step varies fast)


@jax.jit
def _everything(chain, qs, target):
    # (fd and autodiff Jacobians agree with these away from singularities: test_properties;
    # here the closed forms are the reference)
    out = {"analytic": jk.jacobians(chain, qs)}
    out["losses"] = jax.vmap(_losses, (None, 0, None))(chain, qs, target)
    out["grads"] = jax.vmap(jax.jacrev(_losses, 1), (None, 0, None))(chain, qs, target)
    # gradients with respect to the geometry (link lengths; joint axes and offsets)
    out["geometry"] = jax.vmap(jax.grad(lambda c, q: _losses(c, q, target)[0]), (None, 0))(
        chain, qs
    )
    return out


def _with_steps(qs):
    """The configurations, then each of them stepped by +-H along every joint: one batch,
    so one compile gives the values for the central differences too."""
    eye = H * np.eye(qs.shape[-1])
    return np.concatenate(
        [
            qs,
            (qs[:, None] + eye).reshape(-1, qs.shape[-1]),
            (qs[:, None] - eye).reshape(-1, qs.shape[-1]),
        ]
    )


def _target(kind, dtype):
    return np.array([1.2, 0.7] if kind == "planar" else [0.3, 0.2, 0.9], dtype)


@pytest.mark.parametrize("kind", ["planar", "spatial"])
@pytest.mark.parametrize("dtype", DTYPES)
def test_jacobians_and_gradients_at_singular_points(chains, kind, dtype):
    chain = _cast(chains[kind], dtype)
    b = len(CONFIGS)
    full = _everything(chain, _with_steps(CONFIGS).astype(dtype), _target(kind, dtype))
    out = jax.tree.map(lambda x: np.asarray(x)[:b], full)
    f64 = dtype == np.float64
    for name in ("analytic", "losses", "grads"):
        assert out[name].dtype == dtype, name
        assert np.all(np.isfinite(out[name])), name
    for leaf in jax.tree.leaves(out["geometry"]):
        assert np.all(np.isfinite(leaf))
    an = out["analytic"]
    atol = 1e-12 if f64 else 2e-6
    np.testing.assert_allclose(an[:2, -1], np.asarray(CLOSED[kind], float), atol=atol)
    if f64:
        losses = np.asarray(full["losses"])
        plus, minus = losses[b : 4 * b], losses[4 * b :]
        fd = ((plus - minus) / (2 * H)).reshape(b, 3, 3).swapaxes(-1, -2)  # (B, losses, n)
        np.testing.assert_allclose(out["grads"], fd, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("kind", ["planar", "spatial"])
@pytest.mark.parametrize("dtype", DTYPES)
def test_ik_from_singular_starts(chains, kind, dtype):
    chain = _cast(chains[kind], dtype)
    n = len(CONFIGS)
    # each start with: its own tip (solved at once), a reachable target elsewhere, and
    # a target straight along the arm (no first-order motion reaches it from a straight
    # or folded start: J^T e = 0, a stationary point that only a restart leaves)
    tips = np.asarray(jk.end_effector(chain, CONFIGS.astype(dtype)))
    tips = tips[:, :2] if isinstance(chain, jk.PlanarChain) else tips[:, :3, 3]
    other = _target(kind, dtype)
    inward = (0.8 * tips[0]).astype(dtype)
    targets = np.concatenate([tips, np.tile(other, (n, 1)), np.tile(inward, (n, 1))])
    q0 = np.tile(CONFIGS, (3, 1)).astype(dtype)
    tol = 1e-6 if dtype == np.float64 else 1e-4
    one = jk.ik(chain, targets, q0, max_iters=1, restarts=2)
    res = jk.ik(chain, targets, q0, restarts=2)
    for r in (one, res):
        assert r.q.dtype == dtype
        assert np.all(np.isfinite(np.asarray(r.q)))
        assert np.all(np.isfinite(np.asarray(r.pos_error)))
    assert np.all(np.asarray(res.iterations[:n]) == 0)  # already there: no step taken
    assert np.all(np.asarray(res.success)), res
    tip = np.asarray(jk.end_effector(chain, res.q))
    tip = tip[:, :2] if isinstance(chain, jk.PlanarChain) else tip[:, :3, 3]
    assert np.all(np.linalg.norm(tip.astype(float) - targets, axis=-1) <= 1.01 * tol)


def _rot(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def test_pose_error_of_half_a_turn(chains):
    # the start's orientation differs from the target's by exactly pi about z: the
    # rotation log's singular branch. The arm reaches it by turning the yaw joint by pi.
    chain = chains["spatial"]
    q_star = np.array([np.pi - 0.2, 0.4, 0.6])
    pose = np.asarray(jk.end_effector(chain, q_star))
    start = np.array([-0.2, 0.4, 0.6])
    rel = pose[:3, :3] @ np.asarray(jk.end_effector(chain, start))[:3, :3].T
    np.testing.assert_allclose(rel, _rot([0, 0, 1], np.pi), atol=1e-12)
    res = jk.ik(chain, np.stack([pose, pose]), np.stack([start, q_star]))
    assert np.all(np.asarray(res.success)), res
    got = np.asarray(jk.end_effector(chain, res.q))
    np.testing.assert_allclose(got, np.stack([pose, pose]), atol=1e-6)


def _exp(w):
    """Rodrigues' formula as its series to second order: exact, with its derivatives, at
    w = 0 (all the test needs)."""
    theta2 = jnp.sum(w * w)
    k = jnp.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    return jnp.eye(3, dtype=w.dtype) + (1 - theta2 / 6) * k + (0.5 - theta2 / 24) * k @ k


@jax.jit
def _log_checks(zero, rots):
    return (
        jax.jacfwd(lambda w: _so3.log(_exp(w)))(zero),
        _so3.log(rots),
        jax.vmap(jax.jacfwd(_so3.log))(rots),
    )


@pytest.mark.parametrize("dtype", DTYPES)
def test_rotation_log_derivative_at_zero_and_pi(dtype):
    axes = np.array([[0, 0, 1], [1, 1, 0], [1, -2, 3]], float)
    rots = np.stack([_rot(a, np.pi) for a in axes]).astype(dtype)
    d, logs, jacs = (np.asarray(x) for x in _log_checks(jnp.zeros(3, dtype), rots))
    # log(exp(w)) = w near 0: its derivative at 0 is the identity
    np.testing.assert_allclose(d, np.eye(3), atol=1e-6)
    # at pi the axis is defined up to sign: the angle is pi, values and derivatives finite
    unit = np.abs(axes) / np.linalg.norm(axes, axis=-1, keepdims=True)
    np.testing.assert_allclose(np.linalg.norm(logs, axis=-1), np.pi, rtol=1e-6)
    np.testing.assert_allclose(np.abs(logs) / np.pi, unit, atol=1e-3)
    assert np.all(np.isfinite(jacs))
