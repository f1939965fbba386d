"""How long the host takes to learn that the GPU is done (issue 19).

    python3 bench/device/wake.py --n 2000

A top-level `jk.ik` of 2000 Panda poses returns after ~0.7 ms, the GPU is done ~0.1 ms
later, and `block_until_ready` returns ~0.3 ms after that (`profile.py --timeline`).
Each row times a call and its wait, best and median of `--runs`, waiting three ways:

- `block`: `jax.block_until_ready` (the readiness event's callback wakes the host);
- `spin`: polling `jax.Array.is_ready()` (`jaxkin._device.settle`), then
  `block_until_ready`;
- `spin-then-block`: polling for `--spin-us`, then `block_until_ready`.

Rows: a small program (x + 1 on a (2000, 12) array), the same program with a 0.3 ms
loop on the GPU ahead of it, the top-level `jk.ik`, and `jk.ik` inside a jit.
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
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))
from _common import environment, sm_clock, warm_up  # noqa: E402
from compile import problem  # noqa: E402

import jaxkin as jk  # noqa: E402
from jaxkin import _device  # noqa: E402


def wait_block(out):
    jax.block_until_ready(out)


def make_spin_then_block(spin_s):
    """Poll for `spin_s` (`jaxkin._device.settle`, as a top-level `jk.ik` does), then
    `block_until_ready`."""

    def wait(out):
        _device.settle(out, spin_s)
        jax.block_until_ready(out)

    return wait


def timed(call, wait, runs):
    walls = []
    for _ in range(runs):
        start = time.perf_counter()
        wait(call())
        walls.append(time.perf_counter() - start)
    return min(walls) * 1e3, float(np.median(walls)) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=2000)
    parser.add_argument("--runs", type=int, default=300)
    parser.add_argument("--spin-us", type=float, default=2000)
    args = parser.parse_args()
    for key, value in environment().items():
        print(f"{key}: {value}")
    chain, targets, q0, _, _ = problem(args.n)
    t, q = jax.device_put(targets), jax.device_put(q0)
    x = jax.device_put(np.ones((2000, 12), np.float32))
    small = jax.jit(lambda x: x + 1)

    @jax.jit
    def slow(x):  # ~0.3 ms of dependent steps on the GPU, then x + 1
        def body(i, y):
            return jnp.sin(y) * 0.5 + y

        return jax.lax.fori_loop(0, 300, body, x) * 0 + x + 1

    whole = jax.jit(lambda t, q: jk.ik(chain, t, q, restarts=32))
    calls = {
        "small program": lambda: small(x),
        "small program after a GPU loop": lambda: slow(x),
        "jk.ik at the top level": lambda: jk.ik(chain, t, q, restarts=32),
        "jk.ik in a jit (the whole IKResult)": lambda: whole(t, q),
    }
    waits = {
        "block": wait_block,
        "spin": make_spin_then_block(float("inf")),
        f"spin {args.spin_us:.0f} us then block": make_spin_then_block(args.spin_us * 1e-6),
    }
    for name, call in calls.items():
        jax.block_until_ready(call())
        warm_up(call)
        for _ in range(2):  # the waits in turns, twice
            for how, wait in waits.items():
                best, median = timed(call, wait, args.runs)
                print(
                    f"{name}, {how}: best {best:.3f} ms, median {median:.3f} ms "
                    f"(SM clock {sm_clock()})",
                    flush=True,
                )


if __name__ == "__main__":
    main()
