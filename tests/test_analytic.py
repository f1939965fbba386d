"""Closed-form IK (`jk.analytic`) checked against `jk.fk` of the matching chains.

References: forward kinematics of `jk.planar` chains (the solutions must map back to
the target), the configurations the targets were made from, the arm formulas of the
API (x = -l1 sin(theta), y = d + l1 cos(theta) for the PR arm), and the inverse of
the geometric Jacobian for the derivatives.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxkin as jk

A = jk.analytic
TOL = {jnp.float32: 2e-5, jnp.float64: 1e-10}
DTYPES = [jnp.float64, jnp.float32]
# one compile per shape instead of one per primitive: keeps the suite fast
END_EFFECTOR = jax.jit(jk.end_effector)


def wrap(a):
    return np.arctan2(np.sin(a), np.cos(a))


def tip(chain, sols):
    """(..., branches, 3) tip poses of (..., branches, n) solutions."""
    return np.asarray(END_EFFECTOR(chain, sols), np.float64)


def assert_valid_reach(chain, sols, valid, target, atol, pose=False):
    """Every valid branch reaches the target: position, and the wrapped angle for poses."""
    got = tip(chain, sols)
    want = np.broadcast_to(
        np.asarray(target, np.float64)[..., None, :], got.shape[:-1] + (target.shape[-1],)
    )
    v = np.asarray(valid)
    pos_err = np.linalg.norm(got[..., :2] - want[..., :2], axis=-1)
    assert np.all(pos_err[v] < atol), pos_err[v].max()
    if pose:
        ang_err = np.abs(wrap(got[..., 2] - want[..., 2]))
        assert np.all(ang_err[v] < atol), ang_err[v].max()


def assert_wrapped(angles):
    a = np.asarray(angles, np.float64)
    assert np.all((a > -np.pi) & (a <= np.pi)), (a.min(), a.max())


@pytest.fixture(scope="module")
def rng():
    return np.random.default_rng(0)


# -- round trips: random reachable targets ---------------------------------------------------


@pytest.mark.parametrize("dtype", DTYPES)
def test_two_link_round_trip(rng, dtype):
    l1, l2 = 1.0, 0.7
    chain = jk.planar(jnp.array([l1, l2], dtype))
    q = jnp.asarray(rng.uniform(-np.pi, np.pi, (64, 2)), dtype)
    target = END_EFFECTOR(chain, q)[..., :2]
    sols, valid = A.two_link(target, l1, l2)
    assert sols.shape == (64, 2, 2) and valid.shape == (64, 2)
    # Python-float lengths adopt the target's dtype
    assert sols.dtype == dtype and valid.dtype == jnp.bool_
    assert np.all(np.asarray(valid).any(-1))
    assert_valid_reach(chain, sols, valid, np.asarray(target), TOL[dtype])
    # branch order: theta2 >= 0 in branch 0, <= 0 in branch 1; angles in (-pi, pi]
    s = np.asarray(sols, np.float64)
    assert np.all(s[:, 0, 1] >= 0) and np.all(s[:, 1, 1] <= 0)
    assert_wrapped(s)
    # branch 0 puts the elbow clockwise of the line from the base to the target
    tn = np.asarray(target, np.float64)
    elbow = l1 * np.stack([np.cos(s[..., 0]), np.sin(s[..., 0])], -1)
    cross = tn[:, None, 0] * elbow[..., 1] - tn[:, None, 1] * elbow[..., 0]
    assert np.all(cross[:, 0] <= 1e-6) and np.all(cross[:, 1] >= -1e-6)
    # the configuration the target came from is one of the branches
    qn = np.asarray(q, np.float64)
    branch = np.where(qn[:, 1] >= 0, 0, 1)
    picked = s[np.arange(64), branch]
    assert np.allclose(wrap(picked - qn), 0, atol=1e-3 if dtype == jnp.float32 else 1e-8)


@pytest.mark.parametrize("dtype", DTYPES)
def test_three_link_round_trip(rng, dtype):
    lengths = (0.8, 1.1, 0.4)
    chain = jk.planar(jnp.array(lengths, dtype))
    q = jnp.asarray(rng.uniform(-np.pi, np.pi, (64, 3)), dtype)
    pose = END_EFFECTOR(chain, q)
    # phi outside (-pi, pi] must work too
    pose = pose.at[:16, 2].add(4 * np.pi)
    sols, valid = A.three_link(pose, *lengths)
    assert sols.shape == (64, 2, 3) and sols.dtype == dtype
    assert np.all(np.asarray(valid).any(-1))
    assert_valid_reach(chain, sols, valid, np.asarray(pose, np.float64), TOL[dtype], pose=True)
    assert_wrapped(sols)


@pytest.mark.parametrize("dtype", DTYPES)
def test_pr_round_trip(rng, dtype):
    l1 = 0.5
    chain = A.pr_chain(jnp.asarray(l1, dtype), d_range=(0.0, 1.0))
    n = 64
    q = np.stack([rng.uniform(0.0, 1.0, n), rng.uniform(-np.pi, np.pi, n)], -1)
    target = END_EFFECTOR(chain, jnp.asarray(q, dtype))[..., :2]
    sols, valid = A.pr(target, l1, d_range=(0.0, 1.0))
    assert sols.shape == (n, 2, 2) and sols.dtype == dtype
    assert np.all(np.asarray(valid).any(-1))
    assert_valid_reach(chain, sols, valid, np.asarray(target), TOL[dtype])
    assert_wrapped(np.asarray(sols)[..., 1])
    # validity is exactly the slide range for reachable targets (d away from the limits)
    d = np.asarray(sols, np.float64)[..., 0]
    inside = (d >= 0.0) & (d <= 1.0)
    clear = np.abs(d) > 1e-4
    clear &= np.abs(d - 1.0) > 1e-4
    assert np.array_equal(np.asarray(valid)[clear], inside[clear])


@pytest.mark.parametrize("dtype", DTYPES)
def test_rpr_round_trip(rng, dtype):
    l3 = 0.6
    chain = A.rpr_chain(jnp.asarray(l3, dtype))
    n = 64
    q = np.stack(
        [rng.uniform(-np.pi, np.pi, n), rng.uniform(0.05, 2.0, n), rng.uniform(-np.pi, np.pi, n)],
        -1,
    )
    pose = END_EFFECTOR(chain, jnp.asarray(q, dtype))
    sols, valid = A.rpr(pose, l3)
    assert sols.shape == (n, 2, 3) and sols.dtype == dtype
    v = np.asarray(valid)
    # d2 > 0 for every source configuration, so branch 0 is valid and branch 1 is not
    assert np.all(v[:, 0]) and not np.any(v[:, 1])
    assert_valid_reach(chain, sols, valid, np.asarray(pose, np.float64), TOL[dtype], pose=True)
    # branch 1 (d2 < 0) still reaches the pose; only the slide limit rules it out
    assert_valid_reach(chain, sols, np.ones_like(v), np.asarray(pose, np.float64), TOL[dtype])
    assert_wrapped(np.asarray(sols)[..., [0, 2]])
    atol = 1e-4 if dtype == jnp.float32 else 1e-9
    assert np.allclose(wrap(np.asarray(sols, np.float64)[:, 0] - q), 0, atol=atol)
    # with the limit lowered, branch 1 becomes valid
    _, valid_neg = A.rpr(pose, l3, d_min=-np.inf)
    assert np.all(np.asarray(valid_neg))


def test_array_valued_lengths(rng):
    n = 32
    l1 = rng.uniform(0.2, 2.0, n)
    l2 = rng.uniform(0.2, 2.0, n)
    q = rng.uniform(-np.pi, np.pi, (n, 2))
    target = np.stack(
        [
            l1 * np.cos(q[:, 0]) + l2 * np.cos(q[:, 0] + q[:, 1]),
            l1 * np.sin(q[:, 0]) + l2 * np.sin(q[:, 0] + q[:, 1]),
        ],
        -1,
    )
    sols, valid = A.two_link(target, l1, l2)
    sols, valid = np.asarray(sols), np.asarray(valid)
    assert np.all(valid)
    for i in range(0, n, 8):
        chain = jk.planar([l1[i], l2[i]])
        assert_valid_reach(chain, sols[i], valid[i], target[i], 1e-10)


# -- the PR arm at chosen targets: validity decided by d in [0, 1] ---------------------------


@pytest.mark.parametrize(
    "target, l1, expect",
    [
        ((0.3, 0.5), 0.5, (True, True)),  # d = 0.1, 0.9
        ((0.3, 1.2), 0.5, (True, False)),  # d = 0.8, 1.6
        ((-0.3, -0.2), 0.5, (False, True)),  # d = -0.6, 0.2
        ((0.0, 0.5), 0.8, (False, False)),  # d = -0.3, 1.3
        ((0.7, 0.5), 0.5, (False, False)),  # |x| > l1
    ],
)
def test_pr_targets(target, l1, expect):
    chain = A.pr_chain(l1, d_range=(0.0, 1.0))
    sols, valid = A.pr(target, l1, d_range=(0.0, 1.0))
    s = np.asarray(sols)
    assert np.all(np.isfinite(s))
    x, y = target
    lo, hi = np.asarray(chain.limits[0])
    if abs(x) <= l1:
        # the arm formula x = -l1 sin(theta), y = d + l1 cos(theta), solved by hand
        c = np.sqrt(l1**2 - x**2)
        assert np.allclose(s[:, 0], [y - c, y + c], atol=1e-12)
        want = (lo <= s[:, 0]) & (s[:, 0] <= hi)
        # every branch reaches the target, valid or not
        assert_valid_reach(chain, sols, np.ones(2, bool), np.asarray(target), 1e-12)
    else:
        want = np.zeros(2, bool)
        # closest reach: the link horizontal towards the target, the slide at the target's y
        reached = tip(chain, sols)
        assert np.allclose(reached[:, :2], [[np.sign(x) * l1, y]] * 2, atol=1e-12)
    assert tuple(want) == expect
    assert tuple(np.asarray(valid)) == expect


def test_pr_branch_order_and_boundary():
    l1 = 0.5
    sols, valid = A.pr([[0.2, 0.5], [0.5, 0.5], [-0.5, 0.5]], l1)
    s = np.asarray(sols)
    assert np.all(np.cos(s[0, 0, 1]) > 0) and np.all(np.cos(s[0, 1, 1]) < 0)
    # |x| = l1: the two branches coincide (the link horizontal)
    assert np.allclose(s[1, 0], s[1, 1]) and np.allclose(s[2, 0], s[2, 1])
    assert np.allclose(s[1:, :, 1], [[-np.pi / 2] * 2, [np.pi / 2] * 2])
    assert np.all(np.asarray(valid)[1:])


def test_chain_conventions():
    # the API's formulas: PR tip (-l1 sin(theta), d + l1 cos(theta)); RPR wrist at d2 e(theta1)
    l1, d, th = 0.5, 0.3, 0.7
    ee = np.asarray(END_EFFECTOR(A.pr_chain(l1, (0.0, 1.0)), [d, th]))
    assert np.allclose(ee[:2], [-l1 * np.sin(th), d + l1 * np.cos(th)], atol=1e-12)
    assert np.allclose(
        np.asarray(A.pr_chain(l1, (-0.5, 2.0)).limits), [[-0.5, 2.0], [-np.inf, np.inf]]
    )
    l3, t1, d2, t3 = 0.6, 0.4, 1.3, -1.1
    frames = np.asarray(jax.jit(jk.fk)(A.rpr_chain(l3, d_min=0.2), [t1, d2, t3]))
    assert np.allclose(frames[2, :2], [d2 * np.cos(t1), d2 * np.sin(t1)], atol=1e-12)
    assert np.allclose(
        frames[3],
        [d2 * np.cos(t1) + l3 * np.cos(t1 + t3), d2 * np.sin(t1) + l3 * np.sin(t1 + t3), t1 + t3],
        atol=1e-12,
    )
    lim = np.asarray(A.rpr_chain(l3, d_min=0.2).limits)
    assert np.allclose(lim, [[-np.inf, np.inf], [0.2, np.inf], [-np.inf, np.inf]])


# -- unreachable and non-finite targets -----------------------------------------------------


def test_unreachable_two_link_closest_reach():
    l1, l2 = 1.0, 0.3
    chain = jk.planar([l1, l2])
    targets = np.array([[2.0, 1.0], [-0.1, 0.1], [0.0, 0.0], [1e3, -1e3]])
    sols, valid = A.two_link(targets, l1, l2)
    s = np.asarray(sols)
    assert np.all(np.isfinite(s)) and not np.any(np.asarray(valid))
    r = np.linalg.norm(targets, axis=-1)
    gap = np.maximum(r - (l1 + l2), (l1 - l2) - r)
    dist = np.linalg.norm(tip(chain, sols)[..., :2] - targets[:, None], axis=-1)
    assert np.allclose(dist, gap[:, None], atol=1e-9)


def test_unreachable_three_link_and_rpr():
    # wrist beyond reach (2.5 > 1.5), wrist at the origin (inside the hole of radius 0.5)
    s3, v3 = A.three_link([[3.0, 0.0, 0.0], [0.5, 0.0, 0.0]], 1.0, 0.5, 0.5)
    assert np.all(np.isfinite(np.asarray(s3))) and not np.any(np.asarray(v3))
    # wrist at distance 0.2 from the origin, below d_min = 0.5
    pose = [0.2 + 0.6 * np.cos(0.3), 0.6 * np.sin(0.3), 0.3]
    sr, vr = A.rpr(pose, 0.6, d_min=0.5)
    assert np.all(np.isfinite(np.asarray(sr))) and not np.any(np.asarray(vr))
    assert np.allclose(np.asarray(sr)[:, 1], [0.2, -0.2])


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_target(bad):
    calls = [
        (A.two_link, ([bad, 0.5], 1.0, 1.0)),
        (A.three_link, ([0.5, 0.5, bad], 1.0, 1.0, 1.0)),
        (A.pr, ([0.1, bad], 0.5)),
        (A.rpr, ([bad, 0.0, 0.0], 0.5)),
    ]
    for fn, args in calls:
        for f in (fn, jax.jit(fn)):
            sols, valid = f(*args)
            assert np.all(np.isfinite(np.asarray(sols))), fn.__name__
            assert not np.any(np.asarray(valid)), fn.__name__


@pytest.mark.parametrize("dtype, far", [(np.float32, 2e19), (np.float64, 1e160)])
def test_valid_implies_finite_for_huge_targets(dtype, far):
    """Targets whose squared distance overflows: no NaN or inf branch is flagged valid,
    and the unreachable ones (farther than the arm reaches) are never valid."""
    calls = {
        "two_link": (A.two_link, ([far, 0.0], 1.0, 1.0), True),
        "three_link": (A.three_link, ([far, -far, 0.0], 1.0, 1.0, 1.0), True),
        "pr": (A.pr, ([far, 0.0], 1.0), True),  # |x| > l1
        "rpr": (A.rpr, ([far, far, 0.0], 1.0), False),  # reachable by a long slide
    }
    for name, (fn, (target, *lengths), unreachable) in calls.items():
        sols, valid = fn(np.array(target, dtype), *lengths)
        sols, valid = np.asarray(sols), np.asarray(valid)
        assert np.all(np.isfinite(sols[valid])), name
        if unreachable:
            assert not valid.any(), name


def test_nan_length_under_jit():
    sols, valid = jax.jit(A.two_link)(jnp.array([0.5, 0.5]), jnp.nan, 1.0)
    assert np.all(np.isfinite(np.asarray(sols))) and not np.any(np.asarray(valid))


def test_tol_decides_reach():
    # 1e-6 m beyond full reach: out with the default (rounding-level) tolerance, in with 1e-5
    target = [2.0 + 1e-6, 0.0]
    _, valid = A.two_link(target, 1.0, 1.0)
    assert not np.any(np.asarray(valid))
    sols, valid = A.two_link(target, 1.0, 1.0, tol=1e-5)
    assert np.all(np.asarray(valid)) and np.allclose(np.asarray(sols), 0.0)
    _, valid = A.pr([0.5 + 1e-6, 0.5], 0.5, tol=1e-5)
    assert np.all(np.asarray(valid))


# -- the 2R course example ---------------------------------------------------------------------


@pytest.mark.parametrize("dtype", DTYPES)
def test_course_example_full_reach(dtype):
    target = jnp.array([-np.sqrt(2), np.sqrt(2)], dtype)
    sols, valid = A.two_link(target, 1.0, 1.0)
    # sqrt(2) rounds, so r misses 2 by an ulp; without snapping to the boundary, theta2
    # would be off by ~sqrt(eps) (7e-4 rad in float32)
    atol = 1e-6 if dtype == jnp.float32 else 1e-12
    s = np.asarray(sols, np.float64)
    assert np.allclose(s, [[3 * np.pi / 4, 0.0]] * 2, atol=atol)
    assert np.array_equal(s[0], s[1])  # the branches coincide
    assert np.all(np.asarray(valid))


def test_branches_coincide_when_folded_and_at_wrist_origin():
    sols, valid = A.two_link([0.4, 0.0], 1.0, 0.6)
    assert np.allclose(np.asarray(sols)[0], np.asarray(sols)[1])
    assert np.allclose(np.asarray(sols)[0], [0.0, np.pi]) and np.all(np.asarray(valid))
    sols, valid = A.rpr([0.6, 0.0, 0.0], 0.6)
    assert np.allclose(np.asarray(sols)[:, 1], 0.0) and np.all(np.asarray(valid))
    assert np.allclose(np.asarray(sols)[:, 0], [0.0, np.pi])


# -- batching, jit, grad -------------------------------------------------------------------------


def _cases(rng):
    t2 = rng.uniform(-1.5, 1.5, (2, 3, 2))
    t3 = np.concatenate([t2, rng.uniform(-4, 4, (2, 3, 1))], -1)
    la = rng.uniform(0.3, 1.2, (3,))
    return [
        (A.two_link, t2, (la, 0.8), {}),
        (A.three_link, t3, (la, 0.8, 0.3), {}),
        (A.pr, t2, (la,), {"d_range": (-0.5, 0.5)}),
        (A.rpr, t3, (la,), {"d_min": 0.2}),
    ]


def test_batch_broadcast_equals_loop(rng):
    for fn, target, lengths, kw in _cases(rng):
        sols, valid = fn(target, *lengths, **kw)
        assert sols.shape[:3] == (2, 3, 2) and valid.shape == (2, 3, 2), fn.__name__
        sols, valid = np.asarray(sols), np.asarray(valid)
        for i in range(2):
            for j in range(3):
                lij = [np.asarray(length)[j] if np.ndim(length) else length for length in lengths]
                s, v = fn(target[i, j], *lij, **kw)
                assert np.allclose(sols[i, j], np.asarray(s), atol=1e-12), fn.__name__
                assert np.array_equal(valid[i, j], np.asarray(v)), fn.__name__


def test_jit_and_vmap_equal_eager(rng):
    for fn, target, lengths, kw in _cases(rng):
        eager = fn(target, *lengths, **kw)

        def both(t, a, fn=fn, lengths=lengths, kw=kw):
            # one compile holds the jitted batched call and a vmap over the first axis
            batched = fn(t, a, *lengths[1:], **kw)
            mapped = jax.vmap(lambda ti, ai: fn(ti, ai, *lengths[1:], **kw))(t[0], a)
            return batched, mapped

        (js, jv), (vs, vv) = jax.jit(both)(jnp.asarray(target), jnp.asarray(lengths[0]))
        assert np.allclose(np.asarray(eager[0]), np.asarray(js), atol=1e-12), fn.__name__
        assert np.array_equal(np.asarray(eager[1]), np.asarray(jv)), fn.__name__
        assert np.allclose(np.asarray(vs), np.asarray(eager[0][0]), atol=1e-12), fn.__name__
        assert np.array_equal(np.asarray(vv), np.asarray(eager[1][0])), fn.__name__


def test_grad_is_inverse_jacobian(rng):
    l1, l2 = 1.0, 0.7
    chain = jk.planar([l1, l2])
    q = rng.uniform(-2.5, 2.5, (8, 2))
    q[:, 1] = np.sign(q[:, 1]) * np.clip(np.abs(q[:, 1]), 0.3, 2.8)  # away from singularities
    target = END_EFFECTOR(chain, q)[..., :2]
    dsol = jax.jit(jax.vmap(jax.jacfwd(lambda t: A.two_link(t, l1, l2)[0])))(target)  # (8, 2, 2, 2)
    jac = np.asarray(jax.jit(jk.jacobian)(chain, q))[:, :2, :]  # (8, 2, 2), d tip / d q
    branch = np.where(q[:, 1] >= 0, 0, 1)
    d = np.asarray(dsol)[np.arange(8), branch]  # (8, 2 joints, 2 target)
    assert np.allclose(d @ jac, np.eye(2), atol=1e-8)


def test_grad_finite_at_singular_points():
    # full reach, beyond reach, the origin (folded, any theta1), |x| = l1 for the PR arm
    t2 = jnp.array([[2.0, 0.0], [5.0, 1.0], [0.0, 0.0], [0.3, 0.0]])
    t3 = jnp.concatenate([t2, jnp.zeros((4, 1))], -1)
    calls = [
        (lambda t: A.two_link(t, 1.0, 1.0)[0], t2),
        (lambda t: A.three_link(t + jnp.array([0.5, 0.0, 0.0]), 1.0, 1.0, 0.5)[0], t3),
        (lambda t: A.pr(t, 0.3)[0], t2),
        (lambda t: A.rpr(t, 0.0)[0], t3),  # wrist at the origin for the third target
    ]
    for f, t in calls:
        g = jax.jit(jax.vmap(jax.jacfwd(f)))(t)
        assert np.all(np.isfinite(np.asarray(g)))
    # and with respect to the link lengths
    g = jax.jit(jax.grad(lambda a: A.two_link(jnp.array([1.2, 0.4]), a, 0.8)[0].sum()))(1.0)
    assert np.isfinite(float(g))


# -- errors ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda: A.two_link([1.0, 2.0, 3.0], 1.0, 1.0), "target_xy"),
        (lambda: A.two_link(1.0, 1.0, 1.0), "target_xy"),
        (lambda: A.three_link([1.0, 2.0], 1.0, 1.0, 1.0), "target_pose"),
        (lambda: A.pr([1.0, 2.0, 0.0], 1.0), "target_xy"),
        (lambda: A.rpr([1.0, 2.0], 1.0), "target_pose"),
        (lambda: A.two_link([1.0, 2.0], -1.0, 1.0), "l1"),
        (lambda: A.two_link([1.0, 2.0], 1.0, np.nan), "l2"),
        (lambda: A.three_link([1.0, 2.0, 0.0], 1.0, 1.0, np.inf), "l3"),
        (lambda: A.two_link([1.0, 2.0], [1.0, -0.5], 1.0), "l1"),
        (lambda: A.pr([1.0, 2.0], 1.0, d_range=(1.0, 0.0)), "d_range"),
        (lambda: A.pr([1.0, 2.0], 1.0, d_range=(0.0, np.nan)), "d_range"),
        (lambda: A.pr([1.0, 2.0], 1.0, d_range=0.5), "d_range"),
        (lambda: A.rpr([1.0, 2.0, 0.0], 1.0, d_min=np.nan), "d_min"),
        (lambda: A.rpr([1.0, 2.0, 0.0], -0.1), "l3"),
        (lambda: A.two_link(np.zeros((4, 2)), np.ones(3), 1.0), "l1"),
        (lambda: A.two_link([1.0, 2.0], 1.0, 1.0, tol=-1.0), "tol"),
        (lambda: A.two_link([1.0, 2.0], True, 1.0), "l1"),
        (lambda: A.pr_chain([1.0, 2.0]), "l1"),
        (lambda: A.pr_chain(1.0, d_range=(2.0, 1.0)), "d_range"),
        (lambda: A.rpr_chain(-1.0), "l3"),
        (lambda: A.rpr_chain(1.0, d_min=np.inf), "d_min"),
    ],
)
def test_errors_name_the_argument(call, name):
    with pytest.raises(jk.JaxkinError, match=f"^{name}"):
        call()
