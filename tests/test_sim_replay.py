"""jk.sim.replay: the simulated arm, its controllers and the replay loop on MJX.

References: closed-form rigid-body dynamics of a 2R arm of rods and point masses, C
MuJoCo (`mj_step`, `mj_inverse`) on the same model, and properties (batch = singles,
open loop reproduces a closed-loop run from its logged torques, clipping).

An MJX step takes long to compile on a CPU, so every replay here has the same shapes
(a 2R arm, T = 101 ticks at 100 Hz, batch 1 or 2): the module compiles the kernel twice
(batch 1 and 2) and every other call reuses it.
"""

import mujoco
import numpy as np
import pytest
from instruments import compile_events
from oracles import ARM5

import jaxkin as jk
from jaxkin.sim import _replay
from jaxkin.sim._model import arm_model

RATE = 100.0
SUBSTEPS = 5
L1, L2, M1, M2, MJ2, ME = 1.0, 0.8, 1.2, 0.7, 0.4, 0.3


@pytest.fixture(scope="module")
def arm():
    return jk.planar([L1, L2], link_masses=[M1, M2], joint_masses=[0.5, MJ2], ee_mass=ME)


Q0 = np.array([-1.2, 0.5])
Q1 = np.array([-0.4, 1.3])


def move(profile, q0=Q0, q1=Q1):
    """A 1 s joint move at 100 Hz (T = 101 samples)."""
    return jk.traj.through_waypoints(
        np.stack([q0, q1]), segment_duration=1.0, rate_hz=RATE, profile=profile
    )


@pytest.fixture(scope="module")
def quintic():
    return move("quintic")


@pytest.fixture(scope="module")
def runs(arm, quintic):
    """Single replays of the quintic move, one per controller (one compile)."""
    return {c: jk.sim.replay(arm, quintic, controller=c) for c in ("position", "computed_torque")}


@pytest.fixture(scope="module")
def pair(arm):
    """A batch of two: the same move with the quintic and the linear profile."""
    trajs = [move("quintic"), move("linear")]
    batch = jk.traj.Trajectory(
        *(np.stack([getattr(t, f) for t in trajs]) for f in "t q qd qdd".split())
    )
    return batch, jk.sim.replay(arm, batch, controller="position")


def c_model(arm, **kw):
    model, qadr, dadr = arm_model(arm, timestep=1.0 / RATE / SUBSTEPS, **kw)
    return model, mujoco.MjData(model)


# -- the model -------------------------------------------------------------------------------


def test_model_dynamics_match_closed_form(arm):
    """Mass matrix and gravity torques of the 2R model: rods about their ends, point masses."""
    model, data = c_model(arm)
    arm_a = model.dof_armature
    for q in ([0.3, -0.7], [-1.2, 2.0], [2.5, 0.1]):
        data.qpos[:] = q
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        mass = np.zeros((2, 2))
        mujoco.mj_fullM(model, data, mass)
        c1, c2, c12 = np.cos(q[0]), np.cos(q[1]), np.cos(q[0] + q[1])
        m22 = M2 * L2**2 / 3 + ME * L2**2
        m12 = M2 * (L2**2 / 3 + L1 * L2 / 2 * c2) + ME * (L2**2 + L1 * L2 * c2)
        m11 = (
            M1 * L1**2 / 3
            + MJ2 * L1**2
            + M2 * (L1**2 + L2**2 / 3 + L1 * L2 * c2)
            + ME * (L1**2 + L2**2 + 2 * L1 * L2 * c2)
        )
        want = np.array([[m11, m12], [m12, m22]]) + np.diag(arm_a)
        np.testing.assert_allclose(mass, want, rtol=1e-12, atol=1e-12)
        g = 9.81
        g2 = g * (M2 * L2 / 2 + ME * L2) * c12
        g1 = g * (M1 * L1 / 2 + (M2 + MJ2 + ME) * L1) * c1 + g2
        np.testing.assert_allclose(data.qfrc_bias, [g1, g2], rtol=1e-12, atol=1e-12)
        s1, s12 = np.sin(q[0]), np.sin(q[0] + q[1])
        tip = [L1 * c1 + L2 * c12, L1 * s1 + L2 * s12]
        np.testing.assert_allclose(data.site_xpos[0, :2], tip, atol=1e-12)


