"""Forward kinematics: jaxkin against NumPy and C MuJoCo, throughput, and the kernel choice.

Run from the repository root (see bench/README.md for the figures):

    python bench/bench_fk.py                      # planar, spatial, first-call, throughput
    python bench/bench_fk.py --only planar,spatial
    python bench/bench_fk.py --sizes 1,1e3,1e5,1e6  # batch sizes of the throughput table
    python bench/bench_fk.py --kernels            # the planar kernel candidates

Sections (every comparison runs in this one process, the calls taken in turn):

- planar: a 10R arm, all frames, batch 1e5, float32: jitted `jk.fk` vs a NumPy closed form.
- spatial: the Franka Panda (example-robot-data URDF), `jk.end_effector` at batch 1e4 vs a
  Python loop over C MuJoCo's `mj_kinematics` on the model jaxkin compiles.
- first-call: trace + compile + run of a fresh jitted `fk` plus `jacobian` for the Panda, in
  fresh processes (so no jax cache helps).
- throughput: configurations per second for planar 3R, 10R and the Panda, fk of all frames
  and the analytic end-effector Jacobian, at each `--sizes` batch.
- kernels: the candidate formulations of the planar kernel, timed side by side and checked
  against the previous kernel in float64 (the spatial candidates: bench/bench_kernels.py).
"""

from __future__ import annotations

import functools
import json
import math
import os
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import (  # noqa: E402
    add_unroll_option,
    apply_unroll_option,
    arg_parser,
    compile_jit,
    environment,
    fmt_rate,
    fmt_seconds,
    panda_urdf,
    print_environment,
    print_table,
    time_interleaved,
    time_jit,
)

import jaxkin as jk  # noqa: E402
from jaxkin import _fk_fused  # noqa: E402
from jaxkin._math.trig import sincos as _sincos  # noqa: E402

SECTIONS = ("planar", "spatial", "first-call", "throughput", "kernels")
DEFAULT = ("planar", "spatial", "first-call", "throughput")


def random_q(chain, batch: int, dtype=np.float32, seed: int = 0) -> np.ndarray:
    """(batch, n) joint values inside the limits (within +-pi where unlimited)."""
    lim = np.clip(np.asarray(chain.limits, np.float64), -np.pi, np.pi)
    u = np.random.default_rng(seed).uniform(size=(batch, chain.dof))
    return (lim[:, 0] + u * (lim[:, 1] - lim[:, 0])).astype(dtype)


# -- references -------------------------------------------------------------------------------


def numpy_planar_frames(q, lengths, offsets, base):
    """(B, n+1, 3) frames of an all-R planar arm: cumulative sums of cos and sin of the
    cumulative angles, written as one would in NumPy."""
    n = q.shape[-1]
    th = base[2] + np.cumsum(q + offsets, axis=-1)
    out = np.empty(q.shape[:-1] + (n + 1, 3), q.dtype)
    out[..., 0, 0], out[..., 0, 1] = base[0], base[1]
    out[..., 1:, 0] = base[0] + np.cumsum(lengths * np.cos(th), axis=-1)
    out[..., 1:, 1] = base[1] + np.cumsum(lengths * np.sin(th), axis=-1)
    out[..., :n, 2] = th
    out[..., n, 2] = th[..., -1]
    return out


def fk_error(arm, q) -> float:
    """Largest frame-position error of float32 `jk.fk` on this device against float64
    NumPy (closed form for planar arms, the URDF chain of bench/peers for the Panda)."""
    got = np.asarray(jax.jit(jk.fk)(arm, q), np.float64)
    q64 = np.asarray(q, np.float64)
    if isinstance(arm, jk.PlanarChain):
        ref = numpy_planar_frames(q64, *(np.asarray(x, np.float64) for x in (
            arm.link_lengths, arm.offsets, arm.base)))  # fmt: skip
        return float(np.abs(got[..., :2] - ref[..., :2]).max())
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "peers"))
    from run_peers import UrdfChain

    ref = UrdfChain(panda_urdf(), "panda_link8").fk(q64)
    return float(np.abs(got[..., -1, :3, 3] - ref[..., :3, 3]).max())


