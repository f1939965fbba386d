"""Spatial chains from `jk.load` against C MuJoCo and against closed forms.

The reference for every frame is MuJoCo's own kinematics of the same model: frame k is
joint k's anchor ``xpos[b] + xmat[b] @ jnt_pos[j]`` with the rotation ``xmat[b]`` of its
body b (after the joint moves), the end effector is the body's ``xpos``/``xmat`` or the
site's ``site_xpos``/``site_xmat``, and the Jacobians come from ``mj_jac`` with the
columns of the chain's joints. With a `base` body the reference is the relative
transform ``T_base^-1 T`` and the Jacobian rows rotated into the base frame. URDF poses
are also checked against the URDF's own origin/axis transforms composed in NumPy, so
that the reference is not only MuJoCo reading our preprocessed URDF.
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from oracles import ARM5, ARM6, PANDA

import jaxkin as jk
from jaxkin._model.load import compile_model

# One body carrying three joints (hinge, slide, hinge) at different anchors, in degrees
# (MJCF's default), with a nonzero ref; and the same kinematics written with one joint
# per body, which gives MuJoCo's pose of the intermediate frames.
MULTI = """
<mujoco model="multi">
  <worldbody>
    <body name="b1" pos="0.1 0 0.2" euler="10 -20 30">
      <joint name="h1" type="hinge" axis="0 0 1" range="-150 150"/>
      <geom type="sphere" size="0.05" mass="1"/>
      <body name="b2" pos="0.3 0.05 0" euler="0 45 0">
        <joint name="h2" type="hinge" axis="1 0.2 0" pos="0.02 0 0.01" ref="20" range="-90 90"/>
        <joint name="s3" type="slide" axis="0 1 1" pos="0 0.03 0" range="-0.1 0.1"/>
        <joint name="h4" type="hinge" axis="0 1 0" pos="0.1 0 -0.02" range="-120 60"/>
        <geom type="sphere" size="0.05" mass="1"/>
        <body name="b3" pos="0.2 0 0" euler="0 0 -40">
          <joint name="h5" type="hinge" axis="0 0 1" range="-60 60"/>
          <geom type="sphere" size="0.05" mass="1"/>
          <site name="tip" pos="0.2 0 0.03" euler="5 0 -15"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""
