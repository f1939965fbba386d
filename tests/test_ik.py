"""`jk.ik` on planar chains: the course's 2R example, pose goals, closed forms, limits,
bad input, batching, jit, chunks and keys.

References are independent of the solver: forward kinematics in NumPy written from the
chain definitions of API.md (and the PR/RPR arm formulas), the branches of `jk.analytic`,
and the course's gradient-descent loop written out in NumPy. `success` is always
recomputed from the answer.

Each new batch size or option compiles the solver for seconds, so the tests share a few
configurations: one target ("B1") or six ("B6", e.g. a (2, 3, 2) batch), 300 targets with
restarts ("B300", large enough for the solver's work queue to refill its slots), and one
per planar arm (3R, PR, RPR). Spatial chains are in test_ik_spatial.py.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from oracles import np_planar_fk as np_fk

import jaxkin as jk
from jaxkin._ik.config import settings

PI = np.pi
SQRT2 = np.sqrt(2.0)
# the course's example: unit links, a goal at full reach (the answer [3pi/4, 0] is singular)
GOAL = np.array([-SQRT2, SQRT2])
Q0 = np.array([PI / 4, PI / 2])
L3 = (1.0, 0.8, 0.5)  # the 3R arm
L_PR, L_RPR = 0.5, 0.5

ARM2 = jk.planar([1.0, 1.0])
# the same arm within joint limits: only the values of the chain's arrays differ, so it
# shares the compiled solver with ARM2
ARM2_SMALL = jk.planar([1.0, 1.0], limits=[[-0.5, 0.5], [-0.5, 0.5]])
ARM2_PI = jk.planar([1.0, 1.0], limits=[[-PI, PI], [-PI, PI]])
ARM3 = jk.planar(list(L3))


# -- independent references -------------------------------------------------------------------


def wrap(a):
    return np.arctan2(np.sin(a), np.cos(a))


def np_jac2(q):
    """(2, 2) position Jacobian of the unit 2R arm."""
    s1, c1 = np.sin(q[0]), np.cos(q[0])
    s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
    return np.array([[-s1 - s12, -s12], [c1 + c12, c12]])


def pr_tip(q):
    """The PR arm of API.md: x = -l1 sin(theta), y = d + l1 cos(theta)."""
    d, th = q[..., 0], q[..., 1]
    return np.stack([-L_PR * np.sin(th), d + L_PR * np.cos(th)], -1)


def rpr_tip(q):
    """The RPR arm of API.md (`rpr_chain`): [x, y, theta1 + theta3]."""
    t1, d2, t3 = q[..., 0], q[..., 1], q[..., 2]
    return np.stack(
        [
            d2 * np.cos(t1) + L_RPR * np.cos(t1 + t3),
            d2 * np.sin(t1) + L_RPR * np.sin(t1 + t3),
            t1 + t3,
        ],
        -1,
    )


def pos_dist(tip, target):
    return np.linalg.norm(np.asarray(tip)[..., :2] - np.asarray(target)[..., :2], axis=-1)


def assert_success_consistent(res, err, tol, in_limits=True):
    """`success` agrees with errors recomputed from the answer (a margin for rounding)."""
    succ = np.asarray(res.success)
    err = np.asarray(err)
    sure_in = (err <= tol * (1 - 1e-6)) & in_limits
    sure_out = ~((err <= tol * (1 + 1e-6)) & in_limits)
    assert np.all(succ[sure_in]), err[sure_in & ~succ]
    assert not np.any(succ[sure_out]), err[sure_out & succ]


def assert_same_result(a, b, atol=1e-10, iterations=True):
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=atol)
    np.testing.assert_array_equal(a.success, b.success)
    np.testing.assert_allclose(a.pos_error, b.pos_error, rtol=0, atol=atol)
    np.testing.assert_allclose(a.rot_error, b.rot_error, rtol=0, atol=atol)
    if iterations:
        np.testing.assert_array_equal(a.iterations, b.iterations)


@pytest.fixture(scope="module")
def rng():
    return np.random.default_rng(20240531)


# -- the course's 2R example ------------------------------------------------------------------


def test_course_gd_reaches_singular_goal():
    res = jk.ik(ARM2, GOAL, Q0, method="gd")
    dist = pos_dist(np_fk([1, 1], res.q), GOAL)
    assert dist <= 1e-3
    assert bool(res.success)
    assert float(res.pos_error) == pytest.approx(dist, abs=1e-12)
    # near the singular answer [3pi/4, 0]: the elbow is nearly straight (at 1e-3 from
    # full reach it bends by about 2 sqrt(1e-3)) and the arm points at the goal
    q1, q2 = np.asarray(res.q)
    assert abs(q2) < 0.1
    assert abs(wrap(q1 + q2 / 2 - 3 * PI / 4)) < 1e-3


def test_course_lm_reaches_singular_goal():
    res = jk.ik(ARM2, GOAL, Q0, method="lm")
    dist = pos_dist(np_fk([1, 1], res.q), GOAL)
    assert dist <= 1e-6
    assert bool(res.success)
    assert float(res.pos_error) == pytest.approx(dist, abs=1e-12)
    assert float(res.rot_error) == 0.0


def course_loop(step, iters):
    """The course's iterates q <- q + 2 alpha J^T e and their errors |e|."""
    q = Q0.copy()
    qs, errs = [q], [np.linalg.norm(GOAL - np_fk([1, 1], q)[:2])]
    for _ in range(iters):
        e = GOAL - np_fk([1, 1], q)[:2]
        q = q + 2 * step * np_jac2(q).T @ e
        qs.append(q)
        errs.append(np.linalg.norm(GOAL - np_fk([1, 1], q)[:2]))
    return np.array(qs), np.array(errs)


