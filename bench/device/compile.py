"""Where a first call of the fused GPU IK kernel spends its time, and what a new batch
size costs (issue 19).

    python3 bench/device/compile.py --sizes 2000,5000,1e6 --steady 2000,1e6
    python3 bench/device/compile.py --sizes 2000 --cache-dir /tmp/jc   # a new process

Each size is a first call of the default Panda solve, `jk.ik(chain, T, q0, restarts=32)`,
timed to its answer, with the time split by JAX's own compile events: tracing (jaxpr),
lowering to MLIR (which, on jaxlib newer than 0.10.2, includes Pallas' compile of the
kernel's Triton IR to a cubin) and XLA's backend compile. Pallas' Triton compile is also
timed on its own by wrapping `jax._src.lib.triton.compile`, and the IR it is handed is
hashed, so the table says whether two batch sizes compile the same kernel.
"""

from __future__ import annotations

import argparse
import collections
import hashlib
import os
import sys
import time

import jax
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "peers"))
from _common import environment, panda_urdf, sm_clock, warm_up  # noqa: E402
from bench_ik import judge  # noqa: E402
from run_peers import UrdfChain  # noqa: E402

import jaxkin as jk  # noqa: E402
from jaxkin._ik import kernel_cache  # noqa: E402
from jaxkin._ik.config import settings  # noqa: E402

EVENTS = {
    "/jax/core/compile/jaxpr_trace_duration": "trace",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
    "/jax/core/compile/backend_compile_duration": "xla",
}
spent = collections.Counter()
kernels = []  # (ir hash, seconds) per Triton compile


def _listen(event, duration, **_):
    if event in EVENTS:
        spent[EVENTS[event]] += duration


def _time_triton():
    """Wrap Pallas' Triton compile (jaxlib > 0.10.2 compiles while lowering)."""
    try:
        from jax._src.lib import triton
    except ImportError:
        return
    compile_ = getattr(triton, "compile", None)
    if compile_ is None or getattr(compile_, "timed", False):
        return

    def timed(platform, ir, *args, **kwargs):
        start = time.perf_counter()
        out = compile_(platform, ir, *args, **kwargs)
        kernels.append((hashlib.sha1(bytes(ir)).hexdigest()[:10], time.perf_counter() - start))
        if len(kernels) == 1:
            print(f"the compile's result: {type(out)}, {[a for a in dir(out) if a[0] != '_']}")
        return out

    timed.timed = True
    triton.compile = timed


def problem(n):
    urdf = panda_urdf()
    chain = jk.load(urdf, ee="panda_link8")
    lo, hi = (np.asarray(x, np.float64) for x in np.asarray(chain.limits).T)
    rng = np.random.default_rng(0)
    ref = UrdfChain(urdf, "panda_link8")
    q_true = rng.uniform(lo, hi, (n, chain.dof))
    targets = ref.fk(q_true).astype(np.float32)
    q0 = rng.uniform(lo, hi, (n, chain.dof)).astype(np.float32)
    return chain, targets, q0, ref, (lo, hi)


def judged(ref, limits, targets, q):
    """The fraction solved by bench_ik's judge (the NumPy URDF chain: 1 mm, 1 degree,
    inside the limits)."""
    return np.mean(judge(ref, q, targets, *limits)[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="2000,2001,5000")
    parser.add_argument("--steady", default="", help="batches of steady-time rows")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--lanes", default="", help="steady rows again with these lanes")
    parser.add_argument(
        "--hoist", action="store_true",
        help="steady rows again with the constants loaded once (Settings.hoist)",
    )  # fmt: skip
    parser.add_argument("--cache-dir", default="", help="the persistent compilation cache")
    parser.add_argument(
        "--no-kernel-file", action="store_true", help="XLA's kernel file off (Settings)"
    )
    args = parser.parse_args()
    if args.cache_dir:
        jax.config.update("jax_compilation_cache_dir", args.cache_dir)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    for key, value in environment().items():
        print(f"{key}: {value}")
    with settings(kernel_file=not args.no_kernel_file):
        run(args)


def run(args) -> None:
    jax.monitoring.register_event_duration_secs_listener(_listen)
    _time_triton()
    sizes = [int(float(s)) for s in args.sizes.split(",") if s]
    start = time.perf_counter()
    steady = [int(float(s)) for s in args.steady.split(",") if s]
    chain, targets, q0, ref, limits = problem(max(sizes + steady))
    print(f"jk.load and the problem: {time.perf_counter() - start:.2f} s")
    print("| batch | first call | trace | lower | of it Triton | XLA | kernel IR | success |")
    print("|---|---|---|---|---|---|---|---|")
    for size in sizes:
        spent.clear()
        done = len(kernels)
        start = time.perf_counter()
        res = jk.ik(chain, targets[:size], q0[:size], restarts=32)
        jax.block_until_ready(res.q)
        wall = time.perf_counter() - start
        new = kernels[done:]
        tri = sum(s for _, s in new)
        ir = ", ".join(h for h, _ in new) or "none compiled"
        ok = judged(ref, limits, targets[:size], np.asarray(res.q))
        kept = None
        if jax.default_backend() == "gpu" and not args.no_kernel_file:
            kept = dict(kernel_cache.xla_options()).get("xla_gpu_kernel_cache_file")
        if kept:
            size_kb = os.path.getsize(kept) / 1e3 if os.path.exists(kept) else 0.0
            print(f"XLA's kernel file {kept}: {size_kb:.0f} kB", flush=True)
        print(
            f"| {size} | {wall:.2f} s | {spent['trace']:.2f} s | {spent['lower']:.2f} s "
            f"| {tri:.2f} s | {spent['xla']:.2f} s | {ir} | {100 * ok:.2f} % |",
            flush=True,
        )
    variants = [{}] + [{"lanes": int(x)} for x in args.lanes.split(",") if x]
    variants += [{"hoist": True}] if args.hoist else []
    for changes in variants:
        with settings(**changes) as chosen:
            for size in steady:
                steady_row(chain, targets[:size], q0[:size], ref, limits, args.runs, chosen)


def steady_row(chain, targets, q0, ref, limits, runs, chosen):
    t, q = jax.device_put(targets), jax.device_put(q0)
    start = time.perf_counter()
    jax.block_until_ready(jk.ik(chain, t, q, restarts=32).q)
    first = time.perf_counter() - start
    warm = warm_up(lambda: jk.ik(chain, t, q, restarts=32).q)  # the clocks up
    clock = sm_clock()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        res = jk.ik(chain, t, q, restarts=32)
        jax.block_until_ready(res.q)
        times.append(time.perf_counter() - start)
    ok = judged(ref, limits, targets, np.asarray(res.q))
    status = np.bincount(np.asarray(res.status), minlength=5)
    print(
        f"steady, batch {len(targets)}, lanes {getattr(chosen, 'lanes', None)}, "
        f"hoist {getattr(chosen, 'hoist', None)}: "
        f"best {min(times) * 1e3:.3f} ms, "
        f"median {np.median(times) * 1e3:.3f} ms (first call {first:.2f} s); success "
        f"{100 * ok:.2f} % (judged), res.success {100 * np.mean(np.asarray(res.success)):.2f} %, "
        f"status counts {status}, iterations mean {np.mean(np.asarray(res.iterations)):.1f}; "
        f"after {warm} warm-up calls, SM clock {clock}",
        flush=True,
    )


if __name__ == "__main__":
    main()
