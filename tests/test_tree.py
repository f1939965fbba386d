"""Kinematic trees from `jk.load(..., ee=[...])` against C MuJoCo.

The reference is MuJoCo's own kinematics of the same model (`mj_kinematics`, `mj_jac`),
with MuJoCo's qpos filled from the independent joints by the model's own equality data
(``eq_data``: q_f - qpos0_f = c0 + c1 (q_l - qpos0_l)), and a floating base's qpos
(position, quaternion) from the documented convention R = Rz(q5) Ry(q4) Rx(q3), with
its angular Jacobian columns the world axes of those three rotations.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from oracles import (
    BAXTER,
    G1,
    G1_EES,
    MODELS,
    PANDA,
    MjTreeFk,
    axis_rotation,
    g1_floating_mjcf,
)

import jaxkin as jk
from jaxkin._model.load import compile_model

TREE = os.path.join(MODELS, "tree.xml")
TOL = {"fk": 1e-12, "analytic": 1e-12, "autodiff": 1e-12, "fd": 1e-9}
BATCH = 3


class MjTree:
    """C MuJoCo's frames and Jacobians of a tree's frames at its independent joints."""

    def __init__(self, model, tree):
        self.m, self.d, self.tree = model, mujoco.MjData(model), tree
        jid = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)  # noqa: E731
        self.free = jid(tree.floating) if tree.floating else -1
        self.indep = [
            -1 if tree.floating and n.startswith(tree.floating + "_") else jid(n)
            for n in tree.joint_names
        ]
        # followers: (joint, leader or -1, c0, c1) straight from MuJoCo's equality data
        self.follow = [
            (int(model.eq_obj1id[i]), int(model.eq_obj2id[i]), *model.eq_data[i, :2])
            for i in range(model.neq)
            if model.eq_type[i] == mujoco.mjtEq.mjEQ_JOINT
        ]
        self.points = []  # (body id, local offset 4x4) of each frame that MuJoCo has
        n_all = len(tree.tree_joints)
        for f in range(tree.frame_count):
            if f < n_all:
                name = tree.full_joint_names[f]
                if tree.floating and name.startswith(tree.floating + "_"):
                    pt = (model.jnt_bodyid[self.free], np.eye(4)) if name.endswith("_rx") else None
                else:
                    j = jid(name)
                    b = model.jnt_bodyid[j]
                    off = np.eye(4)
                    off[:3, 3] = model.jnt_pos[j]
                    pt = (b, off) if model.body_jntnum[b] == 1 else None
            else:
                name = tree.ee_names[f - n_all]
                b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
                if b >= 0:
                    pt = (b, np.eye(4))
                else:
                    s = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
                    pt = ("site", s)
            self.points.append(pt)
        self.checked = [i for i, p in enumerate(self.points) if p is not None]

    def qpos(self, q):
        m, qpos = self.m, self.m.qpos0.copy()
        for c, j in enumerate(self.indep):
            if j >= 0:
                qpos[m.jnt_qposadr[j]] = q[c]
        if self.free >= 0:
            a = m.jnt_qposadr[self.free]
            qpos[a : a + 3] = q[:3]
            mujoco.mju_mat2Quat(qpos[a + 3 : a + 7], self.base_rot(q).ravel())
        for f, lead, c0, c1 in self.follow:
            fa = m.jnt_qposadr[f]
            dl = 0.0 if lead < 0 else qpos[m.jnt_qposadr[lead]] - m.qpos0[m.jnt_qposadr[lead]]
            qpos[fa] = m.qpos0[fa] + c0 + c1 * dl
        return qpos

    def base_rot(self, q):
        return MjTreeFk.base_rotation(*q[3:6])

    def __call__(self, q):
        """(frames (B, F', 4, 4), jacobians (B, F', 6, n)) of the checked frames F'."""
        m, d = self.m, self.d
        frames, jacs = [], []
        for qi in np.asarray(q, np.float64).reshape(-1, self.tree.dof):
            d.qpos[:] = self.qpos(qi)
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            fr, jc = [], []
            for i in self.checked:
                b, off = self.points[i]
                t = np.eye(4)
                if b == "site":
                    t[:3, :3], t[:3, 3] = d.site_xmat[off].reshape(3, 3), d.site_xpos[off]
                    b = m.site_bodyid[off]
                else:
                    t[:3, :3], t[:3, 3] = d.xmat[b].reshape(3, 3), d.xpos[b]
                    t = t @ off
                jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
                mujoco.mj_jac(m, d, jp, jr, t[:3, 3], b)
                fr.append(t)
                jc.append(self.columns(np.concatenate([jp, jr]), qi))
            frames.append(fr)
            jacs.append(jc)
        return np.array(frames), np.array(jacs)

    def columns(self, jmj, q):
        """(6, n) columns d/dq_c of MuJoCo's (6, nv) Jacobian, through the couplings."""
        m, out = self.m, []
        for c, j in enumerate(self.indep):
            if j < 0:  # a floating-base coordinate
                a = m.jnt_dofadr[self.free]
                if c < 3:
                    out.append(jmj[:, a + c])
                else:  # MuJoCo's rotational dofs are the body-frame angular velocity
                    r = self.base_rot(q)
                    rz, ry = axis_rotation(2, q[5]), axis_rotation(1, q[4])
                    u = [rz @ ry @ [1, 0, 0], rz @ [0, 1, 0], np.array([0.0, 0, 1])][c - 3]
                    out.append(jmj[:, a + 3 : a + 6] @ (r.T @ u))
                continue
            col = jmj[:, m.jnt_dofadr[j]].copy()
            for f, lead, _, c1 in self.follow:
                if lead == j:
                    col += c1 * jmj[:, m.jnt_dofadr[f]]
            out.append(col)
        return np.stack(out, -1)


