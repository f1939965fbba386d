"""The fused GPU kernel of fk, end effector and end-effector Jacobian (`jaxkin._fk_fused`),
on the CPU.

The kernel runs here through Pallas' interpreter and is checked against the chains' own
kernels (themselves checked against C MuJoCo and closed forms in test_spatial.py and
test_planar.py) and a NumPy closed form; its derivatives are the chains' own (a custom
JVP); and it is lowered to Triton for CUDA (`jax.export` needs no GPU), so a kernel that
the GPU backend cannot take fails here, not only on the device machine.
"""

from __future__ import annotations

import dataclasses
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from oracles import ARM5, PANDA, np_planar_fk

import jaxkin as jk
from jaxkin import _device, _fk_fused

WHAT = _fk_fused.WHAT
#: two programs, the second one part full (the masked loads and stores), and a leading axis
SHAPE = (2, 70)


@pytest.fixture(scope="module")
def chains():
    return {
        # an R, a P and an R joint, with offsets and a base pose
        "planar RPR": jk.planar(
            [1.0, 0.7, 0.4], "RPR", offsets=[0.1, 0.2, -0.3], base=(0.1, 0.2, 0.3)
        ),
        "Panda": jk.load(PANDA, ee="panda_link8"),  # the benchmarks' arm: its CUDA lowering
        # hinges and a slide through the joint loop; every frame's Jacobians unrolled, 180
        # entries stored as tiles of 64, 64, 32, 16 and 4
        "arm5 (RRPRR)": jk.load(ARM5, ee="tool"),
    }


def _q(chain, dtype=jnp.float64, shape=SHAPE, seed=0):
    lo, hi = np.asarray(chain.limits).T
    q = np.random.default_rng(seed).uniform(
        np.maximum(lo, -2), np.minimum(hi, 2), shape + (chain.dof,)
    )
    return jnp.asarray(q, dtype)


@jax.jit
def _both(chain, q):
    """Every output of the interpreted kernel and of the chain's kernels, in one program."""
    return {w: (_fk_fused.compute(chain, q, w, True), _fk_fused._own(chain, q, w)) for w in WHAT}


@pytest.mark.parametrize("name", ["planar RPR", "arm5 (RRPRR)"])
def test_kernel_gives_the_chains_own_answers(chains, name):
    chain = chains[name]
    q = _q(chain)
    for what, (got, want) in _both(chain, q).items():
        assert got.shape == want.shape == _fk_fused._shape(chain, q, what)
        assert got.dtype == want.dtype == jnp.float64
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=0, atol=4e-15)


def test_planar_tip_against_a_closed_form():
    chain = jk.planar([1.0, 0.8, 0.5, 0.3], "RPRR")
    q = _q(chain, shape=(130,), seed=3)
    got = np.asarray(jax.jit(_fk_fused.compute, static_argnums=(2, 3))(chain, q, "ee", True))
    want = np_planar_fk(np.asarray(chain.link_lengths), np.asarray(q), chain.joints)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)


def test_float32(chains):
    chain = jax.tree.map(lambda a: a.astype(jnp.float32), chains["planar RPR"])
    q = _q(chain, jnp.float32, shape=(5,))
    for what, (got, want) in _both(chain, q).items():
        assert got.dtype == jnp.float32, what
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=0, atol=2e-6)


def test_derivatives_and_vmap_are_the_chains_own(chains):
    """jax.grad / jacfwd see the chain's own derivative (in q and in the chain's geometry),
    and under vmap the kernel gives each row's answer."""
    chain = chains["planar RPR"]
    q = _q(chain, shape=(3,))

    def loss(f):
        return lambda ch, x: jnp.sum(jnp.sin(f(ch, x)))

    kern = lambda ch, x: _fk_fused.compute(ch, x, "frames", True)  # noqa: E731
    own = lambda ch, x: ch._frames(x)  # noqa: E731
    g_kern, g_own = (jax.jit(jax.grad(loss(f), argnums=(0, 1)))(chain, q) for f in (kern, own))
    for a, b in zip(jax.tree.leaves(g_kern), jax.tree.leaves(g_own), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-14)
    jac = jax.jit(jax.jacfwd(lambda x: _fk_fused.compute(chain, x, "jacobian", True)))(q[0])
    np.testing.assert_allclose(
        np.asarray(jac), np.asarray(jax.jacfwd(lambda x: chain._jacobians(x)[-1])(q[0])),
        rtol=1e-12, atol=1e-14,
    )  # fmt: skip
    mapped = jax.jit(jax.vmap(lambda x: _fk_fused.compute(chain, x, "ee", True)))(q)
    np.testing.assert_allclose(np.asarray(mapped), np.asarray(chain._end_effector(q)), atol=4e-15)


def test_tiles_cover_the_row():
    for width in (3, 12, 16, 33, 96, 112, 128, 336):
        parts = _fk_fused.chunks(width)
        assert sum(parts) == width
        assert all(p & (p - 1) == 0 and p <= _fk_fused.TILE for p in parts)
        assert parts == sorted(parts, reverse=True)
    # the tile puts entry j in column j (Triton's joins, two at a time)
    cols = np.asarray(_fk_fused.tile([jnp.full((3,), float(j)) for j in range(16)]))
    np.testing.assert_array_equal(cols, np.tile(np.arange(16.0), (3, 1)))