def rpr_tip(lengths, offsets, base, q):
    """Closed-form tip of a planar R-P-R chain (the P joint slides before its link)."""
    th0 = base[2] + offsets[0] + q[0]
    p = np.array(base[:2]) + lengths[0] * np.array([np.cos(th0), np.sin(th0)])
    th1 = th0 + offsets[1]
    p = p + (q[1] + lengths[1]) * np.array([np.cos(th1), np.sin(th1)])
    th2 = th1 + offsets[2] + q[2]
    return p + lengths[2] * np.array([np.cos(th2), np.sin(th2)])


def test_model_prismatic_offsets_base_and_options():
    """An RPR chain with offsets and a base: the model's tip follows the closed form;
    gravity off means zero bias at rest; limits become the motors' control ranges."""
    lengths, offsets, base = [0.5, 0.3, 0.2], [0.2, -0.4, 0.3], [0.1, -0.2, 0.5]
    chain = jk.planar(lengths, "RPR", offsets=offsets, base=base)
    model, data = c_model(chain, gravity=False, torque_limit=np.array([2.0, 30.0, np.inf]))
    assert model.jnt_type.tolist() == [
        mujoco.mjtJoint.mjJNT_HINGE,
        mujoco.mjtJoint.mjJNT_SLIDE,
        mujoco.mjtJoint.mjJNT_HINGE,
    ]
    np.testing.assert_array_equal(model.actuator_ctrllimited, [1, 1, 0])
    np.testing.assert_allclose(model.actuator_ctrlrange[:2], [[-2.0, 2.0], [-30.0, 30.0]])
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(-1, 1, 3)
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(
            data.site_xpos[0, :2], rpr_tip(lengths, offsets, base, q), atol=1e-12
        )
        np.testing.assert_allclose(data.qfrc_bias, 0.0, atol=1e-12)


def test_model_of_a_loaded_chain_has_motors_on_its_joints():
    chain = jk.load(ARM5, ee="tool")
    model, qadr, dadr = arm_model(chain, torque_limit=np.full(5, 3.0))
    assert model.nu == 5
    names = [
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, model.actuator_trnid[i, 0])
        for i in range(5)
    ]
    assert names == list(chain.joint_names)
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert not model.geom_contype.any() and not model.geom_conaffinity.any()
    # the file's own bodies and joints, untouched: the same tip and masses as the file's model
    own = mujoco.MjModel.from_xml_path(ARM5)
    np.testing.assert_array_equal(model.body_mass, own.body_mass)
    data, own_data = mujoco.MjData(model), mujoco.MjData(own)
    q = np.array([0.3, -0.4, 0.1, 0.5, -0.2])
    data.qpos[list(qadr)] = q
    own_data.qpos[:] = q
    mujoco.mj_forward(model, data)
    mujoco.mj_forward(own, own_data)
    np.testing.assert_allclose(data.site_xpos, own_data.site_xpos, atol=1e-12)
    np.testing.assert_allclose(data.qfrc_bias, own_data.qfrc_bias, atol=1e-12)


# -- MJX against C MuJoCo --------------------------------------------------------------------


def c_rollout(arm, q0, qd0, torque_at_substep, steps, **kw):
    """C MuJoCo: (q, qd) at the start of each tick, with torques from a callback."""
    model, data = c_model(arm, **kw)
    data.qpos[:], data.qvel[:] = q0, qd0
    qs, qds = [], []
    for k in range(steps):
        qs.append(data.qpos.copy())
        qds.append(data.qvel.copy())
        for _ in range(SUBSTEPS):
            data.ctrl[:] = torque_at_substep(k, model, data)
            mujoco.mj_step(model, data)
    return np.array(qs), np.array(qds)


def test_open_loop_torques_match_c_mujoco(arm, quintic, runs):
    """The computed-torque run's logged torques, replayed open loop on MJX ("torque") and
    on C MuJoCo, give the logged motion to 1e-9 (float64): the log holds the torque
    actually applied, and row k is the state before the step that command drives."""
    ct = runs["computed_torque"]
    tau = np.asarray(ct.tau)
    again = jk.sim.replay(arm, quintic, controller="torque", tau=tau)
    q, qd = c_rollout(arm, Q0, 0.0, lambda k, m, d: tau[k], tau.shape[0])
    np.testing.assert_allclose(np.asarray(ct.q), q, atol=1e-9, rtol=0)
    np.testing.assert_allclose(np.asarray(ct.qd), qd, atol=1e-9, rtol=0)
    np.testing.assert_allclose(np.asarray(again.q), q, atol=1e-9, rtol=0)
    np.testing.assert_allclose(np.asarray(again.tau), tau, atol=0, rtol=0)
    assert np.ptp(q[:, 0]) > 0.5  # the arm really moved