class MujocoLoop:
    """A Python loop over C MuJoCo's `mj_kinematics`, reading one body's pose."""

    def __init__(self, chain, path: str, body: str):
        import mujoco

        from jaxkin._model.load import compile_model

        self.mujoco = mujoco
        self.model = compile_model(path)
        self.data = mujoco.MjData(self.model)
        self.body = self.model.body(body).id
        # the model may have more joints than the chain (the Panda's fingers)
        self.adr = np.array([self.model.joint(j).qposadr[0] for j in chain.joint_names])

    def __call__(self, qs: np.ndarray) -> np.ndarray:
        m, d, body, adr = self.model, self.data, self.body, self.adr
        out = np.zeros((len(qs), 4, 4))
        out[:, 3, 3] = 1.0
        for i, q in enumerate(qs):
            d.qpos[adr] = q
            self.mujoco.mj_kinematics(m, d)
            out[i, :3, :3] = d.xmat[body].reshape(3, 3)
            out[i, :3, 3] = d.xpos[body]
        return out


def ratio_row(name, t, base_t, compile_s=None):
    return [
        name,
        fmt_seconds(compile_s),
        fmt_seconds(t.best_s),
        fmt_seconds(t.median_s),
        fmt_seconds(t.cpu_s),
        f"{base_t.best_s / t.best_s:.2f}x",
    ]


RATIO_HEADERS = ["", "compile", "best", "median", "cpu (best)", "speed-up (best)"]


# -- sections -------------------------------------------------------------------------------


def section_planar(args):
    n, batch = 10, 100_000
    arm = jk.planar(np.ones(n, np.float32))
    qn = random_q(arm, batch)
    q = jnp.asarray(qn)
    fk, compile_s = compile_jit(jk.fk, arm, q)
    lengths, offsets, base = (np.asarray(a) for a in (arm.link_lengths, arm.offsets, arm.base))
    err = np.abs(np.asarray(fk(arm, q)) - numpy_planar_frames(qn, lengths, offsets, base)).max()
    calls = {
        "jk.fk (jit)": lambda: fk(arm, q),
        "NumPy closed form": lambda: numpy_planar_frames(qn, lengths, offsets, base),
    }
    # in turns of 5 calls each (each timed in a loop, as a script meets it), and call by
    # call (each call right after the other's work, which on these VMs slows XLA's call)
    t = time_interleaved(calls, runs=args.runs, block=5)
    single = time_interleaved(calls, runs=args.runs)
    ref = t["NumPy closed form"]
    print_table(
        RATIO_HEADERS,
        [ratio_row("jk.fk (jit)", t["jk.fk (jit)"], ref, compile_s), ratio_row("NumPy", ref, ref)],
        title=f"planar 10R, all {n + 1} frames, batch {batch:.0e}, float32 "
        f"(max |jaxkin - NumPy| = {err:.1e}); goal >= 3x NumPy",
    )
    env = environment()
    one = single["NumPy closed form"].best_s / single["jk.fk (jit)"].best_s
    print(
        f"planar 10R fk at batch {batch:.0e}: {ref.best_s / t['jk.fk (jit)'].best_s:.2f}x the "
        f"NumPy closed form (best {fmt_seconds(t['jk.fk (jit)'].best_s)} against "
        f"{fmt_seconds(ref.best_s)}, same process, in turns of 5 calls; goal >= 3x); "
        f"{one:.2f}x call by call (best {fmt_seconds(single['jk.fk (jit)'].best_s)}), on "
        f"{env['processor']}, {env['cpus']} cpus, load {env.get('load average', '?')}\n",
        flush=True,
    )


