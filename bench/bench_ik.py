"""Inverse kinematics benchmark: jaxkin against its peers, on the same problems, in one run.

The problem (the IK issue's): a Franka Panda (example-robot-data's URDF, end link
panda_link8), N target poses from fk of random in-limit configurations, random
in-limit starting guesses; success = position error < 1 mm and rotation error
< 1 degree with the joints inside their limits, judged for every solver by the
same independent fk (C MuJoCo's ``mj_kinematics``). The peers (roboticstoolbox's
C++ ``ik_LM`` in a loop, pytorch_kinematics' batched ``PseudoInverseIK``) run in
their own venv (``bash bench/peers/setup.sh``), called from here on the same
problem file. Also: planar 3R with many position targets (targets per second).

    .venv/bin/python bench/bench_ik.py [--n 1000] [--sizes 1e4,1e6] [--no-peers]
"""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import arg_parser, fmt_rate, fmt_seconds, print_environment, print_table

import jaxkin as jk

HERE = os.path.dirname(os.path.abspath(__file__))
PEERS_PY = os.path.join(HERE, ".peers", "bin", "python")
POS_TOL, ROT_TOL = 1e-3, np.deg2rad(1.0)


def panda_urdf() -> str:
    root = sysconfig.get_paths()["purelib"]
    return os.path.join(
        root, "cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf"
    )


def judge(model, body: int, q: np.ndarray, targets: np.ndarray, lo, hi, slack=1e-6):
    """Success per target by C MuJoCo's fk: (success, pos_err, rot_err)."""
    import mujoco

    data = mujoco.MjData(model)
    pos = np.empty(len(q))
    rot = np.empty(len(q))
    for i, qi in enumerate(np.asarray(q, np.float64)):
        data.qpos[: len(qi)] = qi
        mujoco.mj_kinematics(model, data)
        pos[i] = np.linalg.norm(data.xpos[body] - targets[i, :3, 3])
        rel = targets[i, :3, :3] @ data.xmat[body].reshape(3, 3).T
        rot[i] = np.arccos(np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0))
    q = np.asarray(q, np.float64)
    inside = np.all((q >= lo - slack) & (q <= hi + slack), -1)
    return (pos < POS_TOL) & (rot < ROT_TOL) & inside, pos, rot


def run_peers(problem_path: str, out_path: str) -> dict | None:
    if not os.path.exists(PEERS_PY):
        print(f"peers: not installed ({PEERS_PY} missing); run `bash bench/peers/setup.sh`\n")
        return None
    cmd = [PEERS_PY, os.path.join(HERE, "peers", "run_peers.py"), "--problem", problem_path]
    proc = subprocess.run(cmd + ["--out", out_path], capture_output=True, text=True)
    if proc.returncode != 0 or not os.path.exists(out_path):
        print("peers: failed\n" + proc.stdout[-2000:] + proc.stderr[-2000:])
        return None
    return dict(np.load(out_path, allow_pickle=False))


def panda_problem(n: int, restarts: int, max_iters: int, peers: bool) -> None:
    import mujoco

    from jaxkin._load import compile_model

    urdf = panda_urdf()
    chain = jk.load(urdf, ee="panda_link8")
    model = compile_model(urdf)
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "panda_link8")
    lo, hi = (np.asarray(x, np.float64) for x in np.asarray(chain.limits).T)
    rng = np.random.default_rng(0)
    q_true = rng.uniform(lo, hi, (n, chain.dof))
    q0 = rng.uniform(lo, hi, (n, chain.dof))
    # targets from C MuJoCo's fk, so the problem does not depend on jaxkin's own fk
    data = mujoco.MjData(model)
    targets = np.tile(np.eye(4), (n, 1, 1))
    for i in range(n):
        data.qpos[: chain.dof] = q_true[i]
        mujoco.mj_kinematics(model, data)
        targets[i, :3, 3] = data.xpos[body]
        targets[i, :3, :3] = data.xmat[body].reshape(3, 3)

    solve = jax.jit(
        lambda t, q: jk.ik(
            chain, t, q, restarts=restarts, max_iters=max_iters, tol=(POS_TOL * 0.5, ROT_TOL * 0.5)
        )
    )
    t32 = jnp.asarray(targets, jnp.float32)
    q32 = jnp.asarray(q0, jnp.float32)
    start = time.perf_counter()
    jax.block_until_ready(solve(t32, q32))
    first = time.perf_counter() - start
    times = []
    for _ in range(3):
        start = time.perf_counter()
        res = jax.block_until_ready(solve(t32, q32))
        times.append(time.perf_counter() - start)
    ok, pos, rot = judge(model, body, np.asarray(res.q), targets, lo, hi, slack=0.0)
    claimed = np.asarray(res.success)
    its = np.asarray(res.iterations)
    rows = [
        [
            f"jaxkin lm (f32, restarts={restarts}, max_iters={max_iters})",
            fmt_seconds(min(times)),
            f"{100 * ok.mean():.1f} %",
            f"{1e3 * np.median(pos):.3g} mm",
            "1.00",
        ]
    ]
    print(
        f"jaxkin: first call (trace + compile + run) {fmt_seconds(first)}; "
        f"steady {', '.join(fmt_seconds(t) for t in times)}; iterations mean {its.mean():.1f}, "
        f"max {its.max()}; claimed success {100 * claimed.mean():.1f} % "
        f"(agrees with the independent check for {100 * np.mean(claimed == ok):.1f} %)"
    )
    if peers:
        with tempfile.TemporaryDirectory() as tmp:
            prob = os.path.join(tmp, "problem.npz")
            np.savez(
                prob, urdf=urdf, ee="panda_link8", T=targets, q0=q0, lower=lo, upper=hi,
                pos_tol=POS_TOL, rot_tol=ROT_TOL,
            )  # fmt: skip
            out = run_peers(prob, os.path.join(tmp, "peers.npz"))
        for key in ("rtb", "ptk"):
            if out is None or f"q_{key}" not in out:
                continue
            ok_p, pos_p, _ = judge(model, body, out[f"q_{key}"], targets, lo, hi)
            t = float(out[f"time_{key}"])
            rows.append(
                [
                    f"{key}: {out[f'config_{key}']}"[:90],
                    fmt_seconds(t),
                    f"{100 * ok_p.mean():.1f} %",
                    f"{1e3 * np.median(pos_p):.3g} mm",
                    f"{t / min(times):.2f}",
                ]
            )
    print_table(
        ["solver", "steady time", "success", "median pos error", "peer time / jaxkin"],
        rows,
        title=f"Panda IK, {n} targets, 1 mm / 1 deg, random starts",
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
    parser.add_argument("--n", type=int, default=1000, help="Panda targets (default 1000)")
    parser.add_argument("--restarts", type=int, default=16)
    parser.add_argument("--max-iters", type=int, default=15)
    parser.add_argument("--no-peers", action="store_true", help="skip the peer solvers")
    args = parser.parse_args(argv)
    print_environment()
    panda_problem(args.n, args.restarts, args.max_iters, peers=not args.no_peers)
    planar_throughput(args.sizes)
    return 0


if __name__ == "__main__":
    sys.exit(main())
