"""Property-based tests (hypothesis) over random chains and configurations.

Planar chains: random link lengths (zero included), R/P mixes, offsets and base poses.
Spatial chains: small MJCF models written here with random axes, body poses, joint
anchors and refs, loaded with `jk.load` and checked against C MuJoCo.

Properties: fd, autodiff and analytic Jacobians agree; the Jacobian predicts small
motions, fk(q + h dq) - fk(q) = h J dq + O(h^2); torques satisfy virtual work,
tau . qdot = w . (J qdot), with J qdot taken from a forward-mode derivative of fk (not
from the Jacobian kernel); fk of an IK answer hits a reachable target (the fk of a
random configuration within the limits).

Compiles are reused: every structure (joint string and dof) is fixed per strategy, and
all quantities of one check come from one jitted function per structure. Runs are
derandomized, so the suite is reproducible.
"""

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxkin as jk

PROPS = settings(
    max_examples=15,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
H = 1e-5  # step of the small-motion check (float64)


def _finite(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False, allow_subnormal=False)


# -- planar chains --------------------------------------------------------------------

PLANAR_JOINTS = ("RPR", "PRP")  # all-R chains: test_singularities, test_planar_fk


def planar_cases_q(draw, joints):
    return np.array([draw(_finite(-np.pi, np.pi) if j == "R" else _finite(-1, 1)) for j in joints])


@st.composite
def planar_cases(draw, joints_from=PLANAR_JOINTS):
    joints = draw(st.sampled_from(joints_from))
    n = len(joints)
    lengths = draw(st.lists(st.one_of(st.just(0.0), _finite(0.0, 1.5)), min_size=n, max_size=n))
    offsets = draw(st.lists(_finite(-np.pi, np.pi), min_size=n, max_size=n))
    base = [draw(_finite(-2, 2)), draw(_finite(-2, 2)), draw(_finite(-np.pi, np.pi))]
    chain = jk.planar(lengths, joints, offsets=offsets, base=base)
    q = planar_cases_q(draw, joints)
    dq = np.array(draw(st.lists(_finite(-1, 1), min_size=n, max_size=n)))
    wrench = np.array(draw(st.lists(_finite(-10, 10), min_size=3, max_size=3)))
    return chain, q, dq, wrench


# -- spatial chains ---------------------------------------------------------------------

SPATIAL_JOINTS = "RRPR"
HINGE_RANGE, SLIDE_RANGE = 2.5, 0.3


def _vec(k, lo, hi, min_norm=0.0):
    vec = st.lists(_finite(lo, hi), min_size=k, max_size=k)
    return vec.filter(lambda x: np.linalg.norm(x) >= min_norm) if min_norm else vec


#: C MuJoCo takes a body or site whose offset from its parent is under ~1e-6 (or whose
#: rotation is that close to the identity) to sit in its parent's frame (``sameframe``)
#: and drops the offset, where jaxkin keeps it: 1e-7 m came back as 0 against 1.19e-7
SAME_FRAME = 1e-5


def _offset(lo, hi):
    """A position offset: exactly zero, or far enough from zero for MuJoCo to keep it."""
    return _vec(3, lo, hi).filter(lambda x: not 0 < np.linalg.norm(x) < SAME_FRAME)


def _quat():
    """A rotation: the identity exactly, or far enough from it for MuJoCo to keep it."""

    def kept(x):
        u = np.asarray(x) / np.linalg.norm(x)
        d = min(np.linalg.norm(u - [1, 0, 0, 0]), np.linalg.norm(u + [1, 0, 0, 0]))
        return not 0 < d < SAME_FRAME

    return _vec(4, -1, 1, min_norm=0.3).filter(kept)


def _fmt(x):
    return " ".join(f"{float(v):.17g}" for v in x)


@st.composite
def spatial_models(draw):
    """(MJCF text, joint letters): a serial chain with random geometry, ee site "tip"."""
    body = []
    for k, kind in enumerate(SPATIAL_JOINTS):
        pos, quat = draw(_offset(-0.4, 0.4)), draw(_quat())
        axis, anchor = draw(_vec(3, -1, 1, min_norm=0.3)), draw(_vec(3, -0.1, 0.1))
        ref = draw(_finite(-1, 1)) if kind == "R" else draw(_finite(-0.1, 0.1))
        lim = HINGE_RANGE if kind == "R" else SLIDE_RANGE
        body.append(
            f'<body name="b{k}" pos="{_fmt(pos)}" quat="{_fmt(quat)}">'
            f'<joint name="j{k}" type="{"hinge" if kind == "R" else "slide"}" '
            f'axis="{_fmt(axis)}" pos="{_fmt(anchor)}" ref="{ref:.17g}" range="-{lim} {lim}"/>'
            '<inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>'
        )
    site = draw(_offset(-0.3, 0.3))
    xml = (
        '<mujoco><compiler angle="radian" autolimits="true"/><worldbody>'
        + "".join(body)
        + f'<site name="tip" pos="{_fmt(site)}"/>'
        + "</body>" * len(SPATIAL_JOINTS)
        + "</worldbody></mujoco>"
    )
    return xml


def _load(xml):
    chain = jk.load(xml, ee="tip")
    # `source` (the XML text) is static pytree data; one value for all examples keeps
    # one compile per structure (the geometry arrays are traced)
    return dataclasses.replace(chain, source="random")


def _spatial_q(draw):
    lim = [HINGE_RANGE if j == "R" else SLIDE_RANGE for j in SPATIAL_JOINTS]
    return np.array([draw(_finite(-0.95 * x, 0.95 * x)) for x in lim])


@st.composite
def spatial_cases(draw):
    xml = draw(spatial_models())
    n = len(SPATIAL_JOINTS)
    q = _spatial_q(draw)
    dq = np.array(draw(st.lists(_finite(-1, 1), min_size=n, max_size=n)))
    wrench = np.array(draw(st.lists(_finite(-10, 10), min_size=6, max_size=6)))
    return xml, q, dq, wrench


# -- one jitted function per structure gives every quantity ------------------------------


def _twist_of(chain, frames, dframes):
    """Frame velocities (..., task_dim) from poses and their time derivatives."""
    if isinstance(chain, jk.PlanarChain):
        return dframes
    omega = dframes[..., :3, :3] @ jnp.swapaxes(frames[..., :3, :3], -1, -2)
    omega = 0.5 * (omega - jnp.swapaxes(omega, -1, -2))
    omega = jnp.stack([omega[..., 2, 1], omega[..., 0, 2], omega[..., 1, 0]], -1)
    return jnp.concatenate([dframes[..., :3, 3], omega], -1)


def _motion(chain, before, after):
    """Displacement (..., task_dim) between two nearby poses: position, then the rotation
    vector of after @ before^T (small angles: its skew part)."""
    if isinstance(chain, jk.PlanarChain):
        d = after - before
        return d.at[..., 2].set(jnp.arctan2(jnp.sin(d[..., 2]), jnp.cos(d[..., 2])))
    rel = after[..., :3, :3] @ jnp.swapaxes(before[..., :3, :3], -1, -2)
    w = 0.5 * (rel - jnp.swapaxes(rel, -1, -2))
    rot = jnp.stack([w[..., 2, 1], w[..., 0, 2], w[..., 1, 0]], -1)
    return jnp.concatenate([after[..., :3, 3] - before[..., :3, 3], rot], -1)


TAU_FRAMES = (-1, 1)


@jax.jit
def quantities(chain, q, dq, wrench):
    out = {m: jk.jacobians(chain, q, method=m) for m in ("analytic", "autodiff", "fd")}
    frames, dframes = jax.jvp(lambda x: jk.fk(chain, x), (q,), (dq,))
    out["twist"] = _twist_of(chain, frames, dframes)  # (n+1, task): J dq, without J
    out["moved"] = _motion(chain, frames, jk.fk(chain, q + H * dq))
    # torques at the end effector and at frame 1 (each call builds all frames' Jacobians)
    f = 2 if isinstance(chain, jk.PlanarChain) else 3
    out["tau"] = jnp.stack([jk.joint_torques(chain, q, wrench, frame=i) for i in TAU_FRAMES])
    out["tau_force"] = jnp.stack(
        [jk.joint_torques(chain, q, wrench[:f], frame=i) for i in TAU_FRAMES]
    )
    return out


def _scale(chain, q):
    """A length scale for tolerances: the reach, prismatic extension included."""
    if isinstance(chain, jk.PlanarChain):
        return 1.0 + float(np.sum(np.asarray(chain.link_lengths))) + float(np.sum(np.abs(q)))
    return 1.0 + float(np.sum(np.linalg.norm(np.asarray(chain.A_pos), axis=-1))) + np.sum(np.abs(q))


def _check_jacobians(chain, q, dq, wrench):
    out = jax.tree.map(np.asarray, quantities(chain, q, dq, wrench))
    an, ad, fd = out["analytic"], out["autodiff"], out["fd"]
    scale = _scale(chain, q)
    assert np.all(np.isfinite(an))
    np.testing.assert_allclose(ad, an, rtol=0, atol=1e-12 * scale)
    # central differences: truncation ~ eps_fd^2 |f'''|, rounding ~ 1e-16 / eps_fd
    np.testing.assert_allclose(fd, an, rtol=0, atol=1e-8 * scale**3)
    # forward-mode velocity of fk along dq (no Jacobian kernel involved) equals J dq
    np.testing.assert_allclose(out["twist"], an @ dq, rtol=0, atol=1e-12 * scale)
    # small motions: the remainder is second order in the step
    remainder = out["moved"] - H * (an @ dq)
    bound = 2 * H**2 * scale * (1 + np.sum(np.abs(dq))) ** 2 + 1e-14 * scale
    assert np.max(np.abs(remainder)) <= bound, (np.max(np.abs(remainder)), bound)
    # virtual work at every frame: tau . qdot = w . (frame velocity); twist from fk's jvp
    twist = out["twist"][list(TAU_FRAMES)]
    power = np.einsum("fk,k->f", twist, wrench)
    np.testing.assert_allclose(out["tau"] @ dq, power, rtol=0, atol=1e-11 * scale * 10)
    f = 2 if isinstance(chain, jk.PlanarChain) else 3
    power_f = np.einsum("fk,k->f", twist[:, :f], wrench[:f])
    np.testing.assert_allclose(out["tau_force"] @ dq, power_f, rtol=0, atol=1e-11 * scale * 10)


@PROPS
@given(planar_cases())
def test_planar_jacobians_motion_and_virtual_work(case):
    _check_jacobians(*case)


def _mujoco_frames(xml, q):
    """(n+1, 4, 4) frames from C MuJoCo: each joint's anchor with its body's pose after
    the motion (``xanchor`` is taken before a slide moves), then the site."""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    out = np.tile(np.eye(4), (model.njnt + 1, 1, 1))
    for j in range(model.njnt):
        b = model.jnt_bodyid[j]
        out[j, :3, :3] = data.xmat[b].reshape(3, 3)
        out[j, :3, 3] = data.xpos[b] + out[j, :3, :3] @ model.jnt_pos[j]
    out[-1, :3, :3] = data.site_xmat[0].reshape(3, 3)
    out[-1, :3, 3] = data.site_xpos[0]
    return out


FK = jax.jit(jk.fk)


@PROPS
@given(spatial_cases())
def test_spatial_jacobians_motion_and_virtual_work(case):
    xml, q, dq, wrench = case
    chain = _load(xml)
    np.testing.assert_allclose(np.asarray(FK(chain, q)), _mujoco_frames(xml, q), atol=1e-12)
    _check_jacobians(chain, q, dq, wrench)


# -- IK round trips ---------------------------------------------------------------------


IK_BATCH = 4  # targets per example: one compile, more configurations per call
WARM = 0.05  # rad or m: the distance of a warm start from the configuration that reaches


def _seeds(chain, q_star, data):
    """q0 for 2 B targets: B cold starts (zeros, the default for symmetric or no limits)
    and B warm starts near the configurations that reach them."""
    noise = np.array(
        data.draw(st.lists(_finite(-WARM, WARM), min_size=q_star.size, max_size=q_star.size))
    )
    lim = np.asarray(chain.limits)
    warm = np.clip(q_star + noise.reshape(q_star.shape), lim[:, 0], lim[:, 1])
    return np.concatenate([np.zeros_like(q_star), warm])


def _check_ik(res, errors, tol=1e-6):
    """`success` is honest (fk of every answer, computed apart, agrees with it) and every
    warm start (the second half) succeeds."""
    ok = np.asarray(res.success)
    np.testing.assert_allclose(np.asarray(res.pos_error), errors[0], atol=1e-12)
    assert np.all(errors[0][ok] <= tol * 1.001) and np.all(errors[1][ok] <= tol * 1.001)
    assert np.all(np.maximum(errors[0], errors[1])[~ok] > tol)
    assert np.all(ok[IK_BATCH:]), res


@settings(PROPS, max_examples=8)
@given(planar_cases(joints_from=("RPR",)), st.data())
def test_planar_ik_hits_reachable_pose_targets(case, data):
    chain = case[0]
    q_star = np.stack([planar_cases_q(data.draw, chain.joints) for _ in range(IK_BATCH)])
    target = np.tile(np.asarray(FK(chain, q_star))[:, -1], (2, 1))
    res = jk.ik(chain, target, _seeds(chain, q_star, data), restarts=3)
    assert res.success.shape == (2 * IK_BATCH,)
    # independent of the solver's own error report: fk of the answer
    tip = np.asarray(FK(chain, res.q))[:, -1]
    gap = np.arctan2(np.sin(tip[:, 2] - target[:, 2]), np.cos(tip[:, 2] - target[:, 2]))
    _check_ik(res, (np.linalg.norm(tip[:, :2] - target[:, :2], axis=-1), np.abs(gap)))


@settings(PROPS, max_examples=6)
@given(spatial_models(), st.data())
def test_spatial_ik_hits_reachable_position_targets(xml, data):
    chain = _load(xml)
    q_star = np.stack([_spatial_q(data.draw) for _ in range(IK_BATCH)])
    target = np.stack([_mujoco_frames(xml, q)[-1, :3, 3] for q in q_star])  # C MuJoCo's site
    target = np.tile(target, (2, 1))
    res = jk.ik(chain, target, _seeds(chain, q_star, data), restarts=3)
    q = np.asarray(res.q)
    tip = np.stack([_mujoco_frames(xml, x)[-1, :3, 3] for x in q])
    _check_ik(res, (np.linalg.norm(tip - target, axis=-1), np.zeros(len(q))))
    lim = np.asarray(chain.limits)
    assert np.all((q >= lim[:, 0]) & (q <= lim[:, 1]))
