"""Spatial kernels on the Franka Panda: fk, the end-effector pose and Jacobian, the IK residual.

For each batch size it prints the compile time (``jax.jit(f).lower(...).compile()``)
and the steady time (best and median of interleaved calls, each waited for with
``block_until_ready``) of:

- ``end_effector``: `jk.end_effector` (the floor: one pass of the joint recursion);
- ``fk``: `jk.fk`, all n+1 frames;
- ``jacobian``: `jk.jacobian`, the end effector's geometric Jacobian;
- ``ee_pose_jacobian``: ``chain._ee_pose_jacobian``, what every IK iteration calls;
- ``residual``: ``jaxkin._ik.residual.residual(chain, "pose", T, q)`` (pose error and Jacobian);

next to C MuJoCo's ``mj_kinematics`` + ``mj_jacBody`` called from a Python loop on the
same model. Options: ``--ik`` also times one iteration of `jk.ik` (Levenberg-Marquardt,
256 lanes), ``--fresh`` the first call of ``jit(fk, jacobian)`` in a new process.

Run: ``python bench/bench_kernels.py [--sizes 1e3,1e4] [--dtype float32] [--ik] [--fresh]``
"""

from __future__ import annotations

import os
import subprocess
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
    panda_urdf,
    print_environment,
    print_table,
    time_interleaved,
)

import jaxkin as jk  # noqa: E402
from jaxkin._ik.residual import residual  # noqa: E402
from jaxkin._model.load import compile_model  # noqa: E402


def panda_path() -> str:
    return panda_urdf()


def load_panda(dtype):
    chain = jk.load(panda_path(), ee="panda_link8")
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), chain)


def random_q(chain, size, seed=0):
    lim = np.asarray(chain.limits, np.float64)
    q = np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], (size, chain.dof))
    return jnp.asarray(q, chain.limits.dtype)


KERNELS = {
    "end_effector": lambda c, q, T: jk.end_effector(c, q),
    "fk": lambda c, q, T: jk.fk(c, q),
    "jacobian": lambda c, q, T: jk.jacobian(c, q),
    "ee_pose_jacobian": lambda c, q, T: c._ee_pose_jacobian(q),
    "residual": lambda c, q, T: residual(c, "pose", T, q),
}


def check_against_mujoco(chain, model, q) -> tuple[float, float]:
    """Largest |pose| and |Jacobian| differences from MuJoCo over the configurations q."""
    import mujoco

    data = mujoco.MjData(model)
    adr = [model.jnt_qposadr[model.joint(n).id] for n in chain.joint_names]
    cols = [model.jnt_dofadr[model.joint(n).id] for n in chain.joint_names]
    body = model.body(chain.ee).id
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    pose, jac = jax.jit(lambda c, q: c._ee_pose_jacobian(q))(chain, q)
    pose, jac = np.asarray(pose, np.float64), np.asarray(jac, np.float64)
    dpose = djac = 0.0
    for b, qb in enumerate(np.asarray(q, np.float64)):
        data.qpos[adr] = qb
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_jacBody(model, data, jacp, jacr, body)
        ref = np.eye(4)
        ref[:3, :3] = data.xmat[body].reshape(3, 3)
        ref[:3, 3] = data.xpos[body]
        dpose = max(dpose, np.abs(pose[b] - ref).max())
        djac = max(djac, np.abs(jac[b] - np.concatenate([jacp[:, cols], jacr[:, cols]])).max())
    return dpose, djac


def time_mujoco(chain, model, q, budget_s=2.0) -> float:
    """Seconds per configuration of mj_kinematics + mj_jacBody in a Python loop."""
    import mujoco

    data = mujoco.MjData(model)
    adr = [model.jnt_qposadr[model.joint(n).id] for n in chain.joint_names]
    body = model.body(chain.ee).id
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    qs = np.asarray(q, np.float64)
    best = np.inf
    start_all = time.perf_counter()
    while time.perf_counter() - start_all < budget_s:
        start = time.perf_counter()
        for qb in qs:
            data.qpos[adr] = qb
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)  # mj_jac reads cdof and subtree_com from here
            mujoco.mj_jacBody(model, data, jacp, jacr, body)
        best = min(best, (time.perf_counter() - start) / len(qs))
    return best