def test_course_gd_fixed_step_takes_plain_steps():
    qs, errs = course_loop(0.05, 20)
    assert np.all(np.diff(errs) < 0)  # the course's claim for this step: monotonic
    for k in (1, 2, 3, 20):
        res = jk.ik(ARM2, GOAL, Q0, method="gd", step=0.05, max_iters=k)
        np.testing.assert_allclose(res.q, qs[k], rtol=0, atol=1e-12)
        assert float(res.pos_error) == pytest.approx(errs[k], abs=1e-12)
        assert int(res.iterations) == k
        assert not bool(res.success)


def test_course_gd_fixed_step_takes_steps_that_raise_the_error():
    # alpha = 0.3 overshoots: the error goes up on step 1, down on step 2, up again on
    # 3 and 4. Every step is taken (as in the course), and the answer is the best
    # iterate so far (the closest configuration found).
    qs, errs = course_loop(0.3, 5)
    assert errs[1] > errs[0] and errs[2] < errs[0] and errs[3] > errs[2]
    for k in range(1, 6):
        res = jk.ik(ARM2, GOAL, Q0, method="gd", step=0.3, max_iters=k)
        best = int(np.argmin(errs[: k + 1]))
        np.testing.assert_allclose(res.q, qs[best], rtol=0, atol=1e-12)
        assert float(res.pos_error) == pytest.approx(errs[best], abs=1e-12)


# -- unreachable and non-finite targets -------------------------------------------------------


@pytest.mark.parametrize("method", ["lm", "gd"])
def test_unreachable_gives_closest_point(method):
    target = np.array([3.0, 1.0])
    res = jk.ik(ARM2, target, method=method)
    tip = np_fk([1, 1], res.q)[:2]
    norm = np.linalg.norm(target)
    assert not bool(res.success)
    # the stretched arm, pointing at the target
    np.testing.assert_allclose(tip, 2 * target / norm, atol=1e-3 if method == "gd" else 1e-5)
    # the distance is flat at the closest point: |t| - 2 to second order
    dist = np.linalg.norm(tip - target)
    assert dist == pytest.approx(norm - 2, abs=1e-6 if method == "gd" else 1e-9)
    assert float(res.pos_error) == pytest.approx(dist, abs=1e-12)


@pytest.mark.parametrize("method", ["lm", "gd"])
@pytest.mark.parametrize("bad", [[np.nan, 0.5], [np.inf, 0.0], [0.5, -np.inf]])
def test_non_finite_target(method, bad):
    res = jk.ik(ARM2, bad, Q0, method=method)
    assert not bool(res.success)
    assert np.all(np.isfinite(np.asarray(res.q)))


# -- bad input --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(target=[1.0, 0.0, 0.0, 0.0]), "target"),
        (dict(target=[1.0]), "target"),
        (dict(target=1.0), "target"),
        (dict(target=["a", "b"]), "target"),
        (dict(q0=[0.0, 0.0, 0.0]), "q0"),
        (dict(q0=0.0), "q0"),
        (dict(target=np.zeros((3, 2)), q0=np.zeros((4, 2))), "q0"),
        (dict(method="newton"), "method"),
        (dict(method="LM"), "method"),
        (dict(restarts=-1), "restarts"),
        (dict(restarts=1.5), "restarts"),
        (dict(restarts=True), "restarts"),
        (dict(max_iters=0), "max_iters"),
        (dict(max_iters=-3), "max_iters"),
        (dict(max_iters=2.0), "max_iters"),
        (dict(method="gd", step=0.0), "step"),
        (dict(method="gd", step=-0.1), "step"),
        (dict(method="gd", step=np.nan), "step"),
        (dict(method="gd", step=np.inf), "step"),
        (dict(step=0.05), "step"),  # method="lm" takes no step
        (dict(tol=0.0), "tol"),
        (dict(tol=-1e-3), "tol"),
        (dict(tol=np.nan), "tol"),
        (dict(tol=np.inf), "tol"),
        (dict(tol=[1e-3, 0.0]), "tol"),
        (dict(tol=[1e-3, 1e-3, 1e-3]), "tol"),
        (dict(chunk_size=0), "chunk_size"),
        (dict(chunk_size=-2), "chunk_size"),
        (dict(chunk_size=2.0), "chunk_size"),
    ],
)
def test_bad_input_names_the_argument(kwargs, name):
    kwargs = dict(kwargs)
    target = kwargs.pop("target", [1.0, 0.5])
    with pytest.raises(jk.JaxkinError, match=name):
        jk.ik(ARM2, target, **kwargs)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(method="gd", step="abc"), "step"),
        (dict(method="gd", step=[0.1, 0.2]), "step"),
        (dict(tol="abc"), "tol"),
        (dict(key=3), "key"),
    ],
)
def test_bad_input_non_numeric(kwargs, name):
    with pytest.raises(jk.JaxkinError, match=name):
        jk.ik(ARM2, [1.0, 0.5], **kwargs)


