"""What memory bandwidth a GPU gives each kind of traffic, beside fk's kernels (issue 19).

    python3 bench/device/bandwidth.py --batch 1e7 --runs 20

Issue 19 asks fk at batch 1e7 for 50 % of the card's copy bandwidth (bytes read and
written over time). Planar 3R's fk reads 12 bytes an item and writes 48, so four fifths
of its traffic are writes. This measures, in one process and in turns, XLA's programs
of known traffic: a copy (an identity jit, which XLA compiles to a device copy), `x + 1`,
a read-only reduction, a write-only fill, and planar 3R's traffic without its arithmetic
(a column of q broadcast to fk's shape); then the fk kernels of planar 3R, planar 10R and
the Panda. Each row: best and median of `--runs` calls (each waited for) and GB/s of the
best, bytes read plus bytes written; then the same calls back to back (`--runs` of them
dispatched, then the last waited for: the GPU's own time a call, without the ~0.1 ms of
a dispatch and a wait that each waited call pays) and its GB/s.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
from _common import environment, panda_urdf, time_interleaved, warm_up  # noqa: E402
from bench_fk import fk_bytes  # noqa: E402

import jaxkin as jk  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", default="1e7")
    parser.add_argument("--runs", type=int, default=20)
    args = parser.parse_args()
    for key, value in environment().items():
        print(f"{key}: {value}")
    n = int(float(args.batch))
    f32 = jnp.float32
    wide = jnp.ones((n, 32), f32)  # 128 bytes an item
    one = jnp.ones((), f32)
    rng = np.random.default_rng(0)
    q3 = jnp.asarray(rng.uniform(-3, 3, (n, 3)), f32)
    arms = {
        "planar 3R": (jk.planar(np.ones(3, np.float32)), q3),
        "planar 10R": (
            jk.planar(np.ones(10, np.float32)),
            jnp.asarray(rng.uniform(-3, 3, (n, 10)), f32),
        ),
        "Panda 7R": (
            jk.load(panda_urdf(), ee="panda_link8"),
            jnp.asarray(rng.uniform(-1, 1, (n, 7)), f32),
        ),
    }
    planar3 = arms["planar 3R"][0]
    # name: (jitted function, its arguments, bytes read, bytes written)
    rows = {
        "copy (identity jit)": (jax.jit(lambda a: a), (wide,), wide.nbytes, wide.nbytes),
        "x + 1": (jax.jit(lambda a: a + 1.0), (wide,), wide.nbytes, wide.nbytes),
        "read only (sum)": (jax.jit(jnp.sum), (wide,), wide.nbytes, 4),
        "write only (fill, 48 B an item)": (
            jax.jit(lambda s: jnp.broadcast_to(s, (n, 12)) + 0.0),
            (one,),
            4,
            n * 48,
        ),
        "planar 3R's bytes (XLA broadcast)": (
            jax.jit(lambda q: fk_bytes(planar3, q)),
            (q3,),
            q3.nbytes,
            n * 48,
        ),
    }
    for name, (arm, q) in arms.items():
        out = jax.eval_shape(jk.fk, arm, q)
        rows[f"{name} fk (kernel)"] = (
            jax.jit(jk.fk),
            (arm, q),
            q.nbytes,
            out.size * out.dtype.itemsize,
        )
    calls = {name: (lambda f=f, a=a: f(*a)) for name, (f, a, _, _) in rows.items()}
    for call in calls.values():
        jax.block_until_ready(call())
    warm_up(calls["x + 1"])
    times = time_interleaved(calls, runs=args.runs, budget_s=60.0)
    streamed = {name: back_to_back(call, args.runs) for name, call in calls.items()}
    print(f"\nbatch {n:g}, float32, best and median of {args.runs} calls in turns, then")
    print(f"the best of 3 rounds of {args.runs} calls back to back (time a call):")
    print(
        f"{'program':36} {'best':>10} {'median':>10} {'GB/s':>8} {'writes':>7} "
        f"{'back to back':>13} {'GB/s':>8}"
    )
    for name, (_, _, read, written) in rows.items():
        t, moved = times[name], read + written
        print(
            f"{name:36} {t.best_s * 1e6:8.0f} us {t.median_s * 1e6:8.0f} us "
            f"{moved / t.best_s / 1e9:8.0f} {100 * written / moved:6.0f} % "
            f"{streamed[name] * 1e6:10.0f} us {moved / streamed[name] / 1e9:8.0f}",
            flush=True,
        )


def back_to_back(call, calls, rounds=3):
    """The least time a call over `rounds` rounds of `calls` calls dispatched one after
    another (each answer dropped but the last, which is waited for)."""
    best = float("inf")
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(calls - 1):
            call()
        jax.block_until_ready(call())
        best = min(best, (time.perf_counter() - start) / calls)
    return best


if __name__ == "__main__":
    main()
