"""Joint torques tau = J^T w against statics computed independently in NumPy (and MuJoCo).

Planar R joint i: tau_i = (p - p_i) x F + m_z (2-D cross product, p the point where
the wrench acts). Planar P joint i: tau_i = u_i . F, u_i its slide direction. Spatial:
tau_j = a_j . ((p - p_j) x F + M) for hinges, a_j . F for slides, with positions and
axes from C MuJoCo.
"""

import jax
import mujoco
import numpy as np
import pytest
from oracles import ARM5

import jaxkin as jk

METHODS = ("analytic", "autodiff", "fd")
B = 6  # one batch size: one compile per chain structure


def _all_methods(chain, q, wrench):
    """Torques by each method, for the force wrench[..., :2] and the full (fx, fy, mz)."""
    return {
        (m, size): jk.joint_torques(chain, q, wrench[..., :size], method=m)
        for m in METHODS
        for size in (2, 3)
    }


TORQUES = jax.jit(_all_methods)
TORQUES_AT = jax.jit(jk.joint_torques, static_argnames=("frame", "method"))


def cross2(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def closed_form(lengths, joints, offsets, base, q):
    """Joint positions (n, 2), tip position (2,) and slide/link directions (n, 2)."""
    rev = np.array([j == "R" for j in joints])
    phi = base[2] + np.cumsum(np.where(rev, q, 0.0) + offsets)
    u = np.stack([np.cos(phi), np.sin(phi)], -1)
    slide = np.where(rev, 0.0, q)[:, None] * u
    link = np.asarray(lengths)[:, None] * u
    # joint i acts at the end of links 0..i-1 and slides 0..i-1
    joint_pos = base[:2] + np.cumsum(link + slide, 0) - (link + slide)
    tip = base[:2] + (link + slide).sum(0)
    return joint_pos, tip, u


def reference_torques(lengths, joints, offsets, base, q, wrench, frame=None):
    """Statics by hand: the wrench acts at frame `frame` (default the tip)."""
    n = len(joints)
    joint_pos, tip, u = closed_form(lengths, joints, offsets, base, q)
    rev = np.array([j == "R" for j in joints])
    force = np.asarray(wrench[:2])
    moment = wrench[2] if len(wrench) == 3 else 0.0
    if frame is None or frame == n:
        point, active = tip, np.ones(n, bool)
    else:
        # frame k sits after joint k has acted (a P joint has already slid)
        point = joint_pos[frame] + (0.0 if rev[frame] else q[frame] * u[frame])
        active = np.arange(n) <= frame
    tau = np.where(rev, cross2(point - joint_pos, force) + moment, u @ force)
    return np.where(active, tau, 0.0)


def test_ten_link_arm_course_check():
    # the course's 10R arm: links of 5, a 5 N force straight up at the tip
    q = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.0, -0.1, -0.2, -0.3, -0.4])
    lengths = np.full(10, 5.0)
    arm = jk.planar(lengths)
    phi = np.cumsum(q)
    joints = np.concatenate(
        [[[0.0, 0.0]], np.cumsum(5.0 * np.stack([np.cos(phi), np.sin(phi)], -1), 0)]
    )
    tip = joints[-1]
    force = np.array([0.0, 5.0])
    want = cross2(tip - joints[:-1], force)  # = 5 (x_tip - x_i)
    np.testing.assert_allclose(want, 5.0 * (tip[0] - joints[:-1, 0]), atol=1e-12)
    # the default (analytic) method; the methods are compared on smaller arms below
    got = np.asarray(TORQUES_AT(arm, np.tile(q, (B, 1)), force))
    assert got.shape == (B, 10)
    np.testing.assert_allclose(got, np.tile(want, (B, 1)), atol=1e-10, rtol=0)
    assert np.abs(want).max() > 50.0


CHAINS = {
    "RRR": dict(
        lengths=[1.0, 0.8, 0.5], joints="RRR", offsets=[0.0, 0.0, 0.0], base=[0.0, 0.0, 0.0]
    ),
    "RPR": dict(
        lengths=[0.7, 0.3, 0.4], joints="RPR", offsets=[0.2, -0.6, 0.1], base=[0.0, 0.0, 0.0]
    ),
    "PRP": dict(
        lengths=[0.5, 1.2, 0.2], joints="PRP", offsets=[1.0, 0.0, -0.4], base=[0.3, -1.0, 0.7]
    ),
}


def make(spec):
    return jk.planar(spec["lengths"], spec["joints"], offsets=spec["offsets"], base=spec["base"])


def spec_args(spec):
    return (
        np.asarray(spec["lengths"]),
        spec["joints"],
        np.asarray(spec["offsets"]),
        np.asarray(spec["base"]),
    )


@pytest.mark.parametrize("name", list(CHAINS))
def test_planar_torques_match_statics(name):
    spec = CHAINS[name]
    chain = make(spec)
    qs = np.random.default_rng(3).uniform(-1.2, 1.2, size=(B, 3))
    wrench = np.array([1.5, -2.0, 0.7])
    got = TORQUES(chain, qs, wrench)
    for size in (2, 3):  # a force (fx, fy), and a force with a moment mz
        want = np.stack([reference_torques(*spec_args(spec), q, wrench[:size]) for q in qs])
        for m in METHODS:
            tol = 1e-7 if m == "fd" else 1e-12
            np.testing.assert_allclose(
                np.asarray(got[m, size]), want, atol=tol, rtol=0, err_msg=f"{m} {size}"
            )


