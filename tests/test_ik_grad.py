"""Derivatives through `jk.ik` (implicit differentiation of the solved condition).

References are independent of the rule: central finite differences of the solver itself
(float64, a tight `tol` so the solver's own error stays far below the tolerance), closed-
form planar Jacobians in NumPy with `np.linalg.pinv` for the documented minimum-norm and
held-joint formulas, and SE(3) curves built with NumPy for the spatial chain. Forward and
reverse mode are compared, and so are vmap and a loop, jit and eager.

Each program compiles the solver for seconds, so the finite differences and the forward-
mode derivatives come from one program per arm: the solver vmapped over "lanes" (the
point and its +-h neighbours) and `jvp` along basis directions that move lane 0 only.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from oracles import ARM6, np_planar_fk

import jaxkin as jk

TOL = 1e-12  # solver tolerance for the finite-difference checks
H = 1e-5  # finite-difference step (truncation ~H^2, solver noise ~1e-14 / H)
FD_ATOL = 1e-6


def np_tip_jacobians(lengths, q):
    """Closed-form position Jacobians of a planar R chain at the origin (NumPy).

    Returns (J, F): J = d tip / d q (2, n) and F = d tip / d lengths (2, n).
    """
    phi = np.cumsum(q)  # the direction of link i
    c, s = np.cos(phi), np.sin(phi)
    lc, ls = np.asarray(lengths) * c, np.asarray(lengths) * s
    # joint i moves every link from i on
    jac = np.stack([-np.cumsum(ls[::-1])[::-1], np.cumsum(lc[::-1])[::-1]])
    return jac, np.stack([c, s])


def np_tip(lengths, q):
    return np_planar_fk(np.asarray(lengths), q)[:2]


def fd_and_jvp(solve, point, directions):
    """One program: central differences of `solve` and its jvp, along `directions`.

    `solve(theta) -> q` for one parameter pytree `theta`; `directions` is a list of
    pytrees like `point`. Returns (fd (k, n), jvp (k, n)) as NumPy arrays.
    """
    k = len(directions)
    tree = jax.tree_util.tree_map
    dirs = tree(lambda *d: jnp.stack(d), *directions)  # (k, ...)
    # lanes: the point, then point + H d_i (k lanes), then point - H d_i (k lanes)
    lanes = tree(lambda p, d: jnp.concatenate([p[None], p + H * d, p - H * d]), point, dirs)

    def solve_lanes(thetas):
        return jax.vmap(solve)(thetas)

    def lane0(d):  # a tangent that moves lane 0 only
        return jnp.concatenate([d[None], jnp.zeros((2 * k,) + d.shape, d.dtype)])

    @jax.jit
    def run(lanes, dirs):
        def one(d):
            return jax.jvp(solve_lanes, (lanes,), (tree(lane0, d),))

        q, dq = jax.vmap(one, out_axes=(None, 0))(dirs)
        return q, dq[:, 0]

    q, dq = run(lanes, dirs)
    q = np.asarray(q)
    return (q[1 : k + 1] - q[k + 1 :]) / (2 * H), np.asarray(dq)


def basis(point):
    """Unit directions along every entry of a pytree of arrays."""
    leaves, treedef = jax.tree_util.tree_flatten(point)
    out = []
    for i, leaf in enumerate(leaves):
        for j in range(leaf.size):
            d = [jnp.zeros_like(x) for x in leaves]
            d[i] = d[i].reshape(-1).at[j].set(1.0).reshape(leaf.shape)
            out.append(jax.tree_util.tree_unflatten(treedef, d))
    return out


# -- square planar arms: finite differences of the solver --------------------------------------


def test_3r_pose_matches_finite_differences():
    # forward mode; the 2R arm's reverse mode is checked the same way further down
    lengths = jnp.asarray([1.0, 0.8, 0.5])
    q_star = np.array([0.3, -0.9, 1.1])
    target = jnp.asarray(np.append(np_tip(np.asarray(lengths), q_star), np.sum(q_star)))
    q0 = jnp.asarray(q_star + 0.05)

    def solve(theta):
        return jk.ik(jk.planar(theta["L"]), theta["t"], q0, tol=TOL).q

    point = {"L": lengths, "t": target}
    dirs = basis(point)
    fd, dq = fd_and_jvp(solve, point, dirs)
    np.testing.assert_allclose(dq, fd, rtol=0, atol=FD_ATOL)
    # the reference is not trivial: every parameter moves the solution
    assert np.all(np.linalg.norm(fd, axis=-1) > 0.05)


# -- a spatial chain: a directional derivative ----------------------------------------------


def se3_exp(xi):
    """(4, 4) exp of a twist (v, w) in NumPy (Rodrigues; the translation part exact)."""
    v, w = np.asarray(xi[:3]), np.asarray(xi[3:])
    th = np.linalg.norm(w)
    k = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    a, b = np.sin(th) / th, (1 - np.cos(th)) / th**2
    c = (th - np.sin(th)) / th**3
    out = np.eye(4)
    out[:3, :3] = np.eye(3) + a * k + b * k @ k
    out[:3, 3] = (np.eye(3) + b * k + c * k @ k) @ v
    return out


def test_spatial_pose_directional_derivative():
    chain = jk.load(ARM6, ee="finger")  # RRPRRP: 6 joints for a 6-D pose target
    assert chain.dof == 6
    q_star = np.array([0.4, -0.5, 0.05, 0.7, 1.0, 0.02])
    target = np.asarray(jk.end_effector(chain, q_star))
    q0 = jnp.asarray(q_star + np.array([0.03, -0.02, 0.01, 0.04, -0.03, 0.005]))
    rng = np.random.default_rng(3)
    xi = rng.normal(size=6)
    # the target moves along an SE(3) curve T(s) = T exp(s xi); the chain along a random
    # direction in its geometry arrays (limits fixed)
    # (unit scale overall: large directions make the finite differences' H^2 term show)
    dchain = jax.tree_util.tree_map(lambda a: jnp.asarray(rng.normal(size=a.shape)) / 8, chain)
    dchain = dataclasses.replace(dchain, limits=jnp.zeros_like(chain.limits))

    def solve(theta):
        s, c = theta["s"], theta["chain"]
        # T exp(s xi) to second order in s, exact enough for |s| <= H: its derivative
        # at s = 0 is T xi^, and the +-H lanes see T(+-H) up to H^3
        t = jnp.asarray(target) @ _exp_series(s, xi)
        return jk.ik(c, t, q0, tol=TOL).q

    point = {"s": jnp.zeros(()), "chain": chain}
    direction = {"s": jnp.ones(()), "chain": dchain}
    fd, dq = fd_and_jvp(solve, point, [direction])
    # the second-order series matches the exact exponential at the FD points
    for s in (H, -H):
        np.testing.assert_allclose(
            np.asarray(_exp_series(jnp.asarray(s), xi)), se3_exp(s * xi), atol=1e-14
        )
    np.testing.assert_allclose(dq[0], fd[0], rtol=0, atol=FD_ATOL)
    assert np.linalg.norm(fd[0]) > 0.1


def _exp_series(s, xi):
    """exp(s xi^) = I + s X + s^2 X^2 / 2 + s^3 X^3 / 6 for a twist (v, w)."""
    v, w = xi[:3], xi[3:]
    x = np.zeros((4, 4))
    x[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
    x[:3, 3] = v
    x2 = x @ x
    return jnp.eye(4) + s * x + s**2 * x2 / 2 + s**3 * (x2 @ x) / 6


# -- redundant arm: the minimum-norm formula ---------------------------------------------------


def test_redundant_matches_min_norm_formula():
    lengths = np.array([1.0, 0.8, 0.5])
    target = np.array([1.2, 0.9])

    def solve(lengths, target):
        q = jk.ik(jk.planar(lengths), target, jnp.array([0.2, 0.4, 0.3]), tol=TOL).q
        return q, q

    (d_lengths, d_target), q = jax.jit(jax.jacfwd(solve, (0, 1), has_aux=True))(lengths, target)
    q = np.asarray(q)
    np.testing.assert_allclose(np_tip(lengths, q), target, atol=1e-11)
    jac, f_len = np_tip_jacobians(lengths, q)
    pinv = np.linalg.pinv(jac)
    # documented: dq = -A^+ B with A = de/dq = -J and B = de/dtheta; e = target - tip
    np.testing.assert_allclose(d_target, pinv, atol=1e-9)
    np.testing.assert_allclose(d_lengths, -pinv @ f_len, atol=1e-9)
    # minimum norm: no component in the null space of J
    null = np.linalg.svd(jac)[2][-1]
    assert np.abs(null @ np.asarray(d_target)).max() < 1e-9


# -- reverse mode, vmap, jit; held joints, non-converged and non-finite targets ---------------

ARM2_L = np.array([1.0, 0.7])
OPEN = np.array([[-np.inf, np.inf]] * 2)
Q0_2R = np.array([0.45, 1.15])


def solve_2r(lengths, limits, target, max_iters=100):
    """(3,): q* and pos_error, of the 2R arm with these lengths and limits."""
    res = jk.ik(jk.planar(lengths, limits=limits), target, Q0_2R, tol=TOL, max_iters=max_iters)
    return jnp.append(res.q, res.pos_error)


JACREV_2R = jax.jit(jax.jacrev(solve_2r, (0, 1, 2)))


@pytest.fixture(scope="module")
def cases_2r():
    """(lengths, limits, target) batch: reachable x2, a joint held at a limit, out of
    reach, NaN."""
    reach = np_tip(ARM2_L, [0.4, 1.2])
    held = np.array([[-np.pi, np.pi], [-0.3, 0.3]])  # q2 = 1.2 would be needed
    cases = [
        (ARM2_L, OPEN, reach),
        (ARM2_L * 1.1, OPEN, np_tip(ARM2_L * 1.1, [-0.3, 0.9])),
        (ARM2_L, held, reach),
        (ARM2_L, OPEN, np.array([2.5, 0.4])),
        (ARM2_L, OPEN, np.array([np.nan, 0.4])),
    ]
    return [tuple(jnp.asarray(x) for x in c) for c in cases]


@pytest.fixture(scope="module")
def loop_2r(cases_2r):
    return [JACREV_2R(*c) for c in cases_2r]


def test_2r_reverse_mode_matches_finite_differences(cases_2r, loop_2r):
    lengths, limits, target = cases_2r[0]
    d_len, _, d_target = (np.asarray(x)[:2] for x in loop_2r[0])
    fd = []
    for which in (0, 2):  # lengths, target
        for i in range(2):
            step = np.eye(2)[i] * H
            args = [lengths, limits, target]
            plus, minus = list(args), list(args)
            plus[which], minus[which] = args[which] + step, args[which] - step
            fd.append((np.asarray(solve_2r(*plus)) - np.asarray(solve_2r(*minus)))[:2] / (2 * H))
    fd = np.stack(fd, -1)  # (2, 4): d q / d (l1, l2, t1, t2)
    np.testing.assert_allclose(np.concatenate([d_len, d_target], -1), fd, rtol=0, atol=FD_ATOL)
    assert np.all(np.linalg.norm(fd, axis=0) > 0.05)  # every parameter moves q*


def test_reverse_mode_matches_closed_form(cases_2r, loop_2r):
    lengths, limits, target = cases_2r[0]
    d_len, _, d_target = (np.asarray(x)[:2] for x in loop_2r[0])
    q = np.asarray(solve_2r(lengths, limits, target))[:2]
    jac, f_len = np_tip_jacobians(ARM2_L, q)
    inv = np.linalg.inv(jac)
    np.testing.assert_allclose(d_target, inv, atol=1e-9)
    np.testing.assert_allclose(d_len, -inv @ f_len, atol=1e-9)


def test_held_joint_moves_with_its_limit_only(cases_2r, loop_2r):
    lengths, limits, target = cases_2r[2]
    d_len, d_lim, d_target = (np.asarray(x)[:2] for x in loop_2r[2])
    q = np.asarray(solve_2r(lengths, limits, target))[:2]
    assert q[1] == 0.3  # held at the upper limit
    jac, f_len = np_tip_jacobians(ARM2_L, q)
    j1 = jac[:, :1]
    # the documented rule: q2 follows its limit, q1 solves the rest in least squares
    np.testing.assert_allclose(d_target[1], 0.0, atol=0)
    np.testing.assert_allclose(d_len[1], 0.0, atol=0)
    np.testing.assert_allclose(d_lim[1], [[0.0, 0.0], [0.0, 1.0]], atol=0)
    np.testing.assert_allclose(d_target[0], np.linalg.pinv(j1)[0], rtol=1e-6)
    np.testing.assert_allclose(d_len[0], -(np.linalg.pinv(j1) @ f_len)[0], rtol=1e-6)
    np.testing.assert_allclose(d_lim[0, 1, 1], -(np.linalg.pinv(j1) @ jac[:, 1])[0], rtol=1e-6)


def test_not_converged_is_finite_and_non_finite_is_zero(cases_2r, loop_2r):
    # out of reach (documented: the Gauss-Newton derivative, finite, not exact there)
    far = [np.asarray(x) for x in loop_2r[3]]
    assert all(np.all(np.isfinite(x)) for x in far)
    # the closest point is stationary, so pos_error = |t| - reach to first order
    # whatever dq*: d pos_error / d target = t / |t|
    t = np.asarray(cases_2r[3][2])
    np.testing.assert_allclose(far[2][2], t / np.linalg.norm(t), atol=1e-6)
    assert not bool(jk.ik(jk.planar(cases_2r[3][0]), cases_2r[3][2], Q0_2R).success)
    nan = [np.asarray(x) for x in loop_2r[4]]
    assert all(np.all(x == 0) for x in nan)


def test_vmap_of_grad_equals_loop(cases_2r, loop_2r):
    stacked = [jnp.stack(x) for x in zip(*cases_2r, strict=True)]
    batched = jax.jit(jax.vmap(jax.jacrev(solve_2r, (0, 1, 2))))(*stacked)
    eps = np.finfo(np.float64).eps
    for i, want in enumerate(loop_2r):
        # cases 2 and 3 stop short of the target, at a least-squares point: the residual is
        # flat there to first order, so q* is fixed only to ~sqrt(eps), and two programs
        # that round their iterations otherwise (jax 0.12's XLA: q1 of case 2 moves by
        # 2e-10) stop at points that far apart. Case 3's derivative is damped by only
        # sqrt(eps) |A|^2 (jk.ik's docstring), so it magnifies a one-ulp difference in the
        # stalled q* by ~1/sqrt(eps)
        tol = {2: np.sqrt(eps), 3: 1e-12 / np.sqrt(eps)}.get(i, 1e-12)
        for got, ref in zip(batched, want, strict=True):
            np.testing.assert_allclose(got[i], ref, rtol=tol, atol=tol)
    q_batched = jax.jit(jax.vmap(solve_2r))(*stacked)
    for i, case in enumerate(cases_2r[:4]):  # the solutions themselves agree to one ulp
        np.testing.assert_allclose(q_batched[i], solve_2r(*case), rtol=4e-16, atol=4e-16)


def test_grad_under_jit_equals_eager(cases_2r, loop_2r):
    eager = jax.jacrev(solve_2r, (0, 1, 2))(*cases_2r[1])
    for got, ref in zip(eager, loop_2r[1], strict=True):
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


# -- the cost of a derivative does not grow with max_iters -------------------------------------


def _count(jaxpr, name):
    """Equations, and those of primitive `name`, in a jaxpr and all its sub-jaxprs."""
    eqns = hits = 0
    for eqn in jaxpr.eqns:
        eqns += 1
        hits += eqn.primitive.name == name
        for sub in _sub_jaxprs(eqn.params.values()):
            e, h = _count(sub, name)
            eqns, hits = eqns + e, hits + h
    return eqns, hits


def _sub_jaxprs(values):
    for x in values:
        if hasattr(x, "eqns"):
            yield x
        elif hasattr(getattr(x, "jaxpr", None), "eqns"):
            yield x.jaxpr
        elif isinstance(x, tuple | list):
            yield from _sub_jaxprs(x)


def test_derivative_cost_does_not_depend_on_max_iters(cases_2r):
    args = cases_2r[0]

    def graphs(max_iters):
        def f(*a):
            return solve_2r(*a, max_iters=max_iters)

        grad = jax.make_jaxpr(jax.jacrev(f, (0, 1, 2)))(*args).jaxpr
        _, lin = jax.linearize(f, *args)
        tangent = jax.make_jaxpr(lin)(*args).jaxpr
        return _count(grad, "while"), _count(tangent, "while")

    (g10, w10), (t10, tw10) = graphs(10)
    (g1000, w1000), (t1000, tw1000) = graphs(1000)
    assert (g10, t10) == (g1000, t1000)
    # one loop (the forward solve) in the gradient, none in the derivative's linear map
    assert w10 == w1000 == 1
    assert tw10 == tw1000 == 0
    assert t10 > 0