def section_spatial(args):
    batch = 10_000
    path = panda_urdf()
    arm = apply_unroll_option(args, jk.load(path, ee="panda_link8"))
    qn = random_q(arm, batch)
    q = jnp.asarray(qn)
    ee, compile_s = compile_jit(jk.end_effector, arm, q)
    loop = MujocoLoop(arm, path, "panda_link8")
    err = np.abs(np.asarray(ee(arm, q)) - loop(qn.astype(np.float64))).max()
    q64 = qn.astype(np.float64)
    t = time_interleaved(
        {"jk.end_effector (jit)": lambda: ee(arm, q), "MuJoCo loop": lambda: loop(q64)},
        runs=min(args.runs, 5),
    )
    ref = t["MuJoCo loop"]
    print_table(
        RATIO_HEADERS,
        [
            ratio_row("jk.end_effector (jit)", t["jk.end_effector (jit)"], ref, compile_s),
            ratio_row("Python loop over mj_kinematics", ref, ref),
        ],
        title=f"Panda (7 R joints, ee panda_link8), end effector, batch {batch:.0e}, float32 "
        f"(max |jaxkin - MuJoCo| = {err:.1e}); goal >= 5x MuJoCo loop",
    )


def first_call_child():
    """Runs in a fresh process: times one first call of a fresh jitted fk + jacobian."""
    start = time.perf_counter()
    arm = jk.load(panda_urdf(), ee="panda_link8")
    load_s = time.perf_counter() - start
    q = jnp.asarray(random_q(arm, 1000))

    def fk_and_jacobian(chain, q):
        return jk.fk(chain, q), jk.jacobian(chain, q)

    f = jax.jit(fk_and_jacobian)
    start = time.perf_counter()
    lowered = f.lower(arm, q)
    traced = time.perf_counter()
    compiled = lowered.compile()
    built = time.perf_counter()
    jax.block_until_ready(compiled(arm, q))
    done = time.perf_counter()
    # the plain first call of another fresh function, as a user makes it
    g = jax.jit(lambda chain, q: fk_and_jacobian(chain, q))
    start_g = time.perf_counter()
    jax.block_until_ready(g(arm, q))
    plain = time.perf_counter() - start_g
    print(
        json.dumps(
            {
                "load_s": load_s,
                "trace_lower_s": traced - start,
                "compile_s": built - traced,
                "run_s": done - built,
                "first_call_s": done - start,
                "plain_first_call_s": plain,
            }
        )
    )


def section_first_call(args):
    env = dict(os.environ, JAX_ENABLE_COMPILATION_CACHE="false")
    rows, totals = [], []
    for i in range(3):
        out = subprocess.run(
            [sys.executable, os.path.abspath(__file__), "--first-call-child"],
            capture_output=True,
            text=True,
            env=env,
            check=True,
        )
        r = json.loads(out.stdout.strip().splitlines()[-1])
        totals.append(r["first_call_s"])
        rows.append(
            [
                f"process {i + 1}",
                fmt_seconds(r["load_s"]),
                fmt_seconds(r["trace_lower_s"]),
                fmt_seconds(r["compile_s"]),
                fmt_seconds(r["run_s"]),
                fmt_seconds(r["first_call_s"]),
                fmt_seconds(r["plain_first_call_s"]),
            ]
        )
    print_table(
        ["", "jk.load", "trace+lower", "compile", "run", "first call", "2nd fresh fn"],
        rows,
        title="Panda, first call of a fresh jax.jit(fk + jacobian), batch 1e3, float32, in "
        f"fresh processes (best {fmt_seconds(min(totals))}); goal < 1.5 s",
    )


def fk_bytes(arm, q):
    """fk's output shape filled from q's first column: fk's memory traffic, no fk."""
    shape = jax.eval_shape(arm._frames, q).shape
    width = math.prod(shape[q.ndim - 1 :])
    return (q[..., :1] * jnp.ones((width,), q.dtype)).reshape(shape)


