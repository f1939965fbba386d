"""Joints that wrap round: an R joint whose limits hold a whole turn (a UR arm's +-2 pi)
is moved into its range by whole turns instead of being stopped at a limit.

The reference values are the turn itself (sin and cos of the angle are unchanged) and
the targets' own poses; the counterpart with a range a little short of a turn shows
that the limit then blocks the same solve.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from oracles import MODELS

import jaxkin as jk
from jaxkin._ik import lm

TURN = 2 * np.pi


def test_into_limits_moves_by_whole_turns():
    rng = np.random.default_rng(0)
    lo = np.array([-TURN, -np.pi, -3.0, 0.0])
    hi = np.array([TURN, np.pi, 3.0, np.inf])
    wrap = np.array([True, True, False, True])
    q = rng.uniform(-25.0, 25.0, (1000, 4))
    out = np.asarray(lm.into_limits(jnp.asarray(q), lo, hi, wrap))
    assert np.all((out >= lo) & (out <= hi))
    turned = wrap & ((q < lo) | (q > hi))
    for f in (np.sin, np.cos):  # the same angle
        np.testing.assert_allclose(f(out[turned]), f(q[turned]), atol=1e-12)
    inside = (q >= lo) & (q <= hi)
    np.testing.assert_array_equal(out[inside], q[inside])  # nothing moves inside its range
    np.testing.assert_array_equal(out[:, 2], np.clip(q[:, 2], -3.0, 3.0))  # clipped


def test_which_joints_wrap():
    f32 = lambda x: jnp.float32(x)  # noqa: E731
    assert bool(lm.wrapping(f32(-np.pi), f32(np.pi), True))  # +-pi in float32 holds a turn
    assert bool(lm.wrapping(-np.inf, 0.0, True))
    assert not bool(lm.wrapping(-3.0, 3.0, True))
    assert not bool(lm.wrapping(-TURN, TURN, False))  # a slide


def test_a_coupled_leader_does_not_wrap():
    """The MJCF tree's r_elbow drives r_wrist by 0.1 + 0.5 q: its turn is not a turn of
    the wrist, so it is not periodic; the other R joints are."""
    tree = jk.load(f"{MODELS}/tree.xml", ee=["l_tool", "r_hand"])
    periodic = dict(zip(tree.joint_names, tree.periodic, strict=True))
    assert not periodic["r_elbow"] and not periodic["l_slide"]
    assert periodic["waist"] and periodic["l_wrist"]


@pytest.mark.parametrize("short", [False, True])
def test_a_solve_crosses_the_limit_by_a_turn(short):
    """A planar 2R arm whose first joint starts 0.05 rad below its upper limit and must
    turn 0.3 rad further: with limits (0, 2 pi) it wraps round and converges from that one
    seed; with (0.01, 2 pi), a range 0.01 short of a turn, it stops at the limit."""
    arm = jk.planar([1.0, 0.7], limits=[(0.01 if short else 0.0, TURN), (-np.pi, np.pi)])
    q0 = jnp.array([TURN - 0.05, 0.4])
    goal = jk.end_effector(arm, q0 + jnp.array([0.3, 0.2]))
    res = jk.ik(arm, goal, q0, restarts=0)
    lim = np.asarray(arm.limits)
    assert np.all((np.asarray(res.q) >= lim[:, 0]) & (np.asarray(res.q) <= lim[:, 1]))
    if short:
        assert not bool(res.success) and int(res.status) == jk.IKStatus.LIMIT_BLOCKED
    else:
        assert bool(res.success)
        got = np.asarray(jk.end_effector(arm, res.q))
        np.testing.assert_allclose(got[:2], goal[:2], atol=1e-4)
        assert abs(np.angle(np.exp(1j * (got[2] - float(goal[2]))))) < 1e-4
        # the first joint is the start's plus 0.3, one turn down
        np.testing.assert_allclose(float(res.q[0]), float(q0[0]) + 0.3 - TURN, atol=1e-3)