CASES = {
    # dual arm, plus an elbow that is an ancestor of the left gripper
    "baxter": (BAXTER, ["left_gripper", "right_gripper", "left_lower_elbow"], {}),
    # a mimic finger: finger_joint2 follows finger_joint1
    "panda": (PANDA, ["panda_leftfinger", "panda_rightfinger", "panda_link5"], {}),
    # a humanoid whose arms share the waist joints
    "g1": (G1, G1_EES, {}),
    # MJCF: shared torso hinge, a slide, refs, a site and a linear coupling with c0
    "mjcf": (TREE, ["l_tool", "r_hand"], {}),
    # the same humanoid with a free joint (an MJCF written through MjSpec)
    "g1_floating": (None, G1_EES, {"floating_base": True}),
}


@pytest.fixture(scope="module")
def loaded():
    """{case: (tree, MjTree, q (BATCH, n), reference frames and Jacobians)} (float64:
    tests/conftest.py)."""
    out = {}
    rng = np.random.default_rng(7)
    for name, (src, ees, kw) in CASES.items():
        src = g1_floating_mjcf() if src is None else src
        tree = jk.load(src, ee=ees, **kw)
        ref = MjTree(compile_model(src), tree)
        lim = np.asarray(tree.limits)
        lo = np.where(np.isfinite(lim[:, 0]), lim[:, 0], -1.0)
        hi = np.where(np.isfinite(lim[:, 1]), lim[:, 1], 1.0)
        q = rng.uniform(lo, hi, (BATCH, tree.dof))
        out[name] = (tree, ref, q, *ref(q))
    return out


@pytest.mark.parametrize("case", CASES)
def test_fk_and_jacobians_match_mujoco(case, loaded):
    tree, ref, q, frames, jacs = loaded[case]
    got = np.asarray(jk.fk(tree, q))[:, ref.checked]
    np.testing.assert_allclose(got, frames, rtol=0, atol=TOL["fk"])
    for method in ("analytic", "autodiff", "fd"):
        got = np.asarray(jk.jacobians(tree, q, method=method))[:, ref.checked]
        np.testing.assert_allclose(got, jacs, rtol=0, atol=TOL[method], err_msg=method)