def section_throughput(args):
    models = {
        "planar 3R": jk.planar(np.ones(3, np.float32)),
        "planar 10R": jk.planar(np.ones(10, np.float32)),
        "Panda 7R": jk.load(panda_urdf(), ee="panda_link8"),
    }
    funcs = {
        "fk (all frames)": jk.fk,
        "end_effector": jk.end_effector,
        "jacobian (ee, analytic)": jk.jacobian,
    }
    # where the GPU kernel serves these (jaxkin._fk_fused), XLA's program beside it, and
    # variants of the kernel: storing entry by entry (strided stores) instead of in tiles,
    # a spatial chain's joints unrolled instead of a loop, and larger programs (fewer of
    # them: planar 3R's 1e7 items took 78125 programs of 128 items, each a few loads, a
    # few sines and 12 stores)
    kernel = lambda arm, q: _fk_fused.run(arm, q, "frames")  # noqa: E731
    xla = {
        "fk (all frames), XLA": lambda arm, q: arm._frames(q),
        # the same bytes as fk without its arithmetic: q read, fk's shape written (a
        # column of q broadcast), XLA's one fusion: the bandwidth this traffic can get
        "fk's bytes, XLA broadcast": fk_bytes,
        "end_effector, XLA": lambda arm, q: arm._end_effector(q),
        "jacobian (ee), XLA": lambda arm, q: arm._jacobians(q)[..., -1, :, :],
        "fk (all frames), entry stores": kernel,
        "fk (all frames), joints unrolled": kernel,
        "fk (all frames), 512 items a program": kernel,
        "fk (all frames), 512 items on 16 warps": kernel,
        "fk (all frames), 1024 items on 8 warps": kernel,
    }
    variants = {
        "entry stores": {"TILE": 1},
        "joints unrolled": {"LOOP": False},
        "512 items a program": {"BLOCK": 512},
        "512 items on 16 warps": {"BLOCK": 512, "WARPS": 16},
        "1024 items on 8 warps": {"BLOCK": 1024, "WARPS": 8},
    }
    rows = []
    for model, arm in models.items():
        fused = _fk_fused.applies(arm, jnp.zeros((1, arm.dof), jnp.float32))
        for fname, f in {**funcs, **(xla if fused else {})}.items():
            for batch in args.sizes:
                q = jnp.asarray(random_q(arm, batch))
                changes = next((v for k, v in variants.items() if fname.endswith(k)), {})
                kept = {k: getattr(_fk_fused, k) for k in changes}
                vars(_fk_fused).update(changes)  # read when the kernel is traced
                try:
                    t = time_jit(f, arm, q, runs=args.runs)
                except Exception as exc:  # a variant that does not build: say so, go on
                    if not changes:
                        raise
                    print(f"{model} | {fname} | {batch:g} | failed: {exc!r:.200}", flush=True)
                    continue
                finally:
                    vars(_fk_fused).update(kept)
                err = fk_error(arm, q[:1000]) if fname.startswith("fk") else None
                # the least memory traffic a kernel can have: read q once, write the outputs
                out = jax.eval_shape(f, arm, q)
                moved = q.nbytes + sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(out))
                rows.append(
                    [
                        model,
                        fname,
                        f"{batch:g}",
                        fmt_seconds(t.compile_s),
                        fmt_seconds(t.best_s),
                        fmt_seconds(t.median_s),
                        fmt_rate(batch / t.best_s),
                        f"{moved / t.best_s / 1e9:.3g}",
                        "-" if err is None else f"{err:.1e}",
                    ]
                )
                print(" | ".join(rows[-1]), flush=True)
    for batch in args.sizes:  # the card's copy bandwidth, for the goal of 50 % of it
        x = jnp.ones((batch, 32), jnp.float32)  # 128 bytes an item, read and written
        t = time_jit(lambda a: a + 1.0, x, runs=args.runs)
        rows.append(
            ["-", "copy (x + 1)", f"{batch:g}", fmt_seconds(t.compile_s),
             fmt_seconds(t.best_s), fmt_seconds(t.median_s), "-",
             f"{2 * x.nbytes / t.best_s / 1e9:.3g}", "-"]
        )  # fmt: skip
        print(" | ".join(rows[-1]), flush=True)
    print()
    print_table(
        [
            "model",
            "function",
            "batch",
            "compile",
            "best",
            "median",
            "configs/s (best)",
            "GB/s (q in + out)",
            "max pos error (m)",
        ],
        rows,
        title="throughput, float32, jitted public functions",
    )


# -- kernel candidates ------------------------------------------------------------------------
# Each planar candidate maps (chain, q (..., n)) to the frames (..., n+1, 3), as chain._frames.


