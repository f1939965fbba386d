"""Forward kinematics and Jacobians as one fused GPU kernel (Pallas, Triton): `jk.fk`,
`jk.end_effector`, `jk.jacobian` and `jk.jacobians` (analytic) of a serial chain on an
NVIDIA GPU.

XLA's program for the chains' own kernels (`jaxkin._model.planar`, `jaxkin._model.spatial`)
computes with the batch axis last and transposes at both ends, in several kernels that each
read and write their intermediates: on an H100 at batch 1e7 it moved about a tenth of the
card's memory bandwidth (bench/README.md, "On a GPU"). Here one kernel reads each item's
joint values once and writes its result once, in the result's own batch-first layout: a
program holds `BLOCK` items, one GPU thread each, computes every frame in registers
(`jaxkin._model.unrolled`), and stores an item's entries side by side as tiles of rows
(power-of-two widths; Triton's layout conversion makes the stores coalesced).

The kernel is never differentiated: a custom JVP gives the tangent of the chain's own
kernel, so `jax.grad`, `jax.jacfwd` and friends see XLA's derivative (in the chain's
geometry too). Under `jax.vmap` a mapped q joins the batch of one launch.
"""

from __future__ import annotations

import functools
import math
import os
from functools import partial

import jax
import jax.numpy as jnp

from . import _device
from ._errors import JaxkinError
from ._model import unrolled
from ._model.planar import PlanarChain
from ._model.spatial import SpatialChain

#: items per kernel program (one thread each) and the program's warps
BLOCK, WARPS = 128, 4
#: a spatial chain's frames by a loop over the joints (`_joint_loop`), not unrolled
LOOP = True
#: the widest tile stored at once (entries per item): a (BLOCK, 64) float32 tile passes
#: through 32 KiB of shared memory on its way to coalesced stores
TILE = 64


#: the environment variable that picks the kernel: "fused" wherever the chain fits (through
#: Pallas' interpreter off a GPU, slowly: for debugging), "xla" never, unset by `applies`
ENV = "JAXKIN_FK_KERNEL"


def applies(chain, q) -> bool:
    """Whether the kernel serves `jk.fk`, `jk.end_effector` and `jk.jacobian` (the end
    effector's, analytic) of `chain` at `q`: an unbatched planar or spatial chain, float32
    or float64, on one NVIDIA GPU that Pallas' Triton backend supports
    (`jaxkin._device`), unless `ENV` says otherwise. Asked by each public call, before
    its program (`jaxkin._kinematics._route`)."""
    choice = _choice()
    if choice == "xla" or (choice != "fused" and not _device.fused_kernels()):
        return False  # the device first: the cheapest test, and the CPU's answer
    return _device.kernels_chosen(
        _chain_fits(chain) and _dtype(chain, q) in (jnp.float32, jnp.float64)
    )


def by_default() -> bool:
    """Whether the kernel is left to `applies` (`ENV` unset), not asked for by name."""
    return _choice() == ""


def _choice() -> str:
    choice = os.environ.get(ENV, "")
    if choice not in ("", "fused", "xla"):
        raise JaxkinError(f"{ENV}: expected 'fused' or 'xla' (or unset), got {choice!r}")
    return choice


def run(chain, q, what):
    """`compute` where `applies` said so: on a GPU the kernel, elsewhere its interpreter."""
    return compute(chain, q, what, jax.default_backend() != "gpu")


def _chain_fits(chain) -> bool:
    if isinstance(chain, PlanarChain):
        return all(getattr(chain, k).ndim == 1 for k in ("link_lengths", "offsets", "base"))
    return isinstance(chain, SpatialChain)


def _dtype(chain, q):
    return jnp.result_type(q, chain.link_lengths if isinstance(chain, PlanarChain) else chain.A_pos)


#: what the kernel computes: every frame (`jk.fk`), the end effector's pose
#: (`jk.end_effector`), the end effector's geometric Jacobian (`jk.jacobian`), or every
#: frame's (`jk.jacobians`, analytic)
WHAT = ("frames", "ee", "jacobian", "jacobians")


@partial(jax.custom_jvp, nondiff_argnums=(2, 3))
def compute(chain, q, what="frames", interpret=False):
    """`what` of `chain` at `q` (`WHAT`), computed by the kernel, in the shape and dtype of
    the chain's own kernel (`interpret`: by Pallas' interpreter, on any machine)."""
    return _kernel(what, interpret)(chain, q)