MULTI_SPLIT = """
<mujoco model="multi_split">
  <worldbody>
    <body name="b1" pos="0.1 0 0.2" euler="10 -20 30">
      <joint name="h1" type="hinge" axis="0 0 1"/>
      <geom type="sphere" size="0.05" mass="1"/>
      <body name="b2a" pos="0.3 0.05 0" euler="0 45 0">
        <joint name="h2" type="hinge" axis="1 0.2 0" pos="0.02 0 0.01" ref="20"/>
        <geom type="sphere" size="0.05" mass="1"/>
        <body name="b2b">
          <joint name="s3" type="slide" axis="0 1 1" pos="0 0.03 0"/>
          <geom type="sphere" size="0.05" mass="1"/>
          <body name="b2">
            <joint name="h4" type="hinge" axis="0 1 0" pos="0.1 0 -0.02"/>
            <geom type="sphere" size="0.05" mass="1"/>
            <body name="b3" pos="0.2 0 0" euler="0 0 -40">
              <joint name="h5" type="hinge" axis="0 0 1"/>
              <geom type="sphere" size="0.05" mass="1"/>
              <site name="tip" pos="0.2 0 0.03" euler="5 0 -15"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""

# name: (source, ee, base, the joints expected on the path, the model MuJoCo checks against)
CASES = {
    "arm5-site": (ARM5, "tool", None, ("j1", "j2", "j3", "j4", "j5"), ARM5),
    "arm5-body-base": (ARM5, "link5", "base_link", ("j1", "j2", "j3", "j4", "j5"), ARM5),
    "urdf-fixed-link": (ARM6, "tool", None, ("j1", "j2", "j3", "j4", "j5"), ARM6),
    "urdf-moving-base": (ARM6, "finger", "l1", ("j2", "j3", "j4", "j5", "j_finger"), ARM6),
    "panda-link8": (
        PANDA,
        "panda_link8",
        None,
        tuple(f"panda_joint{i}" for i in range(1, 8)),
        PANDA,
    ),
    "panda-hand": (PANDA, "panda_hand", None, tuple(f"panda_joint{i}" for i in range(1, 8)), PANDA),
    "multi-joint-body": (MULTI, "tip", None, ("h1", "h2", "s3", "h4", "h5"), MULTI_SPLIT),
}

N_CONFIGS = 4
# float32 runs all methods where the joint count is 5 (their eager kernels are compiled
# once per shape and reused across cases), and fk and analytic Jacobians for the Panda.
FLOAT32_METHODS = {n: ("analytic", "autodiff", "fd") for n in CASES}
FLOAT32_METHODS.update({"panda-link8": ("analytic",), "panda-hand": ("analytic",)})
METHODS = ("analytic", "autodiff", "fd")
# Worst errors seen against MuJoCo (float64 / float32): fk, analytic and autodiff
# 1.2e-15 / 3e-7, fd 3e-11 / 2e-5 (central differences with the default step).
TOL64 = {"fk": 1e-12, "analytic": 1e-12, "autodiff": 1e-12, "fd": 2e-10}
TOL32 = {"fk": 2e-6, "analytic": 2e-6, "autodiff": 2e-6, "fd": 2e-4}


def _configs(chain, seed):
    """(N_CONFIGS, n) random joint values inside the limits (+-pi where unlimited)."""
    lim = np.asarray(chain.limits, dtype=np.float64)
    lo = np.where(np.isfinite(lim[:, 0]), lim[:, 0], -np.pi)
    hi = np.where(np.isfinite(lim[:, 1]), lim[:, 1], np.pi)
    return np.random.default_rng(seed).uniform(lo, hi, size=(N_CONFIGS, chain.dof))


def _mujoco_reference(model, joint_names, ee, base, q, rng):
    """MuJoCo's (n+1, 4, 4) frames and (n+1, 6, n) Jacobians, in the base frame.

    Joints off the path get random values, so that a moving base is exercised too.
    """
    d = mujoco.MjData(model)
    d.qpos[:] = model.qpos0
    for j in range(model.njnt):
        if model.jnt_type[j] in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            d.qpos[model.jnt_qposadr[j]] += rng.uniform(-0.3, 0.3)
    jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) for name in joint_names]
    assert min(jids) >= 0
    for k, j in enumerate(jids):
        d.qpos[model.jnt_qposadr[j]] = q[k]
    mujoco.mj_kinematics(model, d)
    mujoco.mj_comPos(model, d)
    cols = [model.jnt_dofadr[j] for j in jids]
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))

    def pose(rot, pos):
        t = np.eye(4)
        t[:3, :3] = np.reshape(rot, (3, 3))
        t[:3, 3] = pos
        return t

    frames, jacs = [], []
    for j in jids:
        b = model.jnt_bodyid[j]
        point = d.xpos[b] + d.xmat[b].reshape(3, 3) @ model.jnt_pos[j]
        frames.append(pose(d.xmat[b], point))
        mujoco.mj_jac(model, d, jacp, jacr, point, b)
        jacs.append(np.concatenate([jacp[:, cols], jacr[:, cols]]))
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ee)
    if bid >= 0:
        frames.append(pose(d.xmat[bid], d.xpos[bid]))
        mujoco.mj_jacBody(model, d, jacp, jacr, bid)
    else:
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, ee)
        assert sid >= 0
        frames.append(pose(d.site_xmat[sid], d.site_xpos[sid]))
        mujoco.mj_jacSite(model, d, jacp, jacr, sid)
    jacs.append(np.concatenate([jacp[:, cols], jacr[:, cols]]))
    frames, jacs = np.stack(frames), np.stack(jacs)
    if base is not None:
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, base)
        inv = np.linalg.inv(pose(d.xmat[b], d.xpos[b]))
        frames = inv @ frames
        rot_t = inv[:3, :3]
        jacs = np.concatenate([rot_t @ jacs[:, :3], rot_t @ jacs[:, 3:]], axis=1)
    return frames, jacs


def _structure_only(chain):
    """The chain with its names (static pytree data, part of every compile key) replaced
    by ones that depend only on its joint types: chains of one structure share the
    compiled fk and Jacobians (the geometry is traced), e.g. the four RRPRR cases."""
    n = chain.dof
    return dataclasses.replace(
        chain,
        joint_names=tuple(f"j{k}" for k in range(n)),
        frame_bodies=tuple(f"b{k}" for k in range(len(chain.frame_bodies))),
        ee="ee",
        base="world",
        source="shared",
    )


def _evaluate(chain, q, methods=METHODS):
    # fk and Jacobians compile once per structure, dtype and method (`_structure_only`)
    chain = _structure_only(chain)
    out = {"fk": jk.fk(chain, q)}
    out.update({m: jk.jacobians(chain, q, method=m) for m in methods})
    return out


def _to_dtype(chain, dtype):
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), chain)


@pytest.fixture(scope="module")
def loaded():
    """Each case's chain, its MuJoCo reference model and references at random configs."""
    out = {}
    models = {}
    for i, (name, (src, ee, base, _, ref_src)) in enumerate(CASES.items()):
        chain = jk.load(src, ee=ee, base=base)
        if ref_src not in models:
            models[ref_src] = compile_model(ref_src)
        q = _configs(chain, seed=i)
        rng = np.random.default_rng(100 + i)
        refs = [
            _mujoco_reference(models[ref_src], chain.joint_names, ee, base, qi, rng) for qi in q
        ]
        out[name] = (chain, q, np.stack([r[0] for r in refs]), np.stack([r[1] for r in refs]))
    return out


