"""IK -> trajectory -> replay as one program under `jax.jit`, batched by `jax.vmap` (#17.5).

References: the same pipeline run eagerly, one goal set at a time (the jitted and the
vmapped programs must give its numbers), and FK of the IK answer hitting the goals.

Compiles dominate here (an MJX step takes seconds on a CPU): each chain runs one short
motion (2 waypoints, 0.5 s segments at 100 Hz: T = 101 ticks) in two programs, the
eager kernel (batch 1) and one jit of vmap (batch 2), each compiled once. The
planar arm, T and the batch sizes are test_sim_replay's (its 2R arm, 101 ticks, batch 1
and 2), so the eager replay kernels compiled here are the ones it uses: one compile each
in the suite (the kernel's scan length does not change its compile time, only its key).
"""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxkin as jk

RATE = 100.0
SEGMENT = 0.5
MODELS = Path(__file__).parent / "models"


def _planar():
    arm = jk.planar([1.0, 0.8], link_masses=[1.2, 0.7], joint_masses=[0.5, 0.4], ee_mass=0.3)
    q_goals = np.array([[[-0.9, 0.7], [-0.3, 1.2]], [[-1.4, 0.4], [-0.6, 1.5]]])
    return arm, np.array([-1.2, 0.5]), q_goals


def _loaded():
    arm = jk.load(MODELS / "arm5.xml", ee="tool")
    q0 = np.asarray(jk.sim.rest_configuration(arm))
    steps = np.array([[[0.2, 0.1, 0.05, 0.3, -0.2], [0.4, -0.2, 0.1, 0.5, 0.1]]])
    return arm, q0, q0 + np.concatenate([steps, -steps])


def _position(arm, q):
    """(..., d) end-effector positions: planar [x, y] from (..., 3) poses, spatial [x, y, z]
    from (..., 4, 4) ones."""
    pose = jk.end_effector(arm, q)
    return pose[..., :3, 3] if pose.shape[-2:] == (4, 4) else pose[..., :2]


@pytest.fixture(scope="module", params=["planar", "loaded"])
def case(request):
    """(chain, start q0 (n,), goals (B=2, W=2, d) reachable positions, the pipeline)."""
    arm, q0, q_goals = {"planar": _planar, "loaded": _loaded}[request.param]()
    goals = np.asarray(_position(arm, q_goals))

    def motion(goal_set):
        """(W, d) goals -> (IKResult, Trajectory) from q0 through their IK solutions."""
        res = jk.ik(arm, goal_set, q0)
        traj = jk.traj.through_waypoints(
            res.q, start=q0, segment_duration=SEGMENT, rate_hz=RATE, profile="quintic"
        )
        return res, traj

    def pipeline(goal_set):
        """(W, d) goals -> (IKResult, Replay)."""
        res, traj = motion(goal_set)
        return res, jk.sim.replay(arm, traj)

    return arm, goals, motion, pipeline


@pytest.fixture(scope="module")
def eager(case):
    """The pipeline run eagerly, one goal set at a time: (IKResult, Trajectory, Replay)."""
    arm, goals, motion, _ = case
    runs = [motion(g) for g in goals]
    return [(res, traj, jk.sim.replay(arm, traj)) for res, traj in runs]


def _assert_same(got, want):
    for name in ("t", "q_cmd", "q", "qd", "tau", "ee", "ee_cmd", "tau_limit"):
        a, b = np.asarray(getattr(got, name)), np.asarray(getattr(want, name))
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9, err_msg=name)


def test_eager_pipeline_reaches_the_goals(case, eager):
    """The reference is a real motion: IK hits every goal and the replay runs it."""
    arm, goals, _, _ = case
    for goal_set, (res, traj, rep) in zip(goals, eager, strict=True):
        assert np.all(np.asarray(res.success))
        np.testing.assert_allclose(_position(arm, res.q), goal_set, atol=1e-6)
        assert traj.rate_hz == RATE
        np.testing.assert_allclose(np.diff(traj.t), 1.0 / RATE, rtol=1e-12)
        np.testing.assert_allclose(rep.q_cmd[-1], res.q[-1], atol=1e-12)
        assert rep.q.shape == (2 * round(SEGMENT * RATE) + 1, arm.dof)
        assert np.all(np.isfinite(np.asarray(rep.q)))