@functools.cache
def _kernel(what, interpret):
    """The launch of `what`, with its own rule under `jax.vmap`: a mapped q's axis joins
    the batch of one launch (Pallas' own rule would add a grid axis, one program per
    mapped row: at `jax.vmap(jk.fk)` over 1e6 configurations, 1e6 programs of one item
    each), and mapped chains take their own kernels."""

    @jax.custom_batching.custom_vmap
    def kernel(chain, q):
        return _launch(chain, q, what, interpret)

    @kernel.def_vmap
    def _mapped(axis_size, in_batched, chain, q):
        chain_mapped, q_mapped = in_batched
        if not any(jax.tree.leaves(chain_mapped)):
            return kernel(chain, q), True  # q mapped on axis 0: one more leading axis
        axes = jax.tree.map(lambda b: 0 if b else None, chain_mapped)
        own = jax.vmap(partial(_own, what=what), in_axes=(axes, 0 if q_mapped else None))
        return own(chain, q), True

    return kernel


def _own(chain, q, what):
    """The chain's own (XLA) kernel for `what`."""
    if what == "frames":
        return chain._frames(q)
    if what == "ee":
        return chain._end_effector(q)
    if what == "jacobians":
        return chain._jacobians(q)
    return chain._ee_pose_jacobian(q)[1]


@compute.defjvp
def _compute_jvp(what, interpret, primals, tangents):
    _, tangent = jax.jvp(lambda chain, q: _own(chain, q, what), primals, tangents)
    return _kernel(what, interpret)(*primals), tangent


