"""No retracing, no recompiling, no leaks, and deterministic IK.

Traces are counted twice over: a Python counter incremented inside the function handed
to `jax.jit` (it runs once per trace), and JAX's own compile events (`jax.monitoring`:
every jaxpr trace and every backend compile of any jitted function, the ones inside
jaxkin and the per-primitive ones of eager calls included). New values of the same
shapes, new geometry for a chain of the same structure, new tolerances, iteration
budgets and keys must cause neither.
"""

import dataclasses
import gc
import resource
import tracemalloc

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from instruments import compile_events
from oracles import ARM5

import jaxkin as jk


def _planar(lengths=(1.0, 0.5, 0.25), offsets=(0.1, -0.2, 0.3), base=(0.0, 0.0, 0.0)):
    # "RPR" with unlimited joints: the structure test_hostile solves too (shared compiles)
    return jk.planar(list(lengths), "RPR", offsets=list(offsets), base=list(base))


@pytest.fixture(scope="module")
def arm5():
    return jk.load(ARM5, ee="tool")


def test_counting_works():
    # the instruments see a trace and a compile when there is one
    traces = []

    @jax.jit
    def f(x):
        traces.append(1)
        return x * 2.0

    with compile_events() as seen:
        f(jnp.zeros(7))
    assert traces == [1] and ("backend_compile_duration", "jit(f)") in seen
    with compile_events() as seen:
        f(jnp.ones(7))
    assert traces == [1] and seen == []


def test_kinematics_do_not_retrace(arm5):
    traces = []

    @jax.jit
    def kin(chain, q, wrench):
        traces.append(chain.joints)
        return (
            jk.fk(chain, q),
            jk.jacobians(chain, q),
            jk.jacobian(chain, q, method="fd"),
            jk.joint_torques(chain, q, wrench),
        )

    rng = np.random.default_rng(0)
    planar = [_planar(), _planar(rng.uniform(0, 2, 3), rng.normal(size=3), rng.normal(size=3))]
    # a spatial chain with new geometry (not from a file) and the same file loaded again
    moved = dataclasses.replace(arm5, A_pos=arm5.A_pos * 1.5, axes=arm5.axes[::-1])
    spatial = [arm5, moved, jk.load(ARM5, ee="tool")]
    for chains, w in ((planar, np.ones(3)), (spatial, np.ones(6))):
        n = chains[0].dof
        jax.block_until_ready(kin(chains[0], np.zeros((4, n)), w))  # warm-up
        count = len(traces)
        with compile_events() as seen:
            for chain in chains:
                for _ in range(3):
                    q = rng.normal(size=(4, n))
                    jax.block_until_ready(kin(chain, q, rng.normal(size=w.shape)))
        assert len(traces) == count, "retraced"
        assert seen == [], seen


def test_eager_calls_do_not_recompile(arm5):
    rng = np.random.default_rng(1)
    for chain in (_planar(), arm5):
        n = chain.dof
        jk.fk(chain, np.zeros((2, n)))  # warm-up: eager ops compile once per shape
        jk.jacobians(chain, np.zeros((2, n)))
        with compile_events() as seen:
            for _ in range(3):
                jax.block_until_ready(jk.fk(chain, rng.normal(size=(2, n))))
                jax.block_until_ready(jk.jacobians(chain, rng.normal(size=(2, n))))
        assert seen == [], seen


IK_OPTS = dict(restarts=2)  # restarts, so that `key` matters


def _ik_problem(seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, (2, 2)), rng.normal(size=(2, 3))


def test_ik_does_not_recompile():
    target, q0 = _ik_problem(0)
    jk.ik(_planar(), target, q0, **IK_OPTS)  # warm-up
    keys = [jax.random.key(seed) for seed in range(4)]  # made outside: jax's own compiles
    with compile_events() as seen:
        for seed in range(1, 4):
            target, q0 = _ik_problem(seed)
            chain = _planar(np.full(3, 0.5 + seed), np.full(3, 0.1 * seed))
            res = jk.ik(
                chain,
                target,
                q0,
                key=keys[seed],
                tol=10.0**-seed,
                max_iters=20 * seed,
                **IK_OPTS,
            )
            jax.block_until_ready(res)
    assert seen == [], seen


