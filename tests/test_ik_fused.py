"""The fused IK kernel (`jaxkin._ik.fused`), on the CPU.

Its pieces run here as plain jax on whole batches (the kernel's body is ordinary jax
code on per-item vectors) and are checked against other methods: the pose and Jacobian
against `jk.end_effector` / `jk.jacobian` (themselves checked against C MuJoCo in
test_spatial.py), the rotation log against SciPy, the solver's answers against MuJoCo's
fk of them and against the XLA solver seed by seed. The whole kernel runs once through
Pallas' interpreter (`jk.ik` with the kernel forced), and is lowered to Triton for a GPU
(`jax.export` for CUDA needs no GPU), so a kernel that the GPU backend cannot take
fails here, not only on the device machine.
"""

from __future__ import annotations

import dataclasses
import re
from functools import partial

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from oracles import ARM5, PANDA
from scipy.spatial.transform import Rotation

import jaxkin as jk
from jaxkin import _device
from jaxkin._ik import config, plan
from jaxkin._ik import fused as _ik_fused
from jaxkin._ik.config import Settings, settings
from jaxkin._ik.seeds import draw, seed_box, target_words
from jaxkin._ik.solve import Options
from jaxkin._math.linalg import stored
from jaxkin._math.so3 import log_entries

TOL = 1e-9

#: compile options of this file's own programs of the kernel's body as plain jax (not
#: `jk.ik`'s): XLA's backend optimizations off, which halves their compiles. Their
#: rounding may differ from the default build's (the UR5's default `jk.ik` solve built so
#: took 15025 iterations against 15026), as it already differs between them and the XLA
#: queue they are compared with: the tests allow for it (tolerances, and iteration counts
#: compared where the solves converge). On a GPU the kernel's body goes to Triton.
HARNESS = {"xla_backend_optimization_level": 0}


@pytest.fixture(scope="module", autouse=True)
def interpreted_kernel_at_level_0():
    """`jk.ik` with the kernel interpreted here (kernel="fused" on this CPU, a harness of
    the GPU kernel's logic) compiles with HARNESS too: the kernel's interpreter loop is
    most of those programs' compile."""
    base = plan.compile_options

    def options(chosen, size):
        extra = tuple(HARNESS.items()) if chosen.kernel == "fused" else ()
        return base(chosen, size) + extra

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(plan, "compile_options", options)
        yield


@pytest.fixture(scope="module")
def arm5():
    return jk.load(ARM5, ee="tool")


@pytest.fixture(scope="module")
def panda():
    return jk.load(PANDA, ee="panda_link8")


def _box(chain):
    lim = np.asarray(chain.limits, np.float64)
    return np.where(np.isfinite(lim[:, 0]), lim[:, 0], -3.0), np.where(
        np.isfinite(lim[:, 1]), lim[:, 1], 3.0
    )


#: the kernel's constants vector as one program (eagerly, each of its ops compiles alone)
_constants = jax.jit(_ik_fused.constants, static_argnums=1)


def _consts(chain, max_iters=50):
    c = _constants(chain, jnp.float64, jnp.float64(TOL), jnp.float64(TOL), max_iters)
    return lambda i: c[i]


def _columns(x):
    return [jnp.asarray(x[:, k]) for k in range(x.shape[1])]


def _target_entries(poses, kind):
    if kind == "position":
        return _columns(poses[:, :3, 3])
    return [jnp.asarray(poses[:, i, j]) for i in range(3) for j in range(4)]


@pytest.mark.parametrize("name", ["arm5", "panda"])
def test_pose_and_jacobian(request, name):
    chain = request.getfixturevalue(name)
    q = np.random.default_rng(1).uniform(*_box(chain), (40, chain.dof))
    consts = _consts(chain)  # computed before: literals in the program, as in `solved`

    @partial(jax.jit, compiler_options=HARNESS)
    def both(q):
        (rot, pos), jac = _ik_fused.pose_jacobian(consts, chain.joints, _columns(q))
        return (
            jnp.stack([jnp.stack(r, -1) for r in rot], -2),
            jnp.stack(pos, -1),
            jnp.stack([jnp.stack(r, -1) for r in jac], -2),
        )

    rot, pos, jac = both(q)
    pose = np.asarray(jk.end_effector(chain, q))
    np.testing.assert_allclose(rot, pose[:, :3, :3], atol=1e-14)
    np.testing.assert_allclose(pos, pose[:, :3, 3], atol=1e-14)
    np.testing.assert_allclose(jac, jk.jacobian(chain, q, method="autodiff"), atol=1e-13)