def test_prismatic_torque_is_force_along_slide():
    # a lone P joint turned 30 degrees: tau = |F| cos(angle between F and the slide)
    arm = jk.planar([0.4], "P", offsets=[np.pi / 6])
    got = TORQUES(arm, np.full((B, 1), 0.2), np.array([2.0, 0.0, 3.0]))
    np.testing.assert_allclose(np.asarray(got["analytic", 2]), 2.0 * np.cos(np.pi / 6), atol=1e-12)
    # a moment does not push a slide
    np.testing.assert_allclose(np.asarray(got["analytic", 3]), 2.0 * np.cos(np.pi / 6), atol=1e-12)


@pytest.mark.parametrize("frame", [0, 1, -2])
def test_wrench_at_an_inner_frame(frame):
    spec = CHAINS["PRP"]
    chain = make(spec)
    qs = np.random.default_rng(4).uniform(-1.0, 1.0, size=(B, 3))
    wrench = np.array([0.3, 1.1, -0.4])
    got = np.asarray(TORQUES_AT(chain, qs, wrench, frame=frame, method="analytic"))
    want = np.stack([reference_torques(*spec_args(spec), q, wrench, frame=frame % 4) for q in qs])
    np.testing.assert_allclose(got, want, atol=1e-12, rtol=0)


def test_virtual_work_planar():
    # tau . qdot = w . (J qdot): the power the wrench does equals the joints'
    spec = CHAINS["PRP"]
    chain = make(spec)
    rng = np.random.default_rng(8)
    qs, qd = rng.normal(size=(B, 3)), rng.normal(size=(B, 3))
    wrench = rng.normal(size=(B, 3))
    tau = np.asarray(TORQUES(chain, qs, wrench)["analytic", 3])
    jac = np.asarray(jax.jit(jk.jacobian)(chain, qs))
    twist = np.einsum("bkn,bn->bk", jac, qd)
    np.testing.assert_allclose((tau * qd).sum(-1), (wrench * twist).sum(-1), atol=1e-12)
    assert np.abs((tau * qd).sum(-1)).max() > 0.1


def test_wrench_broadcasts_against_q():
    chain = make(CHAINS["RPR"])
    rng = np.random.default_rng(9)
    qs = rng.normal(size=(B, 3))
    wrenches = rng.normal(size=(B, 3))
    # one wrench for a batch of q, and one q for a batch of wrenches
    batch_q = np.asarray(TORQUES(chain, qs, wrenches[0])["analytic", 3])
    batch_w = np.asarray(TORQUES(chain, qs[0], wrenches)["analytic", 3])
    for b in range(B):
        ref_q = reference_torques(*spec_args(CHAINS["RPR"]), qs[b], wrenches[0])
        ref_w = reference_torques(*spec_args(CHAINS["RPR"]), qs[0], wrenches[b])
        np.testing.assert_allclose(batch_q[b], ref_q, atol=1e-12)
        np.testing.assert_allclose(batch_w[b], ref_w, atol=1e-12)


# -- spatial --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def arm5():
    return jk.load(ARM5, ee="tool")


def mujoco_statics(q, force, moment):
    model = mujoco.MjModel.from_xml_path(ARM5)
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    tip = data.site_xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tool")]
    tau = []
    for j in range(model.njnt):
        axis = data.xaxis[j]
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE:
            tau.append(axis @ force)
        else:
            tau.append(axis @ (np.cross(tip - data.xanchor[j], force) + moment))
    return np.array(tau)


def test_spatial_torques_match_mujoco_statics(arm5):
    rng = np.random.default_rng(10)
    lim = np.asarray(arm5.limits)
    qs = rng.uniform(np.maximum(lim[:, 0], -1.5), np.minimum(lim[:, 1], 1.5), size=(B, 5))
    wrench = rng.normal(size=(B, 6))
    spatial = jax.jit(
        lambda c, q, w: (
            jk.joint_torques(c, q, w),
            jk.joint_torques(c, q, w[..., :3]),
            jk.jacobian(c, q),
        )
    )
    tau6, tau3, jac = (np.asarray(x) for x in spatial(arm5, qs, wrench))
    for b in range(B):
        force, moment = wrench[b, :3], wrench[b, 3:]
        np.testing.assert_allclose(tau6[b], mujoco_statics(qs[b], force, moment), atol=1e-12)
        np.testing.assert_allclose(tau3[b], mujoco_statics(qs[b], force, 0.0), atol=1e-12)
    # virtual work with the spatial Jacobian
    qd = rng.normal(size=(B, 5))
    twist = np.einsum("bkn,bn->bk", jac, qd)
    np.testing.assert_allclose((tau6 * qd).sum(-1), (wrench * twist).sum(-1), atol=1e-12)
