"""Scaling benchmark: IK throughput on 1 and 2 devices, and the memory of chunked runs.

Two tables, every figure measured in a fresh subprocess:

- **throughput**: planar 3R, position targets, lm, float32, a batch laid across the
  devices with `jk.shard_batch` and solved by a jitted `jk.ik`: on 1 and 2 host (CPU)
  devices forced by ``--xla_force_host_platform_device_count`` and, when the machine
  has an accelerator, on the devices present. The column "outputs" is the layout of
  ``res.q``; "collectives" counts all-gather / all-reduce ops in the compiled program.
  `jk.ik` runs one work queue per device (since b02be2a), so the outputs stay split.
- **memory**: the resident memory of a planar run of N targets in chunks of C
  (`jk.ik(..., chunk_size=C)`, jitted): after the targets are built, after compiling,
  and its peak while the compiled solve runs (sampled every 5 ms), against the bytes
  that the targets and the answers themselves take; ``ru_maxrss`` for the whole process.

    .venv/bin/python bench/bench_scale.py [--quick] [--size 65536] [--memory 1e7]

Forced host devices share the machine's cores: on 2 cores, 2 devices can at best
double the throughput of 1, and only if the cores are otherwise idle.
"""

from __future__ import annotations

import json
import os
import re
import resource
import subprocess
import sys
import time

import numpy as np
from _common import fmt_rate, fmt_seconds, print_environment, print_table

LINKS = (1.0, 0.8, 0.5)
HERE = os.path.dirname(os.path.abspath(__file__))
_ik_solve_chunks = None  # jk.ik's own _solve_chunks, kept by the experiment


def _targets(size: int, seed: int = 1) -> np.ndarray:
    """(size, 2) float32 reachable positions: the closed-form fk of random angles."""
    rng = np.random.default_rng(seed)
    out = np.empty((size, 2), np.float32)
    step = 1 << 20  # bounded temporaries for 1e7 targets
    for lo in range(0, size, step):
        ang = np.cumsum(rng.uniform(-np.pi, np.pi, (min(step, size - lo), 3)), -1)
        out[lo : lo + step, 0] = np.cos(ang) @ LINKS
        out[lo : lo + step, 1] = np.sin(ang) @ LINKS
    return out


def _closed_form_error(q, targets) -> np.ndarray:
    ang = np.cumsum(np.asarray(q, np.float64), -1)
    tip = np.stack([np.cos(ang) @ LINKS, np.sin(ang) @ LINKS], -1)
    return np.linalg.norm(tip - targets, axis=-1)


# -- children ----------------------------------------------------------------------------


def child_throughput(size: int, runs: int) -> dict:
    import jax

    import jaxkin as jk

    arm = jk.planar(LINKS)
    targets = _targets(size)
    devices = jax.device_count()
    placed = jk.shard_batch(targets) if devices > 1 else jax.device_put(targets)
    solve = jax.jit(lambda t: jk.ik(arm, t, tol=1e-4))
    start = time.perf_counter()
    compiled = solve.lower(placed).compile()
    compile_s = time.perf_counter() - start
    hlo = compiled.as_text()
    res = jax.block_until_ready(compiled(placed))
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        res = jax.block_until_ready(compiled(placed))
        times.append(time.perf_counter() - start)
    err = _closed_form_error(res.q, targets)
    return {
        "devices": f"{devices} x {jax.devices()[0].device_kind}",
        "compile_s": compile_s,
        "best_s": min(times),
        "median_s": float(np.median(times)),
        "success": float(np.mean(err < 1e-3)),
        "outputs": str(getattr(res.q.sharding, "spec", "one device")),
        "collectives": {
            c: len(re.findall(rf"\b{c}(-start)?\(", hlo)) for c in ("all-gather", "all-reduce")
        },
    }


