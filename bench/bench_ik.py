"""Inverse kinematics benchmark: jaxkin against its peers, on the same problems, in one run.

The problem (the IK issue's): a Franka Panda (example-robot-data's URDF, end link
panda_link8), N target poses from fk of random in-limit configurations, random
in-limit starting guesses; success = position error < 1 mm and rotation error
< 1 degree with the joints inside their limits, judged for every solver by the
same independent fk (NumPy, read from the URDF: bench/peers/run_peers.py's
``UrdfChain``). The peers (roboticstoolbox's C++ ``ik_LM`` in a loop,
pytorch_kinematics' batched ``PseudoInverseIK``) run in their own venv
(``bash bench/peers/setup.sh``), called from here on the same problem file. Also: planar 3R
with many position targets (targets per second).

    .venv/bin/python bench/bench_ik.py [--n 1000,1e6] [--sizes 1e4,1e6] [--no-peers]

On the GPU machine (bench/README.md): ``--peers ptk --ptk-device cuda --ptk-dtype float32
--ptk-retries 10,32 --peers-python python3``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import (
    add_unroll_option,
    apply_unroll_option,
    arg_parser,
    fmt_rate,
    fmt_seconds,
    panda_urdf,
    print_environment,
    print_table,
)

import jaxkin as jk
from jaxkin._ik import config

HERE = os.path.dirname(os.path.abspath(__file__))
PEERS_PY = os.path.join(HERE, ".peers", "bin", "python")
POS_TOL, ROT_TOL = 1e-3, np.deg2rad(1.0)
#: --fused: the kernels to time (`jaxkin._ik.config.Settings.kernel`; None: by backend)
FUSED_VARIANTS = {"auto": (None,), "on": ("fused",), "off": ("xla",), "both": ("fused", "xla")}


sys.path.insert(0, os.path.join(HERE, "peers"))
from run_peers import UrdfChain, pose_errors  # noqa: E402  (NumPy, from the URDF; no jax)


def judge(chain, q, targets, lo, hi, slack=1e-6):
    """Success per target by an independent NumPy fk of the URDF: (success, pos, rot)."""
    pos, rot = pose_errors(chain.fk(np.asarray(q, np.float64)), targets)
    q = np.asarray(q, np.float64)
    inside = np.all((q >= lo - slack) & (q <= hi + slack), -1) & np.all(np.isfinite(q), -1)
    return (pos < POS_TOL) & (rot < ROT_TOL) & inside, pos, rot


def run_peers(args, problem_path: str, out_path: str, retries: int) -> dict | None:
    python = shutil.which(args.peers_python) or args.peers_python  # a name on PATH, or a path
    if not os.path.exists(python):
        print(f"peers: not installed ({python} missing); run `bash bench/peers/setup.sh`\n")
        return None
    cmd = [python, os.path.join(HERE, "peers", "run_peers.py"), "--problem", problem_path]
    cmd += ["--out", out_path, "--only", args.peers, "--ptk-retries", str(retries)]
    cmd += ["--ptk-device", args.ptk_device, "--ptk-dtype", args.ptk_dtype]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0 or not os.path.exists(out_path):
        print("peers: failed\n" + proc.stdout[-2000:] + proc.stderr[-2000:])
        return None
    print(proc.stdout)
    return dict(np.load(out_path, allow_pickle=False))


def panda_problem(args, n: int) -> None:
    restarts, max_iters = args.restarts, args.max_iters
    urdf = panda_urdf()
    chain = apply_unroll_option(args, jk.load(urdf, ee="panda_link8"))
    ref = UrdfChain(urdf, "panda_link8")
    lo, hi = (np.asarray(x, np.float64) for x in np.asarray(chain.limits).T)
    rng = np.random.default_rng(0)
    q_true = rng.uniform(lo, hi, (n, chain.dof))
    q0 = rng.uniform(lo, hi, (n, chain.dof))
    # targets from the NumPy fk, so the problem does not depend on jaxkin's own fk
    targets = ref.fk(q_true)

    t32 = jnp.asarray(targets, jnp.float32)
    q32 = jnp.asarray(q0, jnp.float32)
    rows = []
    best = None
    for fused in FUSED_VARIANTS[args.fused]:
        solve = jax.jit(
            lambda t, q: jk.ik(
                chain, t, q, restarts=restarts, max_iters=max_iters,
                tol=(POS_TOL * 0.5, ROT_TOL * 0.5),
            )
        )  # fmt: skip
        start = time.perf_counter()
        with config.settings(**args.settings, kernel=fused):  # read when jk.ik is traced
            compiled = solve.lower(t32, q32).compile()
        compile_s = time.perf_counter() - start
        times = []
        for _ in range(args.runs):
            start = time.perf_counter()
            res = jax.block_until_ready(compiled(t32, q32))
            times.append(time.perf_counter() - start)
        best = min(times) if best is None else best
        ok, pos, rot = judge(ref, np.asarray(res.q), targets, lo, hi, slack=0.0)
        claimed = np.asarray(res.success)
        its = np.asarray(res.iterations)
        name = {None: "", "fused": ", fused kernel", "xla": ", XLA loop"}[fused]
        rows.append(
            [
                f"jaxkin lm (f32, restarts={restarts}, max_iters={max_iters}{name})",
                fmt_seconds(min(times)),
                f"{100 * ok.mean():.2f} %",
                f"{1e3 * np.median(pos):.3g} mm",
                f"{min(times) / best:.2f}",
            ]
        )
        print(
            f"jaxkin{name}, {n} targets: compile {fmt_seconds(compile_s)}; steady "
            f"{', '.join(fmt_seconds(t) for t in times)}; iterations mean {its.mean():.1f}, "
            f"max {its.max()}; claimed success {100 * claimed.mean():.2f} % "
            f"(agrees with the independent check for {100 * np.mean(claimed == ok):.2f} %)",
            flush=True,
        )
    if args.peers:
        with tempfile.TemporaryDirectory() as tmp:
            prob = os.path.join(tmp, "problem.npz")
            np.savez(
                prob, urdf=urdf, ee="panda_link8", T=targets, q0=q0, lower=lo, upper=hi,
                pos_tol=POS_TOL, rot_tol=ROT_TOL,
            )  # fmt: skip
            for retries in args.ptk_retries:
                out = run_peers(args, prob, os.path.join(tmp, f"peers{retries}.npz"), retries)
                for key in ("rtb", "ptk"):
                    if out is None or f"q_{key}" not in out:
                        continue
                    ok_p, pos_p, _ = judge(ref, out[f"q_{key}"], targets, lo, hi)
                    t = float(out[f"time_{key}"])
                    rows.append(
                        [
                            f"{key}: {out[f'config_{key}']}"[:100],
                            fmt_seconds(t),
                            f"{100 * ok_p.mean():.2f} %",
                            f"{1e3 * np.median(pos_p):.3g} mm",
                            f"{t / best:.2f}",
                        ]
                    )
    print_table(
        ["solver", "steady time", "success", "median pos error", "time / first jaxkin"],
        rows,
        title=f"Panda IK, {n} targets, 1 mm / 1 deg, random starts ({jax.devices()[0]})",
    )


def planar_throughput(sizes: list[int]) -> None:
    arm = jk.planar([1.0, 0.8, 0.5])
    rows = []
    rng = np.random.default_rng(1)
    for size in sizes:
        q = rng.uniform(-np.pi, np.pi, (size, 3)).astype(np.float32)
        targets = jk.end_effector(arm, q)[..., :2]
        solve = jax.jit(lambda t: jk.ik(arm, t, restarts=2, tol=1e-4))
        start = time.perf_counter()
        jax.block_until_ready(solve(targets))
        first = time.perf_counter() - start
        start = time.perf_counter()
        res = jax.block_until_ready(solve(targets))
        steady = time.perf_counter() - start
        # independent check: fk of the answers by the NumPy closed form
        qa = np.asarray(res.q, np.float64)
        ang = np.cumsum(qa, -1)
        tip = np.stack([np.cos(ang) @ [1.0, 0.8, 0.5], np.sin(ang) @ [1.0, 0.8, 0.5]], -1)
        err = np.linalg.norm(tip - np.asarray(targets, np.float64), axis=-1)
        rows.append(
            [
                size,
                fmt_seconds(first),
                fmt_seconds(steady),
                fmt_rate(size / steady) + " targets/s",
                f"{100 * np.mean(err < 1e-4):.2f} %",
            ]
        )
    print_table(
        ["batch", "first call", "steady", "throughput", "success (err < 0.1 mm)"],
        rows,
        title="planar 3R, position targets, lm, restarts=2, float32",
    )


def main(argv=None) -> int:
    parser = arg_parser(__doc__.splitlines()[0], sizes=(10_000, 1_000_000))
    parser.set_defaults(runs=3)
    parser.add_argument(
        "--n", default="1000", help="Panda batch sizes, comma-separated (default 1000)"
    )
    parser.add_argument("--restarts", type=int, default=16)
    parser.add_argument("--max-iters", type=int, default=15)
    parser.add_argument(
        "--peers", default="rtb,ptk", help="peers to run, comma-separated ('' for none)"
    )
    parser.add_argument("--no-peers", action="store_const", const="", dest="peers")
    parser.add_argument("--peers-python", default=PEERS_PY, help="python of the peers' venv")
    parser.add_argument("--ptk-device", default="cpu", help="torch device of ptk (cpu, cuda)")
    parser.add_argument("--ptk-dtype", default="float64", choices=("float32", "float64"))
    parser.add_argument(
        "--ptk-retries", default="10", help="ptk retries per target, e.g. 10,32 (one run each)"
    )
    parser.add_argument("--no-planar", action="store_true", help="skip the planar table")
    parser.add_argument(
        "--plan", choices=("cpu", "accelerator"), help="experiment: force jaxkin's IK plan"
    )
    parser.add_argument("--wide", type=int, help="experiment: the accelerator plan's slots")
    add_unroll_option(parser)
    parser.add_argument("--held", choices=("step", "gradient"), help="experiment")
    parser.add_argument(
        "--fused",
        choices=tuple(FUSED_VARIANTS),
        default="auto",
        help="the fused IK kernel: by backend, on (interpreted on a CPU: slow), off, or both",
    )
    parser.add_argument("--block", type=int, help="experiment: items per fused-kernel program")
    parser.add_argument("--warps", type=int, help="experiment: warps per fused-kernel program")
    args = parser.parse_args(argv)
    args.ptk_retries = [int(r) for r in args.ptk_retries.split(",")]
    # the experiments' settings (`jaxkin._ik.config.Settings`), part of jk.ik's compile key
    chosen = dict(plan=args.plan, wide=args.wide, held_by=args.held, block=args.block)
    chosen["warps"] = args.warps
    args.settings = {k: v for k, v in chosen.items() if v is not None}
    print_environment()
    s = config.Settings(**args.settings)
    print(
        f"IK settings: plan {s.plan or f'by backend ({jax.default_backend()})'}, wide "
        f"{s.wide}; spatial scan unroll {args.unroll or 'by backend'}; held by {s.held_by}; "
        f"fused kernel {args.fused} (block {s.block}, warps {s.warps})\n"
    )
    for i, n in enumerate(int(float(x)) for x in args.n.split(",")):
        if i:  # the peers run once, at the first size
            args.peers = ""
        panda_problem(args, n)
    if not args.no_planar:
        planar_throughput(args.sizes)
    return 0


if __name__ == "__main__":
    sys.exit(main())