@pytest.mark.parametrize("case", list(CASES))
def test_joints_on_path(case, loaded):
    chain = loaded[case][0]
    src, ee, base, joints, _ = CASES[case]
    assert chain.joint_names == joints
    assert chain.dof == len(joints)
    assert chain.ee == ee
    assert chain.base == (base or "world")


@pytest.mark.parametrize("dtype", ["float64", "float32"])
@pytest.mark.parametrize("case", list(CASES))
def test_fk_and_jacobians_match_mujoco(case, dtype, loaded):
    chain, q, ref_frames, ref_jacs = loaded[case]
    tol = TOL64 if dtype == "float64" else TOL32
    methods = METHODS if dtype == "float64" else FLOAT32_METHODS[case]
    chain = _to_dtype(chain, dtype)
    out = _evaluate(chain, jnp.asarray(q, dtype), methods)
    n = chain.dof
    assert out["fk"].shape == (N_CONFIGS, n + 1, 4, 4)
    for key, value in out.items():
        assert value.dtype == jnp.dtype(dtype), key
    np.testing.assert_allclose(
        np.asarray(out["fk"], np.float64), ref_frames, rtol=0, atol=tol["fk"]
    )
    for method in methods:
        got = np.asarray(out[method], np.float64)
        assert got.shape == (N_CONFIGS, n + 1, 6, n)
        np.testing.assert_allclose(got, ref_jacs, rtol=0, atol=tol[method], err_msg=method)


def test_end_effector_and_single_jacobian(loaded):
    chain, q, ref_frames, ref_jacs = loaded["arm5-site"]
    np.testing.assert_allclose(jk.end_effector(chain, q[0]), ref_frames[0, -1], atol=1e-12)
    np.testing.assert_allclose(jk.jacobian(chain, q[0]), ref_jacs[0, -1], atol=1e-11)
    np.testing.assert_allclose(jk.jacobian(chain, q[0], frame=2), ref_jacs[0, 2], atol=1e-11)


# --- URDF closed form: the file's own transforms, composed in NumPy -----------------