def test_vmap_under_jit_equals_each_alone(case, eager):
    """The whole pipeline of a batch of goal sets in one jitted, vmapped program.

    Under `jax.vmap` the pipeline is traced with one goal set's shapes, as under a plain
    `jax.jit` (t traced: before #17.5 this failed with "t must be concrete (replay reads
    the control rate from it)"), so this program also stands for the one-jit case; a
    separate `jax.jit(pipeline)` compiled a second MJX program for the same check."""
    _, goals, _, pipeline = case
    res, rep = jax.jit(jax.vmap(pipeline))(jnp.asarray(goals))
    assert rep.q.shape[0] == len(goals)
    for b, (res_b, _, rep_b) in enumerate(eager):
        np.testing.assert_allclose(res.q[b], res_b.q, rtol=1e-12, atol=1e-12)
        _assert_same(jax.tree.map(lambda x, b=b: x[b], rep), rep_b)


@pytest.mark.parametrize("case", ["planar"], indirect=True)
def test_stacked_trajectories_replay_eagerly(case, eager):
    """A batch stacked by `jax.tree.map` keeps the shared rate and replays as the singles."""
    arm, _, _, _ = case
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *(traj for _, traj, _ in eager))
    assert stacked.rate_hz == RATE and stacked.t.shape == (2, 2 * round(SEGMENT * RATE) + 1)
    rep = jk.sim.replay(arm, stacked)
    for b, (_, _, rep_b) in enumerate(eager):
        _assert_same(jax.tree.map(lambda x, b=b: x[b], rep), rep_b)


# -- the static rate -------------------------------------------------------------------------


def _hand_built(rate_hz=None, steps=11, tick=0.01):
    t = np.arange(steps) * tick
    q = np.stack([np.sin(t), np.cos(t)], -1)
    return jk.traj.Trajectory(t, q, np.zeros_like(q), np.zeros_like(q), rate_hz=rate_hz)


def test_rate_is_static_metadata():
    traj = _hand_built(rate_hz=100)
    assert isinstance(traj.rate_hz, float) and traj.rate_hz == 100.0
    leaves, treedef = jax.tree.flatten(traj)
    assert len(leaves) == 4  # t, q, qd, qdd; the rate lives in the structure
    assert jax.tree.unflatten(treedef, leaves).rate_hz == 100.0
    assert jax.tree.structure(traj) != jax.tree.structure(_hand_built(rate_hz=50.0))
    assert _hand_built().rate_hz is None  # positional construction without a rate
    assert jax.jit(lambda tr: tr)(traj).rate_hz == 100.0


@pytest.mark.parametrize("bad", [0.0, -5.0, float("inf"), float("nan"), True, "100", [100.0]])
def test_bad_rate_raises(bad):
    with pytest.raises(jk.JaxkinError, match="rate_hz"):
        _hand_built(rate_hz=bad)


def test_replay_checks_the_rate_against_concrete_t():
    arm, _, _ = _planar()
    with pytest.raises(jk.JaxkinError, match=r"trajectory: expected t in steps of 1 / 50.0 Hz"):
        jk.sim.replay(arm, _hand_built(rate_hz=50.0, tick=0.01))


def test_replay_without_a_rate_needs_concrete_t():
    """Today's behaviour kept for a hand-built Trajectory: a clear error under jit."""
    arm, _, _ = _planar()
    traj = _hand_built()
    with pytest.raises(jk.JaxkinError, match="t must be concrete.*rate_hz"):
        jax.jit(lambda tr: jk.sim.replay(arm, tr))(traj)
