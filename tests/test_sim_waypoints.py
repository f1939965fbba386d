"""`jk.sim.repeat_waypoints`, `jk.sim.play_through_workspace_waypoints` and the HEBI seam.

One simulated replay per function, shared by the tests (the MJX kernel compiles slowly
on CPU); both use the shipped star (6 points, from the rest configuration: 6 segments
of 2 s at 100 Hz, 1201 ticks) and ``controller="computed_torque"``, so the compiled
replay is reused. The sample counts are checked against the course's numbers (2 s per
segment at 100 Hz: 200 intervals), the tip against the points themselves.
"""

import numpy as np
import pytest

import jaxkin as jk

ARM = jk.planar([1.0, 1.0], link_masses=[1.0, 1.0], ee_mass=0.2)
RATE, SEG = 100.0, 2.0
M = 200  # sample intervals per 2 s segment at 100 Hz


@pytest.fixture(scope="module")
def star_joints():
    wp = np.asarray(jk.io.sample_waypoints("star_2dof"))
    return wp, jk.sim.repeat_waypoints(ARM, wp, controller="computed_torque")


@pytest.fixture(scope="module")
def star_drawn():
    pts = np.asarray(jk.io.sample_waypoints("star_xy"))
    return pts, jk.sim.play_through_workspace_waypoints(ARM, pts, controller="computed_torque")


def test_repeat_waypoints_sample_counts(star_joints):
    wp, rep = star_joints
    w = len(wp)
    steps = w * M + 1  # from the start through W waypoints: W segments, both ends sampled
    assert rep.q.shape == rep.q_cmd.shape == rep.tau.shape == (steps, 2)
    assert rep.t.shape == (steps,) and rep.ee.shape == (steps, 2)
    np.testing.assert_allclose(np.asarray(rep.t), np.arange(steps) / RATE, atol=1e-12)
    assert float(rep.t[-1]) == pytest.approx(w * SEG)
    # it starts at the rest configuration (q = 0), measured and commanded
    np.testing.assert_array_equal(np.asarray(rep.q_cmd[0]), [0.0, 0.0])
    np.testing.assert_allclose(np.asarray(rep.q[0]), [0.0, 0.0], atol=1e-12)
    # waypoint k is commanded exactly at the end of segment k (2 s after the one before)
    np.testing.assert_allclose(np.asarray(rep.q_cmd[M::M]), wp, atol=1e-12)
    # and the arm follows: computed torque with its exact model stays within 0.05 rad
    assert np.abs(np.asarray(rep.q - rep.q_cmd)).max() < 0.05


def fk_xy(q):
    a = np.cumsum(q, axis=-1)
    return np.stack([np.cos(a).sum(-1), np.sin(a).sum(-1)], axis=-1)


