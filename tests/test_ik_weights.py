"""`jk.ik`'s `weights` (a freed axis, weighted rows) and `active` (locked joints):
answers checked by C MuJoCo's fk, locked joints bit for bit, no retrace for new values."""

import mujoco
import numpy as np
import pytest
from instruments import compile_events
from oracles import ARM5, MjFk, rotation_angle

import jaxkin as jk

N = 24


@pytest.fixture(scope="module")
def arm():
    chain = jk.load(ARM5, ee="tool")
    fk = MjFk(mujoco.MjModel.from_xml_path(ARM5), chain.joint_names, "tool")
    rng = np.random.default_rng(7)
    lo, hi = np.asarray(chain.limits).T
    lo, hi = np.maximum(lo, -2.5), np.minimum(hi, 2.5)
    q_star = rng.uniform(lo, hi, (N, chain.dof))
    q0 = rng.uniform(lo, hi, (N, chain.dof))
    return chain, fk, q_star, q0


def spin(poses, angle):
    """The poses turned about their own z axis by `angle` (a tool's free spin)."""
    c, s = np.cos(angle), np.sin(angle)
    rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    out = np.array(poses)
    out[..., :3, :3] = out[..., :3, :3] @ rz
    return out


def test_free_spin_axis_is_not_judged(arm):
    chain, fk, q_star, q0 = arm
    poses = spin(fk(q_star), 0.7)  # the tool spun: this exact pose may be out of reach
    w = np.array([1, 1, 1, 1, 1, 0.0])  # rotation about the target's own z is free
    res = jk.ik(chain, poses, q0, restarts=16, weights=w)
    ok = np.asarray(res.success)
    assert ok.mean() > 0.9
    got = fk(np.asarray(res.q, np.float64))[ok]
    # MuJoCo: the position and the tool's z axis match; the spin about it is anything
    pos = np.linalg.norm(got[:, :3, 3] - poses[ok, :3, 3], axis=-1)
    z = np.einsum("bi,bi->b", got[:, :3, 2], poses[ok, :3, 2])
    assert np.all(pos <= 1e-6 * 1.01) and np.all(np.arccos(np.clip(z, -1, 1)) <= 2e-6)
    # the full rotation error is large: success ignored it, rot_error excludes it
    full = rotation_angle(poses[ok, :3, :3], got[:, :3, :3])
    assert np.median(full) > 0.1
    assert np.all(np.asarray(res.rot_error)[ok] <= 1e-6)
    # unweighted, the spun poses mostly fail (5 joints cannot turn the tool freely)
    plain = jk.ik(chain, poses, q0, restarts=16)
    assert np.mean(np.asarray(plain.success)) < ok.mean()


def test_freed_axes_are_ignored_by_success_and_the_errors(arm):
    # the rotation rows freed: judged as a position target is, by MuJoCo's fk of the answer
    chain, fk, q_star, q0 = arm
    poses = spin(fk(q_star), 2.0)
    freed = jk.ik(chain, poses, q0, weights=np.array([1, 1, 1, 0, 0, 0.0]))
    got = fk(np.asarray(freed.q, np.float64))
    pos = np.linalg.norm(got[:, :3, 3] - poses[:, :3, 3], axis=-1)
    np.testing.assert_allclose(freed.pos_error, pos, rtol=1e-6, atol=1e-12)
    np.testing.assert_array_equal(freed.rot_error, 0.0)
    np.testing.assert_array_equal(freed.success, pos <= 1e-6)
    assert np.mean(np.asarray(freed.success)) > 0.8
    # as many as the position targets themselves
    position = jk.ik(chain, poses[:, :3, 3], q0)
    assert abs(np.mean(np.asarray(freed.success)) - np.mean(np.asarray(position.success))) < 0.1


def test_locked_joints_stay_at_q0_bit_for_bit(arm):
    chain, fk, q_star, q0 = arm
    active = np.array([True, False, True, True, False])
    q_star = np.where(active, q_star, q0)  # reachable with the locked joints at q0
    poses = fk(q_star)
    res = jk.ik(chain, poses[:, :3, 3], q0, restarts=8, active=active)
    q = np.asarray(res.q)
    np.testing.assert_array_equal(q[:, ~active], q0[:, ~active])
    ok = np.asarray(res.success)
    assert ok.mean() > 0.9
    pos = np.linalg.norm(fk(q.astype(np.float64))[ok, :3, 3] - poses[ok, :3, 3], axis=-1)
    assert np.all(pos <= 1e-6 * 1.01)


def test_equal_limits_lock_a_joint():
    arm = jk.planar([1.0, 0.8, 0.5], limits=[[-3, 3], [0.4, 0.4], [-3, 3]])
    target = jk.end_effector(arm, np.array([0.3, 0.4, -0.6]))[:2]
    res = jk.ik(arm, target, restarts=4)
    assert bool(res.success) and float(res.q[1]) == pytest.approx(0.4, abs=0)


def test_new_weights_and_active_do_not_retrace(arm):
    chain, fk, q_star, q0 = arm
    poses = fk(q_star)[:4]
    kw = dict(restarts=1, max_iters=5)
    jk.ik(chain, poses, q0[:4], weights=np.ones(6), active=np.ones(5, bool), **kw)
    with compile_events() as seen:
        jk.ik(
            chain,
            poses,
            q0[:4],
            weights=np.full(6, 0.5),
            active=np.eye(5, dtype=bool)[1] == 0,
            **kw,
        )
    assert seen == []


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(weights=np.ones(5)), r"^weights: expected shape \(\.\.\., 6\)"),
        (dict(weights=-np.ones(6)), r"^weights: expected non-negative"),
        (dict(active=np.ones(4, bool)), r"^active: expected \(5,\) bools"),
        (dict(active=np.ones(5)), r"^active: expected \(5,\) bools"),
    ],
)
def test_bad_weights_and_active(arm, kwargs, match):
    chain, fk, q_star, _ = arm
    with pytest.raises(jk.JaxkinError, match=match):
        jk.ik(chain, fk(q_star[:2]), **kwargs)


def test_planar_weights_in_the_target_frame():
    # weight 0 on the target frame's x row: the tip may slide along the line through the
    # target in the direction theta_target; the angle and the normal offset are solved
    arm = jk.planar([1.0, 0.8, 0.5])
    rng = np.random.default_rng(2)
    q_star = rng.uniform(-2, 2, (16, 3))
    goal = np.array(jk.end_effector(arm, q_star))
    goal[:, :2] += 0.3 * np.stack([np.cos(goal[:, 2]), np.sin(goal[:, 2])], -1)  # along x_t
    res = jk.ik(arm, goal, restarts=4, weights=np.array([0.0, 1.0, 1.0]))
    ok = np.asarray(res.success)
    assert ok.mean() > 0.8
    tip = np.asarray(jk.end_effector(arm, res.q), np.float64)
    d = tip[:, :2] - goal[:, :2]
    normal = -np.sin(goal[:, 2]) * d[:, 0] + np.cos(goal[:, 2]) * d[:, 1]
    turn = np.angle(np.exp(1j * (tip[:, 2] - goal[:, 2])))
    assert np.all(np.abs(normal[ok]) <= 1e-6 * 1.01) and np.all(np.abs(turn[ok]) <= 1e-6)
    np.testing.assert_allclose(np.asarray(res.pos_error)[ok], np.abs(normal[ok]), atol=1e-9)