def test_shapes_names_and_zero_columns(loaded):
    tree, _, q, _, _ = loaded["baxter"]
    k, n = len(tree.ee_names), tree.dof
    frames = jk.fk(tree, q)
    assert frames.shape == (BATCH, tree.frame_count, 4, 4) == (BATCH, len(tree.frame_names), 4, 4)
    np.testing.assert_array_equal(jk.end_effector(tree, q), frames[:, -k:])
    jac = jk.jacobian(tree, q)
    assert jac.shape == (BATCH, k, 6, n)
    np.testing.assert_array_equal(jac, jk.jacobians(tree, q)[:, -k:])
    np.testing.assert_array_equal(jk.jacobian(tree, q, frame=2), jk.jacobians(tree, q)[:, 2])
    left = np.array([name.startswith("left") for name in tree.joint_names])
    assert left.sum() == 7 and n == 14
    for i, name in enumerate(tree.ee_names):
        moved = np.abs(np.asarray(jac[:, i])).max(axis=(0, 1)) > 0
        want = left if name.startswith("left") else ~left
        if name == "left_lower_elbow":  # s0, s1, e0 and e1 move the elbow's body
            want = np.isin(tree.joint_names, ["left_s0", "left_s1", "left_e0", "left_e1"])
        np.testing.assert_array_equal(moved, want, err_msg=name)


def test_shared_joints_appear_once_in_the_files_order(loaded):
    tree = loaded["g1"][0]
    model = compile_model(G1)
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in tree.joint_names]
    assert min(ids) >= 0 and ids == sorted(set(ids))
    assert {"waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint"} <= set(tree.joint_names)
    assert tree.dof == 29  # 2 legs of 6, the waist's 3, 2 arms of 7


def test_joint_torques_match_mujoco_apply_ft(loaded):
    """tau = sum_i J_i^T w_i against MuJoCo's mj_applyFT (forces and torques applied at
    each end effector's point, mapped to generalized forces by MuJoCo)."""
    tree, ref, q, _, _ = loaded["baxter"]
    m, d = ref.m, ref.d
    w = np.random.default_rng(3).normal(size=(BATCH, len(tree.ee_names), 6))
    got6 = np.asarray(jk.joint_torques(tree, q, w))
    got3 = np.asarray(jk.joint_torques(tree, q, w[..., :3]))
    dofs = [m.jnt_dofadr[j] for j in ref.indep]
    for b in range(BATCH):
        d.qpos[:] = ref.qpos(q[b])
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        for moments, got in ((True, got6), (False, got3)):
            qfrc = np.zeros(m.nv)
            for i, name in enumerate(tree.ee_names):
                body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
                torque = w[b, i, 3:] if moments else np.zeros(3)
                mujoco.mj_applyFT(m, d, w[b, i, :3], torque, d.xpos[body], body, qfrc)
            np.testing.assert_allclose(got[b], qfrc[dofs], rtol=0, atol=1e-12)


def test_joint_torques_sum_the_mujoco_jacobians_with_coupling(loaded):
    tree, ref, q, _, jacs = loaded["panda"]
    k = len(tree.ee_names)
    w = np.random.default_rng(4).normal(size=(BATCH, k, 6))
    want = np.einsum("bkmn,bkm->bn", jacs[:, -k:], w)
    np.testing.assert_allclose(jk.joint_torques(tree, q, w), want, rtol=0, atol=1e-12)
    with pytest.raises(jk.JaxkinError, match=r"^wrench: expected shape \(\.\.\., 3, 3\) or"):
        jk.joint_torques(tree, q, w[:2, 0])