def _parts(chain, q):
    dt = jnp.result_type(q, chain.link_lengths)
    return (
        q.astype(dt),
        chain.link_lengths.astype(dt),
        chain.offsets.astype(dt),
        chain.base.astype(dt),
        chain.revolute,
    )


def planar_unrolled(chain, q, sincos=None):
    """The previous kernel: joints unrolled in Python, batch-major (..., ) columns."""
    q, lengths, offsets, base = _parts(chain, q)[:4]
    zero = jnp.zeros(
        jnp.broadcast_shapes(q.shape[:-1], lengths.shape[:-1], base.shape[:-1]), q.dtype
    )
    px, py, th = base[..., 0] + zero, base[..., 1] + zero, base[..., 2] + zero
    xs, ys, ths = [], [], []
    for i, kind in enumerate(chain.joints):
        qi = q[..., i]
        th = th + qi + offsets[..., i] if kind == "R" else th + offsets[..., i]
        s, c = (jnp.sin(th), jnp.cos(th)) if sincos is None else sincos(th)
        if kind == "P":
            px, py = px + qi * c, py + qi * s
        xs.append(px)
        ys.append(py)
        ths.append(th)
        px, py = px + lengths[..., i] * c, py + lengths[..., i] * s
    xs.append(px)
    ys.append(py)
    ths.append(th)
    return jnp.stack([jnp.stack(xs, -1), jnp.stack(ys, -1), jnp.stack(ths, -1)], -1)


def planar_cumsum(chain, q, sincos=None, axis=-1):
    """angles = base + cumsum(q * isR + offsets); positions = cumsums of (L + slide) (c, s).

    `axis=0` runs the same sums joint-major (joints first, batch last).
    """
    q, lengths, offsets, base, rev = _parts(chain, q)
    if axis == 0:
        batch = jnp.broadcast_shapes(q.shape[:-1], lengths.shape[:-1], base.shape[:-1])
        pad = (None,) * len(batch)
        q = jnp.moveaxis(jnp.broadcast_to(q, batch + q.shape[-1:]), -1, 0)
        lengths, offsets = lengths[(...,) + pad], offsets[(...,) + pad]
        rev = rev[(...,) + pad]
        bx, by, bth = base[..., 0], base[..., 1], base[..., 2]
    else:
        bx, by, bth = base[..., 0:1], base[..., 1:2], base[..., 2:3]
    th = bth + jnp.cumsum(jnp.where(rev, q, 0.0) + offsets, axis=axis)
    s, c = (jnp.sin(th), jnp.cos(th)) if sincos is None else sincos(th)
    slide = jnp.where(rev, 0.0, q)
    reach = lengths + slide
    first = jnp.zeros_like(jnp.take(th, jnp.array([0]), axis=axis))
    # frame i sits after the links before it and its own slide
    x = bx + jnp.concatenate([first, jnp.cumsum(reach * c, axis=axis)], axis)
    y = by + jnp.concatenate([first, jnp.cumsum(reach * s, axis=axis)], axis)
    x = x + jnp.concatenate([slide * c, first], axis)
    y = y + jnp.concatenate([slide * s, first], axis)
    th = jnp.concatenate([th, jnp.take(th, jnp.array([-1]), axis=axis)], axis)
    out = jnp.stack([x, y, th], -1)
    return jnp.moveaxis(out, 0, -2) if axis == 0 else out


def planar_library(chain, q):
    """The kernel in jaxkin/_model/planar.py."""
    return chain._frames(q)


PLANAR_KERNELS = {
    "unrolled, jnp.sin/cos (previous kernel)": planar_unrolled,
    "unrolled, _sincos": lambda chain, q: planar_unrolled(chain, q, _sincos),
    "cumsum, jnp.sin/cos": planar_cumsum,
    "cumsum, _sincos": lambda chain, q: planar_cumsum(chain, q, _sincos),
    "cumsum joint-major, _sincos": lambda chain, q: planar_cumsum(chain, q, _sincos, axis=0),
    "triangular dots joint-major, _sincos (library)": planar_library,
}


