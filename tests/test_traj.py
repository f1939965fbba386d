"""`jk.traj`: joint and workspace lines, time scaling, waypoint motions and limit checks.

References are independent of jaxkin: NumPy's linspace, the planar arm's closed-form
tip, straight-line geometry, SciPy's Slerp for rotations, closed forms of the profiles
(peak values, the minimum-jerk cost 720 / T^5), finite differences and autodiff.
Every IK path compiles the solver (seconds on a slow CPU), so the IK tests share a
few module-scoped results of one shape each.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

import jaxkin as jk

PI = np.pi
Q_COURSE = np.array([PI / 4, PI / 2, PI / 2])
STEPS = 100
ALL = ("linear", "trapezoid", "cubic", "quintic", "min_jerk")


def tip_rrr(q):
    """(..., 2) tip of the planar RRR arm with unit links, in closed form."""
    th = np.cumsum(np.asarray(q, np.float64), -1)
    return np.stack([np.cos(th).sum(-1), np.sin(th).sum(-1)], -1)


@pytest.fixture(scope="module")
def arm():
    return jk.planar([1.0, 1.0, 1.0])


@pytest.fixture(scope="module")
def line(arm):
    """The course's workspace line: RRR from [pi/4, pi/2, pi/2] to [1, 2] in 100 steps."""
    return jk.traj.linear_workspace(arm, Q_COURSE, [1.0, 2.0], STEPS, full_output=True)


# -- joint lines ------------------------------------------------------------------------


def test_linear_joint_course():
    q_end = np.array([0.0, PI / 2, 0.0])
    Q = np.asarray(jk.traj.linear_joint(Q_COURSE, q_end, STEPS))
    assert Q.shape == (STEPS, 3)
    for j in range(3):
        np.testing.assert_allclose(Q[:, j], np.linspace(Q_COURSE[j], q_end[j], STEPS), atol=1e-14)
    np.testing.assert_array_equal(Q[0], Q_COURSE)
    np.testing.assert_array_equal(Q[-1], q_end)
    # linear in every joint: constant steps, zero second differences
    np.testing.assert_allclose(np.diff(Q, 2, axis=0), 0.0, atol=1e-14)


def test_linear_joint_batch_vmap_jit_float32():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    batched = jk.traj.linear_joint(a, b, 7)
    assert batched.shape == (4, 7, 3)
    loop = np.stack([jk.traj.linear_joint(x, y, 7) for x, y in zip(a, b, strict=True)])
    np.testing.assert_allclose(batched, loop, atol=1e-15)
    vm = jax.vmap(lambda x, y: jk.traj.linear_joint(x, y, 7))(a, b)
    np.testing.assert_allclose(vm, loop, atol=1e-15)
    jitted = jax.jit(lambda x, y: jk.traj.linear_joint(x, y, 7))(a[0], b[0])
    np.testing.assert_allclose(jitted, loop[0], atol=1e-15)
    f32 = jk.traj.linear_joint(a[0].astype(np.float32), b[0].astype(np.float32), 7)
    assert f32.dtype == jnp.float32
    np.testing.assert_allclose(f32, loop[0], atol=1e-6)


# -- workspace lines --------------------------------------------------------------------


def test_linear_workspace_course_straight_monotone_no_jumps(line):
    Q, res = line
    Q = np.asarray(Q)
    assert Q.shape == (STEPS, 3)
    assert np.asarray(res.success).all()
    np.testing.assert_array_equal(Q[0], Q_COURSE)
    p = tip_rrr(Q)
    p0, goal = tip_rrr(Q_COURSE), np.array([1.0, 2.0])
    d = goal - p0
    rel = p - p0
    dist = np.abs(d[0] * rel[:, 1] - d[1] * rel[:, 0]) / np.linalg.norm(d)
    assert dist.max() < 1e-6, dist.max()  # on the straight line
    u = rel @ d / (d @ d)  # position along it, 0 at the start and 1 at the goal
    assert np.all(np.diff(u) > 0)  # monotone
    np.testing.assert_allclose(u, np.linspace(0.0, 1.0, STEPS), atol=1e-6)  # equal steps
    np.testing.assert_allclose(p[-1], goal, atol=1e-6)
    # no jumps: no joint step is large against that joint's average step
    steps = np.abs(np.diff(Q, axis=0))
    total = steps.sum(0)
    assert np.all(steps.max(0) <= 3.0 * total / (STEPS - 1) + 1e-9), (steps.max(0), total)
    assert steps.max() < 0.05


