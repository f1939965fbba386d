"""IK of kinematic trees: independent parts (`SpatialTree.parts`, `solve_parts`), dual-arm
pose pairs, an elbow target, and a floating-base humanoid's hand and foot positions.

Every answer is judged by C MuJoCo's fk of the returned q (`oracles.MjTreeFk`); the
targets are C MuJoCo's fk of configurations sampled within the limits, so they are
reachable. A part's answer is compared, bit for bit, with the same arm loaded and solved
alone. Batches are small and shapes fixed, so the few solver compiles are shared.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from oracles import BAXTER, G1, G1_EES, PANDA, MjTreeFk, g1_floating_mjcf, rotation_angle

import jaxkin as jk
from jaxkin._ik.parts import FIELD_RULES, combine, solve_parts
from jaxkin._ik.result import IKResult
from jaxkin._model.load import compile_model

ELBOW = ["left_gripper", "right_gripper", "left_lower_elbow"]
BATCH, RESTARTS = 6, 8
TOL = 1e-6  # jk.ik's default in float64
#: MuJoCo's fk of the answer against jaxkin's reported errors: both are float64 fk
SLACK = 1e-9


def _sample(tree, rng, size):
    lim = np.asarray(tree.limits)
    lo = np.where(np.isfinite(lim[:, 0]), lim[:, 0], -1.0)
    hi = np.where(np.isfinite(lim[:, 1]), lim[:, 1], 1.0)
    return rng.uniform(lo, hi, (size, tree.dof))


def _errors(ref, q, targets):
    """(pos (B, k) m, rot (B, k) rad) of C MuJoCo's end-effector poses at q."""
    got = ref(np.asarray(q))
    pos = np.linalg.norm(got[..., :3, 3] - targets[..., :3, 3], axis=-1)
    return pos, rotation_angle(got[..., :3, :3], targets[..., :3, :3])


@pytest.fixture(scope="module")
def baxter():
    """(tree, MjTreeFk, targets (B, 3, 4, 4), q0 (B, 14), result of solve_parts): both
    grippers and the left elbow (`ELBOW`), solved once for the tests below (two part
    solvers: the left arm's two poses, the right gripper's)."""
    tree = jk.load(BAXTER, ee=ELBOW)
    ref = MjTreeFk(compile_model(BAXTER), tree)
    rng = np.random.default_rng(2)
    targets = ref(_sample(tree, rng, BATCH))
    q0 = _sample(tree, rng, BATCH)
    res = solve_parts(jk.ik, tree, targets, q0, restarts=RESTARTS)
    return tree, ref, targets, q0, res


def test_parts_split_the_arms_and_equal_the_arms_loaded_alone():
    tree = jk.load(BAXTER, ee=ELBOW)
    parts = tree.parts()
    names = [p.tree.ee_names for p in parts]
    assert names == [("left_gripper", "left_lower_elbow"), ("right_gripper",)]
    np.testing.assert_array_equal(np.sort(np.concatenate([p.joints for p in parts])), np.arange(14))
    np.testing.assert_array_equal(np.sort(np.concatenate([p.ees for p in parts])), np.arange(3))
    for p in parts:
        names = [tree.joint_names[j] for j in p.joints]
        assert all(n.startswith(p.tree.ee_names[0].split("_")[0]) for n in names)
        assert list(p.tree.joint_names) == names
        assert [tree.ee_names[e] for e in p.ees] == list(p.tree.ee_names)
        alone = jk.load(BAXTER, ee=list(p.tree.ee_names))
        leaves, treedef = jax.tree_util.tree_flatten(p.tree)
        leaves_alone, treedef_alone = jax.tree_util.tree_flatten(alone)
        assert treedef == treedef_alone  # names, parents, columns, ...: one compile key
        for a, b in zip(leaves, leaves_alone, strict=True):
            np.testing.assert_array_equal(a, b)
        q = np.random.default_rng(1).uniform(-1, 1, (2, 14))
        np.testing.assert_array_equal(
            jk.end_effector(p.tree, q[:, p.joints]), jk.end_effector(tree, q)[:, p.ees]
        )


def test_shared_joints_and_serial_chains_are_one_part():
    g1 = jk.load(G1, ee=G1_EES)  # fixed pelvis: the waist joins the arms, not the legs
    parts = g1.parts()
    # the legs share no joint with the arms or the waist: three parts (each leg, the arms)
    assert sorted(tuple(p.ees) for p in parts) == [(0, 1), (2,), (3,)]
    arms = next(p for p in parts if len(p.ees) == 2)
    assert {"waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint"} <= set(
        arms.tree.joint_names
    )
    chain = jk.load(PANDA, ee="panda_link8")
    (part,) = chain.parts()
    assert part.tree is chain and part.joints.tolist() == list(range(7))
    tree = jk.load(PANDA, ee=["panda_leftfinger", "panda_rightfinger"])  # the mimic joins them
    (part,) = tree.parts()
    assert part.tree is tree


