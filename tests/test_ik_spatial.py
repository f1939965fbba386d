"""`jk.ik` on spatial chains: round trips on tests/models/arm5.xml and the Franka Panda.

Targets are C MuJoCo's `mj_kinematics` poses of random in-limit configurations, and the
answers are checked with MuJoCo again: the end-effector pose of the answer must be
within `tol` wherever `success` is claimed (and nowhere else), with the joints inside
their limits. Each chain, target kind and batch size compiles the solver for tens of
seconds on a slow CPU, so every test reuses one of five: (64,) pose and position
batches per robot with `restarts=8`, and one target of arm5.
"""

from __future__ import annotations

import jax
import mujoco
import numpy as np
import pytest
from oracles import ARM5, PANDA, MjFk, rotation_angle

import jaxkin as jk
from jaxkin._model.load import compile_model

BATCH = 64
RESTARTS = 8
TOL = 1e-6  # the float64 default for method="lm"


def in_limit_box(chain):
    lim = np.asarray(chain.limits, np.float64)
    lo = np.where(np.isfinite(lim[:, 0]), lim[:, 0], -np.pi)
    hi = np.where(np.isfinite(lim[:, 1]), lim[:, 1], np.pi)
    return lo, hi


def within_limits(chain, q):
    lim = np.asarray(chain.limits, np.float64)
    q = np.asarray(q, np.float64)
    return np.all((q >= lim[:, 0]) & (q <= lim[:, 1]), -1)


@pytest.fixture(scope="module")
def robots():
    """name: (chain, MuJoCo fk, q_star (64, n), target poses (64, 4, 4), starts (64, n))."""
    out = {}
    for i, (name, src, ee, model) in enumerate(
        [
            ("arm5", ARM5, "tool", mujoco.MjModel.from_xml_path(ARM5)),
            ("panda", PANDA, "panda_link8", compile_model(PANDA)),
        ]
    ):
        chain = jk.load(src, ee=ee)
        fk = MjFk(model, chain.joint_names, ee)
        rng = np.random.default_rng(100 + i)
        lo, hi = in_limit_box(chain)
        q_star = rng.uniform(lo, hi, (BATCH, chain.dof))
        q0 = rng.uniform(lo, hi, (BATCH, chain.dof))
        out[name] = (chain, fk, q_star, fk(q_star), q0)
    return out


_SOLVED = {}


def solved(robots, name, kind):
    """The (64,) batch solved once per robot and kind: (targets, result, MuJoCo poses)."""
    if (name, kind) not in _SOLVED:
        chain, fk, _, poses, q0 = robots[name]
        target = poses if kind == "pose" else poses[:, :3, 3]
        res = jk.ik(chain, target, q0, restarts=RESTARTS)
        _SOLVED[name, kind] = (target, res, fk(np.asarray(res.q)))
    return _SOLVED[name, kind]


CASES = [("arm5", "pose"), ("arm5", "position"), ("panda", "pose"), ("panda", "position")]


@pytest.mark.parametrize("name, kind", CASES)
def test_round_trip_answers(robots, name, kind):
    chain, _, _, poses, _ = robots[name]
    target, res, got = solved(robots, name, kind)
    n = chain.dof
    assert res.q.shape == (BATCH, n) and res.success.shape == (BATCH,)
    q = np.asarray(res.q)
    assert np.all(np.isfinite(q))
    assert np.all(within_limits(chain, q))
    pos = np.linalg.norm(got[:, :3, 3] - poses[:, :3, 3], axis=-1)
    rot = rotation_angle(poses[:, :3, :3], got[:, :3, :3]) if kind == "pose" else np.zeros(BATCH)
    # the reported errors are those of the answer (also where it failed)
    np.testing.assert_allclose(res.pos_error, pos, rtol=1e-6, atol=1e-10)
    np.testing.assert_allclose(res.rot_error, rot, rtol=1e-6, atol=1e-10)
    # success is exactly "within tol" (a margin for rounding at the threshold)
    err = np.maximum(pos, rot)
    succ = np.asarray(res.success)
    assert np.all(succ[err <= TOL * (1 - 1e-6)])
    assert not np.any(succ[err > TOL * (1 + 1e-6)])


@pytest.mark.parametrize(
    "name, kind, floor",
    [
        # 5 joints for a 6-D pose, with a short slide: a few random starts fail
        ("arm5", "pose", 0.9),
        ("arm5", "position", 0.95),
        ("panda", "pose", 0.95),
        ("panda", "position", 0.95),
    ],
)
def test_round_trip_success_rate(robots, name, kind, floor):
    _, res, _ = solved(robots, name, kind)
    assert np.mean(np.asarray(res.success)) >= floor