def _rss_mib() -> float:
    """The resident memory of this process now (Linux /proc)."""
    with open("/proc/self/statm", encoding="ascii") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def child_memory(size: int, chunk: int) -> dict:
    import threading

    import jax

    import jaxkin as jk

    arm = jk.planar(LINKS)
    targets = _targets(size)
    after_targets = _rss_mib()
    solve = jax.jit(lambda t: jk.ik(arm, t, tol=1e-4, chunk_size=chunk))
    compiled = solve.lower(targets).compile()
    after_compile = _rss_mib()
    peak, running = [after_compile], [True]

    def sample():  # the peak while the solve runs, every 5 ms
        while running[0]:
            peak[0] = max(peak[0], _rss_mib())
            time.sleep(0.005)

    watcher = threading.Thread(target=sample)
    watcher.start()
    start = time.perf_counter()
    res = jax.block_until_ready(compiled(targets))
    seconds = time.perf_counter() - start
    running[0] = False
    watcher.join()
    sample_rows = slice(0, size, max(1, size // 100_000))
    err = _closed_form_error(np.asarray(res.q[sample_rows]), targets[sample_rows])
    return {
        "rss_targets_mib": after_targets,
        "rss_compiled_mib": after_compile,
        "rss_peak_run_mib": peak[0],
        "maxrss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "seconds": seconds,
        "success": float(np.mean(err < 1e-3)),
    }


def _run_child(args: list[str], env_extra: dict) -> dict:
    env = {**os.environ, **env_extra}
    proc = subprocess.run(
        [sys.executable, os.path.abspath(__file__), *args],
        env=env,
        capture_output=True,
        text=True,
        cwd=HERE,
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode or not lines:
        raise RuntimeError(f"child {args} failed:\n{proc.stderr[-2000:]}")
    return json.loads(lines[-1][len("RESULT ") :])


def _host(devices: int) -> dict:
    return {
        "JAX_PLATFORMS": "cpu",
        "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}",
    }


# -- tables ------------------------------------------------------------------------------


def throughput_table(size: int, runs: int) -> None:
    import jax

    cases = [("1 host device", _host(1)), ("2 host devices", _host(2))]
    if jax.default_backend() != "cpu":
        cases.append((f"present ({jax.default_backend()})", {}))
    rows = []
    for label, env in cases:
        r = _run_child(["--child-throughput", str(size), "--runs", str(runs)], env)
        rows.append(
            [
                label,
                r["devices"],
                size,
                fmt_seconds(r["compile_s"]),
                fmt_seconds(r["best_s"]),
                fmt_seconds(r["median_s"]),
                fmt_rate(size / r["best_s"]) + " targets/s",
                f"{100 * r['success']:.1f} %",
                r["outputs"],
                " / ".join(str(r["collectives"][c]) for c in ("all-gather", "all-reduce")),
            ]
        )
    print_table(
        [
            "case", "devices", "batch", "compile", "best", "median", "throughput",
            "success (err < 1 mm)", "outputs", "collectives (gather / reduce)",
        ],
        rows,
        title="IK throughput: planar 3R, position targets, lm, restarts=0, float32, sharded batch",
    )  # fmt: skip


def memory_table(cases: list[tuple[int, int]]) -> None:
    rows = []
    for size, chunk in cases:
        r = _run_child(["--child-memory", str(size), str(chunk)], _host(1))
        # targets (2 float32), q (3 float32), 2 errors (float32), iterations (int32), success
        io_mib = size * (8 + 12 + 8 + 4 + 1) / 2**20
        rows.append(
            [
                f"{size:.0e}".replace("+0", ""),
                f"{chunk:.0e}".replace("+0", ""),
                f"{r['rss_targets_mib']:.0f} MiB",
                f"{r['rss_compiled_mib']:.0f} MiB",
                f"{r['rss_peak_run_mib']:.0f} MiB",
                f"{r['rss_peak_run_mib'] - r['rss_compiled_mib']:.0f} MiB",
                f"{r['maxrss_mib']:.0f} MiB",
                f"{io_mib:.0f} MiB",
                fmt_seconds(r["seconds"]),
                f"{100 * r['success']:.1f} %",
            ]
        )
    print_table(
        [
            "targets N", "chunk C", "RSS: targets built", "compiled", "peak in run",
            "growth in run", "ru_maxrss",
            "targets + answers", "time", "success (sample)",
        ],
        rows,
        title="Memory of chunked jk.ik: planar 3R, 1 CPU device, float32 (RSS sampled every 5 ms)",
    )  # fmt: skip


def main() -> None:
    argv = sys.argv[1:]
    if "--child-throughput" in argv:
        i = argv.index("--child-throughput")
        runs = int(argv[argv.index("--runs") + 1])
        result = child_throughput(int(argv[i + 1]), runs)
        print("RESULT " + json.dumps(result), flush=True)
        return
    if "--child-memory" in argv:
        i = argv.index("--child-memory")
        print("RESULT " + json.dumps(child_memory(int(argv[i + 1]), int(argv[i + 2]))))
        return
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (a minute or two)")
    parser.add_argument("--size", type=float, default=65536, help="throughput batch")
    parser.add_argument("--runs", type=int, default=5, help="timed calls per figure")
    parser.add_argument("--memory", type=float, default=1e7, help="targets of the memory runs")
    parser.add_argument("--no-memory", action="store_true", help="skip the memory table")
    parser.add_argument("--no-throughput", action="store_true", help="skip the throughput table")
    args = parser.parse_args()
    quick = args.quick or os.environ.get("JAXKIN_QUICK") == "1"
    size = 8192 if quick else int(args.size)
    big = int(1e6 if quick else args.memory)
    print_environment()
    if not args.no_throughput:
        throughput_table(size, 3 if quick else args.runs)
    if not args.no_memory:
        memory_table([(big // 10, big // 100), (big, big // 100), (big, big // 10)])
    print_environment()


if __name__ == "__main__":
    main()