def _rpy(r, p, y):
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _axis_angle(axis, angle):
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def _urdf_closed_form(path, ee, q):
    """Poses (n+1, 4, 4) of the moving joints' child links and of `ee`, world frame."""
    root = ET.parse(path).getroot()
    by_child = {j.find("child").get("link"): j for j in root.findall("joint")}
    chain = []
    link = ee
    while link in by_child:
        chain.append(by_child[link])
        link = by_child[link].find("parent").get("link")
    chain.reverse()
    t = np.eye(4)
    frames, k = [], 0
    for joint in chain:
        origin = joint.find("origin")
        xyz = [float(x) for x in origin.get("xyz", "0 0 0").split()]
        rpy = [float(x) for x in origin.get("rpy", "0 0 0").split()]
        step = np.eye(4)
        step[:3, :3] = _rpy(*rpy)
        step[:3, 3] = xyz
        t = t @ step
        kind = joint.get("type")
        if kind == "fixed":
            continue
        axis = np.array([float(x) for x in joint.find("axis").get("xyz").split()])
        axis /= np.linalg.norm(axis)
        motion = np.eye(4)
        if kind in ("revolute", "continuous"):
            motion[:3, :3] = _axis_angle(axis, q[k])
        else:
            assert kind == "prismatic"
            motion[:3, 3] = axis * q[k]
        t = t @ motion
        frames.append(t)
        k += 1
    assert k == len(q)
    frames.append(t)
    return np.stack(frames)


@pytest.mark.parametrize("case", ["urdf-fixed-link", "panda-hand", "panda-link8"])
def test_urdf_fk_matches_closed_form(case, loaded):
    chain, q, _, _ = loaded[case]
    src, ee = CASES[case][:2]
    got = np.asarray(jk.fk(chain, q))
    want = np.stack([_urdf_closed_form(src, ee, qi) for qi in q])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_urdf_limits_match_file(loaded):
    chain = loaded["urdf-fixed-link"][0]
    root = ET.parse(ARM6).getroot()
    for k, name in enumerate(chain.joint_names):
        joint = next(j for j in root.findall("joint") if j.get("name") == name)
        lim = joint.find("limit")
        if joint.get("type") == "continuous":
            assert np.all(np.isinf(chain.limits[k])) and chain.limits[k, 0] < 0
        else:
            want = [float(lim.get("lower")), float(lim.get("upper"))]
            np.testing.assert_allclose(chain.limits[k], want, rtol=0, atol=1e-15)


def test_mjcf_degrees_and_ref(loaded):
    """Ranges and refs written in degrees come back in radians."""
    chain = loaded["multi-joint-body"][0]
    deg = np.pi / 180
    want = [[-150, 150], [-90, 90], [-0.1 / deg, 0.1 / deg], [-120, 60], [-60, 60]]
    np.testing.assert_allclose(chain.limits, np.array(want) * deg, rtol=0, atol=1e-12)
    np.testing.assert_allclose(chain.refs, [0.0, 20 * deg, 0.0, 0.0, 0.0], rtol=0, atol=1e-12)
    assert chain.joints == "RRPRR"


# --- the chain as a pytree ----------------------------------------------------------


def test_chain_is_a_pytree_of_arrays():
    chain = jk.load(ARM5, ee="tool")
    leaves = jax.tree_util.tree_leaves(chain)
    fields = [chain.A_rot, chain.A_pos, chain.axes, chain.refs, chain.limits]
    assert len(leaves) == len(fields)
    assert all(isinstance(x, jax.Array) for x in leaves)
    assert all(a is b for a, b in zip(leaves, fields, strict=True))
    n = chain.dof
    assert [x.shape for x in leaves] == [(n + 1, 3, 3), (n + 1, 3), (n, 3), (n,), (n, 2)]
    rebuilt = jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(chain), leaves)
    assert rebuilt.joints == chain.joints and rebuilt.joint_names == chain.joint_names


def test_jit_does_not_retrace_for_a_second_load(tmp_path):
    path = tmp_path / "two.xml"
    path.write_text(
        '<mujoco><worldbody><body name="a" pos="0 0 0.1"><joint name="j1" axis="0 1 0"/>'
        '<geom size="0.1"/><body name="b" pos="0.3 0 0"><joint name="j2" axis="1 0 1"/>'
        '<geom size="0.1"/><site name="tip" pos="0.2 0.1 0"/></body></body></worldbody></mujoco>'
    )
    traces = []

    @jax.jit
    def ee_pos(chain, q):
        traces.append(1)
        return jk.end_effector(chain, q)[..., :3, 3]

    q = jnp.array([0.3, -0.7])
    first = jk.load(path, ee="tip")
    second = jk.load(str(path), ee="tip")
    assert first is not second
    a = ee_pos(first, q)
    b = ee_pos(second, q)
    assert len(traces) == 1
    np.testing.assert_array_equal(a, b)
    # new geometry, same topology: still no retrace, and the answer follows the geometry
    shifted = dataclasses.replace(second, A_pos=second.A_pos.at[0].add(jnp.array([0.5, 0.0, 0.0])))
    c = ee_pos(shifted, q)
    assert len(traces) == 1
    np.testing.assert_allclose(c - a, [0.5, 0.0, 0.0], atol=1e-12)


