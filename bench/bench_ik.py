"""Inverse kinematics benchmark: jaxkin against its peers, on the same problems, in one run.

The problems (issue 18's): N target poses from fk of random in-limit configurations and
random in-limit starting guesses, for each robot of ``--robots``:

- ``panda``: the Franka Panda (7 joints), example-robot-data's URDF, end link panda_link8;
- ``ur5``: the Universal Robots UR5 (6 joints; example-robot-data ships no e-series arm),
  end link tool0. jaxkin loads it from an MJCF that MuJoCo writes from the URDF at bench
  time; the bench asserts that this MJCF chain's fk (float64) equals the URDF's NumPy fk.

Success = position error < 1 mm and rotation error < 1 degree with the joints inside the
limits (+- 1e-6, the float32 rounding of a limit), judged for every solver by one
independent fk: NumPy, read from the URDF (bench/peers/run_peers.py's ``UrdfChain``). The
peers (roboticstoolbox's C++ ``ik_LM`` in a loop, the reference of the issue, and
pytorch_kinematics' batched ``PseudoInverseIK``) run in their own venv (``bash
bench/peers/setup.sh``) on the URDF, on the same targets and starts, in the same run.

Rows: the headline is the call a user writes, ``jk.ik(chain, T, q0, restarts=32)`` with
every other argument at its default (``--defaults 32,7`` adds default calls with other
restart counts); tuned calls (``--tuned R:M[:MM:DEG]``, and ``--restarts/--max-iters``) are
separate rows. Each jaxkin row is the call as a user writes it, on device arrays (its
"compile" column is its first call in this process: trace, compile and run), its steady
calls waited for; ``--jitted`` adds the headline call inside a `jax.jit` of the caller's
(where jk.ik's program is part of the caller's, compiled with the caller's options: on a
CPU its loop's fusions may be split across threads; `jaxkin._ik.plan.split`). The first
call of the default call is also timed in fresh processes, so that nothing is compiled
yet (no persistent compilation cache). Also: planar 3R with many position targets
(targets per second).

    .venv/bin/python bench/bench_ik.py [--robots panda,ur5] [--n 1000] [--no-peers]

On the GPU machine (bench/README.md): ``--robots panda --peers ptk --ptk-device cuda
--ptk-dtype float32 --ptk-retries 10,32 --peers-python python3``.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET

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
    time_calls,
    ur5_urdf,
)

import jaxkin as jk
from jaxkin._ik import config

HERE = os.path.dirname(os.path.abspath(__file__))
PEERS_PY = os.path.join(HERE, ".peers", "bin", "python")
POS_TOL, ROT_TOL = 1e-3, np.deg2rad(1.0)
#: joints may end this far outside the limits (rad or m): a limit rounded to float32
LIMIT_SLACK = 1e-6
#: the tolerance of the tuned rows unless given: half the judged one (mm, deg)
TUNED_TOL = (0.5, 0.5)
#: the MJCF chain's fk (float64) against the URDF's NumPy fk, at random q
MJCF_FK_TOL = 1e-9
#: --fused: the kernels to time (`jaxkin._ik.config.Settings.kernel`; None: by backend)
FUSED_VARIANTS = {"auto": (None,), "on": ("fused",), "off": ("xla",), "both": ("fused", "xla")}


sys.path.insert(0, os.path.join(HERE, "peers"))
from run_peers import UrdfChain, pose_errors  # noqa: E402  (NumPy, from the URDF; no jax)

# -- problems ---------------------------------------------------------------------------------


@dataclasses.dataclass
class Problem:
    """One IK problem: jaxkin's chain, the independent reference and the peers' URDF.

    `chain` is what jaxkin solves, `ref` (the URDF's NumPy fk) judges every solver, `urdf`
    and `ee` are what the peers load; `lo`, `hi` (n,) are the URDF's joint limits (rad).
    """

    name: str
    label: str
    chain: object
    ref: UrdfChain
    urdf: str
    ee: str
    lo: np.ndarray
    hi: np.ndarray

    def sample(self, n: int, seed: int = 0):
        """(targets (n, 4, 4) by the NumPy fk of random in-limit q, starts (n, dof))."""
        rng = np.random.default_rng(seed)
        q_true = rng.uniform(self.lo, self.hi, (n, self.ref.dof))
        q0 = rng.uniform(self.lo, self.hi, (n, self.ref.dof))
        return self.ref.fk(q_true), q0


def urdf_problem(name: str, label: str, chain, urdf: str, ee: str) -> Problem:
    """A `Problem` of `chain`, judged by the NumPy fk of `urdf` from its root to `ee`."""
    ref = UrdfChain(urdf, ee)
    if ref.dof != chain.dof:
        raise SystemExit(f"{name}: the URDF chain has {ref.dof} joints, jaxkin's {chain.dof}")
    return Problem(name, label, chain, ref, urdf, ee, ref.lower, ref.upper)


def mjcf_from_urdf(urdf: str, folder: str) -> str:
    """An MJCF file in `folder` that MuJoCo writes from `urdf` (its path).

    MuJoCo compiles the URDF (`jaxkin._model.load.compile_model`: meshes dropped, fixed
    links kept as bodies) and saves the model as MJCF (`mujoco.mj_saveLastXML`). It writes
    numbers with 6 significant digits; the joint ranges are then rewritten from the URDF at
    full precision, so that both files bound the joints alike (the bench judges by the
    URDF's limits).
    """
    import mujoco

    from jaxkin._model.load import compile_model

    model = compile_model(urdf)
    path = os.path.join(folder, os.path.splitext(os.path.basename(urdf))[0] + ".xml")
    mujoco.mj_saveLastXML(path, model)
    limits = {}
    for joint in ET.parse(urdf).getroot().iter("joint"):
        lim = joint.find("limit")
        if lim is not None and {"lower", "upper"} <= set(lim.attrib):
            limits[joint.get("name")] = (lim.get("lower"), lim.get("upper"))
    tree = ET.parse(path)
    for joint in tree.getroot().iter("joint"):
        if joint.get("name") in limits and joint.get("range") is not None:
            joint.set("range", " ".join(limits[joint.get("name")]))
    tree.write(path)
    return path


def check_same_robot(mjcf: str, ee: str, ref: UrdfChain, seed: int = 3) -> float:
    """Max |T_mjcf - T_urdf| over 64 random in-limit q: jaxkin's fk of the MJCF chain in
    float64 against the URDF's NumPy fk. Asserts it is under `MJCF_FK_TOL`, and that the
    chain's limits are the URDF's."""
    q = np.random.default_rng(seed).uniform(ref.lower, ref.upper, (64, ref.dof))
    with jax.enable_x64(True):
        chain = jk.load(mjcf, ee=ee)
        dev = float(np.max(np.abs(np.asarray(jk.end_effector(chain, q)) - ref.fk(q))))
        lim = np.asarray(chain.limits, np.float64)
    assert dev < MJCF_FK_TOL, f"{mjcf}: fk differs from the URDF's by {dev:.2e}"
    assert np.allclose(lim, np.stack([ref.lower, ref.upper], -1), rtol=0, atol=1e-12), lim
    return dev


def make_problem(name: str, args=None, check: bool = True) -> Problem:
    """The `Problem` named `name` ("panda" or "ur5"), with `--unroll` applied."""
    if name == "panda":
        urdf, ee = panda_urdf(), "panda_link8"
        chain, label = jk.load(urdf, ee=ee), "Panda (7 joints, URDF)"
    elif name == "ur5":
        urdf, ee = ur5_urdf(), "tool0"
        with tempfile.TemporaryDirectory() as tmp:
            mjcf = mjcf_from_urdf(urdf, tmp)
            chain = jk.load(mjcf, ee=ee)
            label = "UR5 (6 joints, MJCF written by MuJoCo from the URDF)"
            if check:
                ref = UrdfChain(urdf, ee)
                dev = check_same_robot(mjcf, ee, ref)
                label += f"; MJCF fk = URDF fk to {dev:.1e} (float64)"
    else:
        raise SystemExit(f"--robots: unknown robot {name!r}; known: {', '.join(ROBOTS)}")
    if args is not None:
        chain = apply_unroll_option(args, chain)
    return urdf_problem(name, label, chain, urdf, ee)


ROBOTS = ("panda", "ur5")


# -- judging ----------------------------------------------------------------------------------


def judge(ref: UrdfChain, q, targets, lo, hi, slack=LIMIT_SLACK):
    """Success per target by an independent NumPy fk of the URDF: (success, pos, rot)."""
    q = np.asarray(q, np.float64)
    pos, rot = pose_errors(ref.fk(q), targets)
    inside = np.all((q >= lo - slack) & (q <= hi + slack), -1) & np.all(np.isfinite(q), -1)
    return (pos < POS_TOL) & (rot < ROT_TOL) & inside, pos, rot


def status_names() -> dict[int, str]:
    """{code: name} of `jk.IKStatus` (an enum or a class of int constants); {} before it
    exists."""
    kind = getattr(jk, "IKStatus", None)
    if kind is None:
        return {}
    try:
        return {int(m.value): m.name for m in kind}
    except TypeError:  # not an enum: a namespace of constants
        return {int(v): k for k, v in vars(kind).items() if k.isupper() and isinstance(v, int)}


def status_histogram(res, ok) -> str:
    """Counts of `res.status` codes ("-" where `IKResult` has no status), and how many of
    those marked converged fail the independent check."""
    status = getattr(res, "status", None)
    if status is None:
        return "-"
    codes = np.asarray(status).reshape(-1)
    names = status_names()
    counts = collections.Counter(codes.tolist())
    text = ", ".join(f"{names.get(c, c)} {counts[c]}" for c in sorted(counts))
    converged = [c for c, n in names.items() if n == "CONVERGED"]
    if converged:
        bad = int(np.sum((codes == converged[0]) & ~ok))
        text += f" (converged but failing: {bad})"
    return text


def agreement(claimed, ok) -> str:
    """How often `res.success` matches the independent check, and how it errs."""
    wrong_yes = int(np.sum(claimed & ~ok))
    wrong_no = int(np.sum(~claimed & ok))
    return f"{100 * np.mean(claimed == ok):.2f} % ({wrong_yes} claimed but fail, {wrong_no} missed)"


# -- jaxkin's rows ----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Call:
    """One jaxkin call: `restarts`, and None (the default) or tuned `max_iters` and `tol`
    (m, rad)."""

    restarts: int
    max_iters: int | None = None
    tol: tuple[float, float] | None = None

    @property
    def default(self) -> bool:
        return self.max_iters is None and self.tol is None

    def kwargs(self) -> dict:
        out = {"restarts": self.restarts}
        if self.max_iters is not None:
            out["max_iters"] = self.max_iters
        if self.tol is not None:
            out["tol"] = self.tol
        return out

    def label(self) -> str:
        if self.default:
            return f"jk.ik(chain, T, q0, restarts={self.restarts}) (defaults)"
        parts = [f"restarts={self.restarts}"]
        if self.max_iters is not None:
            parts.append(f"max_iters={self.max_iters}")
        if self.tol is not None:
            parts.append(f"tol=({1e3 * self.tol[0]:.3g} mm, {np.rad2deg(self.tol[1]):.3g} deg)")
        return "tuned: " + ", ".join(parts)


def parse_tuned(text: str) -> list[Call]:
    """`R:M[:MM[:DEG]]` items, comma-separated: restarts, max_iters and the tolerance in
    mm and degrees (default 0.5 mm, 0.5 deg)."""
    calls = []
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        parts = item.split(":")
        if not 2 <= len(parts) <= 4:
            raise SystemExit(f"--tuned: expected R:M[:MM[:DEG]], got {item!r}")
        mm, deg = (float(p) for p in (parts[2:] + [str(t) for t in TUNED_TOL][len(parts) - 2 :]))
        calls.append(Call(int(parts[0]), int(parts[1]), (1e-3 * mm, float(np.deg2rad(deg)))))
    return calls


def solve_row(args, prob: Problem, call: Call, fused, targets, q0, jitted=False) -> dict:
    """Time one jaxkin call as a user writes it (`jk.ik(...)` on device arrays; "compile"
    is its first call: trace, compile and run), or under a `jax.jit` of the caller's own
    (`jitted`; "compile" is the lowering and compile alone); judge its answers."""
    t32 = jnp.asarray(targets, jnp.float32)
    q32 = jnp.asarray(q0, jnp.float32)
    kw = call.kwargs()

    def solve(t, q):
        return jk.ik(prob.chain, t, q, **kw)

    with config.settings(**args.settings, kernel=fused):  # read when jk.ik is called
        start = time.perf_counter()
        if jitted:
            solve = jax.jit(solve).lower(t32, q32).compile()
        else:
            jax.block_until_ready(solve(t32, q32))
        compile_s = time.perf_counter() - start
        timing = time_calls(solve, t32, q32, runs=args.runs, compile_s=compile_s)
        res = jax.block_until_ready(solve(t32, q32))
    ok, pos, rot = judge(prob.ref, res.q, targets, prob.lo, prob.hi)
    strict = judge(prob.ref, res.q, targets, prob.lo, prob.hi, slack=0.0)[0]
    claimed = np.asarray(res.success)
    its = np.asarray(res.iterations)
    name = {None: "", "fused": ", fused kernel", "xla": ", XLA loop"}[fused]
    label = call.label() + name + (", under the caller's jax.jit" if jitted else "")
    print(
        f"{prob.name}: {label}, {len(targets)} targets: compile {fmt_seconds(compile_s)}; "
        f"steady best {fmt_seconds(timing.best_s)}, median {fmt_seconds(timing.median_s)} "
        f"({timing.runs} runs, cpu {fmt_seconds(timing.cpu_s)}); success {100 * ok.mean():.2f} "
        f"% ({100 * strict.mean():.2f} % with exact limits); iterations mean {its.mean():.1f}, "
        f"max {its.max()}; res.success {100 * claimed.mean():.2f} %, agrees with the "
        f"independent check for {agreement(claimed, ok)}; status {status_histogram(res, ok)}",
        flush=True,
    )
    return dict(
        label=label, compile_s=compile_s, best_s=timing.best_s, median_s=timing.median_s,
        ok=ok, pos=pos, agree=agreement(claimed, ok), status=status_histogram(res, ok),
        its=f"{its.mean():.1f} / {its.max()}",
        headline=call.default and call is args.calls[0] and not jitted,
    )  # fmt: skip


# -- the peers --------------------------------------------------------------------------------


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


def peer_rows(args, prob: Problem, targets, q0) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "problem.npz")
        np.savez(
            path, urdf=prob.urdf, ee=prob.ee, T=targets, q0=q0, lower=prob.lo, upper=prob.hi,
            pos_tol=POS_TOL, rot_tol=ROT_TOL,
        )  # fmt: skip
        for i, retries in enumerate(args.ptk_retries):
            peers = (
                args.peers
                if i == 0
                else ",".join(  # rtb once: retries are ptk's
                    p for p in args.peers.split(",") if p.strip() != "rtb"
                )
            )
            if not peers:
                continue
            out_path = os.path.join(tmp, f"peers{retries}.npz")
            out = run_peers(_with(args, peers=peers), path, out_path, retries)
            for key in ("rtb", "ptk"):
                if out is None or f"q_{key}" not in out:
                    continue
                ok, pos, _ = judge(prob.ref, out[f"q_{key}"], targets, prob.lo, prob.hi)
                claimed = np.asarray(out[f"claimed_{key}"], bool)
                rows.append(
                    dict(
                        label=peer_label(key, args, retries),
                        key=key, compile_s=None, best_s=float(out[f"time_{key}"]),
                        median_s=None, ok=ok, pos=pos, agree=agreement(claimed, ok),
                        status="-", its="-", headline=False,
                    )
                )  # fmt: skip
    return rows


def peer_label(key: str, args, retries: int) -> str:
    """A short name of a peer's row (run_peers.py prints the whole configuration)."""
    if key == "rtb":
        return "rtb: roboticstoolbox ik_LM (C++), Python loop"
    return f"ptk: PseudoInverseIK, {retries} retries, {args.ptk_device} {args.ptk_dtype}"


def _with(args, **changes):
    import argparse

    return argparse.Namespace(**{**vars(args), **changes})


# -- the first call, in fresh processes -------------------------------------------------------


def first_call_child(robot: str, n: int, restarts: int) -> None:
    """In a fresh process: the first default call of `jk.ik`, as a user makes it (no jit
    of their own), then a second one; prints a JSON line of seconds."""
    start = time.perf_counter()
    prob = make_problem(robot, check=False)
    load_s = time.perf_counter() - start
    targets, q0 = prob.sample(n)
    t32, q32 = np.asarray(targets, np.float32), np.asarray(q0, np.float32)
    start = time.perf_counter()
    res = jax.block_until_ready(jk.ik(prob.chain, t32, q32, restarts=restarts))
    first = time.perf_counter() - start
    start = time.perf_counter()
    res = jax.block_until_ready(jk.ik(prob.chain, t32, q32, restarts=restarts))
    second = time.perf_counter() - start
    ok = judge(prob.ref, res.q, targets, prob.lo, prob.hi)[0]
    # a new batch size (one target fewer: on a CPU, in the same bucket of padded sizes)
    start = time.perf_counter()
    jax.block_until_ready(jk.ik(prob.chain, t32[1:], q32[1:], restarts=restarts))
    other = time.perf_counter() - start
    print(
        json.dumps(
            dict(load_s=load_s, first_s=first, second_s=second, other_s=other, ok=float(ok.mean()))
        )
    )


def first_call(args, robot: str, n: int) -> None:
    """The first default call in `args.first_calls` fresh processes, a table of seconds."""
    env = dict(os.environ, JAX_ENABLE_COMPILATION_CACHE="false")
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    restarts = args.calls[0].restarts
    cmd = [sys.executable, os.path.abspath(__file__), "--first-call-child", robot, str(n)]
    cmd.append(str(restarts))
    rows, firsts = [], []
    for i in range(args.first_calls):
        out = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if out.returncode != 0:
            print(f"first call, process {i + 1}: failed\n{out.stdout[-2000:]}{out.stderr[-2000:]}")
            return
        r = json.loads(out.stdout.strip().splitlines()[-1])
        firsts.append(r["first_s"])
        rows.append(
            [
                f"process {i + 1}",
                fmt_seconds(r["load_s"]),
                fmt_seconds(r["first_s"]),
                fmt_seconds(r["second_s"]),
                fmt_seconds(r["other_s"]),
                f"{100 * r['ok']:.2f} %",
            ]
        )
    print_table(
        ["", "jk.load (+ MJCF)", "first call", "second call", f"then {n - 1} targets", "success"],
        rows,
        title=f"{robot}: first call of jk.ik(chain, T, q0, restarts={restarts}), {n} targets, "
        f"float32, as a user writes it (trace + compile + run, no jit of their own), in fresh "
        f"processes without a compilation cache: best {fmt_seconds(min(firsts))} (goal <= 3 s)",
    )


# -- a problem's table ------------------------------------------------------------------------


def ik_problem(args, prob: Problem, n: int, with_peers: bool) -> None:
    targets, q0 = prob.sample(n)
    rows = []
    for call in args.calls:
        for fused in FUSED_VARIANTS[args.fused]:
            rows.append(solve_row(args, prob, call, fused, targets, q0))
    if args.jitted:  # the headline call again, inside a jit of the caller's
        rows.insert(1, solve_row(args, prob, args.calls[0], None, targets, q0, jitted=True))
    if with_peers and args.peers:
        rows += peer_rows(args, prob, targets, q0)
    head = rows[0]["best_s"]
    rtb = next((r["best_s"] for r in rows if r.get("key") == "rtb"), None)
    table = []
    for r in rows:
        table.append(
            [
                r["label"] + (" [headline]" if r["headline"] else ""),
                fmt_seconds(r["compile_s"]),
                fmt_seconds(r["best_s"]),
                fmt_seconds(r["median_s"]),
                f"{100 * r['ok'].mean():.2f} %",
                f"{1e3 * np.median(r['pos']):.2g} mm",
                r["agree"],
                r["its"],
                r["status"],
                f"{r['best_s'] / head:.2f}",
                "-" if rtb is None else f"{rtb / r['best_s']:.2f}x",
            ]
        )
    print_table(
        [
            "call", "compile", "steady (best)", "median", "success (independent)",
            "median pos error", "res.success agrees", "iterations mean / max",
            "res.status counts", "time / headline", "rtb ik_LM time / time",
        ],
        table,
        title=f"{prob.label}: IK of {n} random reachable poses, random in-limit starts, judged "
        f"by the URDF's NumPy fk at 1 mm / 1 deg inside the limits ({jax.devices()[0]})",
    )  # fmt: skip
    ok = rows[0]["ok"].mean()
    line = f"{prob.name} headline ({rows[0]['label']}): {100 * ok:.2f} % success (goal >= 99.9 %)"
    if rtb is not None:
        line += f", {rtb / head:.2f}x faster than the rtb ik_LM loop (goal >= 5x)"
    for r in rows:
        if r.get("key") == "ptk":
            line += f"; {r['best_s'] / head:.2f}x faster than {r['label']}"
    print(line + "\n", flush=True)


# -- planar -----------------------------------------------------------------------------------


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


# -- options ----------------------------------------------------------------------------------


def parse_args(argv=None):
    parser = arg_parser(__doc__.splitlines()[0], sizes=(10_000, 1_000_000))
    parser.set_defaults(runs=3)
    parser.add_argument(
        "--robots", default="panda,ur5", help=f"comma-separated, among {', '.join(ROBOTS)}"
    )
    parser.add_argument("--n", default="1000", help="batch sizes, comma-separated (default 1000)")
    parser.add_argument(
        "--defaults",
        default="32",
        help="restarts of the default calls, comma-separated; the first is the headline "
        "(default %(default)s)",
    )
    parser.add_argument(
        "--tuned",
        default="16:15,32:20",
        help="tuned rows, comma-separated R:M[:MM[:DEG]] (restarts, max_iters, tolerance in mm "
        "and deg, default 0.5 mm, 0.5 deg); '' for none (default %(default)s)",
    )
    parser.add_argument("--restarts", type=int, help="one more tuned row: its restarts")
    parser.add_argument("--max-iters", type=int, help="one more tuned row: its max_iters")
    parser.add_argument(
        "--first-calls",
        type=int,
        default=3,
        help="fresh processes timing the first default call per robot; 0 for none "
        "(default %(default)s)",
    )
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
        "--jitted", action="store_true", help="a row of the headline call under jax.jit"
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="a smoke run: --n 100 --runs 1 --first-calls 1 --tuned= --sizes 1000",
    )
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
    if args.quick:
        args.n, args.runs, args.first_calls, args.tuned, args.sizes = "100", 1, 1, "", [1000]
    args.ptk_retries = [int(r) for r in args.ptk_retries.split(",")]
    args.robots = [r.strip() for r in args.robots.split(",") if r.strip()]
    unknown = set(args.robots) - set(ROBOTS)
    if unknown or not args.robots:
        parser.error(f"--robots: expected names among {ROBOTS}, got {args.robots}")
    defaults = [Call(int(r)) for r in args.defaults.split(",") if r.strip()]
    if not defaults:
        parser.error("--defaults: expected at least one restart count (the headline)")
    tuned = parse_tuned(args.tuned)
    if args.restarts is not None or args.max_iters is not None:
        mm, deg = TUNED_TOL
        tol = (1e-3 * mm, float(np.deg2rad(deg)))
        tuned.append(Call(args.restarts if args.restarts is not None else 16, args.max_iters, tol))
    args.calls = defaults + [c for c in tuned if c not in defaults]
    # the experiments' settings (`jaxkin._ik.config.Settings`), part of jk.ik's compile key
    chosen = dict(plan=args.plan, wide=args.wide, held_by=args.held, block=args.block)
    chosen["warps"] = args.warps
    args.settings = {k: v for k, v in chosen.items() if v is not None}
    return args


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--first-call-child"]:
        first_call_child(argv[1], int(argv[2]), int(argv[3]))
        return 0
    args = parse_args(argv)
    print_environment()
    s = config.Settings(**args.settings)
    print(
        f"IK settings: plan {s.plan or f'by backend ({jax.default_backend()})'}, wide "
        f"{s.wide}; spatial scan unroll {args.unroll or 'by backend'}; held by {s.held_by}; "
        f"fused kernel {args.fused} (block {s.block}, warps {s.warps})\n"
    )
    sizes = [int(float(x)) for x in args.n.split(",")]
    for robot in args.robots:
        if args.first_calls:
            first_call(args, robot, sizes[0])
        prob = make_problem(robot, args)
        for i, n in enumerate(sizes):
            ik_problem(args, prob, n, with_peers=i == 0)  # the peers run at the first size
    if not args.no_planar:
        planar_throughput(args.sizes)
    print_environment()  # the load may have changed while the figures were taken
    return 0


if __name__ == "__main__":
    sys.exit(main())