def test_linear_workspace_unreachable_is_flagged(arm):
    goal = [3.0, 2.0]  # |goal| > 3 = the reach
    with pytest.raises(jk.JaxkinError, match=r"goal: step \d+ of 100.*full_output=True"):
        jk.traj.linear_workspace(arm, Q_COURSE, goal, STEPS)
    Q, res = jk.traj.linear_workspace(arm, Q_COURSE, goal, STEPS, full_output=True)
    ok = np.asarray(res.success)
    p0 = tip_rrr(Q_COURSE)
    targets = p0 + np.linspace(0, 1, STEPS)[:, None] * (np.array(goal) - p0)
    radius = np.linalg.norm(targets, axis=-1)
    assert not ok[radius > 3.0 + 1e-6].any()
    assert ok[radius < 2.9].all()
    # the closest configurations are still finite and reach towards the goal
    assert np.isfinite(np.asarray(Q)).all()
    np.testing.assert_allclose(np.linalg.norm(tip_rrr(Q[-1])), 3.0, atol=1e-3)


def test_linear_workspace_batch_vmap_jit(arm, line):
    """A batched call, jit(vmap(.)) and the eager loop agree."""
    q2 = np.stack([Q_COURSE, Q_COURSE + np.array([0.1, -0.2, 0.1])])
    g2 = np.array([[1.0, 2.0], [0.5, 2.2]])
    eager = [line[0], jk.traj.linear_workspace(arm, q2[1], g2[1], STEPS)]
    batched = jk.traj.linear_workspace(arm, q2, g2, STEPS)
    assert batched.shape == (2, STEPS, 3)
    vj = jax.jit(jax.vmap(lambda q, g: jk.traj.linear_workspace(arm, q, g, STEPS)))(q2, g2)
    for i in range(2):
        np.testing.assert_allclose(batched[i], eager[i], atol=1e-9)
        np.testing.assert_allclose(vj[i], eager[i], atol=1e-9)


def test_linear_workspace_se2_float32():
    """An SE(2) goal in float32: the tip on the line, its angle turning the short way."""
    arm32 = jk.planar(np.ones(3, np.float32))
    goal = np.array([1.0, 2.0, PI / 2], np.float32)
    Q, res = jk.traj.linear_workspace(
        arm32, Q_COURSE.astype(np.float32), goal, STEPS, full_output=True
    )
    assert Q.dtype == jnp.float32 and res.pos_error.dtype == jnp.float32
    assert np.asarray(res.success).all()
    p, p0 = tip_rrr(Q), tip_rrr(Q_COURSE)
    d = goal[:2] - p0
    rel = p - p0
    assert (np.abs(d[0] * rel[:, 1] - d[1] * rel[:, 0]) / np.linalg.norm(d)).max() < 1e-4
    np.testing.assert_allclose(rel @ d / (d @ d), np.linspace(0, 1, STEPS), atol=1e-4)
    # from 5 pi / 4 to pi / 2 the short way is -3 pi / 4 (not +5 pi / 4)
    theta = np.cumsum(np.asarray(Q, np.float64), -1)[:, -1]
    want = 5 * PI / 4 - 0.75 * PI * np.linspace(0, 1, STEPS)
    np.testing.assert_allclose(np.angle(np.exp(1j * (theta - want))), 0.0, atol=1e-4)


SIX = """<mujoco><worldbody><body name="b0">
  <joint name="x" type="slide" axis="1 0 0" range="-2 2"/>
  <body name="b1"><joint name="y" type="slide" axis="0 1 0" range="-2 2"/>
  <body name="b2"><joint name="z" type="slide" axis="0 0 1" range="-2 2"/>
  <body name="b3"><joint name="rz" type="hinge" axis="0 0 1"/>
  <body name="b4"><joint name="ry" type="hinge" axis="0 1 0"/>
  <body name="b5"><joint name="rx" type="hinge" axis="1 0 0"/>
  <site name="tool"/>
  </body></body></body></body></body></body></worldbody></mujoco>"""


def _zyx(q):
    return Rotation.from_euler("ZYX", q).as_matrix()