def test_full_q_follows_mujocos_equality(loaded):
    for case in ("panda", "mjcf"):
        tree, ref, q, _, _ = loaded[case]
        m = ref.m
        adr = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]
               for n in tree.full_joint_names]  # fmt: skip
        want = np.stack([ref.qpos(qi)[adr] for qi in q])
        assert len(tree.full_joint_names) == tree.dof + 1  # one follower each
        np.testing.assert_allclose(tree.full_q(q), want, rtol=0, atol=1e-15, err_msg=case)


def test_a_serial_path_through_a_mimic_joint_keeps_serial_shapes():
    """One ee whose path crosses a follower (panda_finger_joint2): a tree with a serial
    chain's shapes, whose dof includes the off-path leader panda_finger_joint1."""
    tree = jk.load(PANDA, ee="panda_rightfinger")
    assert tree.ee_shape == () and tree.dof == 8
    assert tree.joint_names[-1] == "panda_finger_joint1"
    ref = MjTree(compile_model(PANDA), tree)
    q = np.linspace(-1.0, 1.0, tree.dof)[None] * 0.5
    pose, jac = ref(q)
    np.testing.assert_allclose(jk.end_effector(tree, q[0]), pose[0, -1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(jk.jacobian(tree, q[0]), jac[0, -1], rtol=0, atol=1e-12)
    assert np.abs(jac[0, -1, :3, -1]).max() > 0.5  # the leader moves the finger
    assert tree.target_kind(jnp.eye(4), "t") == ("pose", 2)
    assert tree.target_kind(jnp.zeros(3), "t") == ("position", 1)


def test_floating_base_is_roll_pitch_yaw_about_world_axes(loaded):
    tree, ref, q, frames, _ = loaded["g1_floating"]
    assert tree.joint_names[:6] == tuple(f"root_{s}" for s in ("x", "y", "z", "rx", "ry", "rz"))
    assert tree.joints[:6] == "PPPRRR"
    assert np.all(np.isinf(np.asarray(tree.limits[:6])))
    pelvis = list(tree.frame_names).index("pelvis") + 5  # the last of its six frames
    got = np.asarray(jk.fk(tree, q))[:, pelvis]
    for b in range(BATCH):
        np.testing.assert_allclose(got[b, :3, 3], q[b, :3], rtol=0, atol=1e-15)
        np.testing.assert_allclose(got[b, :3, :3], ref.base_rot(q[b]), rtol=0, atol=1e-14)


def test_target_error_layout_and_its_derivative(loaded):
    """The residual is ee-major (position rows, then rotation rows) and its derivative
    along q is -task_jacobian of the end effectors' Jacobians (for the rotation rows at
    zero error, where d log(R_t R^T) = -omega exactly)."""
    tree, _, q, _, _ = loaded["mjcf"]
    k = len(tree.ee_names)
    q0 = jnp.asarray(q[0])
    target = np.asarray(jk.end_effector(tree, q[1]))
    for kind, m in (("pose", 6), ("position", 3)):
        tgt = target if kind == "pose" else target[:, :3, 3]
        assert tree.target_kind(tgt) == (kind, 3 if kind == "pose" else 2)

        def err(qq, kind=kind, tgt=tgt):
            return tree.target_error(kind, tgt, tree._end_effector(qq))

        # one jitted program per kind (eagerly, each call re-traced the kernels' scans)
        @jax.jit
        def parts(q0, at, err=err, kind=kind):
            rows = [tree.task_jacobian(kind, tree._ee_pose_jacobian(x)[1]) for x in (q0, at)]
            return err(q0), rows[0], rows[1], jax.jacfwd(err)(at)

        at = q0 if kind == "position" else jnp.asarray(q[1])
        e, rows0, rows, derr = (np.asarray(x) for x in parts(q0, at))
        assert e.shape == (k * m,)
        pose = np.asarray(jk.end_effector(tree, q0))
        for i in range(k):
            np.testing.assert_allclose(
                e[i * m : i * m + 3], target[i, :3, 3] - pose[i, :3, 3], rtol=0, atol=1e-15
            )
        assert rows0.shape == (k * m, tree.dof)
        np.testing.assert_allclose(derr, -rows, rtol=0, atol=1e-12)


def test_interpolate_and_tangent_per_end_effector(loaded):
    tree, _, q, _, _ = loaded["mjcf"]
    a, b = jk.end_effector(tree, q[0]), jk.end_effector(tree, q[1])
    h = 1e-6

    # one jitted program for the five points (s traced), instead of eager op by op
    @jax.jit
    def run(s):
        at = jax.vmap(lambda s: tree.interpolate("pose", a, b, s))(s)
        fd = tree.twist_rows(at[4], (at[3] - at[2]) / (2 * h))
        return at, fd, tree.path_tangent("pose", a, b).reshape(len(tree.ee_names), 6)

    at, fd, tangent = (np.asarray(x) for x in run(jnp.array([0.0, 1.0, 0.5 - h, 0.5 + h, 0.5])))
    np.testing.assert_allclose(at[0], a, rtol=0, atol=1e-15)
    np.testing.assert_allclose(at[1], b, rtol=0, atol=1e-15)
    np.testing.assert_allclose(fd, tangent, rtol=0, atol=1e-8)


def test_bad_input():
    with pytest.raises(jk.JaxkinError, match=r"^ee: no body or site named 'nope'; bodies: \["):
        jk.load(TREE, ee=["l_tool", "nope"])
    with pytest.raises(jk.JaxkinError, match=r"^ee: expected distinct names, got \['l_tool'\]"):
        jk.load(TREE, ee=["l_tool", "r_hand", "l_tool"])
    with pytest.raises(jk.JaxkinError, match=r"^ee: expected body or site names \(str\), got int"):
        jk.load(TREE, ee=["l_tool", 3])
    with pytest.raises(jk.JaxkinError, match=r"^ee: expected at least one"):
        jk.load(TREE, ee=[])
    with pytest.raises(jk.JaxkinError, match=r"^floating_base: True, but no free joint"):
        jk.load(TREE, ee=["l_tool"], floating_base=True)
    with open(TREE) as fh:
        text = fh.read()
    with pytest.raises(jk.JaxkinError, match=r"^ee: joint 'r_wrist' follows a polynomial"):
        jk.load(text.replace('polycoef="0.1 0.5 0 0 0"', 'polycoef="0.1 0.5 0.2 0 0"'), ee="r_hand")
    free = text.replace('<body name="torso" pos="0 0 0.5" euler="0 0 15">',
                        '<body name="torso" pos="0 0 0.5"><freejoint name="fly"/>')  # fmt: skip
    free = free.replace('<joint name="waist" type="hinge" axis="0 0 1" range="-90 90"/>', "")
    with pytest.raises(jk.JaxkinError, match=r"^ee: .*free joint 'fly'.*floating_base=True"):
        jk.load(free, ee=["l_tool", "r_hand"])
    tree = jk.load(free, ee=["l_tool", "r_hand"], floating_base=True)
    assert tree.dof == 6 + 5 and tree.floating == "fly"
    with pytest.raises(jk.JaxkinError, match=r"^target: expected shape \(\.\.\., 2, 3\)"):
        tree.target_kind(jnp.zeros((3, 3)))
    with pytest.raises(jk.JaxkinError, match=r"^chain: the simulator drives fixed-base"):
        tree.mujoco_model()


def test_plot_draws_every_branch(loaded):
    tree, _, q, _, _ = loaded["baxter"]
    path = np.linspace(q[0], q[1], 4)
    fig = jk.plot.trajectory(tree, path)
    arm = [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid() == "arm"]
    pts = np.asarray(arm[-1].get_data_3d()).T  # the arm at the last sample
    ends = np.asarray(jk.end_effector(tree, path[-1]))[:, :3, 3]
    for end in ends:  # every end effector is on the drawn line
        assert np.min(np.linalg.norm(pts - end, axis=1)) < 1e-12
    np.testing.assert_allclose(pts[-1], ends[-1], rtol=0, atol=1e-12)
