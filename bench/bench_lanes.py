"""The fused GPU IK kernel's lanes per target, modelled on the CPU (issue 19).

    python3 bench/bench_lanes.py --n 2000 --lanes 8,16,32,64

Runs the kernel's own logic (`jaxkin._ik.fused.solve_targets`, plain jax, one kernel
program's block of `128 / lanes` targets per vmapped item) on the Panda problem of
`bench/device/compile.py` (`jk.ik(chain, T, q0, restarts=32)`'s defaults) and counts
the steps of every block's loop: a GPU program steps until its last lane is done. The
counts give two figures per lanes setting, in steps, whatever a step costs on a card:

- the latency of a small batch: blocks taken in order by `--slots` resident programs
  (132 SMs x 2 programs of 128 threads on an H100 or H200), the time at which the last
  one ends (the makespan);
- the work of a large batch: block steps per target (the card runs `slots` programs at
  a time, so a batch of 1e6 takes about 1e6 x this / slots steps).

The iterations are `IKResult.iterations`' mean (every lane's steps of a target), which
the card's run reports too (run 4: 274.3 at lanes 32; this model's 273.7).
"""

from __future__ import annotations

import argparse
import heapq
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "peers"))
from _common import panda_urdf, print_environment  # noqa: E402
from run_peers import UrdfChain  # noqa: E402

import jaxkin as jk  # noqa: E402
from jaxkin._ik import fused  # noqa: E402
from jaxkin._ik.config import Settings  # noqa: E402
from jaxkin._ik.seeds import target_words  # noqa: E402


def counted(loop):
    """`jax.lax.while_loop` that also counts its steps (into `counted.steps`)."""

    def run(cond, body, state):
        def step(s):
            s = dict(s)
            n = s.pop("_steps")
            return dict(body(s), _steps=n + 1)

        def test(s):
            s = dict(s)
            s.pop("_steps")
            return cond(s)

        out = loop(test, step, dict(state, _steps=jnp.zeros((), jnp.int32)))
        run.steps = out.pop("_steps")
        return out

    return run


def block_steps(chain, targets, q0, lanes, max_iters, tol):
    """(steps of each block's loop, iterations of each target) for `lanes` lanes."""
    n_seeds, dof = 33, chain.dof
    per = Settings().block // lanes
    size = targets.shape[0] // per * per
    words = target_words(jax.random.key(0), jnp.arange(size))
    dt = jnp.float32
    consts = jax.jit(fused.constants, static_argnums=1)(chain, dt, dt(tol), dt(tol), max_iters)

    def block(t, q, w):
        loop = counted(jax.lax.while_loop)
        jax.lax.while_loop, plain = loop, jax.lax.while_loop
        try:
            _, its, _ = fused.solve_targets(
                consts.__getitem__, chain.joints, "pose", True, [t[:, k] for k in range(12)],
                [q[:, k] for k in range(dof)], w, n_seeds, lanes,
            )  # fmt: skip
        finally:
            jax.lax.while_loop = plain
        return loop.steps, its

    rows = jnp.asarray(targets[:size, :3, :].reshape(size, 12)).reshape(-1, per, 12)
    starts = jnp.asarray(q0[:size]).reshape(-1, per, dof)
    steps, its = jax.jit(jax.vmap(block))(rows, starts, words.reshape(-1, per))
    return np.asarray(steps), np.asarray(its)


def makespan(steps, slots):
    """When the last block ends, blocks taken in order by `slots` programs."""
    free = [0] * slots
    for s in steps:
        heapq.heappush(free, heapq.heappop(free) + int(s))
    return max(free)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=2000)
    parser.add_argument("--lanes", default="8,16,32")
    parser.add_argument("--slots", type=int, default=264, help="programs resident at once")
    parser.add_argument("--max-iters", type=int, default=100)
    parser.add_argument("--tol", type=float, default=1e-4)
    args = parser.parse_args()
    print_environment()
    urdf = panda_urdf()
    chain = jk.load(urdf, ee="panda_link8")
    lo, hi = (np.asarray(x, np.float64) for x in np.asarray(chain.limits).T)
    rng = np.random.default_rng(0)  # compile.py's problem
    targets = UrdfChain(urdf, "panda_link8").fk(rng.uniform(lo, hi, (args.n, chain.dof)))
    targets = targets.astype(np.float32)
    q0 = rng.uniform(lo, hi, (args.n, chain.dof)).astype(np.float32)
    print(f"Panda, {args.n} targets, restarts=32, max_iters={args.max_iters}, tol={args.tol}")
    print("| lanes | blocks | block steps: mean | p99 | max | makespan | steps/target | its |")
    print("|---|---|---|---|---|---|---|---|")
    for lanes in (int(x) for x in args.lanes.split(",")):
        start = time.perf_counter()
        steps, its = block_steps(chain, targets, q0, lanes, args.max_iters, args.tol)
        per = Settings().block // lanes
        print(
            f"| {lanes} | {len(steps)} | {steps.mean():.1f} | {np.percentile(steps, 99):.0f} "
            f"| {steps.max()} | {makespan(steps, args.slots)} | {steps.mean() / per:.2f} "
            f"| {its.mean():.1f} |  ({time.perf_counter() - start:.0f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
