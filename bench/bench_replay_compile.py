"""The first call of `jk.sim.replay`: where its seconds go (trace, lower, XLA compile).

Run from the repository root:

    python bench/bench_replay_compile.py                      # arm5 and the 2R arm
    python bench/bench_replay_compile.py --models arm5 --controllers position

Each (model, controller) runs in a fresh process, as a script's first replay does: a
0.5 s motion through two waypoints at 100 Hz (T = 51 ticks, 5 substeps), float64. The
replay kernel's programs are traced, lowered and compiled apart (their wall seconds
each), then the call is timed whole, and a second call once compiled. Models: "arm5"
(tests/models/arm5.xml, 5 joints of a loaded MJCF) and "2r" (`jk.planar([1, 0.8])`).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MODELS = ("arm5", "2r")
CONTROLLERS = ("position", "computed_torque", "torque")


def child(model: str, controller: str) -> None:
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    import jaxkin as jk
    from jaxkin.sim import _replay

    if model == "arm5":
        arm = jk.load(REPO / "tests" / "models" / "arm5.xml", ee="tool")
        q0 = np.asarray(jk.sim.rest_configuration(arm))
        way = np.stack([q0 + 0.2, q0 - 0.1])
    else:
        arm = jk.planar([1.0, 0.8], link_masses=[1.2, 0.7])
        q0 = np.array([-1.2, 0.5])
        way = np.array([[-0.9, 0.7], [-0.3, 1.2]])
    traj = jk.traj.through_waypoints(
        way, start=q0, segment_duration=0.25, rate_hz=100.0, profile="quintic"
    )
    parts = []
    for name in ("_kernel", "_inverse_dynamics"):
        program = getattr(_replay, name, None)
        if program is None:  # an older replay without it
            continue

        def timed(*a, _program=program, _name=name, **k):
            t0 = time.perf_counter()
            traced = _program.trace(*a, **k)
            t1 = time.perf_counter()
            lowered = traced.lower()
            t2 = time.perf_counter()
            lowered.compile()
            t3 = time.perf_counter()
            parts.append(dict(program=_name, trace=t1 - t0, lower=t2 - t1, xla=t3 - t2))
            return _program(*a, **k)

        setattr(_replay, name, timed)
    start = time.perf_counter()
    jax.block_until_ready(jk.sim.replay(arm, traj, controller=controller))
    first = time.perf_counter() - start
    print(json.dumps(dict(first=first, parts=parts)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", default=",".join(MODELS))
    parser.add_argument("--controllers", default=",".join(CONTROLLERS))
    parser.add_argument("--child", nargs=2, metavar=("MODEL", "CONTROLLER"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(*args.child)
        return
    sys.path.insert(0, str(Path(__file__).parent))
    from _common import print_environment, print_table

    print_environment()
    rows = []
    for model in args.models.split(","):
        for controller in args.controllers.split(","):
            out = subprocess.run(
                [sys.executable, __file__, "--child", model, controller],
                capture_output=True, text=True, check=True, env=dict(os.environ),
            ).stdout  # fmt: skip
            got = json.loads(out.strip().splitlines()[-1])
            split = ", ".join(
                f"{p['program']}: {p['trace']:.2f} + {p['lower']:.2f} + {p['xla']:.2f}"
                for p in got["parts"]
            )
            rows.append([model, controller, f"{got['first']:.2f} s", split])
    print_table(
        ["model", "controller", "first call", "programs: trace + lower + XLA compile (s)"],
        rows,
        title="jk.sim.replay's first call in a fresh process (float64, T = 51, 5 substeps)",
    )


if __name__ == "__main__":
    main()