def test_batch_sizes_of_a_bucket_share_the_solver():
    """A top-level call on the CPU pads its batch to a power of two (`plan.padded`): 5, 7
    and 8 targets run the solver compiled for 8 (only the padding and the slicing compile
    anew), with the answers of the 5 solved at their own size inside a caller's jit."""
    rng = np.random.default_rng(9)
    targets, q0 = rng.uniform(-1, 1, (8, 2)), rng.normal(size=(8, 3))
    exact = jax.jit(lambda t, q: jk.ik(_planar(), t, q, **IK_OPTS))  # no padding in a trace
    jk.ik(_planar(), targets[:6], q0[:6], **IK_OPTS)  # the bucket's solver, compiled
    for size in (5, 7, 8):
        with compile_events() as seen:
            res = jax.block_until_ready(jk.ik(_planar(), targets[:size], q0[:size], **IK_OPTS))
        assert not [name for _, name in seen if "_run" in str(name)], seen
        if size == 5:
            want = exact(targets[:size], q0[:size])
            for name in ("q", "iterations", "status", "pos_error", "success"):
                np.testing.assert_array_equal(getattr(res, name), getattr(want, name), name)


def test_top_level_ik_runs_no_eager_op(arm5, monkeypatch):
    """A warm top-level `jk.ik` on JAX arrays dispatches only its compiled programs: no
    operation runs op by op (each costs a dispatch, and on a GPU a copy; four scalar
    conversions were ~0.3 ms of a 2.9 ms solve of 8 targets on a 2-core AMD EPYC)."""
    rng = np.random.default_rng(4)
    q = jnp.asarray(rng.uniform(-1, 1, (4, arm5.dof)), jnp.float32)
    target, q0 = jk.end_effector(arm5, q), q[::-1]
    jax.block_until_ready(jk.ik(arm5, target, q0, restarts=2))  # warm-up
    ops = []
    eager = jax._src.core.EvalTrace.process_primitive  # every op run op by op
    spy = lambda self, op, *a, **k: ops.append(str(op)) or eager(self, op, *a, **k)  # noqa: E731
    monkeypatch.setattr(jax._src.core.EvalTrace, "process_primitive", spy)
    res = jax.block_until_ready(jk.ik(arm5, target, q0, restarts=2))
    monkeypatch.undo()
    assert ops == []
    assert np.all(np.asarray(res.pos_error)[np.asarray(res.success)] <= 1e-4)


def test_ik_legacy_key_shares_the_compile():
    target, q0 = _ik_problem(0)
    jk.ik(_planar(), target, q0, key=jax.random.key(3), **IK_OPTS)
    with compile_events() as seen:
        jax.block_until_ready(jk.ik(_planar(), target, q0, key=jax.random.PRNGKey(3), **IK_OPTS))
    assert [e for e in seen if e[1] in ("_run", "jit(_run)")] == [], seen


def test_same_key_same_answers():
    target, q0 = _ik_problem(5)  # the shapes of test_ik_does_not_recompile: one compile
    runs = [jk.ik(_planar(), target, q0, key=jax.random.key(7), **IK_OPTS) for _ in range(4)]
    first = jax.tree.leaves(runs[0])
    for run in runs[1:]:
        for a, b in zip(first, jax.tree.leaves(run), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # the answers do depend on the key: with one iteration per seed, the best of the
    # random seeds is the answer
    a = jk.ik(_planar(), target, q0, key=jax.random.key(1), max_iters=1, **IK_OPTS)
    b = jk.ik(_planar(), target, q0, key=jax.random.key(2), max_iters=1, **IK_OPTS)
    assert not np.array_equal(np.asarray(a.q), np.asarray(b.q))


def _rss_mb():
    # current resident set size (Linux): /proc/self/statm, in pages
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * resource.getpagesize() / 2**20


def _grows(call, repeats, warmup=50):
    """(Python heap growth in MB, RSS growth in MB, live arrays growth) over `repeats`."""
    for i in range(warmup):
        call(i)
    gc.collect()
    live0, rss0 = len(jax.live_arrays()), _rss_mb()
    tracemalloc.start()
    heap0 = tracemalloc.get_traced_memory()[0]
    for i in range(repeats):
        call(i)
    gc.collect()
    heap1 = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    return (heap1 - heap0) / 2**20, _rss_mb() - rss0, len(jax.live_arrays()) - live0


def test_repeated_calls_do_not_grow_memory(arm5):
    kin = jax.jit(lambda c, q: (jk.fk(c, q), jk.jacobians(c, q)))
    q = np.zeros((16, arm5.dof))

    def fk_call(i):
        jax.block_until_ready(kin(arm5, q + i * 1e-3))

    heap, rss, live = _grows(fk_call, 1000)
    assert live <= 0, live
    assert heap < 0.5, heap
    assert rss < 20.0, rss
    target, q0 = _ik_problem(0)
    chain = _planar()

    def ik_call(i):
        jax.block_until_ready(jk.ik(chain, target + i * 1e-4, q0, **IK_OPTS))

    heap, rss, live = _grows(ik_call, 100, warmup=10)
    assert live <= 0, live
    assert heap < 0.5, heap
    assert rss < 20.0, rss
