"""IK of kinematic trees (issue 20): a dual-arm robot and a floating-base humanoid.

Run from the repository root:

    python bench/bench_tree.py [--n 1000] [--restarts 32] [--runs 5] [--only dual,floating]

- dual: Baxter (example-robot-data's URDF), end effectors left_gripper and right_gripper,
  14 joints. N random reachable pose pairs (C MuJoCo's fk of random in-limit
  configurations) from random in-limit starts, float32. Rows, each a jitted call timed in
  turn with the others (compile timed apart): the tree solved by its independent parts
  (`jaxkin._ik.parts.solve_parts` with `jk.ik`), the call a user writes (`jk.ik(tree, ...)`,
  which solves the independent parts apart itself), and the two arms as two serial chains
  (`jk.load(..., ee=one)`) solved one after the other in one call, the issue's reference
  (goal: the tree within 2.5x of it, and >= 99.9 % of pairs within 1 mm / 1 deg on both
  arms).
- floating: the Unitree G1 (29 joints) with a free joint on its pelvis (an MJCF written
  through MjSpec), hands and ankle-roll links as end effectors, 35 degrees of freedom.
  Targets: C MuJoCo's fk of configurations sampled within the joint limits, the base at a
  uniform position in +-0.5 m and roll, pitch, yaw uniform in +-pi; q0: the model's qpos0
  for the joints, zeros for the base (goal: >= 99 % within 1 mm / 1 deg on all four).

Success is judged by C MuJoCo (`mj_kinematics` on the model jaxkin compiles,
`jaxkin._model.load.compile_model`): every end effector within 1 mm and 1 degree, the
joints within their limits (+- 1e-6, a limit rounded to float32).
"""

from __future__ import annotations

import argparse
import os
import sys

import jax
import mujoco
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import (  # noqa: E402
    ROBOTS,
    compile_jit,
    fmt_seconds,
    print_environment,
    print_table,
    robot_file,
    time_interleaved,
)

import jaxkin as jk  # noqa: E402
from jaxkin._ik.parts import solve_parts  # noqa: E402
from jaxkin._model.load import compile_model, prepare_urdf, read_source  # noqa: E402

POS_TOL, ROT_TOL = 1e-3, np.deg2rad(1.0)
LIMIT_SLACK = 1e-6
BAXTER_TAIL = f"{ROBOTS}/baxter_description/urdf/baxter.urdf"
G1_TAIL = f"{ROBOTS}/g1_description/urdf/g1_29dof_rev_1_0.urdf"
ARMS = ["left_gripper", "right_gripper"]
G1_EES = ["left_rubber_hand", "right_rubber_hand", "left_ankle_roll_link", "right_ankle_roll_link"]
#: the sampled floating base: position within +-BASE_POS m, roll, pitch, yaw within +-pi
BASE_POS = 0.5


def g1_floating_mjcf(urdf: str) -> str:
    """The G1 URDF as MJCF text with a free joint "root" on its pelvis (MjSpec)."""
    root, _, _ = read_source(urdf)
    spec = mujoco.MjSpec.from_string(prepare_urdf(root))
    spec.body("pelvis").add_freejoint(name="root")
    spec.compiler.boundmass = 1e-9
    spec.compiler.boundinertia = 1e-12
    spec.compile()
    return spec.to_xml()