def _random_chain(rng, joints):
    """A serial MJCF chain of random geometry (body poses, axes, anchors, refs), site "tip"."""

    def vec(k, scale):
        return " ".join(f"{v:.17g}" for v in rng.uniform(-scale, scale, k))

    body = "".join(
        f'<body pos="{vec(3, 0.4)}" quat="{vec(4, 1.0)}"><joint name="j{k}" '
        f'type="{"hinge" if kind == "R" else "slide"}" axis="{vec(3, 1.0)}" '
        f'pos="{vec(3, 0.1)}" ref="{rng.uniform(-1, 1):.17g}"/>'
        '<inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>'
        for k, kind in enumerate(joints)
    )
    xml = (
        '<mujoco><compiler angle="radian"/><worldbody>' + body
        + f'<site name="tip" pos="{vec(3, 0.3)}"/>' + "</body>" * len(joints)
        + "</worldbody></mujoco>"
    )  # fmt: skip
    # one `source` for all: the geometry is traced, so every chain shares one compile
    return dataclasses.replace(jk.load(xml, ee="tip"), source="random")


def test_pose_and_jacobian_of_random_chains():
    """The kernel's per-entry kinematics and the CPU scan come from one table of joint
    constants (`joint_constants`): equal on random chains of hinges and slides."""
    rng = np.random.default_rng(11)

    @partial(jax.jit, compiler_options=HARNESS)
    def both(chain, q):
        c = _ik_fused.constants(chain, jnp.float64, jnp.float64(TOL), jnp.float64(TOL), 50)
        (rot, pos), jac = _ik_fused.pose_jacobian(c.__getitem__, chain.joints, _columns(q))
        pose, ref_jac = chain._ee_pose_jacobian(q)
        got_pose = jnp.concatenate([jnp.stack([jnp.stack(r, -1) for r in rot], -2),
                                    jnp.stack(pos, -1)[..., None]], -1)  # fmt: skip
        got_jac = jnp.stack([jnp.stack(r, -1) for r in jac], -2)
        return got_pose - pose[..., :3, :], got_jac - ref_jac

    for _ in range(6):
        chain = _random_chain(rng, "RPRRPR")
        q = rng.uniform(-2.0, 2.0, (16, chain.dof))
        d_pose, d_jac = both(chain, q)
        assert np.abs(np.asarray(d_pose)).max() < 1e-13
        assert np.abs(np.asarray(d_jac)).max() < 1e-13