def test_a_part_solves_as_the_arm_alone_bit_for_bit(baxter):
    tree, _, targets, q0, res = baxter
    assert res.q.shape == (BATCH, 14) and res.pos_error.shape == (BATCH, 3)
    its = 0
    for p in tree.parts():
        alone = jk.load(BAXTER, ee=list(p.tree.ee_names))
        r = jk.ik(alone, targets[:, p.ees], q0[:, p.joints], restarts=RESTARTS)
        np.testing.assert_array_equal(res.q[:, p.joints], r.q)  # the other joints: other part
        np.testing.assert_array_equal(res.pos_error[:, p.ees], r.pos_error)
        np.testing.assert_array_equal(res.rot_error[:, p.ees], r.rot_error)
        its = its + r.iterations
        assert (res.success <= r.success).all()
    np.testing.assert_array_equal(res.iterations, its)


def test_dual_arm_pose_pairs_reach_both_targets_by_mujoco(baxter):
    tree, ref, targets, _, res = baxter
    assert res.success.mean() >= 5 / 6
    pos, rot = _errors(ref, res.q, targets)
    ok = np.asarray(res.success)
    assert (pos[ok] < TOL + SLACK).all() and (rot[ok] < TOL + SLACK).all()
    np.testing.assert_allclose(res.pos_error, pos, rtol=0, atol=SLACK)
    lim = np.asarray(tree.limits)
    assert ((res.q >= lim[:, 0]) & (res.q <= lim[:, 1])).all()


def test_an_elbow_target(baxter):
    """left_lower_elbow is an ancestor of left_gripper: both poses on the left arm's
    seven joints (the elbow's on its first four), the right gripper's on the right arm."""
    tree, ref, targets, _, res = baxter
    assert tree.ee_names == tuple(ELBOW)
    assert res.success.mean() >= 5 / 6 and res.pos_error.shape == (BATCH, 3)
    pos, rot = _errors(ref, res.q, targets)
    ok = np.asarray(res.success)
    assert (pos[ok] < TOL + SLACK).all() and (rot[ok] < TOL + SLACK).all()
    np.testing.assert_allclose(res.rot_error, rot, rtol=0, atol=SLACK)


def test_floating_humanoid_reaches_sampled_hands_and_feet():
    """The G1 on a free joint (35 dof): hand and foot positions, (k, 3) targets, of
    configurations sampled within the limits (the base within 0.3 m and 0.5 rad of the
    origin), from qpos0 (zeros). Positions, not poses: the solver's 24-row pose problem
    compiles for over a minute in float64 (its residual solve is unrolled)."""
    source = g1_floating_mjcf()
    tree = jk.load(source, ee=G1_EES, floating_base=True)
    assert len(tree.parts()) == 1  # the base moves every end effector
    ref = MjTreeFk(compile_model(source), tree)
    rng = np.random.default_rng(3)
    q = _sample(tree, rng, 3)
    q[:, :3] = rng.uniform(-0.3, 0.3, (3, 3))
    q[:, 3:6] = rng.uniform(-0.5, 0.5, (3, 3))
    targets = ref(q)
    q0 = np.zeros(tree.dof)
    res = solve_parts(jk.ik, tree, targets[..., :3, 3], q0, restarts=4)
    assert res.success.all() and res.pos_error.shape == (3, 4)
    np.testing.assert_array_equal(res.rot_error, 0.0)
    pos, _ = _errors(ref, res.q, targets)
    assert (pos < TOL + SLACK).all()
    np.testing.assert_allclose(res.pos_error, pos, rtol=0, atol=SLACK)


