"""Jacobians: the three methods against each other and against independent references.

References: the complex-step derivative of a NumPy closed form (planar), C MuJoCo's
``mj_jac`` (the spatial test model), the exact central-difference error of a rotation
(``sin(eps) / eps``), and the time derivative of the pose along a joint path.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from oracles import ARM5
from planar_specs import PLANAR_SPECS

import jaxkin as jk


def _everything(chain, q):
    out = {m: jk.jacobians(chain, q, method=m) for m in ("analytic", "autodiff", "fd")}
    out["fk"] = jk.fk(chain, q)
    return out


# One compile per chain structure, shape and dtype gives fk and all three Jacobians:
# far cheaper than compiling each separately, or than eager op-by-op dispatch.
EVERYTHING = jax.jit(_everything)
FD_STEP = jax.jit(jk.jacobians, static_argnames=("method", "eps"))


def jacobians(chain, q, method="analytic"):
    return np.asarray(EVERYTHING(chain, q)[method])


def fk(chain, q):
    return np.asarray(EVERYTHING(chain, q)["fk"])


PLANAR = PLANAR_SPECS


def spec_arrays(spec, dtype=np.float64):
    n = len(spec["lengths"])
    lengths = np.asarray(spec["lengths"], dtype)
    offsets = np.asarray(spec.get("offsets", np.zeros(n)), dtype)
    base = np.asarray(spec.get("base", np.zeros(3)), dtype)
    return lengths, spec["joints"], offsets, base


def make_planar(spec, dtype=np.float64):
    lengths, joints, offsets, base = spec_arrays(spec, dtype)
    return jk.planar(lengths, joints, offsets=offsets, base=base)


def closed_form_frames(lengths, joints, offsets, base, q):
    """(n+1, 3) poses from cumulative angles and sums of link and slide vectors."""
    rev = np.array([j == "R" for j in joints])
    phi = base[2] + np.cumsum(np.where(rev, q, 0.0) + offsets)
    u = np.stack([np.cos(phi), np.sin(phi)], -1)
    slide = np.where(rev, 0.0, q)[:, None] * u
    link = np.asarray(lengths)[:, None] * u
    pos = (
        base[:2] + np.concatenate([np.zeros((1, 2)), np.cumsum(link, 0)[:-1]]) + np.cumsum(slide, 0)
    )
    tip = base[:2] + link.sum(0) + slide.sum(0)
    return np.concatenate(
        [np.concatenate([pos, tip[None]]), np.concatenate([phi, phi[-1:]])[:, None]], -1
    )


def complex_step_jacobians(spec, q, h=1e-30):
    """(n+1, 3, n) derivatives of the closed form, exact to rounding (complex step)."""
    lengths, joints, offsets, base = spec_arrays(spec)
    n = len(joints)
    cols = []
    for j in range(n):
        qc = np.asarray(q, complex) + 1j * h * np.eye(n)[j]
        cols.append(closed_form_frames(lengths, joints, offsets, base.astype(complex), qc).imag / h)
    return np.stack(cols, -1)


# One batch size everywhere: eager dispatch compiles each operation once per shape.
B = 8


def random_q(n, seed, batch=B):
    return np.random.default_rng(seed).uniform(-1.5, 1.5, size=(batch, n))


# -- planar ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(PLANAR))
def test_planar_methods_agree_with_complex_step(name):
    spec = PLANAR[name]
    chain = make_planar(spec)
    n = chain.dof
    qs = random_q(n, seed=n)
    want = np.stack([complex_step_jacobians(spec, q) for q in qs])
    for method in ("analytic", "autodiff"):
        got = jacobians(chain, qs, method)
        assert got.shape == (B, n + 1, 3, n)
        np.testing.assert_allclose(got, want, atol=1e-12, rtol=0, err_msg=method)
    # default eps ~ 6e-6: truncation ~ eps^2 ~ 4e-11, rounding ~ 1e-16 / eps ~ 2e-11
    fd = jacobians(chain, qs, "fd")
    np.testing.assert_allclose(fd, want, atol=1e-9, rtol=0)


@pytest.mark.parametrize("name", ["RPR", "PPRRP"])
def test_planar_fd_has_exact_central_difference_error(name):
    # Turning joint j by +-eps rotates everything downstream rigidly, so the central
    # difference of a position is exactly sin(eps)/eps times its derivative. Slides and
    # angles are linear in q, so their differences are exact.
    spec = PLANAR[name]
    chain = make_planar(spec)
    qs = random_q(chain.dof, seed=7)
    eps = 0.1
    analytic = jacobians(chain, qs)
    fd = np.asarray(FD_STEP(chain, qs, method="fd", eps=eps))
    scale = np.where(chain.revolute, np.sin(eps) / eps, 1.0)  # (n,) per column
    want = analytic.copy()
    want[..., :2, :] *= scale
    np.testing.assert_allclose(fd, want, atol=1e-13, rtol=0)
    # and the error is really there: fd with a large step is not the derivative
    assert np.abs(fd - analytic).max() > 1e-4


def test_planar_fd_wraps_angle_across_pi():
    # the frame angle crosses +-pi inside the difference: the wrap keeps omega = 1
    arm = jk.planar([1.0, 1.0, 1.0], base=[0.0, 0.0, np.pi - 1e-3])
    jac = np.asarray(FD_STEP(arm, np.zeros((B, 3)), method="fd", eps=0.01))
    np.testing.assert_allclose(
        jac[:, :, 2, :], [[[1, 0, 0], [1, 1, 0], [1, 1, 1], [1, 1, 1]]] * B, atol=1e-12
    )


def test_rrr_rotation_rows_course_check():
    arm = jk.planar([1.0, 1.0, 1.0])
    want = np.array([[1, 0, 0], [1, 1, 0], [1, 1, 1], [1, 1, 1]], float)
    for method in ("analytic", "autodiff", "fd"):
        jac = jacobians(arm, np.zeros((B, 3)), method)[0]
        assert jac.shape == (4, 3, 3)
        np.testing.assert_allclose(jac[:, 2, :], want, atol=1e-9, err_msg=method)
        # linear rows at q = 0: every joint j <= i moves frame i straight up by (i - j)
        np.testing.assert_allclose(jac[:, 0, :], 0.0, atol=1e-9)
        lever = np.clip(np.arange(4)[:, None] - np.arange(3)[None, :], 0, None)
        np.testing.assert_allclose(jac[:, 1, :], lever, atol=1e-9)


def test_jacobian_selects_frame():
    chain = make_planar(PLANAR["PRP"])
    q = random_q(3, seed=3)
    full = jacobians(chain, q)
    frames = (-1, 0, 2, -4)
    picked = jax.jit(lambda c, q: [jk.jacobian(c, q, frame=f) for f in frames])(chain, q)
    for got, idx in zip(picked, (3, 0, 2, 0), strict=True):
        np.testing.assert_allclose(np.asarray(got), full[:, idx], atol=1e-15, rtol=0)


def test_planar_float32():
    spec = PLANAR["PRP"]
    chain32 = make_planar(spec, np.float32)
    q = random_q(3, seed=11)
    want = np.stack([complex_step_jacobians(spec, qi) for qi in q])
    q32 = q.astype(np.float32)
    for method, atol in (("analytic", 1e-5), ("autodiff", 1e-5), ("fd", 1e-3)):
        got = EVERYTHING(chain32, q32)[method]
        assert got.dtype == jnp.float32, method
        np.testing.assert_allclose(np.asarray(got), want, atol=atol, rtol=0, err_msg=method)


# -- spatial --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def arm5():
    return jk.load(ARM5, ee="tool")


@pytest.fixture(scope="module")
def arm5_qs(arm5):
    lim = np.asarray(arm5.limits)
    lo = np.maximum(lim[:, 0], -1.5)
    hi = np.minimum(lim[:, 1], 1.5)
    return np.random.default_rng(5).uniform(lo, hi, size=(B, arm5.dof))


def mujoco_jacobians(q):
    """(n+1, 6, n) world Jacobians of the frame origins from C MuJoCo, and their positions."""
    model = mujoco.MjModel.from_xml_path(ARM5)
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    out, points = [], []
    for k in range(model.njnt):
        jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        point = data.xanchor[k].copy()
        if model.jnt_type[k] == mujoco.mjtJoint.mjJNT_SLIDE:
            # MuJoCo's anchor stays where the slide starts; jaxkin's frame moves with the body
            adr = model.jnt_qposadr[k]
            point += data.xaxis[k] * (data.qpos[adr] - model.qpos0[adr])
        mujoco.mj_jac(model, data, jacp, jacr, point, model.jnt_bodyid[k])
        out.append(np.concatenate([jacp, jacr]))
        points.append(point)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tool")
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, jacr, site)
    out.append(np.concatenate([jacp, jacr]))
    points.append(data.site_xpos[site].copy())
    return np.stack(out), np.stack(points)


def test_spatial_analytic_matches_mujoco(arm5, arm5_qs):
    assert arm5.joint_names == ("j1", "j2", "j3", "j4", "j5")  # MuJoCo's qpos order
    jac = jacobians(arm5, arm5_qs)
    frames = fk(arm5, arm5_qs)
    assert jac.shape == (B, 6, 6, 5)
    for b, q in enumerate(arm5_qs[:3]):
        want, points = mujoco_jacobians(q)
        np.testing.assert_allclose(frames[b, :, :3, 3], points, atol=1e-12)
        np.testing.assert_allclose(jac[b], want, atol=1e-12)


def test_spatial_methods_agree(arm5, arm5_qs):
    analytic = jacobians(arm5, arm5_qs, "analytic")
    autodiff = jacobians(arm5, arm5_qs, "autodiff")
    np.testing.assert_allclose(autodiff, analytic, atol=1e-13, rtol=0)
    # fd: truncation (eps^2 / 6) |d^3 f| ~ 1e-11 at the default eps ~ 6e-6, rounding
    # ~ 1e-16 / eps ~ 2e-11; a one-sided difference would be off by ~ eps ~ 1e-6
    fd = jacobians(arm5, arm5_qs, "fd")
    np.testing.assert_allclose(fd, analytic, atol=1e-9, rtol=0)


def test_spatial_float32(arm5, arm5_qs):
    arm5_32 = jax.tree.map(lambda x: x.astype(jnp.float32), arm5)
    want = jacobians(arm5, arm5_qs)
    q32 = arm5_qs.astype(np.float32)
    two = jax.jit(lambda c, q: {m: jk.jacobians(c, q, method=m) for m in ("analytic", "fd")})
    got32 = two(arm5_32, q32)  # autodiff in float32: see the planar test
    for method, atol in (("analytic", 2e-6), ("fd", 1e-3)):
        got = got32[method]
        assert got.dtype == jnp.float32, method
        np.testing.assert_allclose(np.asarray(got), want, atol=atol, rtol=0, err_msg=method)


# -- JAX's own derivatives of fk --------------------------------------------------------


def test_jacfwd_equals_jacrev_of_fk():
    # planar here; reverse mode through the spatial kernel is checked in test_transforms
    chain = make_planar(PLANAR["PPRRP"])
    q = random_q(5, seed=2)[0]
    fwd = jax.jit(jax.jacfwd(jk.fk, argnums=1))(chain, q)
    rev = jax.jit(jax.jacrev(jk.fk, argnums=1))(chain, q)
    assert fwd.shape == (6, 3, 5)
    np.testing.assert_allclose(np.asarray(fwd), np.asarray(rev), atol=1e-14, rtol=0)
    np.testing.assert_allclose(
        np.asarray(fwd), complex_step_jacobians(PLANAR["PPRRP"], q), atol=1e-12
    )


# -- the course's "sample velocities" check --------------------------------------------


def joint_path(n, t):
    """A smooth joint path q(t): (..., n) for t of shape (...)."""
    k = np.arange(1, n + 1)
    return 0.3 * k / n + 0.8 * np.sin(2.0 * t[..., None] * k / n + 0.5 * k)


def joint_path_rate(n, t):
    """The exact derivative of `joint_path`."""
    k = np.arange(1, n + 1)
    return 0.8 * 2.0 * k / n * np.cos(2.0 * t[..., None] * k / n + 0.5 * k)


def sample_velocity_error(chain, slide_scale):
    """max |J(q(t)) qdot(t) - d/dt pose(q(t))|, the derivative a central difference in t."""
    t = np.linspace(0.0, 3.0, B)
    h = 1e-5  # truncation ~ h^2 ~ 1e-10, rounding ~ 1e-16 / h ~ 1e-11
    s = np.where(chain.revolute, 1.0, slide_scale)  # shorter strokes for slides
    q, qd = s * joint_path(chain.dof, t), s * joint_path_rate(chain.dof, t)
    ee_plus = fk(chain, s * joint_path(chain.dof, t + h))[:, -1]
    ee_minus = fk(chain, s * joint_path(chain.dof, t - h))[:, -1]
    predicted = np.einsum("tkn,tn->tk", jacobians(chain, q)[:, -1], qd)
    if isinstance(chain, jk.PlanarChain):
        measured = (ee_plus - ee_minus) / (2 * h)
    else:
        rot = fk(chain, q)[:, -1, :3, :3]
        w = (ee_plus[:, :3, :3] - ee_minus[:, :3, :3]) / (2 * h) @ np.swapaxes(rot, -1, -2)
        omega = np.stack([w[:, 2, 1], w[:, 0, 2], w[:, 1, 0]], -1)  # w = skew(omega)
        measured = np.concatenate([(ee_plus - ee_minus)[:, :3, 3] / (2 * h), omega], -1)
    return np.abs(predicted - measured).max(), np.abs(predicted).max()


def test_sample_velocities_on_a_fine_time_grid():
    # the course's version: np.gradient of the end-effector path sampled at 1 kHz
    arm = jk.planar([1.0, 1.0, 1.0])
    t = np.linspace(0.0, 1.0, 1001)
    q, qd = joint_path(3, t), joint_path_rate(3, t)
    ee = np.asarray(jax.jit(jk.end_effector)(arm, q))
    jac = np.asarray(jax.jit(jk.jacobian)(arm, q))
    predicted = np.einsum("tkn,tn->tk", jac, qd)
    measured = np.gradient(ee, t, axis=0)
    # np.gradient: second order inside, (dt^2 / 6) |x'''| ~ 1e-6; first order at the ends
    assert np.abs(predicted - measured)[1:-1].max() < 1e-5
    assert np.abs(predicted).max() > 1.0


@pytest.mark.parametrize("name", ["RRR", "PRP", "PPRRP"])
def test_sample_velocities_planar(name):
    err, scale = sample_velocity_error(make_planar(PLANAR[name]), slide_scale=0.2)
    assert scale > 0.5
    assert err < 1e-8


def test_sample_velocities_spatial(arm5):
    err, scale = sample_velocity_error(arm5, slide_scale=0.1)
    assert scale > 0.1
    assert err < 1e-8