def test_position_servo_matches_c_mujoco(arm, quintic, runs):
    """The PD servo at every physics step, written again against C MuJoCo (gains from the
    mass matrix diagonal at the start, w = 2 pi rate / 20), gives the same run to 1e-9."""
    model, data = c_model(arm)
    data.qpos[:] = Q0
    mujoco.mj_forward(model, data)
    mass = np.zeros((2, 2))
    mujoco.mj_fullM(model, data, mass)
    w = 2 * np.pi * RATE / 20
    kp, kd = np.diag(mass) * w**2, 2 * np.diag(mass) * w
    qc, qdc = np.asarray(quintic.q), np.asarray(quintic.qd)
    applied = []

    def servo(k, m, d):
        u = kp * (qc[k] - d.qpos) + kd * (qdc[k] - d.qvel)
        applied.append(u)
        return u

    q, qd = c_rollout(arm, Q0, 0.0, servo, qc.shape[0])
    rep = runs["position"]
    np.testing.assert_allclose(np.asarray(rep.q), q, atol=1e-9, rtol=0)
    np.testing.assert_allclose(np.asarray(rep.qd), qd, atol=1e-9, rtol=0)
    mean = np.array(applied).reshape(-1, SUBSTEPS, 2).mean(1)
    np.testing.assert_allclose(np.asarray(rep.tau), mean, atol=1e-9, rtol=0)


# -- controllers -----------------------------------------------------------------------------


def test_slow_move_tracked_and_computed_torque_tracks_better(runs, quintic):
    err = {c: np.abs(np.asarray(r.q - r.q_cmd)).max() for c, r in runs.items()}
    assert err["position"] < 0.05  # rad
    assert err["computed_torque"] < 0.2 * err["position"]
    assert err["computed_torque"] < 2e-3
    # the tip follows too (meters)
    tip = {c: np.linalg.norm(np.asarray(r.ee - r.ee_cmd), axis=-1).max() for c, r in runs.items()}
    assert tip["computed_torque"] < tip["position"] < 0.1


def test_linear_profile_needs_more_peak_torque_than_quintic(pair):
    _, rep = pair
    peak = np.abs(np.asarray(rep.tau)).max(axis=(-2, -1))  # per trajectory
    assert peak[1] > 2.0 * peak[0], peak


def test_logged_torque_agrees_with_mj_inverse(arm, runs):
    """C MuJoCo's inverse dynamics of the logged motion (accelerations from the logged
    velocities) gives the logged torques, for the held and the servo torques alike."""
    model, data = c_model(arm)
    for rep in runs.values():
        q, qd, tau = (np.asarray(x) for x in (rep.q, rep.qd, rep.tau))
        acc = np.diff(qd, axis=0) * RATE
        inv = []
        for k in range(len(acc)):
            data.qpos[:], data.qvel[:], data.qacc[:] = q[k], 0.5 * (qd[k] + qd[k + 1]), acc[k]
            mujoco.mj_inverse(model, data)
            inv.append(data.qfrc_inverse.copy())
        scale = np.abs(tau).max()
        np.testing.assert_allclose(np.array(inv), tau[:-1], atol=0.02 * scale)


def test_torque_limit_clips_and_the_log_shows_it(arm, quintic, runs):
    free = np.abs(np.asarray(runs["computed_torque"].tau)).max(0)
    limit = np.array([0.6 * free[0], np.inf])
    rep = jk.sim.replay(arm, quintic, controller="computed_torque", torque_limit=limit)
    tau = np.asarray(rep.tau)
    assert np.all(np.abs(tau[:, 0]) <= limit[0])
    assert np.sum(np.abs(tau[:, 0]) == limit[0]) >= 3  # saturated at the limit, exactly
    np.testing.assert_array_equal(np.asarray(rep.tau_limit), limit)
    # the clipped torques are the applied ones: open loop from the log gives the same run
    q, _ = c_rollout(arm, Q0, 0.0, lambda k, m, d: tau[k], tau.shape[0])
    np.testing.assert_allclose(np.asarray(rep.q), q, atol=1e-9, rtol=0)
    worse = np.abs(np.asarray(rep.q - rep.q_cmd)).max()
    assert worse > 2 * np.abs(np.asarray(runs["computed_torque"].q - quintic.q)).max()


