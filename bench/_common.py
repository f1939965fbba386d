"""Helpers shared by the benchmark scripts: the environment, timing, options and tables.

Every figure a script prints comes with the device and the versions it ran on.
Compilation is timed on its own (``jax.jit(f).lower(*args).compile()``); steady
times are the best and the median of several runs, each waited for with
``jax.block_until_ready``. Nothing here is specific to the CPU, so the scripts run
unchanged on a GPU.
"""

from __future__ import annotations

import argparse
import glob
import os
import platform
import statistics
import subprocess
import sys
import sysconfig
import time
from collections.abc import Callable
from dataclasses import dataclass

import jax
import numpy as np


def _version(module: str) -> str:
    try:
        mod = __import__(module)
    except ImportError:
        return "not installed"
    return getattr(mod, "__version__", "?")


def environment() -> dict[str, str]:
    """What the figures were measured on: device, platform, CPUs and package versions."""
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        usable = os.cpu_count()
    env = {
        "devices": ", ".join(str(d) for d in jax.devices()),
        "backend": jax.default_backend(),
        "platform": f"{platform.platform()} {platform.machine()}",
        "processor": _cpu_model(),
        "cpus": f"{os.cpu_count()} ({usable} usable)",
        "python": sys.version.split()[0],
        "jax": jax.__version__,
        "jaxlib": _version("jaxlib"),
        "numpy": np.__version__,
        "mujoco": _version("mujoco"),
        "x64": str(jax.config.jax_enable_x64),
        "commit": _commit(),
    }
    if hasattr(os, "getloadavg"):
        # other work on the machine inflates every time; say how busy it was
        env["load average"] = " ".join(f"{x:.1f}" for x in os.getloadavg())
    return env


