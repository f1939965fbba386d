"""Replay on the simulated arm: `jk.sim.replay` against a bare `lax.scan` of `mjx.step`.

Run from the repository root:

    python bench/bench_replay.py                  # batches of 1, 256 and 1024
    python bench/bench_replay.py --sizes 1,64 --controller computed_torque

The problem: the 2-link arm (`jk.planar([1, 1])`, 1 kg/m rods, gravity on), a 4 s
trajectory through three waypoints at 100 Hz (T = 401 ticks, quintic segments) with 5
physics substeps per tick (2005 MJX steps per trajectory), a batch of trajectories from
random waypoints. Times, in one process, the calls taken in turn:

- replay: ``jk.sim.replay(arm, batch, controller=...)``, the public call (host checks,
  model build, the cached jitted kernel, end-effector paths); its first call (tracing and
  compiling included) and its steady time.
- bare: ``jax.jit(jax.vmap(loop))`` where ``loop`` is one ``jax.lax.scan`` over the same
  2005 steps of ``mjx.step`` on the same model, with a PD law on the same commands at
  every step; compile time apart, then its steady time.

The goal is replay at most 1.2x the bare loop. Nothing here is CPU-specific: on a GPU
the same script runs as it is (the device and versions print first).
"""

from __future__ import annotations

import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import (  # noqa: E402
    arg_parser,
    compile_jit,
    fmt_seconds,
    print_environment,
    print_table,
    time_interleaved,
)

import jaxkin as jk  # noqa: E402
from jaxkin.sim._model import arm_model, import_mjx  # noqa: E402

RATE_HZ = 100.0
SEGMENT_S = 2.0  # two segments: 4 s
SUBSTEPS = 5


def trajectories(batch: int, seed: int = 0):
    """A batch of 4 s joint motions through three random waypoints (quintic)."""
    rng = np.random.default_rng(seed)
    way = rng.uniform(-1.5, 1.5, size=(batch, 3, 2))
    return jk.traj.through_waypoints(
        way, segment_duration=SEGMENT_S, rate_hz=RATE_HZ, profile="quintic"
    )


def bare_loop(mjx, kp, kd):
    """f(mx, d0, q_cmd, qd_cmd) -> (B, T*substeps, n) q: a batch of `lax.scan`s of
    `mjx.step` with a PD law; the model is an argument, as it is to replay's kernel."""

    def run(mx, d0, q_cmd, qd_cmd):
        d = d0.replace(qpos=q_cmd[0])
        cmds = (jnp.repeat(q_cmd, SUBSTEPS, axis=0), jnp.repeat(qd_cmd, SUBSTEPS, axis=0))

        def step(d, cmd):
            qc, qdc = cmd
            u = kp * (qc - d.qpos) + kd * (qdc - d.qvel)
            return mjx.step(mx, d.replace(ctrl=u)), d.qpos

        return jax.lax.scan(step, d, cmds)[1]

    return jax.vmap(run, in_axes=(None, None, 0, 0))


def main() -> None:
    parser = arg_parser(__doc__.splitlines()[0], sizes=(1, 256, 1024))
    parser.add_argument("--controller", default="position", help="replay's controller")
    args = parser.parse_args()
    print_environment()
    mjx = import_mjx()
    arm = jk.planar([1.0, 1.0])
    model, _, _ = arm_model(arm, timestep=1.0 / RATE_HZ / SUBSTEPS)
    mx = mjx.put_model(model)
    d0 = mjx.make_data(mx)
    dt = d0.qpos.dtype
    # the replay's position gains at a typical pose, so both loops do the same work
    omega = 2 * np.pi * RATE_HZ / 20
    kp = jnp.asarray([2.5, 0.33], dt) * omega**2
    kd = jnp.asarray([2.5, 0.33], dt) * 2 * omega

    rows = []
    for batch in args.sizes:
        traj = trajectories(batch)
        q_cmd, qd_cmd = jnp.asarray(traj.q, dt), jnp.asarray(traj.qd, dt)

        def replay(traj=traj):
            return jk.sim.replay(arm, traj, controller=args.controller, substeps=SUBSTEPS).q

        start = time.perf_counter()
        jax.block_until_ready(replay())
        first = time.perf_counter() - start
        bare, bare_compile = compile_jit(bare_loop(mjx, kp, kd), mx, d0, q_cmd, qd_cmd)
        calls = {"replay": replay, "bare": lambda b=bare, q=q_cmd, qd=qd_cmd: b(mx, d0, q, qd)}
        times = time_interleaved(calls, runs=args.runs, budget_s=60.0)
        rep, base = times["replay"], times["bare"]
        rows.append(
            [
                batch,
                fmt_seconds(first),
                fmt_seconds(rep.best_s),
                fmt_seconds(rep.median_s),
                fmt_seconds(bare_compile),
                fmt_seconds(base.best_s),
                fmt_seconds(base.median_s),
                f"{rep.best_s / base.best_s:.2f}",
                f"{batch * 401 * SUBSTEPS / rep.best_s:.3g}",
            ]
        )
        print(f"batch {batch} done", flush=True)
    print_table(
        [
            "batch",
            "replay first call",
            "replay best",
            "replay median",
            "bare compile",
            "bare best",
            "bare median",
            "ratio (best)",
            "replay steps/s",
        ],
        rows,
        title=(
            f"2-link arm, 4 s at {RATE_HZ:g} Hz, {SUBSTEPS} substeps, "
            f"controller={args.controller!r}, dtype {dt}"
        ),
    )


if __name__ == "__main__":
    main()