def chunks(width: int) -> list[int]:
    """`width` as a sum of powers of two of at most `TILE`, largest first: the widths
    of the tiles an item's entries are stored in."""
    out = [TILE] * (width // TILE)
    rest = width % TILE
    return out + [1 << b for b in reversed(range(rest.bit_length())) if rest >> b & 1]


def tile(entries):
    """2^k entries (each (m,)) -> the (m, 2^k) tile with entry j in column j.

    Triton joins two tensors into a new last axis of 2 (`jnp.stack`, two at a time), so
    the tile is a tree of joins: entry j and j + 2^(k-1) first, then by the lower bits,
    which leaves the axes in the order of j's bits, highest first."""
    parts = list(entries)
    while len(parts) > 1:
        half = len(parts) // 2
        parts = [jnp.stack([parts[i], parts[i + half]], -1) for i in range(half)]
    return parts[0].reshape(parts[0].shape[0], -1)


def entries(chain, c, q, what):
    """An item's output entries in the result's row-major order."""
    joints = chain.joints
    if isinstance(chain, PlanarChain):
        xs, ys, ths = unrolled.planar_frames(c, joints, q)
        if what == "jacobian":
            return sum(unrolled.planar_jacobian(joints, xs, ys, ths), [])
        if what == "jacobians":
            jacs = [unrolled.planar_jacobian(joints, xs, ys, ths, i) for i in range(len(xs))]
            return sum(sum(jacs, []), [])
        poses = list(zip(xs, ys, ths, strict=True))
        return list(poses[-1]) if what == "ee" else sum(map(list, poses), [])
    joint_frames, ee, axes = unrolled.spatial_frames(c, joints, q, axes=what.startswith("jac"))
    if what == "jacobian":
        return sum(unrolled.spatial_jacobian(joints, joint_frames, axes, ee[1]), [])
    if what == "jacobians":  # frame i moves with the joints up to i; the end effector, all
        points = [p for _, p in joint_frames] + [ee[1]]
        jacs = [
            unrolled.spatial_jacobian(joints, joint_frames, axes, p, i)
            for i, p in enumerate(points)
        ]
        return sum(sum(jacs, []), [])
    out = []
    for rot, pos in [ee] if what == "ee" else joint_frames + [ee]:
        for i in range(3):
            out += rot[i] + [pos[i]]
        out += [0.0, 0.0, 0.0, 1.0]
    return out


def _store(o_ref, rows, valid, col, out):
    """Store an item's entries `out` (each (BLOCK,)) from column `col` (an int, or an
    int32 scalar whose divisibility Triton reads), as tiles of `chunks`."""
    from jax.experimental import pallas as pl
    from jax.experimental.pallas import triton as plgpu

    done = 0
    for k in chunks(len(out)):
        at = jnp.int32(col) + done if isinstance(col, int) else col + done
        if k == 1:
            plgpu.store(o_ref.at[rows, at], out[done], mask=valid)
        else:
            mask = jnp.broadcast_to(valid[:, None], (BLOCK, k))
            plgpu.store(o_ref.at[rows, pl.ds(at, k)], tile(out[done : done + k]), mask=mask)
        done += k


def _joint_loop(chain, dt, c_ref, q_ref, o_ref, rows, valid, every_frame):
    """A spatial chain's frames as a loop over its joints (`jaxkin._model.spatial`'s
    recursion): each step loads one joint's constants and joint value and, with
    `every_frame`, stores that joint's frame, so the registers hold one joint's constants
    at a time (unrolled, ptxas loads all of a Panda's ~250 up front: 254 registers, two
    programs per SM). The rotation is ``c1 + c0 cos t + c2 sin t`` and the shift
    ``A_pos + w t`` for hinges and slides alike (c0 = c2 = 0 for a slide, w = 0 for a
    hinge), as in the chain's own kernel."""
    from jax.experimental.pallas import triton as plgpu

    def entries_of(x):  # [R | p] rows, then (0, 0, 0, 1)
        (rot, pos), zero = x, jnp.zeros((BLOCK,), dt)
        out = sum((rot[i] + [pos[i]] for i in range(3)), [])
        return [jnp.broadcast_to(e, (BLOCK,)) for e in out] + [zero, zero, zero, zero + 1.0]

    def step(k, flat):
        x = ([list(flat[0:3]), list(flat[3:6]), list(flat[6:9])], list(flat[9:12]))
        base = k * unrolled.PER_JOINT

        def c(i):
            return c_ref[base + i]

        theta = plgpu.load(q_ref.at[rows, k], mask=valid, other=0.0) - c(unrolled.REF)
        sin, cos = jnp.sin(theta), jnp.cos(theta)
        tab = unrolled.TABLE
        rot = [[c(tab + 3 * i + j) + c(tab + 9 + 3 * i + j) * cos + c(tab + 18 + 3 * i + j) * sin
                for j in range(3)] for i in range(3)]  # fmt: skip
        shift = [c(unrolled.POS + i) + c(unrolled.W + i) * theta for i in range(3)]
        x = unrolled.compose(x, (rot, shift))
        if every_frame:
            _store(o_ref, rows, valid, 16 * k, entries_of(x))
        return tuple(x[0][0] + x[0][1] + x[0][2] + x[1])

    one, zero = jnp.ones((BLOCK,), dt), jnp.zeros((BLOCK,), dt)
    eye = (one, zero, zero, zero, one, zero, zero, zero, one, zero, zero, zero)
    flat = jax.lax.fori_loop(jnp.int32(0), jnp.int32(chain.dof), step, eye)  # int32 under x64
    x = ([list(flat[0:3]), list(flat[3:6]), list(flat[6:9])], list(flat[9:12]))
    end0 = chain.dof * unrolled.PER_JOINT
    end = ([[c_ref[end0 + 3 * i + j] for j in range(3)] for i in range(3)],
           [c_ref[end0 + 9 + i] for i in range(3)])  # fmt: skip
    ee = entries_of(unrolled.compose(x, end))
    _store(o_ref, rows, valid, 16 * chain.dof if every_frame else 0, ee)


def _shape(chain, q, what):
    """The result's shape: (..., F, *pose), (..., *pose) or (..., task, n)."""
    if what == "jacobian":
        return q.shape[:-1] + (chain.task_dim, chain.dof)
    if what == "jacobians":
        return q.shape[:-1] + (chain.frame_count, chain.task_dim, chain.dof)
    return q.shape[:-1] + (() if what == "ee" else (chain.frame_count,)) + chain.pose_shape


def _launch(chain, q, what, interpret):
    from jax.experimental import pallas as pl  # only where the kernel runs
    from jax.experimental.pallas import triton as plgpu

    dt = _dtype(chain, q)
    planar = isinstance(chain, PlanarChain)
    shape = _shape(chain, q, what)
    width = math.prod(shape[q.ndim - 1 :])
    consts = (unrolled.planar_constants if planar else unrolled.spatial_constants)(chain, dt)
    flat = q.astype(dt).reshape(-1, chain.dof)
    size = flat.shape[0]
    if size == 0:
        return jnp.zeros(shape, dt)

    def kernel(c_ref, q_ref, o_ref):
        start = pl.program_id(0) * BLOCK
        valid = start + jnp.arange(BLOCK, dtype=jnp.int32) < size
        rows = pl.ds(start, BLOCK)
        if not planar and what in ("frames", "ee") and LOOP:
            return _joint_loop(chain, dt, c_ref, q_ref, o_ref, rows, valid, what == "frames")
        values = [c_ref[i] for i in range(consts.shape[0])]
        qs = [
            plgpu.load(q_ref.at[rows, jnp.int32(j)], mask=valid, other=0.0)
            for j in range(chain.dof)
        ]
        out = entries(chain, values.__getitem__, qs, what)
        _store(o_ref, rows, valid, 0, [jnp.broadcast_to(jnp.asarray(e, dt), (BLOCK,)) for e in out])

    params = {}
    if not interpret:
        params["compiler_params"] = plgpu.CompilerParams(num_warps=WARPS, num_stages=1)
    out = pl.pallas_call(
        kernel,
        grid=(-(-size // BLOCK),),
        out_shape=jax.ShapeDtypeStruct((size, width), dt),
        interpret=interpret,
        **params,
    )(consts, flat)
    return out.reshape(shape)