def _commit() -> str:
    """The checkout's commit (and whether files differ from it), or "?" outside git."""
    import subprocess

    here = os.path.dirname(os.path.abspath(__file__))
    try:
        head = subprocess.run(
            ["git", "-C", here, "rev-parse", "--short", "HEAD"],
            capture_output=True, text=True, timeout=10, check=True,
        ).stdout.strip()  # fmt: skip
        dirty = subprocess.run(
            ["git", "-C", here, "status", "--porcelain", "--untracked-files=no"],
            capture_output=True, text=True, timeout=10, check=True,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return "?"
    return head + (" (with uncommitted changes)" if dirty else "")


def _cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo, with its family, model and widest vector
    extension (a generic name such as "Intel Xeon Processor" hides which one it is)."""
    fields = {}
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if not line.strip():
                    break  # the first processor is enough
                key, _, value = line.partition(":")
                fields[key.strip()] = value.strip()
    except OSError:
        pass
    name = fields.get("model name") or platform.processor() or "?"
    flags = set(fields.get("flags", "").split())
    vector = next((v for f, v in VECTOR_FLAGS if f in flags), None)
    extra = [f"family {fields['cpu family']}, model {fields['model']}"] if "model" in fields else []
    return name + (f" ({', '.join(extra + ([vector] if vector else []))})" if extra else "")


#: /proc/cpuinfo flag -> the vector extension it names, widest first
VECTOR_FLAGS = (("avx512f", "AVX-512"), ("avx2", "AVX2"), ("avx", "AVX"), ("sse4_2", "SSE4.2"))


def print_environment() -> None:
    for key, value in environment().items():
        print(f"{key:>13}: {value}")
    print()


@dataclass(frozen=True)
class Timing:
    """Seconds: compile (None for host code), the best and median steady runs (wall
    clock), and the least process CPU time of a run (all threads; on a busy machine
    it shows the work done when the wall clock also counts waiting for a core)."""

    compile_s: float | None
    best_s: float
    median_s: float
    runs: int
    cpu_s: float


def compile_jit(f: Callable, *args) -> tuple[Callable, float]:
    """`jax.jit(f)` lowered and compiled for `args`; returns (compiled, seconds).

    The seconds cover tracing, lowering and XLA compilation. `f` is wrapped in a
    new function first, so that jax's cache of earlier traces of `f` is not used.
    """

    def fresh(*a):
        return f(*a)

    start = time.perf_counter()
    compiled = jax.jit(fresh).lower(*args).compile()
    return compiled, time.perf_counter() - start


def time_calls(
    f: Callable, *args, runs: int = 7, budget_s: float = 5.0, compile_s: float | None = None
) -> Timing:
    """Steady time of `f(*args)`: one warm-up call, then up to `runs` timed calls.

    Stops early (after at least two timed calls) once `budget_s` seconds are spent,
    so that a slow baseline does not hold the script up.
    """
    jax.block_until_ready(f(*args))
    times, cpus = [], []
    while len(times) < runs and (len(times) < 2 or sum(times) < budget_s):
        wall, cpu = _timed(f, *args)
        times.append(wall)
        cpus.append(cpu)
    return Timing(compile_s, min(times), statistics.median(times), len(times), min(cpus))


def _timed(f: Callable, *args) -> tuple[float, float]:
    """Wall-clock and process-CPU seconds of one call, waited for."""
    cpu = time.process_time()
    start = time.perf_counter()
    jax.block_until_ready(f(*args))
    return time.perf_counter() - start, time.process_time() - cpu


def time_jit(f: Callable, *args, runs: int = 7, budget_s: float = 5.0) -> Timing:
    """Compile `jax.jit(f)` for `args` (timed), then time its steady calls."""
    compiled, seconds = compile_jit(f, *args)
    return time_calls(compiled, *args, runs=runs, budget_s=budget_s, compile_s=seconds)


def time_interleaved(
    calls: dict[str, Callable[[], object]], runs: int = 7, budget_s: float = 20.0, block: int = 1
) -> dict[str, Timing]:
    """Steady times of several zero-argument calls, taken in turn (A, B, A, B, ...), or
    in turns of `block` calls each (A A A, B B B, ...), every call timed.

    On a shared machine the load changes from second to second; alternating the
    calls exposes each to the same load, so the ratios of their best times are fair.
    A call that follows another's work can be slower than in a loop of its own (on
    these VMs, XLA's first call after 20 ms of other work takes 1.5-2.5x its time in a
    loop); blocks time each in a loop, as a script that calls it repeatedly meets it.
    """
    for call in calls.values():
        jax.block_until_ready(call())
    times: dict[str, list[float]] = {name: [] for name in calls}
    cpus: dict[str, list[float]] = {name: [] for name in calls}
    start_all = time.perf_counter()
    for i in range(runs):
        if i >= 2 and time.perf_counter() - start_all > budget_s:
            break
        for name, call in calls.items():
            for _ in range(block):
                wall, cpu = _timed(call)
                times[name].append(wall)
                cpus[name].append(cpu)
    return {
        name: Timing(None, min(ts), statistics.median(ts), len(ts), min(cpus[name]))
        for name, ts in times.items()
    }


ROBOTS = "cmeel.prefix/share/example-robot-data/robots"
PANDA_TAIL = f"{ROBOTS}/panda_description/urdf/panda.urdf"
UR5_TAIL = f"{ROBOTS}/ur_description/urdf/ur5_robot.urdf"


def robot_file(tail: str, variable: str) -> str:
    """A robot file: ``$variable`` if set, else example-robot-data's copy (no download).

    The variable serves machines without example-robot-data (the GPU machine, where a copy
    of the file travels with the working tree).
    """
    path = os.environ.get(variable)
    if path:
        if not os.path.isfile(path):
            raise SystemExit(f"{variable}={path!r}: no such file")
        return path
    for root in {sysconfig.get_paths()["purelib"], *sys.path}:
        hits = glob.glob(os.path.join(root, tail))
        if hits:
            return hits[0]
    raise SystemExit(
        f"no {os.path.basename(tail)}: pip install example-robot-data, or set {variable} to "
        "its path"
    )


def panda_urdf() -> str:
    """The Franka Panda URDF: ``$JAXKIN_PANDA_URDF``, else example-robot-data's."""
    return robot_file(PANDA_TAIL, "JAXKIN_PANDA_URDF")