def test_drawn_star_passes_every_point(star_drawn):
    pts, rep = star_drawn
    steps = len(pts) * M + 1
    assert rep.q.shape == (steps, 2)
    at = np.arange(1, len(pts) + 1) * M  # point k is reached at sample (k + 1) M
    # the command passes exactly (to jk.ik's float64 tolerance, 1e-6 m)
    np.testing.assert_allclose(np.asarray(rep.ee_cmd)[at], pts, atol=1e-5)
    # the logged tip is the fk of the logged joints (NumPy closed form)
    np.testing.assert_allclose(np.asarray(rep.ee), fk_xy(np.asarray(rep.q)), atol=1e-12)
    # the simulated tip: within 1 mm of each point at its tick (measured: < 0.1 mm). The
    # segments run at about 0.48 m/s (0.95 m in 2 s), so a log one tick early misses by
    # ~4.8 mm and one tick late by ~1.8 mm (the tip is still turning the corner): 1 mm
    # also checks that row k is the state measured when command k is sent.
    miss = np.linalg.norm(np.asarray(rep.ee)[at] - pts, axis=1)
    assert miss.max() < 1e-3, miss
    # between the points the tip draws straight lines: the commanded path is on them
    a, b = pts[:-1], pts[1:]
    mid = np.asarray(rep.ee_cmd)[at[:-1] + M // 2]
    d, e = b - a, mid - a
    cross = (d[:, 0] * e[:, 1] - d[:, 1] * e[:, 0]) / np.linalg.norm(d, axis=1)
    np.testing.assert_allclose(cross, 0.0, atol=1e-5)


def test_rest_configuration_is_clipped_into_limits():
    arm = jk.planar([1.0, 1.0], limits=[[0.5, 1.0], [-1.0, 1.0]])
    np.testing.assert_array_equal(np.asarray(jk.sim.rest_configuration(arm)), [0.5, 0.0])
    np.testing.assert_array_equal(np.asarray(jk.sim.rest_configuration(ARM)), [0.0, 0.0])


# -- bad input (all raised on the host, before anything compiles) -----------------------------

WP = np.asarray([[0.1, 0.2], [0.3, 0.4]])
PTS = np.asarray([[1.2, 0.3], [1.0, 0.5]])


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: jk.sim.repeat_waypoints(ARM, np.zeros((3, 3))), r"waypoints.*\(W, 2\)"),
        (lambda: jk.sim.repeat_waypoints(ARM, np.zeros(2)), "waypoints"),
        (lambda: jk.sim.repeat_waypoints(ARM, [[0.0, np.nan]]), "waypoints.*finite"),
        (lambda: jk.sim.repeat_waypoints(ARM, WP, start=[0.0]), "start"),
        (lambda: jk.sim.repeat_waypoints(ARM, WP, start=np.zeros((2, 2))), "start"),
        (lambda: jk.sim.repeat_waypoints(ARM, WP, segment_duration=-1.0), "segment_duration"),
        (lambda: jk.sim.repeat_waypoints(ARM, WP, use_simulator="no"), "use_simulator"),
        (lambda: jk.sim.repeat_waypoints(ARM, WP, bogus=1), "bogus"),
        (lambda: jk.sim.repeat_waypoints(ARM, WP, family="Arm"), "family.*use_simulator=False"),
        (lambda: jk.sim.repeat_waypoints(ARM, WP, controller="pid"), "controller"),
        (lambda: jk.sim.repeat_waypoints("arm", WP), "chain"),
        (lambda: jk.sim.play_through_workspace_waypoints(ARM, np.zeros((2, 4))), "points"),
        (lambda: jk.sim.play_through_workspace_waypoints(ARM, [[np.inf, 0.0]]), "points"),
        (lambda: jk.sim.play_through_workspace_waypoints(ARM, PTS, approach="air"), "approach"),
        (lambda: jk.sim.play_through_workspace_waypoints(ARM, PTS, start=[1.0]), "start"),
    ],
)
def test_bad_input(call, match):
    with pytest.raises(jk.JaxkinError, match=match):
        call()


def test_unreachable_first_point(star_drawn):  # after the fixture: jk.ik is compiled
    with pytest.raises(jk.JaxkinError, match=r"points\[0\].*not reached"):
        jk.sim.play_through_workspace_waypoints(ARM, [[3.0, 0.0], [1.0, 0.5]])


# -- the HEBI seam: no hardware here, no mock ---------------------------------------------------

HEBI = {"family": "Arm", "names": ["J1_base", "J2_elbow"], "timeout": 0.5}


def test_hardware_without_hebi_raises_what_it_looked_for():
    # hebi-py is not installed in the test environment; if it were, no module answers here
    for call in (
        lambda: jk.sim.repeat_waypoints(ARM, WP, use_simulator=False, **HEBI),
        lambda: jk.sim.play_through_workspace_waypoints(ARM, PTS, use_simulator=False, **HEBI),
    ):
        with pytest.raises(jk.JaxkinError, match=r"J1_base.*J2_elbow.*'Arm'") as err:
            call()
        assert "pip install hebi-py" in str(err.value) or "answered within" in str(err.value)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({}, "family=.*names="),
        ({"family": "Arm", "names": ["J1"]}, r"names.*one module name per joint \(2\)"),
        ({"family": 3, "names": ["J1", "J2"]}, "family"),
        ({**HEBI, "controller": "position"}, "controller.*simulator"),
        ({**HEBI, "timeout": -1.0}, "timeout"),
    ],
)
def test_hardware_bad_options(kw, match):
    with pytest.raises(jk.JaxkinError, match=match):
        jk.sim.repeat_waypoints(ARM, WP, use_simulator=False, **kw)