def _random_planar_chains(rng, count):
    for _ in range(count):
        n = int(rng.integers(1, 11))
        joints = "".join(rng.choice(["R", "P"], n))
        yield jk.planar(
            rng.uniform(0.0, 2.0, n),
            joints,
            offsets=rng.uniform(-3, 3, n),
            base=rng.uniform(-2, 2, 3),
        )


def check_planar_kernels(kernels):
    """max |candidate - previous kernel| in float64 over random R/P chains and batch shapes."""
    rng = np.random.default_rng(1)
    worst = dict.fromkeys(kernels, 0.0)
    with jax.enable_x64(True):
        chains = list(_random_planar_chains(rng, 25))
        for arm in chains:
            for shape in [(arm.dof,), (7, arm.dof), (2, 3, arm.dof)]:
                q = jnp.asarray(rng.uniform(-4, 4, shape))
                ref = np.asarray(planar_unrolled(arm, q))
                for name, kernel in kernels.items():
                    out = np.asarray(jax.jit(kernel)(arm, q))
                    worst[name] = max(worst[name], float(np.abs(out - ref).max()))
        unit = jk.planar([1.0, 1.0, 1.0])
        xs = {name: np.asarray(k(unit, jnp.zeros(3)))[:, 0] for name, k in kernels.items()}
    return worst, xs


def section_kernels(args):
    batch = args.kernel_batch
    worst, xs = check_planar_kernels(PLANAR_KERNELS)
    for n in (3, 10):
        arm = jk.planar(np.ones(n, np.float32))
        qn = random_q(arm, batch)
        q = jnp.asarray(qn)
        compiled, compile_s = {}, {}
        for name, kernel in PLANAR_KERNELS.items():
            compiled[name], compile_s[name] = compile_jit(kernel, arm, q)
        lengths, offsets, base = (np.asarray(a) for a in (arm.link_lengths, arm.offsets, arm.base))
        calls = {name: functools.partial(c, arm, q) for name, c in compiled.items()}
        calls["NumPy closed form"] = functools.partial(
            numpy_planar_frames, qn, lengths, offsets, base
        )
        t = time_interleaved(calls, runs=max(args.runs, 9))
        ref = t["unrolled, jnp.sin/cos (previous kernel)"]
        rows = []
        for name in calls:
            rows.append(
                ratio_row(name, t[name], ref, compile_s.get(name))
                + [
                    f"{t['NumPy closed form'].best_s / t[name].best_s:.2f}x",
                    f"{worst[name]:.1e}" if name in worst else "-",
                ]
            )
        print_table(
            RATIO_HEADERS[:-1] + ["vs previous", "vs NumPy", "float64 |diff|"],
            rows,
            title=f"planar kernels, {n}R, all frames, batch {batch:.0e}, float32; last column: "
            "max |kernel - previous kernel| in float64 over 25 random R/P chains with offsets "
            "and a base",
        )
    bad = [name for name, x in xs.items() if not np.allclose(x, [0, 1, 2, 3], atol=1e-12)]
    print("RRR unit links, q = 0: frames at x = 0, 1, 2, 3 for every kernel" if not bad else bad)
    print()


def main():
    if "--first-call-child" in sys.argv:
        first_call_child()
        return
    parser = arg_parser(__doc__.split("\n")[0])
    parser.add_argument(
        "--only",
        default=",".join(DEFAULT),
        help=f"comma-separated sections among {', '.join(SECTIONS)} (default %(default)s)",
    )
    parser.add_argument(
        "--kernels", action="store_true", help="run the kernel comparison only (--only kernels)"
    )
    parser.add_argument(
        "--kernel-batch", type=int, default=100_000, help="batch of the planar kernel comparison"
    )
    add_unroll_option(parser)
    args = parser.parse_args()
    if args.unroll:
        print(f"spatial joint scan unroll: {args.unroll}")
    sections = ["kernels"] if args.kernels else [s.strip() for s in args.only.split(",")]
    unknown = set(sections) - set(SECTIONS)
    if unknown:
        parser.error(f"unknown sections {sorted(unknown)}; choose among {SECTIONS}")
    print_environment()
    for name in sections:
        globals()["section_" + name.replace("-", "_")](args)
    print_environment()  # the load may have changed while the figures were taken


if __name__ == "__main__":
    main()