# the most iterations a target may take, (max_iters + 1) * (restarts + 2) (its seeds and
# the polish of the best), is 2**30: the
# solver's counters are int32 (2**30 with restarts used to stop after 4 iterations,
# 2**31 - 1 after 0; 2**31 was a raw OverflowError)
@pytest.mark.parametrize(
    "max_iters, restarts, most",
    [(2**30, 4, 2**30 // 6 - 1), (2**31 - 1, 0, 2**29 - 1), (2**31, 0, 2**29 - 1)],
)
def test_max_iters_beyond_int32_is_refused(max_iters, restarts, most):
    with pytest.raises(jk.JaxkinError, match=rf"^max_iters: expected at most {most} "):
        jk.ik(ARM2, [1.0, 0.5], max_iters=max_iters, restarts=restarts)


def test_restarts_beyond_int32_is_refused():
    with pytest.raises(jk.JaxkinError, match="^restarts: expected at most"):
        jk.ik(ARM2, [1.0, 0.5], restarts=2**29)


def test_largest_max_iters_runs():
    # at the largest budget the solve is that of a small max_iters (both stop at
    # convergence long before): the budget did not wrap around
    target, q0 = np_fk([1, 1], [0.4, 1.2])[:2], [0.0, 0.3]
    one = jk.ik(ARM2_PI, target, q0, restarts=4, max_iters=2**30 // 6 - 1)
    ref = jk.ik(ARM2_PI, target, q0, restarts=4, max_iters=100)
    assert bool(one.success) and 2 <= int(one.iterations) <= 100
    assert_same_result(one, ref, atol=0)


@pytest.mark.parametrize("x64", [False, True])
def test_the_solves_dtype_is_jaxs_promotion(x64):
    """`jk.ik` works in `jnp.result_type` of the target, the limits and q0, memoized by
    dtypes where no argument is weakly typed (a weak one asks JAX each time)."""
    from jaxkin._ik.api import _result_type

    with jax.enable_x64(x64):
        arrays = [
            np.zeros(3, np.float64), np.zeros(3, np.float32), np.zeros(3, np.float16),
            jnp.zeros(3, jnp.float32), jnp.zeros(3, jnp.bfloat16), jnp.asarray(1.0),
            np.zeros(3, np.int32),
        ]  # fmt: skip
        for a in arrays:
            for b in arrays:
                for c in ([], [jnp.zeros(2, jnp.float32)]):
                    assert _result_type(a, b, *c) == jnp.result_type(a, b, *c), (a, b, c)


@pytest.mark.parametrize(
    "key",
    [jax.random.split(jax.random.key(0), 2), jax.random.split(jax.random.PRNGKey(0), 2)],
    ids=["typed", "legacy"],
)
def test_batch_of_keys_is_refused(key):
    with pytest.raises(jk.JaxkinError, match=r"^key: expected one jax.random key.*\(2,\)"):
        jk.ik(ARM2, [1.0, 0.5], key=key)


def test_bad_chain():
    with pytest.raises(jk.JaxkinError, match="chain"):
        jk.ik(object(), [1.0, 0.5])


# -- joint limits -----------------------------------------------------------------------------


def in_limits(chain, q):
    lim = np.asarray(chain.limits)
    q = np.asarray(q)
    return np.all((q >= lim[:, 0]) & (q <= lim[:, 1]), -1)


def test_target_reachable_only_outside_limits():
    target = np.array([-1.0, 1.0])  # needs q1 near 3pi/4; the limits allow |q| <= 0.5
    res = jk.ik(ARM2_SMALL, target)
    assert not bool(res.success)
    assert in_limits(ARM2_SMALL, res.q)
    free = jk.ik(ARM2_SMALL, target, limits=False)
    assert bool(free.success)
    assert pos_dist(np_fk([1, 1], free.q), target) <= 1e-6
    assert not in_limits(ARM2_SMALL, free.q)


def test_answer_on_a_limit():
    # the only solution within the limits has joint 1 at its upper limit (the other
    # elbow branch needs q1 = 0.7); LM must slide along the limit to reach it
    q_star = np.array([0.5, 0.2])
    target = np_fk([1, 1], q_star)[:2]
    res = jk.ik(ARM2_SMALL, target, [-0.4, -0.4])
    assert bool(res.success)
    assert in_limits(ARM2_SMALL, res.q)
    assert pos_dist(np_fk([1, 1], res.q), target) <= 1e-6
    np.testing.assert_allclose(res.q, q_star, atol=1e-5)


def test_start_outside_limits():
    target = np_fk([1, 1], [0.1, 0.3])[:2]
    res = jk.ik(ARM2_SMALL, target, [2.0, -2.0])
    assert bool(res.success)
    assert in_limits(ARM2_SMALL, res.q)
    assert pos_dist(np_fk([1, 1], res.q), target) <= 1e-6


# -- pose goals on RRR ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def rrr_poses(rng):
    """Six reachable pose targets (6, 3), the configurations they come from, and starts.

    Target 0 has the angle near +pi while its configuration sums to near -pi, target 1
    has the angle written 4 pi away from the configuration's: both are reached only
    with the angle error wrapped.
    """
    q_star = rng.uniform(-PI, PI, (6, 3))
    q_star[:, 1] = rng.choice([-1, 1], 6) * rng.uniform(0.4, 2.6, 6)  # away from singular
    q_star[0, 2] = -PI - 1e-3 - q_star[0, 0] - q_star[0, 1]
    target = np_fk(L3, q_star)
    target[0, 2] = PI - 1e-3  # the same orientation as -pi - 1e-3
    target[1, 2] += 4 * PI
    return target, q_star


@pytest.mark.parametrize("method, noise", [("lm", 0.05), ("gd", 0.3)])
def test_rrr_pose_goals(rrr_poses, rng, method, noise):
    target, q_star = rrr_poses
    q0 = q_star + rng.uniform(-noise, noise, q_star.shape)
    res = jk.ik(ARM3, target, q0, method=method)
    tol = 1e-6 if method == "lm" else 1e-3
    tip = np_fk(L3, res.q)
    pos = pos_dist(tip, target)
    ang = np.abs(wrap(tip[:, 2] - target[:, 2]))
    assert np.all(pos <= tol), pos
    assert np.all(ang <= tol), ang
    assert np.all(np.asarray(res.success))
    np.testing.assert_allclose(res.pos_error, pos, atol=1e-12)
    np.testing.assert_allclose(res.rot_error, ang, atol=1e-9)
    # the wrapped cases: the raw angles of answer and target are 2 pi and 4 pi apart
    assert abs(tip[0, 2] - target[0, 2]) > 6
    assert abs(tip[1, 2] - target[1, 2]) > 12


# -- analytic vs numeric: started near a branch, the solver converges to it -------------------


def test_two_link_branches(rng):
    r = rng.uniform(0.4, 1.8, 6)
    phi = rng.uniform(-PI, PI, 6)
    target = np.stack([r * np.cos(phi), r * np.sin(phi)], -1)
    sols, valid = jk.analytic.two_link(target, 1.0, 1.0)
    assert np.all(np.asarray(valid))
    for b in range(2):
        q0 = np.asarray(sols[:, b]) + rng.uniform(-0.05, 0.05, (6, 2))
        res = jk.ik(ARM2, target, q0)
        assert np.all(np.asarray(res.success))
        assert np.all(pos_dist(np_fk([1, 1], res.q), target) <= 1e-6)
        np.testing.assert_allclose(wrap(np.asarray(res.q) - sols[:, b]), 0, atol=1e-4)


def test_three_link_branches(rrr_poses, rng):
    target, _ = rrr_poses
    sols, valid = jk.analytic.three_link(target, *L3)
    assert np.all(np.asarray(valid))
    for b in range(2):
        q0 = np.asarray(sols[:, b]) + rng.uniform(-0.05, 0.05, (6, 3))
        res = jk.ik(ARM3, target, q0)
        assert np.all(np.asarray(res.success))
        np.testing.assert_allclose(wrap(np.asarray(res.q) - sols[:, b]), 0, atol=1e-4)


def test_pr_branches(rng):
    chain = jk.analytic.pr_chain(L_PR, (0.0, 1.0))
    # both branches within the slide's range: d in [0.4, 0.6], |cos(theta)| in [0.2, 0.35]
    # (the other branch's slide differs by 2 l1 |cos(theta)| <= 0.35)
    d = rng.uniform(0.4, 0.6, 6)
    c = rng.uniform(0.2, 0.35, 6) * rng.choice([-1, 1], 6)
    th = rng.choice([-1, 1], 6) * np.arccos(c)
    target = pr_tip(np.stack([d, th], -1))
    sols, valid = jk.analytic.pr(target, L_PR, (0.0, 1.0))
    assert np.all(np.asarray(valid))
    for b in range(2):
        q0 = np.asarray(sols[:, b]) + rng.uniform(-0.03, 0.03, (6, 2))
        res = jk.ik(chain, target, q0)
        q = np.asarray(res.q)
        assert np.all(np.asarray(res.success))
        assert np.all(pos_dist(pr_tip(q), target) <= 1e-6)
        np.testing.assert_allclose(q[:, 0], sols[:, b, 0], atol=1e-5)
        np.testing.assert_allclose(wrap(q[:, 1] - sols[:, b, 1]), 0, atol=1e-5)
        assert np.all((q[:, 0] >= 0.0) & (q[:, 0] <= 1.0))


def test_pr_slide_limits(rng):
    # the link up (branch 0) with d in [0.6, 0.9]: branch 1 needs d > 1, out of range.
    # Started near branch 1, the answer stays within the range; if it reaches the
    # target, it is branch 0.
    chain = jk.analytic.pr_chain(L_PR, (0.0, 1.0))
    d = rng.uniform(0.6, 0.9, 6)
    th = rng.uniform(-PI / 3, PI / 3, 6)
    target = pr_tip(np.stack([d, th], -1))
    sols, valid = jk.analytic.pr(target, L_PR, (0.0, 1.0))
    np.testing.assert_array_equal(valid, np.tile([True, False], (6, 1)))
    assert np.all(np.asarray(sols[:, 1, 0]) > 1.0)
    q0 = np.asarray(sols[:, 1]) + rng.uniform(-0.03, 0.03, (6, 2))
    res = jk.ik(chain, target, q0)
    q = np.asarray(res.q)
    assert np.all((q[:, 0] >= 0.0) & (q[:, 0] <= 1.0))
    ok = np.asarray(res.success)
    dist = pos_dist(pr_tip(q), target)
    assert_success_consistent(res, dist, 1e-6)
    np.testing.assert_allclose(q[ok, 0], sols[ok, 0, 0], atol=1e-5)
    # and started near branch 0 it converges there
    res0 = jk.ik(chain, target, np.asarray(sols[:, 0]) + rng.uniform(-0.03, 0.03, (6, 2)))
    assert np.all(np.asarray(res0.success))
    np.testing.assert_allclose(res0.q[:, 0], sols[:, 0, 0], atol=1e-5)


def rpr_targets(rng):
    q = np.stack([rng.uniform(-PI, PI, 6), rng.uniform(0.3, 1.5, 6), rng.uniform(-PI, PI, 6)], -1)
    return rpr_tip(q)


@pytest.mark.parametrize("d_min", [0.0, -2.0])
def test_rpr_branches(rng, d_min):
    chain = jk.analytic.rpr_chain(L_RPR, d_min)
    target = rpr_targets(rng)
    sols, valid = jk.analytic.rpr(target, L_RPR, d_min)
    np.testing.assert_array_equal(valid[:, 0], True)
    np.testing.assert_array_equal(valid[:, 1], d_min < 0)
    for b in range(2) if d_min < 0 else (0,):
        q0 = np.asarray(sols[:, b]) + rng.uniform(-0.03, 0.03, (6, 3))
        res = jk.ik(chain, target, q0)
        q = np.asarray(res.q)
        tip = rpr_tip(q)
        assert np.all(np.asarray(res.success))
        assert np.all(pos_dist(tip, target) <= 1e-6)
        assert np.all(np.abs(wrap(tip[:, 2] - target[:, 2])) <= 1e-6)
        np.testing.assert_allclose(wrap(q[:, [0, 2]] - sols[:, b, [0, 2]]), 0, atol=1e-5)
        np.testing.assert_allclose(q[:, 1], sols[:, b, 1], atol=1e-5)
        assert np.all(q[:, 1] >= d_min)


def test_rpr_slide_limit(rng):
    # branch 1 (d2 < 0) is outside d2 >= 0: started near it, the slide stays >= 0 and a
    # reached target is branch 0
    chain = jk.analytic.rpr_chain(L_RPR, 0.0)
    target = rpr_targets(rng)
    sols, _ = jk.analytic.rpr(target, L_RPR, 0.0)
    q0 = np.asarray(sols[:, 1]) + rng.uniform(-0.03, 0.03, (6, 3))
    res = jk.ik(chain, target, q0)
    q = np.asarray(res.q)
    assert np.all(q[:, 1] >= 0.0)
    tip = rpr_tip(q)
    err = np.maximum(pos_dist(tip, target), np.abs(wrap(tip[:, 2] - target[:, 2])))
    assert_success_consistent(res, err, 1e-6)
    ok = np.asarray(res.success)
    np.testing.assert_allclose(q[ok, 1], sols[ok, 0, 1], atol=1e-5)


# -- batches, broadcasting, jit ---------------------------------------------------------------


@pytest.fixture(scope="module")
def batch(rng):
    """A (2, 3, 2) batch of reachable targets, starts (2, 3, 2), and one call's result."""
    q_star = rng.uniform(-PI, PI, (2, 3, 2))
    q_star[..., 1] = rng.choice([-1, 1], (2, 3)) * rng.uniform(0.4, 2.6, (2, 3))
    target = np_fk([1, 1], q_star)[..., :2]
    q0 = q_star + rng.uniform(-0.3, 0.3, q_star.shape)
    return target, q0, jk.ik(ARM2, target, q0)


def test_batch_shapes_dtypes_and_success(batch):
    target, _, res = batch
    assert res.q.shape == (2, 3, 2) and res.q.dtype == jnp.float64
    assert res.success.shape == (2, 3) and res.success.dtype == jnp.bool_
    for x in (res.pos_error, res.rot_error):
        assert x.shape == (2, 3) and x.dtype == jnp.float64
    assert res.iterations.shape == (2, 3)
    assert jnp.issubdtype(res.iterations.dtype, jnp.integer)
    assert np.all(np.asarray(res.iterations) >= 1)
    dist = pos_dist(np_fk([1, 1], res.q), target)
    assert np.all(dist <= 1e-6)
    assert np.all(np.asarray(res.success))
    np.testing.assert_allclose(res.pos_error, dist, atol=1e-12)
    np.testing.assert_array_equal(res.rot_error, 0.0)


def test_batch_equals_loop(batch):
    target, q0, res = batch
    for i in np.ndindex(2, 3):
        one = jk.ik(ARM2, target[i], q0[i])
        assert one.q.shape == (2,) and one.success.shape == ()
        sub = jax.tree_util.tree_map(lambda x, i=i: x[i], res)
        assert_same_result(one, sub)


def test_q0_broadcasts(batch):
    target, q0, _ = batch
    # q0 (3, 2) against targets (2, 3, 2)
    a = jk.ik(ARM2, target, q0[0])
    b = jk.ik(ARM2, target, np.broadcast_to(q0[0], (2, 3, 2)))
    assert a.q.shape == (2, 3, 2)
    assert_same_result(a, b, atol=0)
    # one q0 (2,) for all
    a = jk.ik(ARM2, target, Q0)
    b = jk.ik(ARM2, target, np.broadcast_to(Q0, (2, 3, 2)))
    assert_same_result(a, b, atol=0)
    # one target against a (2, 3) batch of starts: the batch comes from q0
    a = jk.ik(ARM2, target[0, 0], q0)
    b = jk.ik(ARM2, np.broadcast_to(target[0, 0], (2, 3, 2)), q0)
    assert a.q.shape == (2, 3, 2) and a.success.shape == (2, 3)
    assert_same_result(a, b, atol=0)


def test_jit_equals_eager_without_retrace(batch, rng):
    target, q0, res = batch
    traces = []

    @jax.jit
    def solve(chain, target, q0):
        traces.append(1)
        return jk.ik(chain, target, q0)

    out = solve(ARM2, target, q0)
    assert isinstance(out, jk.IKResult)
    assert_same_result(out, res)
    # new values of the same shapes: no new trace
    other = np_fk([1, 1], rng.uniform(-PI, PI, (2, 3, 2)))[..., :2]
    bad = target.copy()
    bad[0, 1] = [np.nan, 0.3]
    bad[1, 2] = [np.inf, -np.inf]
    out2 = solve(ARM2, other, q0 + 0.1)
    out3 = solve(ARM2, bad, q0)
    out4 = solve(jk.planar([1.0, 0.8]), target, q0)
    assert len(traces) == 1
    assert_same_result(out2, jk.ik(ARM2, other, q0 + 0.1))
    # non-finite targets inside jit: success=False and finite q, other lanes unharmed
    s3 = np.asarray(out3.success)
    assert not s3[0, 1] and not s3[1, 2]
    assert np.all(np.isfinite(np.asarray(out3.q)))
    good = np.ones((2, 3), bool)
    good[0, 1] = good[1, 2] = False
    np.testing.assert_allclose(np.asarray(out3.q)[good], np.asarray(res.q)[good], atol=1e-10)
    assert np.all(s3[good])
    # the chain is an argument, not a constant: another arm's answer reaches with its links
    assert np.all(pos_dist(np_fk([1.0, 0.8], out4.q), target)[np.asarray(out4.success)] <= 1e-6)


def test_ikresult_is_a_pytree(batch):
    res = batch[2]
    leaves = jax.tree_util.tree_leaves(res)
    assert len(leaves) == 6  # q, success, pos_error, rot_error, iterations, status
    assert all(isinstance(x, jax.Array) for x in leaves)
    flat, tree = jax.tree_util.tree_flatten(res)
    back = jax.tree_util.tree_unflatten(tree, flat)
    assert isinstance(back, jk.IKResult)
    assert_same_result(back, res, atol=0)
    doubled = jax.tree_util.tree_map(lambda x: x[:1], res)
    assert doubled.q.shape == (1, 3, 2)


def test_float32():
    arm = jk.planar(np.array([1.0, 1.0], np.float32))
    target = np_fk([1, 1], [0.7, 1.1])[:2].astype(np.float32)
    res = jk.ik(arm, target, np.zeros(2, np.float32))
    assert res.q.dtype == jnp.float32
    assert res.pos_error.dtype == jnp.float32 and res.rot_error.dtype == jnp.float32
    assert bool(res.success)
    # the float32 default tol is 1e-4; the check in float64 adds float32 rounding
    assert pos_dist(np_fk([1, 1], np.asarray(res.q, np.float64)), target) <= 1e-4 + 1e-6


def test_grad_is_implicit():
    # for a square system at a solution, dq/dtarget = J^-1
    q_star = np.array([0.4, 1.2])
    target = jnp.asarray(np_fk([1, 1], q_star)[:2])
    # under jit the transpose is traced (and fails) before anything compiles
    grad = jax.jit(jax.grad(lambda t: jnp.sum(jk.ik(ARM2, t, q_star + 0.05).q)))(target)
    want = np.linalg.inv(np_jac2(q_star)).T @ np.ones(2)
    np.testing.assert_allclose(grad, want, atol=1e-5)


# -- restarts, keys and chunks (300 targets: the solver's slots refill) -----------------------


@pytest.fixture(scope="module")
def many(rng):
    """300 targets: 20 stuck starts, 250 reachable from random starts, 30 unreachable."""
    n_stuck, n_reach, n_far = 20, 250, 30
    # targets on the x axis: from q = 0 both J^T e and the LM step vanish (a stationary
    # point). On +x, away from the seam of the [-pi, pi] limits at q1 = pi.
    stuck = np.stack([rng.uniform(0.3, 1.5, n_stuck), np.zeros(n_stuck)], -1)
    q0_stuck = np.zeros((n_stuck, 2))
    r = rng.uniform(0.2, 1.9, n_reach)
    phi = rng.uniform(-PI, PI, n_reach)
    reach = np.stack([r * np.cos(phi), r * np.sin(phi)], -1)
    r = rng.uniform(2.1, 3.0, n_far)
    phi = rng.uniform(-PI, PI, n_far)
    far = np.stack([r * np.cos(phi), r * np.sin(phi)], -1)
    target = np.concatenate([stuck, reach, far])
    q0 = np.concatenate([q0_stuck, rng.uniform(-PI, PI, (n_reach + n_far, 2))])
    kinds = np.array(["stuck"] * n_stuck + ["reach"] * n_reach + ["far"] * n_far)
    res = jk.ik(ARM2_PI, target, q0, restarts=4)
    return target, q0, kinds, res


def test_stationary_start_needs_restarts(many):
    target, q0, kinds, _ = many
    one = jk.ik(ARM2_PI, target[0], q0[0])  # no restarts: stuck at the start
    assert not bool(one.success)
    np.testing.assert_allclose(one.q, q0[0], atol=1e-12)


def test_restarts_succeed(many):
    target, _, kinds, res = many
    dist = pos_dist(np_fk([1, 1], res.q), target)
    ok = np.asarray(res.success)
    assert np.all(in_limits(ARM2_PI, res.q))
    assert_success_consistent(res, dist, 1e-6, in_limits(ARM2_PI, res.q))
    assert np.all(ok[kinds == "stuck"])
    # not all: a projected step past the elbow's limit at +-pi lands on the folded arm
    # (tip at the base, the first column of J zero), where the solver stalls
    assert np.mean(ok[kinds == "reach"]) >= 0.95
    assert not np.any(ok[kinds == "far"])
    # unreachable: never closer than the closest reach |t| - 2, and nearly always at it; a
    # target beyond the seam of the [-pi, pi] limits can leave every seed at the limit
    # (a local minimum), so "closest" means the closest configuration found
    far = kinds == "far"
    gap = dist[far] - (np.linalg.norm(target[far], axis=-1) - 2)
    assert np.all(gap >= -1e-9)
    assert np.mean(gap <= 1e-8) >= 0.9
    # the budget: max_iters (100) steps per attempt, 5 seeds and the polish of the best
    # (loading an attempt may count too)
    assert np.all(np.asarray(res.iterations) <= 101 * 6)


def test_restarts_succeed_on_unlimited_joints(many):
    target, q0, kinds, _ = many
    res = jk.ik(ARM2, target, q0, restarts=4)
    assert np.all(np.asarray(res.success)[kinds == "stuck"])


def test_chunks_equal_one_call(many):
    target, q0, _, res = many
    # 300 = 2 * 128 + 44: the last chunk is padded; bit for bit (a pose target of a
    # spatial chain: test_ik_spatial.py)
    chunked = jk.ik(ARM2_PI, target, q0, restarts=4, chunk_size=128)
    assert_same_result(chunked, res, atol=0)


def test_chunks_equal_one_call_side_by_side():
    # the accelerator plan runs a small batch's seeds side by side, as many as fit its
    # slots: the whole batch's count, never the chunk's (which would let other seeds win)
    rng = np.random.default_rng(3)
    target = np_fk([1, 1], rng.uniform(-PI, PI, (23, 2)))[:, :2]
    q0 = np.array([0.0, PI])  # folded: many targets need a restart
    kw = dict(restarts=4, max_iters=5)  # few enough that some targets fail
    with settings(plan="accelerator", wide=64):  # 2 seeds at a time
        one = jk.ik(ARM2_PI, target, q0, **kw)
        chunked = jk.ik(ARM2_PI, target, q0, chunk_size=8, **kw)
    # the answers bit for bit; not `iterations`: on this plan a seed's count can differ by
    # a few steps between batch sizes (1 of these 23 at some chunk sizes, before this
    # session's queue too), an LM accept test that rounds apart where the slots differ
    assert_same_result(chunked, one, atol=0, iterations=False)
    assert 0 < np.sum(np.asarray(one.success)) < 23  # a test of which seed wins


@pytest.mark.parametrize("max_iters", [None, 1])
def test_chunks_equal_one_call_iterations(many, max_iters):
    # one call runs 256 slots that refill; chunks of 128 never refill
    target, q0, _, _ = many
    kw = dict(restarts=4, max_iters=max_iters)
    one = jk.ik(ARM2_PI, target, q0, **kw)
    chunked = jk.ik(ARM2_PI, target, q0, chunk_size=128, **kw)
    assert_same_result(chunked, one)


def test_keys(many):
    target, q0, _, _ = many
    # one iteration per seed: the answer is the best of the five seeds' first steps,
    # so it depends on the seeds drawn
    kw = dict(restarts=4, max_iters=1)
    a = jk.ik(ARM2_PI, target, q0, key=jax.random.key(1), **kw)
    b = jk.ik(ARM2_PI, target, q0, key=jax.random.key(1), **kw)
    c = jk.ik(ARM2_PI, target, q0, key=jax.random.key(2), **kw)
    d = jk.ik(ARM2_PI, target, q0, key=jax.random.key(0), **kw)
    e = jk.ik(ARM2_PI, target, q0, **kw)  # the default key is key(0)
    assert_same_result(a, b, atol=0)
    assert_same_result(d, e, atol=0)
    assert np.max(np.abs(np.asarray(a.q) - np.asarray(c.q))) > 1e-3
    for r in (a, c):
        assert np.all(in_limits(ARM2_PI, r.q))
        # five seeds and the polish of the best (`jaxkin._ik.queue`), two evaluations each
        assert np.all(np.asarray(r.iterations) <= 2 * 6)


# -- every seed gets its max_iters ------------------------------------------------------------


def test_each_seed_gets_max_iters():
    # A chain whose limits are a single point makes the random seed that point exactly;
    # limits=False leaves the start q0 free. Fixed-step gd from the seed needs exactly
    # m steps (the course's loop in NumPy), from q0 more than m: with max_iters=m and
    # one restart the seed must reach the target on its m-th step.
    seed = np.array([0.0, 0.8])
    chain = jk.planar([1.0, 1.0], limits=np.stack([seed, seed], -1))
    target = np_fk([1, 1], [0.3, 1.2])[:2]
    alpha = 0.2

    def steps_to_tol(q):
        q = np.array(q, float)
        for k in range(1000):
            e = target - np_fk([1, 1], q)[:2]
            if np.linalg.norm(e) <= 1e-3:
                return k, q
            q = q + 2 * alpha * np_jac2(q).T @ e
        raise AssertionError("no convergence")

    m, q_end = steps_to_tol(seed)
    q0 = np.array([2.5, 0.5])
    assert steps_to_tol(q0)[0] > m
    res = jk.ik(chain, target, q0, method="gd", step=alpha, max_iters=m, restarts=1, limits=False)
    assert bool(res.success)
    np.testing.assert_allclose(res.q, q_end, rtol=0, atol=1e-10)