def test_linear_workspace_se3_geodesic():
    """A Cartesian arm with a Z-Y-X wrist: the tool position moves on the segment (the
    slides are linear) and its rotation follows SciPy's Slerp between the two poses."""
    chain = jk.load(SIX, ee="tool")
    q0 = np.array([0.1, -0.2, 0.3, 0.2, -0.3, 0.4])
    q1 = np.array([0.5, 0.3, -0.1, 1.2, 0.4, -0.6])
    goal = np.eye(4)
    goal[:3, :3], goal[:3, 3] = _zyx(q1[3:]), q1[:3]
    n = 11
    Q, res = jk.traj.linear_workspace(chain, q0, goal, n, full_output=True)
    assert np.asarray(res.success).all()
    Q = np.asarray(Q)
    s = np.linspace(0.0, 1.0, n)
    np.testing.assert_allclose(Q[:, :3], (1 - s)[:, None] * q0[:3] + s[:, None] * q1[:3], atol=1e-6)
    ref = Slerp([0.0, 1.0], Rotation.from_matrix([_zyx(q0[3:]), _zyx(q1[3:])]))(s)
    got = Rotation.from_matrix(_zyx(Q[:, 3:]))
    assert (got * ref.inv()).magnitude().max() < 1e-6


def test_workspace_rotation_path_helpers():
    """The geodesic and its tangent: R(s) = exp(s phi) R_a, angular velocity phi."""
    from jaxkin._math import so3

    chain = jk.load(SIX, ee="tool")
    a, b = np.eye(4), np.eye(4)
    a[:3, :3], b[:3, :3] = _zyx([0.3, -0.2, 0.5]), _zyx([-1.0, 0.7, 2.0])
    b[:3, 3] = [0.1, 0.2, 0.3]
    tan = np.asarray(jax.jit(lambda x, y: chain.path_tangent("pose", x, y))(a, b))
    point_at = jax.jit(lambda x, y, s: chain.interpolate("pose", x, y, s))
    phi = Rotation.from_matrix(b[:3, :3] @ a[:3, :3].T).as_rotvec()
    np.testing.assert_allclose(tan, np.r_[b[:3, 3], phi], atol=1e-12)
    for s in (0.0, 0.3, 1.0):
        got = np.asarray(point_at(a, b, s))
        want = Rotation.from_rotvec(s * phi).as_matrix() @ a[:3, :3]
        np.testing.assert_allclose(got[:3, :3], want, atol=1e-12)
        np.testing.assert_allclose(got[3], [0, 0, 0, 1])
    np.testing.assert_allclose(so3.exp(jnp.zeros(3)), np.eye(3), atol=0)


# -- time scaling -----------------------------------------------------------------------


@pytest.mark.parametrize("kind", ALL)
def test_profile_ends_and_monotone(kind):
    T = 2.0
    t = np.linspace(0.0, T, 401)
    s, sd, sdd = (np.asarray(x) for x in jk.traj.time_scaling(kind, t, T))
    assert s[0] == 0.0 and s[-1] == 1.0
    assert np.all(np.diff(s) >= 0) and np.all(sd >= 0)
    if kind == "linear":
        np.testing.assert_allclose(sd, 1.0 / T)
        np.testing.assert_allclose(sdd, 0.0)
    else:
        assert abs(sd[0]) < 1e-14 and abs(sd[-1]) < 1e-14
    if kind in ("quintic", "min_jerk"):
        assert abs(sdd[0]) < 1e-14 and abs(sdd[-1]) < 1e-14
    # at rest outside [0, T]
    out = [np.asarray(x) for x in jk.traj.time_scaling(kind, np.array([-1.0, T + 1.0]), T)]
    np.testing.assert_array_equal(np.stack(out), [[0, 1], [0, 0], [0, 0]])