def test_combine_follows_the_rule_table_for_every_field():
    assert {f.name for f in dataclasses.fields(IKResult)} <= set(FIELD_RULES)
    tree = jk.load(BAXTER, ee=ELBOW)
    parts = tree.parts()  # joints: left 7..13, right 0..6; ees: left (0, 2), right (1,)
    results = [
        IKResult(
            q=jnp.full((2, len(p.joints)), i + 1.0),
            success=jnp.array([True, i == 0]),
            pos_error=jnp.full((2, len(p.ees)), 10.0 * (i + 1)),
            rot_error=jnp.zeros((2, len(p.ees))),
            iterations=jnp.array([3, 4]) * (i + 1),
            status=jnp.array([0, 2], jnp.int8) * i,
        )
        for i, p in enumerate(parts)
    ]
    out = combine(parts, results)
    assert isinstance(out, IKResult)
    np.testing.assert_array_equal(out.q[0], [2.0] * 7 + [1.0] * 7)
    np.testing.assert_array_equal(out.pos_error[0], [10.0, 20.0, 10.0])
    np.testing.assert_array_equal(out.success, [True, False])
    np.testing.assert_array_equal(out.iterations, [9, 12])
    np.testing.assert_array_equal(out.status, [0, 2])


def test_per_end_effector_and_per_joint_arguments_are_split():
    """`weights` (..., k, m) go to each part by end effector, `active` (n,) by joint (an
    `ik` that records what it gets stands in for the solver), and a wrong size is a
    `JaxkinError` naming the argument."""
    tree = jk.load(BAXTER, ee=ELBOW)
    seen = []

    def record(sub, target, q0, **kw):
        seen.append((sub.ee_names, target.shape, None if q0 is None else q0.shape, kw))
        n, k = sub.dof, len(sub.ee_names)
        zeros = jnp.zeros(target.shape[:-3] + (k,))
        batch = target.shape[:-3]
        return IKResult(jnp.zeros(batch + (n,)), zeros == 0, zeros, zeros,
                        jnp.zeros(batch, jnp.int32), jnp.zeros(batch, jnp.int8))  # fmt: skip

    weights = np.arange(3 * 6.0).reshape(3, 6)
    active = np.arange(14) % 2 == 0
    targets = np.broadcast_to(np.eye(4), (5, 3, 4, 4))
    out = solve_parts(record, tree, targets, None, weights=weights, active=active, key=7)
    assert out.q.shape == (5, 14) and out.success.all()
    for (ees, shape, q0_shape, kw), p in zip(seen, tree.parts(), strict=True):
        assert ees == p.tree.ee_names and shape == (5, len(p.ees), 4, 4) and q0_shape is None
        np.testing.assert_array_equal(kw["weights"], weights[p.ees])
        np.testing.assert_array_equal(kw["active"], active[p.joints])
        assert kw["key"] == 7
    with pytest.raises(jk.JaxkinError, match=r"^weights: expected 3 entries \(one per ee\)"):
        solve_parts(record, tree, targets, None, weights=weights[:2])
    with pytest.raises(jk.JaxkinError, match=r"^active: expected 14 entries \(one per joint\)"):
        solve_parts(record, tree, targets, None, active=active[:7])
    with pytest.raises(jk.JaxkinError, match=r"^target: expected shape \(\.\.\., 3, 3\)"):
        solve_parts(record, tree, targets[:, :2], None)


def test_replay_of_a_fixed_base_tree_on_its_own_model():
    """`jk.sim.replay` drives a tree (a torso, two arms, a coupled wrist) on the file's own
    model: the commands are tracked, and the logged end-effector paths are C MuJoCo's
    positions of the simulated joints (the coupled one expanded by `full_q`)."""
    import mujoco
    from oracles import MODELS

    path = f"{MODELS}/tree.xml"
    tree = jk.load(path, ee=["l_tool", "r_hand"])
    way = np.array([[0.2, 0.1, 0.05, -0.1, 0.3, 0.1], [0.0, -0.2, 0.0, 0.2, -0.1, 0.0]])
    tr = jk.traj.through_waypoints(way, segment_duration=0.2, start=np.zeros(tree.dof),
                                   profile="quintic")  # fmt: skip
    rep = jk.sim.replay(tree, tr, gravity=False)
    assert rep.q.shape == tr.q.shape and rep.ee.shape == (tr.q.shape[0], 2, 3)
    # the position servo lags a 0.2 s quintic move by a few hundredths of a radian
    assert np.abs(np.asarray(rep.q) - np.asarray(rep.q_cmd)).max() < 0.1
    model = mujoco.MjModel.from_xml_path(path)
    data = mujoco.MjData(model)
    adr = [model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)]
           for n in tree.full_joint_names]  # fmt: skip
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "l_tool")
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "r_hand")
    full = np.asarray(tree.full_q(np.asarray(rep.q, np.float64)))
    for k in range(0, full.shape[0], 10):
        data.qpos[adr] = full[k]
        mujoco.mj_kinematics(model, data)
        want = np.stack([data.site_xpos[site], data.xpos[body]])
        np.testing.assert_allclose(np.asarray(rep.ee)[k], want, atol=1e-5)