def _rot(axis: int, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


class MjJudge:
    """C MuJoCo's end-effector poses of a tree's independent joints (no coupled joints),
    a floating base's six as position and R = Rz(q5) Ry(q4) Rx(q3) (the documented
    convention)."""

    def __init__(self, source: str, tree):
        assert len(tree.full_joint_names) == tree.dof, "coupled joints are not judged here"
        self.m = compile_model(source)
        self.d = mujoco.MjData(self.m)
        m, obj = self.m, mujoco.mjtObj
        self.free = mujoco.mj_name2id(m, obj.mjOBJ_JOINT, tree.floating) if tree.floating else -1
        start = 6 if tree.floating else 0
        ids = [mujoco.mj_name2id(m, obj.mjOBJ_JOINT, n) for n in tree.joint_names[start:]]
        assert min(ids, default=0) >= 0
        self.adr = np.array([m.jnt_qposadr[j] for j in ids], np.int64)
        self.start = start
        self.ees = []
        for name in tree.ee_names:
            body = mujoco.mj_name2id(m, obj.mjOBJ_BODY, name)
            site = mujoco.mj_name2id(m, obj.mjOBJ_SITE, name)
            self.ees.append(("body", body) if body >= 0 else ("site", site))
        self.lo, self.hi = (np.asarray(tree.limits[:, i], np.float64) for i in (0, 1))

    def qpos(self, q) -> np.ndarray:
        qpos = self.m.qpos0.copy()
        qpos[self.adr] = q[self.start :]
        if self.free >= 0:
            a = self.m.jnt_qposadr[self.free]
            qpos[a : a + 3] = q[:3]
            rot = _rot(2, q[5]) @ _rot(1, q[4]) @ _rot(0, q[3])
            mujoco.mju_mat2Quat(qpos[a + 3 : a + 7], rot.ravel())
        return qpos

    def poses(self, q) -> np.ndarray:
        """(B, k, 4, 4) end-effector poses of q (B, n), float64."""
        q = np.asarray(q, np.float64)
        out = np.zeros((len(q), len(self.ees), 4, 4))
        out[..., 3, 3] = 1.0
        for b, qb in enumerate(q):
            self.d.qpos[:] = self.qpos(qb)
            mujoco.mj_kinematics(self.m, self.d)
            for i, (kind, idx) in enumerate(self.ees):
                if kind == "body":
                    pos, mat = self.d.xpos[idx], self.d.xmat[idx]
                else:
                    pos, mat = self.d.site_xpos[idx], self.d.site_xmat[idx]
                out[b, i, :3, :3], out[b, i, :3, 3] = mat.reshape(3, 3), pos
        return out

    def judge(self, q, targets):
        """(success (B,), pos (B, k) m, rot (B, k) rad): every end effector within 1 mm /
        1 deg and the joints within their limits."""
        q = np.asarray(q, np.float64)
        got = self.poses(q)
        pos = np.linalg.norm(got[..., :3, 3] - targets[..., :3, 3], axis=-1)
        m = np.swapaxes(got[..., :3, :3], -1, -2) @ targets[..., :3, :3]
        cos = np.clip(0.5 * (np.trace(m, axis1=-2, axis2=-1) - 1.0), -1.0, 1.0)
        skew = m - np.swapaxes(m, -1, -2)
        axial = np.stack([skew[..., 2, 1], skew[..., 0, 2], skew[..., 1, 0]])
        sin = 0.5 * np.linalg.norm(axial, axis=0)
        rot = np.arctan2(sin, cos)
        inside = np.all((q >= self.lo - LIMIT_SLACK) & (q <= self.hi + LIMIT_SLACK), -1)
        ok = np.all((pos < POS_TOL) & (rot < ROT_TOL), -1) & inside & np.all(np.isfinite(q), -1)
        return ok, pos, rot


def _row(label, compile_s, timing, ok, pos, res_success, its, ref_best):
    return [
        label,
        fmt_seconds(compile_s),
        fmt_seconds(timing.best_s),
        fmt_seconds(timing.median_s),
        f"{100 * ok.mean():.2f} %",
        f"{1e3 * np.median(pos):.2g} mm",
        f"{np.mean(np.asarray(res_success) == ok) * 100:.1f} %",
        f"{np.mean(its):.0f} / {np.max(its)}",
        "-" if ref_best is None else f"{timing.best_s / ref_best:.2f}",
    ]


HEADERS = [
    "call", "compile", "steady (best)", "median", "success (C MuJoCo)", "median pos error",
    "res.success agrees", "iterations mean / max", "time / two chains",
]  # fmt: skip


def dual_arm(args) -> None:
    urdf = robot_file(BAXTER_TAIL, "JAXKIN_BAXTER_URDF")
    tree = jk.load(urdf, ee=ARMS)
    chains = [jk.load(urdf, ee=name) for name in ARMS]
    cols = [np.array([tree.joint_names.index(n) for n in c.joint_names]) for c in chains]
    judge = MjJudge(urdf, tree)
    rng = np.random.default_rng(0)
    q_true = rng.uniform(judge.lo, judge.hi, (args.n, tree.dof))
    q0 = rng.uniform(judge.lo, judge.hi, (args.n, tree.dof)).astype(np.float32)
    targets = judge.poses(q_true)
    t32 = targets.astype(np.float32)
    restarts = args.restarts

    def parts(t, q):
        return solve_parts(jk.ik, tree, t, q, restarts=restarts)

    def whole(t, q):
        return jk.ik(tree, t, q, restarts=restarts)

    def two_chains(t, q):
        return [jk.ik(c, t[:, i], q[:, cols[i]], restarts=restarts) for i, c in enumerate(chains)]

    calls = {
        f"tree by parts: solve_parts(jk.ik, tree, T, q0, restarts={restarts})": parts,
        f"tree: jk.ik(tree, T, q0, restarts={restarts})": whole,
        f"two chains: jk.ik(arm, T[:, i], q0[:, arm], restarts={restarts}), in turn": two_chains,
    }
    compiled, compile_s = {}, {}
    for label, f in calls.items():
        compiled[label], compile_s[label] = compile_jit(f, t32, q0)
    timings = time_interleaved(
        {label: (lambda c=c: c(t32, q0)) for label, c in compiled.items()}, runs=args.runs
    )
    ref = list(calls)[2]
    rows, summary = [], {}
    for label, c in compiled.items():
        res = c(t32, q0)
        if isinstance(res, list):  # the two chains: q reassembled, success of both
            q = np.zeros((args.n, tree.dof), np.float32)
            for i, r in enumerate(res):
                q[:, cols[i]] = np.asarray(r.q)
            claimed = np.logical_and(*[np.asarray(r.success) for r in res])
            its = sum(np.asarray(r.iterations) for r in res)
        else:
            q, claimed, its = res.q, res.success, np.asarray(res.iterations)
        ok, pos, _ = judge.judge(q, targets)
        summary[label] = ok.mean()
        rows.append(_row(label, compile_s[label], timings[label], ok, pos, claimed, its,
                         timings[ref].best_s))  # fmt: skip
    print_table(
        HEADERS, rows,
        title=f"Baxter, both grippers: IK of {args.n} random reachable pose pairs, random "
        f"in-limit starts, float32, judged by C MuJoCo at 1 mm / 1 deg on both arms "
        f"({jax.devices()[0]})",
    )  # fmt: skip
    head = list(calls)[0]
    print(
        f"dual-arm headline (tree by parts): {100 * summary[head]:.2f} % (goal >= 99.9 %), "
        f"{timings[head].best_s / timings[ref].best_s:.2f}x the two chains' time (goal <= 2.5x)\n",
        flush=True,
    )


def floating(args) -> None:
    urdf = robot_file(G1_TAIL, "JAXKIN_G1_URDF")
    source = g1_floating_mjcf(urdf)
    tree = jk.load(source, ee=G1_EES, floating_base=True)
    judge = MjJudge(source, tree)
    rng = np.random.default_rng(1)
    lo = np.concatenate([np.full(3, -BASE_POS), np.full(3, -np.pi), judge.lo[6:]])
    hi = np.concatenate([np.full(3, BASE_POS), np.full(3, np.pi), judge.hi[6:]])
    q_true = rng.uniform(lo, hi, (args.n, tree.dof))
    targets = judge.poses(q_true)
    q0 = np.zeros(tree.dof, np.float32)
    q0[6:] = judge.m.qpos0[judge.adr]
    t32 = targets.astype(np.float32)
    restarts = args.restarts

    def solve(t):
        return jk.ik(tree, t, q0, restarts=restarts)

    compiled, compile_s = compile_jit(solve, t32)
    timing = time_interleaved({"g1": lambda: compiled(t32)}, runs=args.runs)["g1"]
    res = compiled(t32)
    ok, pos, _ = judge.judge(res.q, targets)
    label = f"jk.ik(tree, T, q0, restarts={restarts})"
    row = _row(label, compile_s, timing, ok, pos, res.success, np.asarray(res.iterations), None)
    print_table(
        HEADERS[:-1], [row[:-1]],
        title=f"G1 on a floating base ({tree.dof} dof), hands and feet: IK of {args.n} sampled "
        f"configurations' poses (base within +-{BASE_POS} m, any orientation) from qpos0, "
        f"float32, judged by C MuJoCo at 1 mm / 1 deg on all four ({jax.devices()[0]})",
    )  # fmt: skip
    print(f"floating-base headline: {100 * ok.mean():.2f} % (goal >= 99 %)\n", flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000, help="targets (default %(default)s)")
    parser.add_argument("--restarts", type=int, default=32, help="(default %(default)s)")
    parser.add_argument("--runs", type=int, default=5, help="timed calls (default %(default)s)")
    parser.add_argument("--only", default="dual,floating", help="sections (default %(default)s)")
    args = parser.parse_args(argv)
    print_environment()
    only = {s.strip() for s in args.only.split(",")}
    if "dual" in only:
        dual_arm(args)
    if "floating" in only:
        floating(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