def test_iterations_within_budget(robots):
    _, res, _ = solved(robots, "panda", "pose")
    its = np.asarray(res.iterations)
    assert np.all(its >= 1)
    # max_iters (100) steps per seed (loading a seed may count as one more)
    assert np.all(its <= 101 * (RESTARTS + 1))


def test_batch_shape_and_loop(robots):
    chain, _, q_star, poses, _ = robots["arm5"]
    rng = np.random.default_rng(7)
    lo, hi = in_limit_box(chain)
    q0 = np.clip(q_star + rng.uniform(-0.05, 0.05, q_star.shape), lo, hi)
    flat = jk.ik(chain, poses, q0, restarts=RESTARTS)
    # the same targets as an (8, 8) batch: the same compiled solver, the same answers
    grid = jk.ik(chain, poses.reshape(8, 8, 4, 4), q0.reshape(8, 8, -1), restarts=RESTARTS)
    assert grid.q.shape == (8, 8, chain.dof) and grid.success.shape == (8, 8)
    np.testing.assert_array_equal(grid.q.reshape(BATCH, -1), flat.q)
    # started near their configurations, all are reached
    assert np.all(np.asarray(flat.success))
    # and one call per target gives the same answers (the first five)
    for i in range(5):
        one = jk.ik(chain, poses[i], q0[i], restarts=RESTARTS)
        assert one.q.shape == (chain.dof,) and one.success.shape == ()
        np.testing.assert_allclose(one.q, flat.q[i], rtol=0, atol=1e-10)
        assert bool(one.success) == bool(flat.success[i])
        np.testing.assert_allclose(one.pos_error, flat.pos_error[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(one.rot_error, flat.rot_error[i], rtol=0, atol=1e-12)
        assert int(one.iterations) == int(flat.iterations[i])


def test_chunks_equal_one_call_bitwise(robots):
    # 200 pose targets, chunks of 48 (the last padded): the chunks run fewer solver slots
    # than one call, and XLA's CPU reductions round differently at other sizes, which
    # restarts amplified into other answers (up to 2 pi in a joint) before the solver's
    # sums became ordered additions
    chain, fk, _, _, _ = robots["arm5"]
    rng = np.random.default_rng(21)
    lo, hi = in_limit_box(chain)
    poses = fk(rng.uniform(lo, hi, (200, chain.dof)))
    q0 = rng.uniform(lo, hi, (200, chain.dof))
    one = jk.ik(chain, poses, q0, restarts=RESTARTS)
    chunked = jk.ik(chain, poses, q0, restarts=RESTARTS, chunk_size=48)
    for name in ("q", "success", "pos_error", "rot_error", "iterations"):
        np.testing.assert_array_equal(getattr(chunked, name), getattr(one, name), err_msg=name)
    # and the answers are answers (MuJoCo's fk of q reaches the target where claimed)
    got = fk(np.asarray(one.q))
    err = np.maximum(
        np.linalg.norm(got[:, :3, 3] - poses[:, :3, 3], axis=-1),
        rotation_angle(poses[:, :3, :3], got[:, :3, :3]),
    )
    ok = np.asarray(one.success)
    assert np.mean(ok) >= 0.9 and np.all(err[ok] <= TOL * (1 + 1e-6))


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_pose(robots, bad):
    chain, _, _, poses, q0 = robots["arm5"]
    target = poses[0].copy()
    target[0, 3] = bad
    # the one-target solver of the loop in test_batch_shape_and_loop (a q0 as there: the
    # default q0 would be another program)
    res = jk.ik(chain, target, q0[0], restarts=RESTARTS)
    assert not bool(res.success)
    assert np.all(np.isfinite(np.asarray(res.q)))
    assert within_limits(chain, res.q)


@pytest.mark.parametrize("shape", [(4,), (6,), (2,), (3, 4), (4, 4, 2), (4, 3, 4), ()])
def test_bad_target_shape(robots, shape):
    chain = robots["panda"][0]
    with pytest.raises(jk.JaxkinError, match="target"):
        jk.ik(chain, np.zeros(shape))


@pytest.mark.parametrize("q0", [np.zeros(5), np.zeros((2, 6)), np.zeros(8)])
def test_bad_q0_shape(robots, q0):
    chain = robots["panda"][0]
    with pytest.raises(jk.JaxkinError, match="q0"):
        jk.ik(chain, np.eye(4), q0)


def test_ikresult_leaves(robots):
    _, res, _ = solved(robots, "panda", "position")
    leaves = jax.tree_util.tree_leaves(res)
    assert len(leaves) == 6  # q, success, pos_error, rot_error, iterations, status
    np.testing.assert_array_equal(res.rot_error, 0.0)