def test_inverse_dynamics_feedforward_and_gravity_switch(arm, quintic):
    """controller="torque" without tau: the trajectory's inverse dynamics, open loop,
    which follows the slow move closely; without gravity, zero torque leaves the arm at
    rest, and with gravity it falls."""
    rep = jk.sim.replay(arm, quintic, controller="torque")
    assert np.abs(np.asarray(rep.q - rep.q_cmd)).max() < 0.05
    still = jk.traj.through_waypoints(np.stack([Q0, Q0]), segment_duration=1.0, rate_hz=RATE)
    zero = np.zeros((101, 2))
    flat = jk.sim.replay(arm, still, controller="torque", tau=zero, gravity=False)
    np.testing.assert_allclose(np.asarray(flat.q), np.broadcast_to(Q0, (101, 2)), atol=1e-12)
    fall = jk.sim.replay(arm, still, controller="torque", tau=zero, gravity=True)
    assert np.abs(np.asarray(fall.q[-1]) - Q0).max() > 0.1


# -- batching, caching -----------------------------------------------------------------------


def test_batched_replay_equals_single_replays(arm, pair, runs):
    batch, rep = pair
    assert rep.q.shape == (2, 101, 2) and rep.t.shape == (2, 101) and rep.ee.shape == (2, 101, 2)
    single = runs["position"]
    np.testing.assert_allclose(np.asarray(rep.q[0]), np.asarray(single.q), atol=1e-12)
    np.testing.assert_allclose(np.asarray(rep.tau[0]), np.asarray(single.tau), atol=1e-9)
    lin = jk.sim.replay(arm, move("linear"), controller="position")
    np.testing.assert_allclose(np.asarray(rep.q[1]), np.asarray(lin.q), atol=1e-12)


def test_second_call_does_not_retrace(arm, quintic, runs):
    heavier = jk.planar([L1, L2], link_masses=[2.0, 1.0], ee_mass=0.5)
    with compile_events() as seen:
        for controller in ("position", "computed_torque", "torque"):
            rep = jk.sim.replay(heavier, quintic, controller=controller, torque_limit=50.0)
    assert not [name for _, name in seen if "_kernel_fn" in str(name)], seen
    assert np.isfinite(np.asarray(rep.q)).all()


# -- bad input -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"controller": "pid"}, "controller"),
        ({"torque_limit": -1.0}, "torque_limit"),
        ({"torque_limit": [1.0, 2.0, 3.0]}, "torque_limit"),
        ({"substeps": 0}, "substeps"),
        ({"gravity": "yes"}, "gravity"),
        ({"tau": np.zeros((101, 2))}, "tau"),  # tau with the position controller
        ({"controller": "torque", "tau": np.zeros((100, 2))}, "tau"),
    ],
)
def test_bad_arguments(arm, quintic, kwargs, name):
    with pytest.raises(jk.JaxkinError, match=name):
        jk.sim.replay(arm, quintic, **kwargs)


def test_bad_trajectories(arm, quintic):
    three = jk.traj.through_waypoints(np.zeros((2, 3)), segment_duration=1.0, rate_hz=RATE)
    with pytest.raises(jk.JaxkinError, match="trajectory.*2 joints"):
        jk.sim.replay(arm, three)
    q = np.array(quintic.q)
    q[5, 1] = np.nan
    with pytest.raises(jk.JaxkinError, match="trajectory.*finite"):
        jk.sim.replay(arm, jk.traj.Trajectory(quintic.t, q, quintic.qd, quintic.qdd))
    t = np.array(quintic.t)
    t[50] += 0.003
    with pytest.raises(jk.JaxkinError, match="trajectory.*evenly"):
        jk.sim.replay(arm, jk.traj.Trajectory(t, quintic.q, quintic.qd, quintic.qdd))
    with pytest.raises(jk.JaxkinError, match="trajectory"):
        jk.sim.replay(arm, quintic.q)
    with pytest.raises(jk.JaxkinError, match="chain"):
        jk.sim.replay("arm", quintic)


def test_joint_indices_as_slices_only_when_contiguous():
    x = np.arange(10.0) * 3
    for idx in ([0, 1, 2], [4, 5], [2, 4, 5], [5, 4], [3]):
        got = _replay._index(idx)
        assert isinstance(got, slice) == (idx in ([0, 1, 2], [4, 5], [3]))
        np.testing.assert_array_equal(x[got], x[np.asarray(idx)])