def time_ik_iteration(chain, lanes=256, iters=(5, 45)) -> tuple[float, float]:
    """(compile seconds, seconds per loop iteration) of `jk.ik` (LM) on `lanes` targets.

    Targets are poses of random configurations with a tolerance no solver reaches, so
    every lane iterates; the cost of one iteration is the difference of two runs with
    different `max_iters`, divided by the difference of their iteration counts.
    """
    target = jk.end_effector(chain, random_q(chain, lanes, seed=1))
    times, counts = [], []
    compile_s = None
    for m in iters:
        run = jax.jit(lambda c, t, m=m: jk.ik(c, t, tol=1e-30, max_iters=m))
        start = time.perf_counter()
        res = jax.block_until_ready(run(chain, target))
        if compile_s is None:
            compile_s = time.perf_counter() - start
        best = np.inf
        for _ in range(5):
            start = time.perf_counter()
            res = jax.block_until_ready(run(chain, target))
            best = min(best, time.perf_counter() - start)
        times.append(best)
        counts.append(int(np.max(np.asarray(res.iterations))))
    return compile_s, (times[1] - times[0]) / max(counts[1] - counts[0], 1)


FRESH = """
import time, jax, jax.numpy as jnp, numpy as np, sys
sys.path.insert(0, {bench!r})
from bench_kernels import load_panda, random_q
import jaxkin as jk
chain = load_panda(jnp.{dtype})
q = random_q(chain, 1000)
start = time.perf_counter()
jax.block_until_ready(jax.jit(lambda c, q: (jk.fk(c, q), jk.jacobian(c, q)))(chain, q))
print(time.perf_counter() - start)
"""


def fresh_first_call(dtype: str) -> float:
    """Seconds of the first call of jit(fk, jacobian) at batch 1000, in a new process."""
    code = FRESH.format(bench=os.path.dirname(os.path.abspath(__file__)), dtype=dtype)
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    return float(out.split()[-1])


def main(argv=None) -> None:
    parser = arg_parser(__doc__.splitlines()[0], sizes=(1000, 10000))
    parser.add_argument("--dtype", default="float32", choices=["float32", "float64"])
    parser.add_argument("--ik", action="store_true", help="time one jk.ik iteration too")
    parser.add_argument("--fresh", action="store_true", help="first call in a new process")
    args = parser.parse_args(argv)
    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    dtype = getattr(jnp, args.dtype)
    print_environment()
    chain = load_panda(dtype)
    model = compile_model(panda_path())
    print(f"Panda ({chain.joints}, ee {chain.ee!r}), {args.dtype}\n")

    dpose, djac = check_against_mujoco(chain, model, random_q(chain, 20, seed=5))
    print(f"vs MuJoCo at 20 configurations: |pose| <= {dpose:.1e}, |Jacobian| <= {djac:.1e}\n")
    per_config_mj = time_mujoco(chain, model, random_q(chain, 1000))

    for size in args.sizes:
        q = random_q(chain, size)
        target = jk.end_effector(chain, random_q(chain, size, seed=1))
        compiled, calls = {}, {}
        for name, f in KERNELS.items():
            fn, seconds = compile_jit(f, chain, q, target)
            compiled[name] = seconds
            calls[name] = lambda fn=fn, q=q, target=target: fn(chain, q, target)
        timings = time_interleaved(calls, runs=args.runs, budget_s=30.0)
        floor = timings["end_effector"].best_s
        rows = [
            [
                name,
                fmt_seconds(compiled[name]),
                fmt_seconds(t.best_s),
                fmt_seconds(t.median_s),
                fmt_seconds(t.best_s / size),
                f"{t.best_s / floor:.2f}",
            ]
            for name, t in timings.items()
        ]
        rows.append(
            ["MuJoCo mj_kinematics+mj_jacBody (Python loop)", "-",
             fmt_seconds(per_config_mj * size), "-", fmt_seconds(per_config_mj),
             f"{per_config_mj * size / floor:.2f}"]
        )  # fmt: skip
        print_table(
            ["kernel", "compile", "best", "median", "per config", "x end_effector"],
            rows,
            title=f"batch {size} ({timings['end_effector'].runs} interleaved runs each)",
        )
    if args.ik:
        compile_s, per_iter = time_ik_iteration(chain)
        print(f"jk.ik (lm, 256 lanes): first call {fmt_seconds(compile_s)}, "
              f"one iteration {fmt_seconds(per_iter)}\n")  # fmt: skip
    if args.fresh:
        print(f"fresh process: first call of jit(fk, jacobian), batch 1000: "
              f"{fmt_seconds(fresh_first_call(args.dtype))}")  # fmt: skip


if __name__ == "__main__":
    main()