@pytest.mark.parametrize("kind", ALL)
def test_profile_derivatives_match_fd_and_autodiff(kind):
    T, h = 1.5, 1e-5
    # interior points clear of the trapezoid's switching times (0.375, 1.125)
    t = np.linspace(0.01, T - 0.01, 37)
    t = t[(np.abs(t - 0.375) > 1e-3) & (np.abs(t - 1.125) > 1e-3)]

    def f(x):
        return [np.asarray(y) for y in jk.traj.time_scaling(kind, x, T)]

    s, sd, sdd = f(t)
    (sp, sdp, _), (sm, sdm, _) = f(t + h), f(t - h)
    np.testing.assert_allclose(sd, (sp - sm) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(sdd, (sdp - sdm) / (2 * h), atol=1e-7)
    ds = jax.vmap(jax.grad(lambda x: jk.traj.time_scaling(kind, x, T)[0]))(jnp.asarray(t))
    np.testing.assert_allclose(ds, sd, atol=1e-12)


@pytest.mark.parametrize("blend", [0.1, 0.25, 0.5])
def test_trapezoid_closed_form_peaks(blend):
    T = 3.0
    t = np.linspace(0.0, T, 3001)
    s, sd, sdd = (np.asarray(x) for x in jk.traj.time_scaling("trapezoid", t, T, blend=blend))
    acc = 1.0 / (blend * (1.0 - blend) * T**2)
    np.testing.assert_allclose(np.abs(sdd).max(), acc, rtol=1e-12)
    np.testing.assert_allclose(sd.max(), 1.0 / ((1.0 - blend) * T), rtol=1e-12)
    # the acceleration phase lasts blend * T
    np.testing.assert_allclose(t[sdd > 0].max(), blend * T, atol=T / 3000 + 1e-12)
    # the peak acceleration also follows from s alone: second differences of s
    h = t[1] - t[0]
    fd = np.diff(s, 2) / h**2
    np.testing.assert_allclose(np.abs(fd).max(), acc, rtol=1e-6)


def test_min_jerk_minimizes_jerk():
    """Its jerk cost is the rest-to-rest minimum 720 / T^5 (Flash and Hogan); the cubic
    and trapezoid profiles have jumps in acceleration (unbounded jerk)."""
    T = 2.0
    t = np.linspace(0.0, T, 20001)
    h = t[1] - t[0]
    _, _, sdd = (np.asarray(x) for x in jk.traj.time_scaling("min_jerk", t, T))
    jerk = np.diff(sdd) / h
    np.testing.assert_allclose(np.sum(jerk**2) * h, 720.0 / T**5, rtol=1e-5)
    for kind in ("cubic", "trapezoid"):
        _, _, a = (np.asarray(x) for x in jk.traj.time_scaling(kind, t, T))
        assert np.abs(np.diff(np.r_[0.0, a, 0.0])).max() > 0.5 / T**2


def test_step_profile_is_no_trajectory():
    s, sd, sdd = jk.traj.time_scaling("step", np.array([0.0, 1e-9, 1.0, 2.0]), 2.0)
    np.testing.assert_array_equal(s, [0.0, 1.0, 1.0, 1.0])
    np.testing.assert_array_equal(sd, 0.0)


def test_time_scaling_broadcast_vmap_jit_float32():
    t = np.linspace(0.0, 2.0, 9)
    durations = np.array([1.0, 2.0, 4.0])
    got = jk.traj.time_scaling("quintic", t[None, :], durations[:, None])
    assert got[0].shape == (3, 9)
    for i, T in enumerate(durations):
        tau = np.clip(t / T, 0, 1)
        np.testing.assert_allclose(got[0][i], 10 * tau**3 - 15 * tau**4 + 6 * tau**5, atol=1e-14)
    vm = jax.vmap(lambda T: jk.traj.time_scaling("quintic", t, T))(durations)
    jt = jax.jit(lambda T: jk.traj.time_scaling("quintic", t, T))(2.0)
    for k in range(3):
        np.testing.assert_allclose(vm[k], got[k], atol=1e-15)
        np.testing.assert_allclose(jt[k], got[k][1], atol=1e-15)
    f32 = jk.traj.time_scaling("trapezoid", t.astype(np.float32), 2.0)
    assert all(x.dtype == jnp.float32 for x in f32)


# -- waypoints --------------------------------------------------------------------------

WAYPOINTS = np.array([[0.0, 0.5, -0.5], [1.0, -0.5, 0.2], [0.3, 0.3, 0.3]])


@pytest.mark.parametrize("profile", ALL)
def test_through_waypoints_timing_and_exactness(profile):
    tr = jk.traj.through_waypoints(WAYPOINTS, start=Q_COURSE, profile=profile)
    # 3 segments of 2 s at 100 Hz: 200 intervals each, the last waypoint included
    assert tr.t.shape == (601,) and tr.q.shape == tr.qd.shape == tr.qdd.shape == (601, 3)
    np.testing.assert_allclose(tr.t, np.arange(601) / 100.0, atol=1e-14)
    assert float(tr.t[-1]) == pytest.approx(6.0)
    q = np.asarray(tr.q)
    np.testing.assert_array_equal(q[0], Q_COURSE)
    for k in range(3):
        np.testing.assert_array_equal(q[200 * (k + 1)], WAYPOINTS[k])
    if profile != "linear":  # at rest at every waypoint
        np.testing.assert_allclose(np.asarray(tr.qd)[::200], 0.0, atol=1e-14)
    # each segment stays on the straight joint line between its ends
    seg = q[200:401]
    u = (seg - WAYPOINTS[0]) @ (WAYPOINTS[1] - WAYPOINTS[0])
    u /= np.sum((WAYPOINTS[1] - WAYPOINTS[0]) ** 2)
    np.testing.assert_allclose(seg, WAYPOINTS[0] + u[:, None] * (WAYPOINTS[1] - WAYPOINTS[0]))
    assert np.all(np.diff(u) >= -1e-15)


@pytest.mark.parametrize("profile", ["trapezoid", "quintic"])
def test_through_waypoints_derivatives_match_fd(profile):
    tr = jk.traj.through_waypoints(WAYPOINTS, rate_hz=1000.0, profile=profile)
    t, q, qd, qdd = (np.asarray(x) for x in (tr.t, tr.q, tr.qd, tr.qdd))
    h = t[1] - t[0]
    inner = np.r_[1:1999, 2001:3999]  # central differences inside the two segments
    # away from the trapezoid's acceleration steps (where q is only C1)
    smooth = np.abs(qdd[inner + 1] - qdd[inner - 1]).max(1) < 0.1 * np.abs(qdd).max()
    inner = inner[smooth]
    assert inner.size > 3900
    fd = (q[inner + 1] - q[inner - 1]) / (2 * h)
    np.testing.assert_allclose(qd[inner], fd, atol=1e-5)
    fd2 = (qd[inner + 1] - qd[inner - 1]) / (2 * h)
    np.testing.assert_allclose(qdd[inner], fd2, atol=1e-4)


def test_through_waypoints_counts_and_rounding():
    tr = jk.traj.through_waypoints(WAYPOINTS)  # no start: 2 segments
    assert tr.q.shape == (401, 3)
    np.testing.assert_array_equal(np.asarray(tr.q)[[0, 200, 400]], WAYPOINTS)
    # 1/3 s at 30 Hz = 10 intervals; the waypoint sits at t = 1/3 s exactly
    tr = jk.traj.through_waypoints(WAYPOINTS[:2], segment_duration=1 / 3, rate_hz=30.0)
    assert tr.q.shape == (11, 3)
    assert float(tr.t[-1]) == pytest.approx(1 / 3)
    one = jk.traj.through_waypoints(WAYPOINTS[:1], start=Q_COURSE, segment_duration=0.5)
    assert one.q.shape == (51, 3)


def test_through_waypoints_batch_vmap_jit_float32():
    rng = np.random.default_rng(1)
    w = rng.normal(size=(4, 3, 3))
    starts = rng.normal(size=(4, 3))
    kw = dict(segment_duration=0.5, rate_hz=20.0, profile="cubic")
    batched = jk.traj.through_waypoints(w, start=starts, **kw)
    assert batched.q.shape == (4, 31, 3) and batched.t.shape == (4, 31)
    loop = [jk.traj.through_waypoints(w[i], start=starts[i], **kw) for i in range(4)]
    vm = jax.vmap(lambda a, b: jk.traj.through_waypoints(a, start=b, **kw))(w, starts)
    jt = jax.jit(lambda a, b: jk.traj.through_waypoints(a, start=b, **kw))(w[0], starts[0])
    for f in ("t", "q", "qd", "qdd"):
        ref = np.stack([getattr(x, f) for x in loop])
        np.testing.assert_allclose(getattr(batched, f), ref, atol=1e-14)
        np.testing.assert_allclose(getattr(vm, f), ref, atol=1e-14)
        np.testing.assert_allclose(getattr(jt, f), ref[0], atol=1e-14)
    f32 = jk.traj.through_waypoints(w[0].astype(np.float32), **kw)
    assert all(x.dtype == jnp.float32 for x in (f32.t, f32.q, f32.qd, f32.qdd))


@pytest.fixture(scope="module")
def workspace_motion(arm):
    points = np.array([[1.0, 2.0], [2.0, 0.5]])
    tr, res = jk.traj.through_workspace_points(
        arm, points, Q_COURSE, rate_hz=50.0, profile="quintic", tol=1e-10, full_output=True
    )
    return points, tr, res


def test_through_workspace_points_hits_points_on_lines(workspace_motion):
    points, tr, res = workspace_motion
    assert tr.q.shape == (201, 3) and tr.t.shape == (201,)
    assert np.asarray(res.success).all()
    p = tip_rrr(tr.q)
    np.testing.assert_array_equal(np.asarray(tr.q)[0], Q_COURSE)
    np.testing.assert_allclose(p[[100, 200]], points, atol=1e-9)
    # segment 2 on the straight line from points[0] to points[1], with the quintic's timing
    d = points[1] - points[0]
    rel = p[100:] - points[0]
    assert (np.abs(d[0] * rel[:, 1] - d[1] * rel[:, 0]) / np.linalg.norm(d)).max() < 1e-9
    tau = np.linspace(0.0, 1.0, 101)
    np.testing.assert_allclose(rel @ d / (d @ d), 10 * tau**3 - 15 * tau**4 + 6 * tau**5, atol=1e-9)


def test_through_workspace_points_rates_match_fd(workspace_motion):
    """qd = J^+ xd and its derivative qdd against central differences of q and qd, which
    err by O(h^2 q''') (h = 0.02 s); at rest (qd = 0) at the start and every point."""
    _, tr, _ = workspace_motion
    t, q, qd, qdd = (np.asarray(x) for x in (tr.t, tr.q, tr.qd, tr.qdd))
    h = t[1] - t[0]
    inner = np.r_[1:100, 101:200]
    fd = (q[inner + 1] - q[inner - 1]) / (2 * h)
    fd2 = (qd[inner + 1] - qd[inner - 1]) / (2 * h)
    np.testing.assert_allclose(qd[inner], fd, atol=2e-3 * np.abs(qd).max())
    np.testing.assert_allclose(qdd[inner], fd2, atol=4e-3 * np.abs(qdd).max())
    np.testing.assert_allclose(qd[[0, 100, 200]], 0.0, atol=1e-12)
    # the tip velocity J qd equals the path's: the closed-form Jacobian of the RRR arm
    th = np.cumsum(q, -1)
    vx = -np.cumsum(np.sin(th)[:, ::-1], -1)[:, ::-1]
    vy = np.cumsum(np.cos(th)[:, ::-1], -1)[:, ::-1]
    v = np.stack([np.sum(vx * qd, -1), np.sum(vy * qd, -1)], -1)
    fd_tip = (tip_rrr(q[inner + 1]) - tip_rrr(q[inner - 1])) / (2 * h)
    np.testing.assert_allclose(v[inner], fd_tip, atol=2e-3 * np.abs(v).max())


def test_through_workspace_points_unreachable(arm):
    with pytest.raises(jk.JaxkinError, match=r"points: sample \d+ .*points\[1\]"):
        jk.traj.through_workspace_points(
            arm, [[1.0, 2.0], [3.5, 0.0]], Q_COURSE, rate_hz=50.0, profile="quintic", tol=1e-10
        )


# -- limits -----------------------------------------------------------------------------


def _one_joint(profile, blend=0.25):
    return jk.traj.through_waypoints(
        np.array([[1.0]]), start=np.array([0.0]), profile=profile, blend=blend
    )


def _trapezoid_np(t, T=2.0, b=0.25):
    """Closed-form s and ds/dt of the trapezoid profile (NumPy)."""
    v = 1.0 / ((1.0 - b) * T)
    a = v / (b * T)
    ta = b * T
    s = np.where(t < ta, 0.5 * a * t**2, np.where(t > T - ta, 1 - 0.5 * a * (T - t) ** 2,
                                                   0.5 * a * ta**2 + v * (t - ta)))  # fmt: skip
    return s, np.where(t < ta, a * t, np.where(t > T - ta, a * (T - t), v))


def test_check_limits_trapezoid_closed_form():
    # 1 rad in T = 2 s, blend 1/4: v = 1 / (0.75 * 2) = 2/3 rad/s, a = v / 0.5 = 4/3 rad/s^2
    tr = _one_joint("trapezoid")
    ok = jk.traj.check_limits(tr, velocity=0.67, acceleration=1.34)
    assert bool(ok.ok), ok.summary()
    assert "within limits" in ok.summary()
    np.testing.assert_allclose(ok.velocity, [2 / 3], rtol=1e-12)
    np.testing.assert_allclose(ok.acceleration, [4 / 3], rtol=1e-9)
    assert np.isnan(float(ok.first_time))
    bad = jk.traj.check_limits(tr, velocity=0.55)
    assert not bool(bad.ok)
    # over the limit where a t > 0.55 (t > 0.4125 s) and a (2 - t) > 0.55 (t < 1.5875 s)
    t = np.asarray(tr.t)
    _, sd = _trapezoid_np(t)
    np.testing.assert_array_equal(bad.velocity_mask[:, 0], sd > 0.55)
    assert (sd > 0.55).sum() == 117  # samples 0.42 s ... 1.58 s
    assert float(bad.first_time) == pytest.approx(0.42)
    assert "joint 0 velocity" in bad.summary()


@pytest.mark.parametrize("field, bad", [("q", np.nan), ("qd", np.nan), ("qd", np.inf)])
def test_check_limits_flags_non_finite_samples(field, bad):
    """A NaN or inf sample is a violation, with limits or without, from that sample on."""
    tr = _one_joint("trapezoid")
    values = np.array(getattr(tr, field))
    values[50, 0] = bad
    tr = dataclasses.replace(tr, **{field: jnp.asarray(values)})
    for limits in ({"velocity": 100.0}, {}):
        rep = jk.traj.check_limits(tr, **limits)
        assert not bool(rep.ok), rep.summary()
        assert bool(rep.mask[50, 0]) and not bool(rep.mask[:50].any())
        assert float(rep.first_time) == pytest.approx(float(tr.t[50]))
        assert "non-finite" in rep.summary()


def test_check_limits_jerk_and_jumps():
    """Only the quintic keeps the jerk bounded; the linear profile's velocity steps are
    accelerations of v / dt at 100 Hz (v = 0.5 rad/s: 50 rad/s^2)."""
    jerk = {p: jk.traj.check_limits(_one_joint(p), jerk=100.0) for p in ALL}
    ok = {p: bool(r.ok) for p, r in jerk.items()}
    assert ok == {"linear": False, "cubic": False, "quintic": True, "min_jerk": True,
                  "trapezoid": False}  # fmt: skip
    # the quintic's peak jerk is 60 / T^3 per rad at the ends (T = 2 s: 7.5 rad/s^3)
    np.testing.assert_allclose(jerk["quintic"].jerk, [7.5], rtol=2e-2)
    # the cubic starts with s'' = 6 / T^2 = 1.5 rad/s^2 from rest: a step of 1.5 in 0.01 s
    np.testing.assert_allclose(jerk["cubic"].jerk, [150.0], rtol=1e-9)
    lin = _one_joint("linear")
    np.testing.assert_allclose(lin.qdd, 0.0)
    rep = jk.traj.check_limits(lin, acceleration=10.0)
    np.testing.assert_allclose(rep.acceleration, [50.0], rtol=1e-9)
    assert not bool(rep.ok) and float(rep.first_time) == 0.0
    assert bool(rep.acceleration_mask[0, 0]) and bool(rep.acceleration_mask[-1, 0])
    assert bool(jk.traj.check_limits(lin, acceleration=10.0, at_rest=False).ok)
    # no trajectory at all: the jump to the goal is 1 rad in one sample period
    step = jk.traj.check_limits(_one_joint("step"), velocity=10.0)
    np.testing.assert_allclose(step.velocity, [100.0], rtol=1e-9)
    assert not bool(step.ok) and float(step.first_time) == pytest.approx(0.01)


def test_check_limits_batch_and_per_joint():
    tr = jk.traj.through_waypoints(np.array([[[1.0, -2.0]], [[0.1, 0.1]]]), start=np.zeros(2))
    rep = jk.traj.check_limits(tr, velocity=[0.6, 2.0])
    assert rep.mask.shape == (2, 201, 2) and rep.ok.shape == (2,)
    np.testing.assert_array_equal(rep.ok, [True, True])
    rep = jk.traj.check_limits(tr, velocity=[0.4, 2.0])
    np.testing.assert_array_equal(rep.ok, [False, True])
    assert "1 of 2" in rep.summary()


# -- bad input --------------------------------------------------------------------------


def test_bad_input(arm):
    E = jk.JaxkinError
    with pytest.raises(E, match="steps"):
        jk.traj.linear_joint([0.0, 0.0], [1.0, 1.0], 1)
    with pytest.raises(E, match="steps"):
        jk.traj.linear_workspace(arm, Q_COURSE, [1.0, 2.0], 1)
    with pytest.raises(E, match="q_end"):
        jk.traj.linear_joint([0.0, 0.0], [1.0, 1.0, 1.0], 5)
    with pytest.raises(E, match="q_start"):
        jk.traj.linear_joint([0.0, np.nan], [1.0, 1.0], 5)
    with pytest.raises(E, match="q_start"):
        jk.traj.linear_workspace(arm, [0.0, 0.0], [1.0, 2.0], 10)
    with pytest.raises(E, match="goal"):
        jk.traj.linear_workspace(arm, Q_COURSE, [1.0, 2.0, 3.0, 4.0], 10)
    with pytest.raises(E, match="goal"):
        jk.traj.linear_workspace(arm, Q_COURSE, [1.0, np.inf], 10)
    with pytest.raises(E, match="ik_opts"):
        jk.traj.linear_workspace(arm, Q_COURSE, [1.0, 2.0], 10, q0=Q_COURSE)
    with pytest.raises(E, match="kind"):
        jk.traj.time_scaling("sigmoid", 0.5, 1.0)
    with pytest.raises(E, match="duration"):
        jk.traj.time_scaling("cubic", 0.5, -1.0)
    with pytest.raises(E, match="blend"):
        jk.traj.time_scaling("trapezoid", 0.5, 1.0, blend=0.7)
    with pytest.raises(E, match="waypoints"):
        jk.traj.through_waypoints([[0.0, 1.0], [np.nan, 0.0]])
    with pytest.raises(E, match="waypoints"):
        jk.traj.through_waypoints([[0.0, 1.0]])  # one waypoint and no start
    with pytest.raises(E, match="start"):
        jk.traj.through_waypoints([[0.0, 1.0]], start=[0.0, 0.0, 0.0])
    with pytest.raises(E, match="profile"):
        jk.traj.through_waypoints(WAYPOINTS, profile="bang")
    with pytest.raises(E, match="segment_duration"):
        jk.traj.through_waypoints(WAYPOINTS, segment_duration=-1.0)
    with pytest.raises(E, match="rate_hz"):
        jk.traj.through_waypoints(WAYPOINTS, rate_hz=0.0)
    with pytest.raises(E, match="segment_duration"):
        jk.traj.through_waypoints(WAYPOINTS, segment_duration=0.001, rate_hz=100.0)
    with pytest.raises(E, match="points"):
        jk.traj.through_workspace_points(arm, [[1.0, 2.0, 0.0, 1.0]], Q_COURSE)
    with pytest.raises(E, match="points"):
        jk.traj.through_workspace_points(arm, [[1.0, np.nan]], Q_COURSE)
    with pytest.raises(E, match="q_start"):
        jk.traj.through_workspace_points(arm, [[1.0, 2.0]], [0.0, 0.0])
    tr = jk.traj.through_waypoints(WAYPOINTS)
    with pytest.raises(E, match="velocity"):
        jk.traj.check_limits(tr, velocity=[1.0, 2.0])
    with pytest.raises(E, match="acceleration"):
        jk.traj.check_limits(tr, acceleration=-1.0)
    with pytest.raises(E, match="trajectory"):
        jk.traj.check_limits(np.zeros((5, 3)), velocity=1.0)


def test_public_names():
    import jaxkin.traj as traj

    for name in traj.__all__:
        assert hasattr(traj, name), name
    assert set(traj.PROFILES) >= set(ALL)