def test_grad_wrt_geometry_matches_finite_differences():
    chain = jk.load(ARM5, ee="tool")
    q = jnp.asarray(_configs(chain, seed=11)[1])
    weights = jnp.asarray(np.random.default_rng(3).normal(size=(chain.dof + 1, 4, 4)))

    def objective(a_pos):
        frames = jk.fk(dataclasses.replace(chain, A_pos=a_pos), q)
        return jnp.sum(weights * frames)

    grad = np.asarray(jax.jit(jax.grad(objective))(chain.A_pos))
    # every central difference at once, mapping over perturbed geometries
    h = 1e-6
    steps = h * np.eye(chain.A_pos.size).reshape((-1,) + chain.A_pos.shape)
    values = jax.jit(jax.vmap(objective))(chain.A_pos + np.concatenate([steps, -steps]))
    fd = ((values[: len(steps)] - values[len(steps) :]) / (2 * h)).reshape(chain.A_pos.shape)
    np.testing.assert_allclose(grad, fd, rtol=0, atol=1e-8)
    assert np.abs(grad).max() > 0.1  # the objective does depend on the geometry


def test_ee_position_gradient_is_the_parent_rotation(loaded):
    """d p_ee / d A_pos[k] is the rotation of frame k-1 (the identity for k = 0)."""
    chain, q, ref_frames, _ = loaded["arm5-site"]

    def ee_position(a_pos):
        return jk.end_effector(dataclasses.replace(chain, A_pos=a_pos), q[0])[:3, 3]

    jac = np.asarray(jax.jit(jax.jacrev(ee_position))(chain.A_pos))
    for k in range(chain.dof + 1):
        want = np.eye(3) if k == 0 else ref_frames[0, k - 1, :3, :3]
        np.testing.assert_allclose(jac[:, k, :], want, rtol=0, atol=1e-12)


def test_stacked_geometry_is_refused_with_a_pointer_to_vmap():
    chain = jk.load(ARM5, ee="tool")
    q = jnp.zeros(chain.dof)
    for field in ("A_rot", "A_pos", "axes", "refs"):
        value = getattr(chain, field)
        stacked = dataclasses.replace(chain, **{field: jnp.stack([value, value])})
        with pytest.raises(jk.JaxkinError, match=rf"^chain: .*{field} .*jax\.vmap"):
            jk.fk(stacked, q)
    # mapped with vmap, the same stack works and each member matches its own chain
    moved = dataclasses.replace(chain, A_pos=chain.A_pos.at[0, 2].add(0.5))
    both = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), chain, moved)
    got = jax.vmap(jk.end_effector, in_axes=(0, None))(both, q)
    np.testing.assert_allclose(got[1, :3, 3] - got[0, :3, 3], [0, 0, 0.5], atol=1e-12)


def test_joint_scan_unrolled_on_accelerators_and_equal(monkeypatch):
    """The joint recursion runs as a loop on a CPU and unrolled elsewhere; both compute
    the same frames and Jacobians (the chain's static `unroll` is part of the compile key)."""
    from jaxkin._model.spatial import scan_unroll

    chain = jk.load(ARM5, ee="link5")
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert scan_unroll(chain) is True
    monkeypatch.setattr(jax, "default_backend", lambda: "cpu")
    assert scan_unroll(chain) == 1
    assert scan_unroll(dataclasses.replace(chain, unroll=True)) is True
    q = np.random.default_rng(4).uniform(-1.0, 1.0, (7, chain.dof))
    outs = []
    for unroll in (1, True):
        c = dataclasses.replace(chain, unroll=unroll)
        outs.append([np.asarray(x) for x in (jk.fk(c, q), jk.jacobians(c, q))])
    for loop, unrolled in zip(*outs, strict=True):
        np.testing.assert_allclose(unrolled, loop, rtol=1e-6, atol=1e-6)
