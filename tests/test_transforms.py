"""JAX transformations: broadcasting equals vmap, jit equals eager, grad through the
geometry matches finite differences, and jitted calls do not retrace."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from oracles import ARM5

import jaxkin as jk

METHODS = ("analytic", "autodiff", "fd")


def everything(chain, q, wrench):
    """Every public kinematics function at once (one compile per chain structure)."""
    out = {"fk": jk.fk(chain, q), "ee": jk.end_effector(chain, q)}
    for m in METHODS:
        out[f"jacobians_{m}"] = jk.jacobians(chain, q, method=m)
    out["jacobian1"] = jk.jacobian(chain, q, frame=1)
    out["torques"] = jk.joint_torques(chain, q, wrench)
    return out


@pytest.fixture(scope="module")
def rpr():
    return jk.planar([0.7, 0.3, 0.4], "RPR", offsets=[0.2, -0.6, 0.1], base=[0.3, -1.0, 0.7])


@pytest.fixture(scope="module")
def arm5():
    return jk.load(ARM5, ee="tool")


# -- broadcasting and vmap ------------------------------------------------------------


def test_planar_broadcasting_equals_vmap(rpr):
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, size=(2, 3, 3))
    wrench = rng.normal(size=(2, 3, 3))
    broadcast = jax.jit(everything)(rpr, q, wrench)
    mapped = jax.jit(jax.vmap(jax.vmap(everything, (None, 0, 0)), (None, 0, 0)))(rpr, q, wrench)
    assert broadcast["fk"].shape == (2, 3, 4, 3)
    assert broadcast["jacobians_fd"].shape == (2, 3, 4, 3, 3)
    assert broadcast["torques"].shape == (2, 3, 3)
    for key in broadcast:
        np.testing.assert_allclose(
            np.asarray(broadcast[key]),
            np.asarray(mapped[key]),
            atol=1e-13,
            rtol=0,
            err_msg=str(key),
        )


def test_spatial_broadcasting_equals_vmap(arm5):
    q = np.random.default_rng(1).uniform(-0.1, 0.2, size=(2, 3, 5))

    def f(chain, q):
        return jk.fk(chain, q), jk.jacobians(chain, q)

    broadcast = jax.jit(f)(arm5, q)
    mapped = jax.jit(jax.vmap(jax.vmap(f, (None, 0)), (None, 0)))(arm5, q)
    assert broadcast[0].shape == (2, 3, 6, 4, 4)
    assert broadcast[1].shape == (2, 3, 6, 6, 5)
    for a, b in zip(broadcast, mapped, strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-13, rtol=0)


def test_vmap_over_chains_of_different_lengths():
    # many arms at once: map over the link lengths (the chain's array leaves)
    lengths = np.array([[1.0, 1.0], [0.5, 2.0], [2.0, 0.1]])
    q = np.array([0.4, -0.9])

    def tip(L):
        return jk.end_effector(jk.planar(L), q)

    got = np.asarray(jax.jit(jax.vmap(tip))(lengths))
    phi = np.cumsum(q)
    for L, pose in zip(lengths, got, strict=True):
        np.testing.assert_allclose(
            pose[:2], L @ np.stack([np.cos(phi), np.sin(phi)], -1), atol=1e-13
        )
        np.testing.assert_allclose(pose[2], phi[-1], atol=1e-13)


# -- jit equals eager -----------------------------------------------------------------


def test_planar_jit_equals_eager(rpr):
    q = np.array([[0.3, 0.2, -1.1], [1.0, -0.4, 0.5]])
    wrench = np.array([0.5, -1.0, 0.25])
    eager = everything(rpr, q, wrench)
    jitted = jax.jit(everything)(rpr, q, wrench)
    assert set(eager) == {"fk", "ee", "jacobian1", "torques"} | {f"jacobians_{m}" for m in METHODS}
    for key in eager:
        # fd divides rounding differences (XLA may fuse and reorder) by 2 eps ~ 1e-5
        atol = 1e-10 if key == "jacobians_fd" else 1e-13
        np.testing.assert_allclose(
            np.asarray(jitted[key]), np.asarray(eager[key]), atol=atol, rtol=0, err_msg=key
        )


# -- grad with respect to the geometry ------------------------------------------------

Q = np.array([0.3, 0.45, -0.8])
W_FK = np.random.default_rng(2).normal(size=(4, 3))
W_JAC = np.random.default_rng(3).normal(size=(3, 3))


def geometry_loss(chain):
    """A scalar that depends on the geometry through fk, a Jacobian and a torque."""
    frames = jk.fk(chain, Q)
    jac = jk.jacobian(chain, Q)
    tau = jk.joint_torques(chain, Q, jnp.array([1.0, -2.0]))
    return jnp.sum(W_FK * frames) + jnp.sum(W_JAC * jac) + jnp.sum(tau**2)


def build(lengths, offsets=(0.2, -0.6, 0.1), base=(0.3, -1.0, 0.7)):
    return jk.planar(lengths, "RPR", offsets=jnp.asarray(offsets), base=jnp.asarray(base))


LOSS = jax.jit(geometry_loss)


def central_gradient(f, x, h=1e-6):
    x = np.asarray(x, float)
    out = np.zeros_like(x)
    for i in range(x.size):
        e = np.zeros_like(x)
        e.flat[i] = h
        out.flat[i] = (f(x + e) - f(x - e)) / (2 * h)
    return out


def test_grad_through_planar_of_traced_lengths():
    lengths = np.array([0.7, 0.3, 0.4])
    grad = np.asarray(jax.jit(jax.grad(lambda L: geometry_loss(build(L))))(lengths))
    assert np.all(np.isfinite(grad))
    want = central_gradient(lambda L: float(LOSS(build(L))), lengths)
    np.testing.assert_allclose(grad, want, rtol=1e-7, atol=1e-8)
    assert np.abs(grad).max() > 0.1


def test_grad_with_respect_to_the_chain_pytree(rpr):
    grad = jax.jit(jax.grad(geometry_loss))(rpr)
    assert isinstance(grad, jk.PlanarChain) and grad.joints == rpr.joints
    for leaf in jax.tree.leaves(grad):
        assert np.all(np.isfinite(np.asarray(leaf)))
    lengths, offsets, base = (np.asarray(x) for x in (rpr.link_lengths, rpr.offsets, rpr.base))
    want_l = central_gradient(lambda L: float(LOSS(build(L, offsets, base))), lengths)
    want_o = central_gradient(lambda o: float(LOSS(build(lengths, o, base))), offsets)
    want_b = central_gradient(lambda b: float(LOSS(build(lengths, offsets, b))), base)
    np.testing.assert_allclose(np.asarray(grad.link_lengths), want_l, rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose(np.asarray(grad.offsets), want_o, rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose(np.asarray(grad.base), want_b, rtol=1e-7, atol=1e-8)
    # the loss does not see the limits or the masses
    np.testing.assert_array_equal(np.asarray(grad.limits), 0.0)
    np.testing.assert_array_equal(np.asarray(grad.link_masses), 0.0)


def test_grad_with_respect_to_spatial_geometry(arm5):
    import mujoco

    q = np.array([0.3, -0.5, 0.1, 1.2, -0.7])
    weights = np.random.default_rng(4).normal(size=3)

    def tip_along(chain):
        return jnp.dot(jk.end_effector(chain, q)[:3, 3], weights)

    grad = jax.jit(jax.grad(tip_along))(arm5)
    assert isinstance(grad, jk.SpatialChain)
    for leaf in jax.tree.leaves(grad):
        assert np.all(np.isfinite(np.asarray(leaf)))
    # The tip is sum_k R_{k-1} A_pos[k] (+ slides): its derivative along A_pos[k] is
    # R_{k-1}^T w, with R_{k-1} the world orientation of frame k - 1 (the world for k = 0),
    # here taken from C MuJoCo: the body that joint k - 1 moves.
    model = mujoco.MjModel.from_xml_path(ARM5)
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    rots = [np.eye(3)] + [data.xmat[model.jnt_bodyid[j]].reshape(3, 3) for j in range(5)]
    want = np.stack([r.T @ weights for r in rots])
    np.testing.assert_allclose(np.asarray(grad.A_pos), want, atol=1e-12)


# -- no retracing ---------------------------------------------------------------------


def test_jit_does_not_retrace_for_new_values():
    traces = []

    @jax.jit
    def kinematics(chain, q):
        traces.append(chain.joints)  # runs only while tracing
        return jk.fk(chain, q), jk.jacobians(chain, q)

    arm = jk.planar([1.0, 0.5, 0.25], "RRP")
    q = np.zeros((2, 3))
    kinematics(arm, q)
    kinematics(arm, q + 0.5)
    kinematics(arm, jnp.ones((2, 3)))
    assert len(traces) == 1
    # same joints, other geometry: the chain's arrays are leaves, not static
    other = jk.planar([2.0, 0.1, 3.0], "RRP", offsets=[0.1, 0.2, 0.3], base=[1.0, 2.0, 3.0])
    frames, _ = kinematics(other, q)
    assert len(traces) == 1
    phi = 3.0 + np.cumsum([0.1, 0.2, 0.3])  # base angle plus offsets (q = 0)
    tip = np.array([1.0, 2.0]) + np.array([2.0, 0.1, 3.0]) @ np.stack(
        [np.cos(phi), np.sin(phi)], -1
    )
    np.testing.assert_allclose(np.asarray(frames[0, -1, :2]), tip, atol=1e-12)
    # other joints are another structure: a new trace (the counter works)
    kinematics(jk.planar([1.0, 0.5, 0.25], "RPP"), q)
    assert len(traces) == 2
    # a new shape of q retraces too
    kinematics(arm, np.zeros((3, 3)))
    assert len(traces) == 3


def test_spatial_jit_equals_eager_and_does_not_retrace(arm5):
    traces = []

    @jax.jit
    def tip(chain, q):
        traces.append(1)
        return jk.end_effector(chain, q)

    q = np.array([0.3, -0.5, 0.1, 1.2, -0.7])
    first = tip(arm5, q)
    eager = jk.end_effector(arm5, q)
    assert eager.shape == (4, 4)
    np.testing.assert_allclose(np.asarray(first), np.asarray(eager), atol=1e-14, rtol=0)
    tip(arm5, q + 0.1)
    moved = dataclasses.replace(arm5, A_pos=arm5.A_pos.at[0].add(jnp.array([1.0, 0.0, 0.0])))
    second = tip(moved, q)
    tip(jk.load(ARM5, ee="tool"), q)  # equal static fields: the same trace
    assert len(traces) == 1
    # moving the base body by +1 m in x moves the tip by +1 m in x
    np.testing.assert_allclose(np.asarray(second - first)[:3, 3], [1.0, 0.0, 0.0], atol=1e-12)