def test_so3_log_against_scipy():
    rng = np.random.default_rng(2)
    vecs = Rotation.random(200, random_state=3).as_rotvec()
    axes = rng.normal(size=(60, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    # near 0, near pi (from both sides), exactly pi about the axes, and the identity
    angles = np.concatenate(
        [np.full(20, 1e-9), np.pi - np.logspace(-9, -3, 20), np.full(20, np.pi)]
    )
    vecs = np.concatenate([vecs, axes * angles[:, None], np.zeros((1, 3))])
    mats = Rotation.from_rotvec(vecs).as_matrix()
    entries = lambda r: [[r[:, i, j] for j in range(3)] for i in range(3)]  # noqa: E731
    got = jax.jit(lambda r: jnp.stack(log_entries(entries(r)), -1))(mats)
    got = np.array(got)  # a writable copy (SciPy's from_rotvec wants one)
    # the same rotation (a rotation by pi has two vectors, +-u pi)
    np.testing.assert_allclose(Rotation.from_rotvec(got).as_matrix(), mats, atol=1e-7)
    angle = np.linalg.norm(vecs, axis=-1)
    np.testing.assert_allclose(np.linalg.norm(got, axis=-1), angle, atol=1e-7)
    generic = angle < np.pi - 1e-3
    np.testing.assert_allclose(got[generic], vecs[generic], atol=1e-12)


@pytest.fixture(scope="module")
def arm5_wrap(arm5):
    """arm5 with its last joint's limits widened to +-2 pi, so that it wraps round
    (`jaxkin._ik.lm.wrapping`)."""
    return dataclasses.replace(arm5, limits=arm5.limits.at[4].set(jnp.array([-6.3, 6.3])))


@pytest.fixture(scope="module")
def solved(arm5_wrap):
    """arm5 (with a wrapping joint) pose targets from random configurations, solved from
    random seeds in limits by `solve_targets` as plain jax (one seed and one lane per
    target, then 8 seeds on 4 lanes, drawn as `jk.ik` draws them), and by the XLA solver
    on the same seeds; the one-lane solve's squared errors at its answers last."""
    arm5 = arm5_wrap
    rng = np.random.default_rng(4)
    lo, hi = _box(arm5)
    q_star = rng.uniform(lo, hi, (48, arm5.dof))
    q0 = rng.uniform(lo, hi, (48, arm5.dof))
    poses = np.array(jk.end_effector(arm5, q_star))
    poses[-1, 0, 3] += 5.0  # out of reach
    words = target_words(jax.random.key(0), jnp.arange(48))

    # two programs, the constants computed before (the programs see them as literals, as
    # the kernel's are loaded once): XLA compiles these two apart faster than both in one
    # program or than constants computed in the program
    consts = _consts(arm5)

    @partial(jax.jit, static_argnums=(2, 3), compiler_options=HARNESS)
    def run(t, q0, n_seeds, lanes):
        return _ik_fused.solve_targets(
            consts, arm5.joints, "pose", True, _target_entries(t, "pose"), _columns(q0),
            words, n_seeds, lanes, once=stored,
        )  # fmt: skip

    (q, its, squares), (q8, _, _) = run(poses, q0, 1, 1), run(poses, q0, 8, 4)
    one = jk.ik(arm5, poses, q0, tol=TOL, max_iters=50)
    eight = jk.ik(arm5, poses, q0, tol=TOL, max_iters=50, restarts=7)
    stacked = np.stack(q, -1), np.asarray(its), one
    return poses, stacked, (np.stack(q8, -1), eight), np.stack(squares, -1)


def test_solve_targets_answers(arm5_wrap, solved):
    arm5 = arm5_wrap
    poses, (q, its, _), _, squares = solved
    model = mujoco.MjModel.from_xml_path(ARM5)
    data = mujoco.MjData(model)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tool")
    lo, hi = np.asarray(arm5.limits).T
    assert np.all((q >= lo) & (q <= hi))
    errs = []
    for qi, pose in zip(q, poses, strict=True):
        data.qpos[:] = qi  # arm5's joints are its whole qpos, in order
        mujoco.mj_kinematics(model, data)
        rel = pose[:3, :3] @ data.site_xmat[site].reshape(3, 3).T
        pos = np.linalg.norm(pose[:3, 3] - data.site_xpos[site])
        errs.append((pos, Rotation.from_matrix(rel).magnitude()))
    errs = np.array(errs)
    solved_ = np.all(errs <= 1e-6, -1)
    assert solved_.mean() > 0.25 and not solved_[-1]  # one random seed each
    # at most the attempt's 50 steps, and the polish's start and 50 steps
    assert np.all(its >= 0) and np.all(its[solved_] <= 50) and its[-1] <= 101
    # the kernel's own errors at its answers (which settle a padded top-level batch's
    # `pos_error`, `rot_error` and `success`): MuJoCo's
    np.testing.assert_allclose(np.sqrt(squares), errs, rtol=1e-7, atol=1e-11)


def test_solve_targets_is_the_xla_iteration(solved):
    """One seed per target: the same algorithm as `_ik._queue`, so the same answers and
    iterations where the solve converges (elsewhere an ill-conditioned step amplifies
    rounding apart), the progress test and the polish included."""
    _, (q, its, xla), _, _ = solved
    ok = np.asarray(xla.success)
    assert ok.mean() > 0.25
    np.testing.assert_allclose(q[ok], np.asarray(xla.q)[ok], atol=1e-9)
    np.testing.assert_array_equal(its[ok], np.asarray(xla.iterations)[ok])
    # the target that no seed reaches: the same number of iterations, the polish's too
    assert not ok[-1] and its[-1] == np.asarray(xla.iterations)[-1]


def test_lanes_give_the_queues_answers(solved):
    """Seeds side by side on lanes, a target's lanes stopping at its lowest converged
    seed: the answer is the XLA queue's (whose slots try the seeds in another order)."""
    _, _, (q, xla), _ = solved
    ok = np.asarray(xla.success)
    assert ok.mean() > 0.9 and not ok[-1]
    np.testing.assert_allclose(q[ok], np.asarray(xla.q)[ok], atol=1e-9)
    # the unreachable target: both polish the same best seed to nearby ends
    np.testing.assert_allclose(q[~ok], np.asarray(xla.q)[~ok], atol=1e-4)


def test_drawn_seeds_are_the_xla_seeds(arm5):
    """The kernel draws a target's seeds itself, as `jaxkin._ik.seeds.draw` does (both
    under one jit, as they run: eagerly, each of their many small ops compiled alone)."""

    @partial(jax.jit, compiler_options=HARNESS)
    def both(chain):
        words = target_words(jax.random.key(3), jnp.arange(6))
        lo, hi = seed_box(chain)
        ref = draw(words, 4, lo, hi)  # (6, 4, n): seeds 1..4
        c = _consts(chain)
        got = [_ik_fused.draw_seed(c, chain.dof, words, jnp.int32(k)) for k in range(1, 5)]
        return jnp.stack([jnp.stack(g, -1) for g in got], 1), ref

    got, ref = both(arm5)
    assert ref.shape == (6, 4, arm5.dof)
    np.testing.assert_array_equal(got, ref)


#: `jk.ik`'s options for the solves through the kernel in float64 (one compile each of the
#: plain and the vmapped program: an interpreted kernel compiles for about 10 s)
THROUGH = dict(restarts=3, max_iters=30)


def _near_zero_targets(arm5):
    """(6, 3) positions of configurations near q = 0, each solved from the default q0."""
    q_star = np.random.default_rng(6).uniform(-1, 1, (6, 5)) * [1, 1, 0.05, 1, 1]
    return np.asarray(jk.end_effector(arm5, q_star))[:, :3, 3]


@pytest.fixture(scope="module")
def through_kernel(arm5):
    """`jk.ik` through Pallas (interpreted here) on 130 position targets: a NaN one, one
    out of reach, the 6 of `_near_zero_targets`, then random ones in the limits, in 5
    blocks of 32 (the last padded) on a grid of 2 programs of 2 blocks each: 2 launches,
    the first with 2 blocks a program (in turns), the second with one block, on program 0
    (program 1 idle). As on a GPU (the accelerator plan), the batch is padded to the
    launches (256 targets), whose last 3 blocks are not solved. (targets, IKResult)"""
    rng = np.random.default_rng(5)
    lo, hi = _box(arm5)
    poses = np.array(jk.end_effector(arm5, rng.uniform(lo, hi, (130, arm5.dof))))
    poses[0, 2, 3] = np.nan
    poses[1, 0, 3] += 5.0
    target = poses[:, :3, 3]
    target[2:8] = _near_zero_targets(arm5)
    with settings(kernel="fused", plan="accelerator", programs=2, turns=2):
        return target, jk.ik(arm5, target, **THROUGH)


def test_ik_through_the_kernel(arm5, through_kernel):
    """`jk.ik` through Pallas (interpreted here): seeds as items, the best one picked."""
    target, res = through_kernel
    q = np.asarray(res.q)
    assert res.q.shape == (130, arm5.dof)
    assert np.all(np.isfinite(q)) and np.all(within(arm5, q))
    tip = np.asarray(jk.end_effector(arm5, q))[:, :3, 3]
    err = np.linalg.norm(tip - target, axis=-1)
    ok = np.asarray(res.success)
    assert not ok[0] and not ok[1]
    assert ok[2:].mean() > 0.95
    np.testing.assert_array_less(err[ok], 1e-6 * (1 + 1e-6))  # the float64 default tolerance
    np.testing.assert_allclose(np.asarray(res.pos_error)[1:], err[1:], rtol=1e-9, atol=1e-12)
    # restarts: seeds beyond q0 were used (iterations of all seeds together)
    assert np.asarray(res.iterations)[2:].max() > 30
    # the padded solve's answers come through one array (`api._pack`): each field keeps
    # its dtype, and the status is the answer's (computed from it, not the solver's)
    assert (res.success.dtype, res.iterations.dtype, res.status.dtype) == (bool, np.int32, np.int8)
    status = np.asarray(res.status)
    assert status[0] == jk.IKStatus.NONFINITE and status[1] == jk.IKStatus.BEYOND_REACH
    np.testing.assert_array_equal(status == jk.IKStatus.CONVERGED, ok)


def test_a_top_level_call_through_the_kernel_returns_settled(arm5, through_kernel, monkeypatch):
    """A top-level `jk.ik` through the kernel polls for its answer before returning
    (`_device.settle`: a short solve comes back ready; this one, interpreted on a CPU,
    may outlast the poll); the answer is the one of the call before (the same compiled
    programs)."""
    target, res = through_kernel
    settled = []
    settle = _device.settle
    monkeypatch.setattr(_device, "settle", lambda tree: settled.append(tree) or settle(tree))
    with settings(kernel="fused", plan="accelerator", programs=2, turns=2):
        again = jk.ik(arm5, target, **THROUGH)
    assert len(settled) == 1 and settled[0] is again
    np.testing.assert_array_equal(np.asarray(again.q), np.asarray(res.q))


def test_one_program_a_size_gives_the_three_programs_answers(arm5, through_kernel, monkeypatch):
    """On a GPU a padded solve is one program a batch size (`api._whole`: padding,
    solve, slicing), whose padded solve is exported once (`api._padded_solve`) and called
    inside the program of every size that pads to it: forced here on the CPU, the
    answers are the three programs' bit for bit, and a second size lowers without a
    second export."""
    from jaxkin._ik import api

    target, res = through_kernel
    monkeypatch.setattr(api, "ONE_PROGRAM", True)
    calls, jitted = [], api._jitted

    def spy(f, options, out=None):  # the arguments of the program of a size, kept
        program = jitted(f, options, out)
        if f is not api._whole:
            return program
        return lambda *a, **k: calls.append((a, k)) or program(*a, **k)

    monkeypatch.setattr(api, "_jitted", spy)
    before = api._padded_solve.cache_info()
    with settings(kernel="fused", plan="accelerator", programs=2, turns=2):
        one = jk.ik(arm5, target, **THROUGH)
    exported = api._padded_solve.cache_info()
    assert len(calls) == 1 and exported.misses == before.misses + 1
    for a, b in zip(jax.tree_util.tree_leaves(one), jax.tree_util.tree_leaves(res), strict=True):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # the program of another size that pads to the same rows, traced (not compiled here)
    args, static = calls[0]
    args = (*args[:2], args[2][:129], *args[3:])
    shapes = jax.eval_shape(partial(api._whole, args[0], **dict(static, batch=(129,))), *args[1:])
    assert shapes[0].q.shape == (129, arm5.dof)
    assert api._padded_solve.cache_info().misses == exported.misses


def test_settle_polls_until_ready_or_out_of_time():
    """`_device.settle` polls until the arrays are ready (True), or gives up once its
    time is spent (False), having asked at least once."""

    class Later:  # an array that is ready after `polls` polls
        def __init__(self, polls):
            self.polls, self.asked = polls, 0

        def is_ready(self):
            self.asked += 1
            return self.asked > self.polls

    soon, never = Later(3), Later(10**9)
    assert _device.settle([soon], 60.0) and soon.asked >= 4
    assert not _device.settle([never], 0.0) and never.asked == 1
    assert _device.settle(()) and _device.settle([1.0])  # nothing to wait for


def within(chain, q):
    lo, hi = np.asarray(chain.limits).T
    return np.all((q >= lo) & (q <= hi), -1)


@pytest.mark.parametrize(
    "kind, dtype", [("pose", jnp.float32), ("position", jnp.float32), ("pose", jnp.float64)]
)
def test_lowers_to_triton_for_a_gpu(arm5, kind, dtype, cuda_lowering):
    """The kernel lowers for CUDA (Pallas' Triton lowering runs on any machine) to one
    launch of the same kernel at every batch size: the same Triton IR, grid and options
    (the key by which XLA keeps a compiled kernel), also where a batch takes several
    launches (3 launches of 4 programs of 32 targets, for one of the cases)."""

    def f(opts, chain, target, q0, words):
        tol = dtype(1e-3)
        return _ik_fused.solve(opts, chain, target, q0, words, tol, tol, jnp.int32(20))

    launches, exported = [], []
    cases = [(5, 2048, False), (300, 2048, False)]
    if kind == "pose" and dtype == jnp.float32:  # several launches: one case is enough
        cases += [(5, 4, False), (300, 4, False), (5, 2048, True)]  # and constants hoisted
    for size, programs, hoist in cases:
        chosen = Settings(
            plan="accelerator", kernel="fused", programs=programs, turns=1, hoist=hoist
        )
        opts = Options("lm", kind, 3, True, False, chosen)
        shape = (size, 4, 4) if kind == "pose" else (size, 3)
        exp = jax.export.export(
            jax.jit(partial(f, opts)),
            platforms=["cuda"],
            disabled_checks=[jax.export.DisabledSafetyCheck.custom_call("__gpu$xla.gpu.triton")],
        )(arm5, jnp.zeros(shape, dtype), jnp.zeros((size, arm5.dof), dtype),
          jnp.zeros(size, jnp.uint32))  # fmt: skip
        module = exp.mlir_module()
        exported.append(module)
        assert module.count("__gpu$xla.gpu.triton") == 1
        call = next(line for line in module.splitlines() if "@__gpu$xla.gpu.triton(" in line)
        fields = ("grid_x", "grid_y", "grid_z", "num_warps", "num_stages", "name")
        backend = {k: re.search(rf"\b{k} = ([^,]*)", call).group(1) for k in fields}
        launches.append((backend, re.search(r'\bir = "([^"]*)"', call).group(1)))
    assert launches[0] == launches[1] and launches[0][0]["grid_x"] == "2048 : i32"
    if len(launches) > 2:
        assert launches[2] == launches[3] and launches[2][0]["grid_x"] == "4 : i32"
        assert "stablehlo.while" in exported[3]  # 300 targets in 3 launches: a loop of them
        assert launches[4][1] != launches[0][1]  # constants loaded once: another kernel


def test_used_only_where_it_applies(arm5, monkeypatch):
    def available(chain=arm5, method="lm", fixed_step=False, kernel=None):
        return _ik_fused.available(method, fixed_step, chain, kernel)

    assert not available()  # on a CPU: the XLA solver
    assert available(kernel="fused")
    assert not available(jk.planar([1.0, 1.0]), kernel="fused")
    assert not available(method="gd", kernel="fused")
    assert not available(fixed_step=True, kernel="fused")
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert not available()  # a device without a CUDA capability
    for capability, used in [(7.5, False), (8.0, True), (9.0, True)]:
        monkeypatch.setattr(_device, "capability", lambda c=capability: c)
        assert available() == (used and jax.device_count() == 1)
    monkeypatch.setenv("JAXKIN_IK_KERNEL", "xla")
    assert config.current().kernel == "xla"
    assert not available(kernel=config.current().kernel)
    monkeypatch.setenv("JAXKIN_IK_KERNEL", "cuda")
    with pytest.raises(jk.JaxkinError, match="JAXKIN_IK_KERNEL"):
        jk.ik(arm5, np.zeros(3))


@pytest.mark.parametrize("one_program", [False, True], ids=["three programs", "one program"])
def test_a_kernel_that_cannot_be_built_falls_back_to_xla(arm5, monkeypatch, one_program):
    """Where the kernel that the defaults chose fails to build (here: the solve's program
    raises, as a jaxlib whose Triton refuses the IR would), `jk.ik` answers with XLA's
    program and warns, and the kernels stay off for the process; a kernel asked for by
    name raises. The same whether the padded solve is three programs or one (a GPU's)."""
    from jaxkin._ik import api

    jitted, calls = api._jitted, []

    def spy(f, options, out=None):  # the solve's programs (`_run`, `_whole`) can fail
        program = jitted(f, options, out)
        if f not in (api._run, api._whole):
            return program

        def run(opts, *args, **kwargs):
            calls.append((f.__name__, opts.settings.kernel))
            if opts.settings.kernel == "fused" or broken_xla:
                raise RuntimeError(f"Triton: cannot build the {opts.settings.kernel} program")
            return program(opts, *args, **kwargs)

        return run

    monkeypatch.setattr(api, "_jitted", spy)
    monkeypatch.setattr(api, "ONE_PROGRAM", one_program)
    tried = [("_whole" if one_program else "_run", "fused"), ("_run", "xla")]
    monkeypatch.setattr(_ik_fused, "available", lambda *a: True)  # as on a GPU
    monkeypatch.setattr(_device, "_failed", None)
    target = _near_zero_targets(arm5)[0]  # solved from the default q0
    with settings(plan="accelerator"):  # a GPU's plan: the batch padded to the launches
        broken_xla = False
        with pytest.raises(RuntimeError, match="cannot build the fused program"):
            with settings(kernel="fused"):
                jk.ik(arm5, target)
        assert _device._failed is None
        with pytest.warns(RuntimeWarning, match=r"could not be built \(RuntimeError: Triton: "):
            res = jk.ik(arm5, target)
        assert calls[-2:] == tried and bool(res.success)
        with settings(kernel="xla"):
            np.testing.assert_array_equal(res.q, jk.ik(arm5, target).q)  # XLA's own answer
        assert "Triton: cannot build" in _device._failed
        monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
        monkeypatch.setattr(_device, "capability", lambda: 9.0)
        assert not _device.fused_kernels()  # off for the process, fk's kernel too
        broken_xla = True  # both fail: the kernel's error, no warning
        monkeypatch.setattr(_device, "_failed", None)
        calls.clear()
        with pytest.raises(RuntimeError, match="cannot build the fused program"):
            jk.ik(arm5, target)
        assert calls == tried and _device._failed is None


def test_batch_sizes_of_a_launch_share_one_program(arm5, through_kernel, monkeypatch):
    """The GPU plan pads a batch to the kernel's launches: 129 targets run the program of
    the 130 above (no new trace, as on a GPU no new compile) and get the same answers."""
    target, res = through_kernel
    traced = []
    monkeypatch.setattr(
        _ik_fused, "solve", lambda *a, f=_ik_fused.solve, **k: traced.append(1) or f(*a, **k)
    )
    with settings(kernel="fused", plan="accelerator", programs=2, turns=2):
        fewer = jk.ik(arm5, target[:129], **THROUGH)
    assert traced == []
    for got, want in zip(jax.tree.leaves(fewer), jax.tree.leaves(res), strict=True):
        np.testing.assert_array_equal(got, np.asarray(want)[:129])


def test_vmap_and_grad_through_the_kernel(arm5, through_kernel):
    """Under jax.vmap the kernel gives the batch's answers; jax.grad differentiates the
    solution implicitly, as the XLA solver's (the kernel itself is never differentiated).

    The mapped answers and their gradient come from one program (`jax.value_and_grad` of
    the vmapped solve): one compile of the interpreted kernel for both."""
    t = _near_zero_targets(arm5)

    def solve(x):
        return jk.ik(arm5, x, **THROUGH)

    def mapped_and_grad():
        """(vmapped answers (6, n), d sum(q_i) / d t_i (6, 3)), each target on its own."""

        def loss(x):
            q = jax.vmap(solve)(x).q
            return q.sum(), q

        # one program of the test's own (HARNESS, as jk.ik's interpreted solves here)
        grad = jax.jit(jax.value_and_grad(loss, has_aux=True), compiler_options=HARNESS)
        (_, q), g = grad(t)
        return np.asarray(q), np.asarray(g)

    # the batch's answers: t solved among test_ik_through_the_kernel's targets (at 2..7), by
    # the program compiled for those (in 2 launches, the blocks in turns); each converges
    # from its first seed, the default q0 (under vmap each target is solved as the first
    # of a batch of one launch, with other random seeds)
    _, batch = through_kernel
    batch = jax.tree.map(lambda x: np.asarray(x)[2:8], batch)
    with settings(kernel="fused"):
        mapped, fused = mapped_and_grad()
        assert np.all(batch.success)
        np.testing.assert_array_equal(mapped, batch.q)
    with settings(kernel="xla"):
        xla = mapped_and_grad()[1]
    # row 0: the gradient at t[0] alone (under vmap each target is solved on its own); other
    # targets may converge to another solution with the XLA solver's seeds
    np.testing.assert_allclose(fused[0], xla[0], rtol=1e-9, atol=1e-12)


def test_kernel_options(arm5, monkeypatch):
    """float32, no limits, no restarts, in chunks: the answers reach their targets."""
    rng = np.random.default_rng(7)
    q_star = rng.uniform(*_box(arm5), (10, arm5.dof))
    target = np.asarray(jk.end_effector(arm5, q_star))[:, :3, 3].astype(np.float32)
    q0 = (q_star + rng.uniform(-0.2, 0.2, q_star.shape)).astype(np.float32)
    chain = jax.tree.map(lambda x: x.astype(np.float32), arm5)
    with settings(kernel="fused"):
        res = jk.ik(chain, target, q0, limits=False, chunk_size=4, max_iters=30)
    assert res.q.dtype == np.float32 and res.q.shape == (10, arm5.dof)
    assert np.all(np.asarray(res.success))
    tip = np.asarray(jk.end_effector(arm5, np.asarray(res.q, np.float64)))[:, :3, 3]
    np.testing.assert_array_less(np.linalg.norm(tip - target, axis=-1), 2e-4)


def test_a_launch_holds_at_most_its_targets():
    """A launch holds `Settings.launch` targets at every seed count, so a GPU batch is
    padded to at most that: with one lane a target (restarts=0, 128 targets a block),
    2048 programs of 8 blocks would hold 2M targets, 320 MB of tiles for any batch."""
    chosen = Settings()
    for n_seeds in (1, 2, 5, 17, 33, 100):
        per = chosen.block // _ik_fused.lanes_of(chosen, n_seeds)
        assert _ik_fused.launch_targets(chosen, n_seeds) == 1 << 16
        assert _ik_fused.launch_blocks(chosen, per) * per == 1 << 16
    gpu = dataclasses.replace(chosen, plan="accelerator", kernel="fused")
    assert plan.padded(gpu, 1000, 1) == 1 << 16  # restarts=0
    assert plan.padded(gpu, 70000, 33) == 1 << 17  # restarts=32: two launches
    # a grid too small for the cap: programs * turns blocks; a cap below one block: one
    assert _ik_fused.launch_targets(Settings(programs=2, turns=2), 4) == 4 * 32
    assert _ik_fused.launch_targets(Settings(launch=64), 1) == 128
    with pytest.raises(jk.JaxkinError, match="^launch: expected"):
        Settings(launch=0)


def test_lanes_per_target():
    """A power of 2 up to the seeds (Triton's block shapes), at most the setting."""
    got = [_ik_fused.lanes_of(Settings(), s) for s in (1, 2, 3, 8, 33, 100)]
    assert got == [1, 2, 4, 8, 8, 8]
    assert _ik_fused.lanes_of(Settings(lanes=32), 33) == 32
    for bad in (3, 0, True):
        with pytest.raises(jk.JaxkinError, match="lanes"):
            Settings(lanes=bad)
    bad_values = (("programs", 0), ("turns", True), ("turns", 1.5), ("kernel_file", 1))
    for name, bad in bad_values + (("hoist", "no"),):
        with pytest.raises(jk.JaxkinError, match=f"^{name}: expected"):
            Settings(**{name: bad})