def ur5_urdf() -> str:
    """The Universal Robots UR5 URDF (6 revolute joints): ``$JAXKIN_UR5_URDF``, else
    example-robot-data's (it ships the UR3, UR5 and UR10, not the e-series)."""
    return robot_file(UR5_TAIL, "JAXKIN_UR5_URDF")


def _size(text: str) -> int:
    value = float(text)  # accepts 1e5
    if value < 1 or value != int(value):
        raise argparse.ArgumentTypeError(f"expected a positive whole batch size, got {text!r}")
    return int(value)


def _sizes(text: str) -> list[int]:
    return [_size(t) for t in text.split(",") if t.strip()]


def arg_parser(description: str, sizes: tuple[int, ...] = (1, 1000, 100_000)):
    """An `argparse` parser with the options every bench script takes.

    `--sizes 1,1e3,1e5` (batch sizes), `--runs N` (timed calls per figure).
    """
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument(
        "--sizes",
        type=_sizes,
        default=list(sizes),
        help="comma-separated batch sizes, e.g. 1,1e3,1e5,1e6 (default %(default)s)",
    )
    parser.add_argument(
        "--runs", type=int, default=7, help="timed calls per figure (default %(default)s)"
    )
    return parser


def add_unroll_option(parser) -> None:
    """`--unroll all|none`: an experiment, the spatial joint scan unrolled or not."""
    parser.add_argument(
        "--unroll",
        choices=("all", "none"),
        help="experiment: unroll the spatial joint scan, or not (default: by backend)",
    )


def apply_unroll_option(args, chain):
    """`chain` with the joint scan unrolled as `--unroll` says (a static field of the
    chain, so part of the compile key); planar chains and no option: `chain` itself."""
    if not args.unroll or not hasattr(chain, "unroll"):
        return chain
    import dataclasses

    return dataclasses.replace(chain, unroll=True if args.unroll == "all" else 1)


def fmt_seconds(seconds: float | None) -> str:
    if seconds is None:
        return "-"
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("us", 1e-6)):
        if seconds >= scale:
            return f"{seconds / scale:.3g} {unit}"
    return f"{seconds / 1e-9:.3g} ns"


def fmt_rate(per_second: float) -> str:
    for unit, scale in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if per_second >= scale:
            return f"{per_second / scale:.3g}{unit}"
    return f"{per_second:.3g}"


def print_table(headers: list[str], rows: list[list[object]], title: str | None = None) -> None:
    """A plain-text table (also valid Markdown), columns padded to their widest cell."""
    cells = [[str(h) for h in headers]] + [[str(c) for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    if title:
        print(title)
    for i, row in enumerate(cells):
        print("| " + " | ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) + " |")
        if i == 0:
            print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    print(flush=True)


def sm_clock() -> str:
    """The GPU's SM clock now (nvidia-smi), or '' without one."""
    try:
        out = subprocess.run(
            ["nvidia-smi", "--query-gpu=clocks.sm", "--format=csv,noheader"],
            capture_output=True, text=True, timeout=10,
        )  # fmt: skip
        return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def warm_up(call: Callable[[], object], seconds: float = 0.5) -> int:
    """Calls `call` (waited for) for `seconds`; returns how many times. An idle GPU's
    clocks are low (345 MHz against 1980 on an H200), and a few short calls do not raise
    them."""
    start, calls = time.perf_counter(), 0
    while time.perf_counter() - start < seconds:
        jax.block_until_ready(call())
        calls += 1
    return calls
