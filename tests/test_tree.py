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
import mujoco
import numpy as np
import pytest
from oracles import MODELS, PANDA

import jaxkin as jk
from jaxkin._model.load import compile_model, prepare_urdf, read_source

ROBOTS = os.path.dirname(os.path.dirname(os.path.dirname(PANDA)))
BAXTER = os.path.join(ROBOTS, "baxter_description/urdf/baxter.urdf")
G1 = os.path.join(ROBOTS, "g1_description/urdf/g1_29dof_rev_1_0.urdf")
TREE = os.path.join(MODELS, "tree.xml")
G1_EES = ["left_rubber_hand", "right_rubber_hand", "left_ankle_roll_link", "right_ankle_roll_link"]
TOL = {"fk": 1e-12, "analytic": 1e-12, "autodiff": 1e-12, "fd": 1e-9}
BATCH = 3


def _g1_floating_mjcf():
    """The G1 URDF as MJCF with a free joint on its pelvis (MjSpec, written at test time)."""
    root, _, _ = read_source(G1)
    spec = mujoco.MjSpec.from_string(prepare_urdf(root))
    spec.body("pelvis").add_freejoint(name="root")
    spec.compiler.boundmass = 1e-9
    spec.compiler.boundinertia = 1e-12
    spec.compile()
    return spec.to_xml()


def _rot(axis, a):
    c, s = np.cos(a), np.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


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
        return _rot(2, q[5]) @ _rot(1, q[4]) @ _rot(0, q[3])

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
                    u = [_rot(2, q[5]) @ _rot(1, q[4]) @ [1, 0, 0], _rot(2, q[5]) @ [0, 1, 0],
                         np.array([0.0, 0, 1])][c - 3]  # fmt: skip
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
        src = _g1_floating_mjcf() if src is None else src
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
