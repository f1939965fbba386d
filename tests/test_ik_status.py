"""`IKResult.status`: each code, on a target built to reach it; CONVERGED is `success`
and passes an independent check (the NumPy planar fk, C MuJoCo for the spatial arm)."""

import mujoco
import numpy as np
import pytest
from oracles import ARM5, MjFk, np_planar_fk, rotation_angle

import jaxkin as jk

S = jk.IKStatus
L = [1.0, 0.7]
#: the elbow limited to [-0.3, 0.3]: targets near the base need it bent further
ARM = jk.planar(L, limits=[[-np.pi, np.pi], [-0.3, 0.3]])


def test_codes_are_the_documented_int8_constants():
    assert [int(c) for c in S] == [0, 1, 2, 3, 4]
    assert [c.name for c in S] == [
        "CONVERGED", "STALLED", "BEYOND_REACH", "LIMIT_BLOCKED", "NONFINITE"
    ]  # fmt: skip


@pytest.fixture(scope="module")
def planar_cases():
    reach = np_planar_fk(L, [0.4, 0.2])[:2]  # elbow within its limits
    cases = {
        "converged": reach,
        "beyond_reach": np.array([1.2, 1.5]),  # |t| = 1.92 > 1.0 + 0.7
        "limit_blocked": np_planar_fk(L, [0.3, 1.2])[:2],  # needs the elbow at 1.2
        "nonfinite": np.array([np.nan, 0.5]),
    }
    names = list(cases)
    res = jk.ik(ARM, np.stack([cases[k] for k in names]), [0.1, 0.0])
    return names, np.stack([cases[k] for k in names]), res


def test_planar_codes(planar_cases):
    names, targets, res = planar_cases
    code = dict(zip(names, np.asarray(res.status), strict=True))
    assert code == {
        "converged": S.CONVERGED, "beyond_reach": S.BEYOND_REACH,
        "limit_blocked": S.LIMIT_BLOCKED, "nonfinite": S.NONFINITE,
    }  # fmt: skip
    assert res.status.dtype == np.int8
    np.testing.assert_array_equal(np.asarray(res.status) == S.CONVERGED, res.success)
    # the independent check: the NumPy fk of the converged answer hits its target
    tip = np_planar_fk(L, np.asarray(res.q, np.float64))[:, :2]
    err = np.linalg.norm(tip - targets, axis=-1)
    assert err[0] <= 1e-4 * (1 + 1e-5)
    # the blocked elbow sits at its limit; the target was in the arm's workspace
    assert float(res.q[2, 1]) == pytest.approx(0.3)
    assert np.linalg.norm(targets[2]) < sum(L)


def test_stalled_when_the_iterations_run_out():
    # one LM step from far away: no limit touched, the target in reach, not converged
    res = jk.ik(jk.planar(L), np_planar_fk(L, [2.0, 1.0])[:2], [0.0, 0.3], max_iters=1)
    assert not bool(res.success) and int(res.status) == S.STALLED


def test_beyond_reach_of_a_slide_counts_its_travel():
    # a P joint of travel [0, 0.5] then a 1 m link: reach 1.5 from the base
    arm = jk.planar([0.0, 1.0], "PR", limits=[[0.0, 0.5], [-np.pi, np.pi]])
    res = jk.ik(arm, np.array([[1.45, 0.0], [1.6, 0.0]]))
    np.testing.assert_array_equal(res.status, [S.CONVERGED, S.BEYOND_REACH])


def test_spatial_codes_and_converged_passes_mujoco():
    chain = jk.load(ARM5, ee="tool")
    fk = MjFk(mujoco.MjModel.from_xml_path(ARM5), chain.joint_names, "tool")
    rng = np.random.default_rng(3)
    lo, hi = np.asarray(chain.limits).T
    poses = fk(rng.uniform(np.maximum(lo, -3), np.minimum(hi, 3), (24, chain.dof)))
    poses[0, 0, 3] += 10.0  # far beyond the arm's length
    poses[1, 1, 1] = np.inf
    # from the middle of the limits (zero where unlimited: jk.ik's default start), given as
    # a (24, n) array with 16 restarts: the program of test_ik_weights' unweighted solve
    both = np.isfinite(lo) & np.isfinite(hi)
    mid = np.where(both, 0.5 * (np.where(both, lo, 0.0) + np.where(both, hi, 0.0)), 0.0)
    res = jk.ik(chain, poses, np.tile(mid, (24, 1)), restarts=16)
    code = np.asarray(res.status)
    assert code[0] == S.BEYOND_REACH and code[1] == S.NONFINITE
    ok = code == S.CONVERGED
    np.testing.assert_array_equal(ok, res.success)
    assert ok.mean() > 0.8
    got = fk(np.asarray(res.q, np.float64))[ok]
    pos = np.linalg.norm(got[:, :3, 3] - poses[ok, :3, 3], axis=-1)
    rot = rotation_angle(poses[ok, :3, :3], got[:, :3, :3])
    assert np.all(pos <= 1e-3) and np.all(rot <= np.deg2rad(1.0))


def test_tree_reach_bound_holds_and_proves_beyond_reach():
    from oracles import BAXTER

    robot = jk.load(BAXTER, ee=["left_gripper", "right_gripper"])
    anchor, radius = (np.asarray(x) for x in robot.reach_bound())
    assert anchor.shape == (2, 3) and radius.shape == (2,)
    lo, hi = np.asarray(robot.limits).T
    q = np.random.default_rng(5).uniform(lo, hi, (500, robot.dof))
    tips = np.asarray(jk.end_effector(robot, q))[..., :3, 3]
    assert np.all(np.linalg.norm(tips - anchor, axis=-1) <= radius * (1 + 1e-6))  # a bound
    # the right gripper's target 5 m away: the pair is beyond reach, whatever the left
    goal = np.array(jk.end_effector(robot, q[:2]))
    goal[1, 1, :3, 3] += [0.0, -5.0, 0.0]
    res = jk.ik(robot, goal, restarts=2)
    np.testing.assert_array_equal(res.status, [S.CONVERGED, S.BEYOND_REACH])