def _triton_grid(f, *args):
    """The grid of the one Triton kernel that `f` lowers to for CUDA."""
    exp = jax.export.export(
        jax.jit(f),
        platforms=["cuda"],
        disabled_checks=[jax.export.DisabledSafetyCheck.custom_call("__gpu$xla.gpu.triton")],
    )(*args)
    module = exp.mlir_module()
    assert module.count("__gpu$xla.gpu.triton") == 1
    call = next(line for line in module.splitlines() if "@__gpu$xla.gpu.triton(" in line)
    return int(re.search(r"\bgrid_x = (\d+) : i32", call).group(1))


@pytest.mark.parametrize("name", ["planar RPR", "Panda"])
def test_lowers_to_triton_for_a_gpu(chains, name, cuda_lowering):
    """Each output lowers for CUDA to one Triton kernel, on a grid of one program per 128
    items; under jax.vmap too (the mapped axis joins the launch's batch)."""
    chain = chains[name]
    for what, size in [(w, 300) for w in WHAT] + [("frames", 5)]:
        q = jnp.zeros((size, chain.dof), jnp.float32)
        grid = _triton_grid(lambda ch, x, w=what: _fk_fused.compute(ch, x, w), chain, q)
        assert grid == -(-size // 128), what
    mapped = jax.vmap(lambda x: _fk_fused.compute(chain, x, "frames"))
    assert _triton_grid(mapped, jnp.zeros((300, chain.dof), jnp.float32)) == 3


def test_used_only_where_it_applies(chains, monkeypatch):
    panda, planar = chains["Panda"], chains["planar RPR"]
    q = jnp.zeros((1, panda.dof), jnp.float32)
    assert not _fk_fused.applies(panda, q)  # on a CPU: XLA's program
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    monkeypatch.setattr(_device, "capability", lambda: 8.0)
    monkeypatch.setattr(_device, "triton", lambda: True)
    assert _fk_fused.applies(panda, q) == (jax.device_count() == 1)
    if jax.device_count() == 1:
        stacked = dataclasses.replace(planar, link_lengths=jnp.ones((2, 3)))  # a batch of chains
        assert not _fk_fused.applies(stacked, jnp.zeros((2, 3)))
        assert _fk_fused.applies(planar, jnp.zeros((1, 3)))
        monkeypatch.setattr(_device, "capability", lambda: 7.5)
        assert not _fk_fused.applies(panda, q)
    monkeypatch.setenv(_fk_fused.ENV, "xla")
    monkeypatch.setattr(_device, "capability", lambda: 8.0)
    assert not _fk_fused.applies(panda, q)
    monkeypatch.setenv(_fk_fused.ENV, "cuda")
    with pytest.raises(jk.JaxkinError, match=_fk_fused.ENV):
        _fk_fused.applies(panda, q)


def test_a_kernel_that_cannot_be_built_falls_back_to_xla(chains, monkeypatch):
    """On a GPU (as the device query says here), a kernel that cannot be built (its launch
    raises, as a jaxlib whose Triton refuses the IR would) gives way to XLA's program,
    with one warning, and the kernels stay off for the process."""
    if jax.device_count() != 1:
        pytest.skip("the kernels serve one device")
    chain = chains["planar RPR"]
    q = _q(chain, jnp.float32, shape=(5, 2))  # a shape of its own: traced afresh
    want = [np.asarray(f(chain, q)) for f in (jk.fk, jk.jacobian)]
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    monkeypatch.setattr(_device, "capability", lambda: 9.0)
    monkeypatch.setattr(_device, "_failed", None)
    monkeypatch.delenv(_fk_fused.ENV, raising=False)
    calls = []

    def launch(*args):
        calls.append(args[2])
        raise RuntimeError("Triton: cannot build the kernel")

    monkeypatch.setattr(_fk_fused, "_launch", launch)
    assert _fk_fused.applies(chain, q)
    with pytest.warns(RuntimeWarning, match=r"could not be built \(RuntimeError: Triton: "):
        got = jk.fk(chain, q)
    assert calls == ["frames"] and "cannot build" in _device._failed
    np.testing.assert_array_equal(np.asarray(got), want[0])
    assert not _fk_fused.applies(chain, q)
    np.testing.assert_array_equal(np.asarray(jk.jacobian(chain, q)), want[1])  # no kernel
    assert calls == ["frames"]


def test_public_functions_take_the_kernel_where_it_applies(chains, monkeypatch):
    """`jk.fk`, `jk.end_effector`, `jk.jacobian` and `jk.jacobians` route through the
    kernel (forced here, through the interpreter) and keep their answers."""
    chain = chains["planar RPR"]
    q = _q(chain, jnp.float32, shape=(3, 2))  # a shape of its own: traced afresh

    def public():
        return [f(chain, q) for f in (jk.fk, jk.end_effector, jk.jacobian, jk.jacobians)]

    want = public()
    monkeypatch.setenv(_fk_fused.ENV, "fused")
    calls = []
    monkeypatch.setattr(
        _fk_fused, "_launch", lambda *a, f=_fk_fused._launch: calls.append(a[2]) or f(*a)
    )
    jax.clear_caches()
    got = public()
    assert calls == list(WHAT)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=2e-6)
