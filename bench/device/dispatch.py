"""What launching each program of a top-level `jk.ik` costs the host (issue 19).

    python3 bench/device/dispatch.py --n 2000

A top-level Panda call `jk.ik(chain, T, q0, restarts=32)` on the fused GPU kernel runs
three programs (`jaxkin._ik.api`: the padding and the checks' numbers, the solve, the
slicing). Their arguments are caught from one call; then each program is called alone,
`--calls` times back to back (the host's time per launch, the device left to catch up
at the end) and waited for each time. Beside them, programs of known size calibrate the
host: an identity of one array, `x + 1`, and a slice of six arrays. For each program the
kernels of its compiled module (XLA's fusions, custom calls and copies in the entry
computation) are counted, and the optimized HLO is written to `$OUT` (or --hlo-dir).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))
from _common import environment  # noqa: E402
from compile import problem  # noqa: E402

import jaxkin as jk  # noqa: E402
from jaxkin._ik import api  # noqa: E402

caught: dict[str, tuple] = {}


def catch(name, f):
    def caught_call(*args, **kwargs):
        caught.setdefault(name, (f, args, kwargs))
        return f(*args, **kwargs)

    return caught_call


def per_call(call, calls):
    """(host time per call back to back, wall per call waited for), in microseconds."""
    jax.block_until_ready(call())
    start = time.perf_counter()
    outs = [call() for _ in range(calls)]
    host = time.perf_counter() - start
    jax.block_until_ready(outs)
    walls = []
    for _ in range(calls):
        t0 = time.perf_counter()
        jax.block_until_ready(call())
        walls.append(time.perf_counter() - t0)
    return host / calls * 1e6, float(np.median(walls)) * 1e6


def kernels(text):
    """Counts of the launches in a compiled module's entry computation."""
    entry = text[text.index("ENTRY") :]
    entry = entry[: entry.index("\n}")]
    counts = {}
    for kind in ("fusion", "custom-call", "copy", "while", "conditional", "command-buffer"):
        counts[kind] = len(re.findall(rf"= [^=]*\b{kind}\(", entry))
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=2000)
    parser.add_argument("--calls", type=int, default=500)
    parser.add_argument("--hlo-dir", default=os.environ.get("OUT", "/tmp"))
    args = parser.parse_args()
    for key, value in environment().items():
        print(f"{key}: {value}")
    print("XLA_FLAGS:", os.environ.get("XLA_FLAGS", ""))
    os.makedirs(args.hlo_dir, exist_ok=True)
    chain, targets, q0, _, _ = problem(args.n)
    t, q = jax.device_put(targets), jax.device_put(q0)
    api._flatten = catch("padding", api._flatten)
    api._unpad = catch("slicing", api._unpad)
    program = api._program
    api._program = lambda options: catch("solve", program(options))
    jax.block_until_ready(jk.ik(chain, t, q, restarts=32))
    api._program = program

    x = jnp.ones((2048, 16), jnp.float32)
    six = tuple(jnp.ones((2048, 7), jnp.float32) for _ in range(6))
    calibration = {
        "identity of one array": (jax.jit(lambda a: a), (x,), {}),
        "x + 1": (jax.jit(lambda a: a + 1), (x,), {}),
        "six slices": (jax.jit(lambda s: tuple(a[:2000] for a in s)), (six,), {}),
    }
    print(f"\nbatch {args.n}, {args.calls} calls each (microseconds):")
    print(f"{'program':28} {'host/call':>10} {'waited':>10}  kernels")
    for name, (f, a, k) in {**calibration, **caught}.items():
        host, wall = per_call(lambda f=f, a=a, k=k: f(*a, **k), args.calls)
        counts = ""
        lowered = _lower(f, a, k)
        if lowered is not None:
            text = lowered.compile().as_text()
            counts = kernels(text)
            path = os.path.join(args.hlo_dir, f"hlo-{re.sub(r'[^A-Za-z0-9]+', '-', name)}.txt")
            with open(path, "w") as fh:
                fh.write(text)
        print(f"{name:28} {host:10.1f} {wall:10.1f}  {counts}", flush=True)


def _lower(f, a, k):
    """The lowered program behind `f` (a jax.jit, or `api._flatten`/`api._unpad`)."""
    if hasattr(f, "lower"):
        return f.lower(*a, **k)
    inner = {"_flatten": api._flat_and_stats, "_unpad": api._first_rows}.get(f.__name__)
    if inner is None:
        return None
    options = k.get("options", ())
    kw = {key: v for key, v in k.items() if key != "options"}
    return api._jitted(inner, options).lower(*a, **kw)


if __name__ == "__main__":
    main()
