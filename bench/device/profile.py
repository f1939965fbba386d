"""Where the device time of one call goes: the kernels of a jitted call, by total time.

    python3 bench/device/profile.py ik --n 2000       # Panda IK (bench_ik's problem)
    python3 bench/device/profile.py fk --n 10000000   # Panda fk, all frames
    python3 bench/device/profile.py ik --n 2000 --top-level   # jk.ik as a script calls it
    python3 bench/device/profile.py ik --n 2000 --top-level --timeline   # and in order

Traces a few steady calls with `jax.profiler.trace`, reads the trace back with
`jax.profiler.ProfileData` (no TensorBoard needed) and prints, per device plane, the
busy time (sum of kernel durations) against the wall time, and the kernels that take
the most time, with their counts; `--timeline`: the last call's host and GPU events in
the order they start (what the host does before and after each kernel).
"""

from __future__ import annotations

import argparse
import collections
import glob
import os
import sys
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "peers"))
from _common import (  # noqa: E402
    add_unroll_option,
    apply_unroll_option,
    panda_urdf,
    sm_clock,
    warm_up,
)
from run_peers import UrdfChain  # noqa: E402

import jaxkin as jk  # noqa: E402


def ik_call(args, n: int, restarts: int, max_iters: int):
    urdf = panda_urdf()
    chain = apply_unroll_option(args, jk.load(urdf, ee="panda_link8"))
    lo, hi = (np.asarray(x, np.float64) for x in np.asarray(chain.limits).T)
    rng = np.random.default_rng(0)
    targets = UrdfChain(urdf, "panda_link8").fk(rng.uniform(lo, hi, (n, chain.dof)))
    q0 = rng.uniform(lo, hi, (n, chain.dof))
    tol = (0.5e-3, np.deg2rad(0.5))
    f = lambda t, q: jk.ik(chain, t, q, restarts=restarts, max_iters=max_iters, tol=tol)  # noqa: E731
    # top level: jk.ik as a script calls it (padded to the kernel's launches on a GPU)
    inputs = (jnp.asarray(targets, jnp.float32), jnp.asarray(q0, jnp.float32))
    return (f if args.top_level else jax.jit(f)), inputs


def fk_call(args, n: int, *_):
    chain = apply_unroll_option(args, jk.load(panda_urdf(), ee="panda_link8"))
    lo, hi = (np.asarray(x, np.float32) for x in np.asarray(chain.limits).T)
    q = jnp.asarray(np.random.default_rng(0).uniform(lo, hi, (n, chain.dof)), jnp.float32)
    return jax.jit(lambda q: jk.fk(chain, q)), (q,)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=("ik", "fk"))
    parser.add_argument("--n", type=float, default=2000)
    parser.add_argument("--restarts", type=int, default=32)
    parser.add_argument("--max-iters", type=int, default=20)
    parser.add_argument("--calls", type=int, default=3)
    parser.add_argument("--top", type=int, default=25)
    parser.add_argument("--top-level", action="store_true", help="ik: jk.ik itself, not in a jit")
    parser.add_argument(
        "--timeline", action="store_true",
        help="the last traced call's host and device events in the order they start",
    )  # fmt: skip
    add_unroll_option(parser)
    args = parser.parse_args()
    make = ik_call if args.what == "ik" else fk_call
    f, inputs = make(args, int(args.n), args.restarts, args.max_iters)
    for _ in range(3):
        jax.block_until_ready(f(*inputs))
    warm = warm_up(lambda: f(*inputs))  # the clocks up (the SM clock is printed after)
    clock = sm_clock()
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        with jax.profiler.trace(tmp):
            for _ in range(args.calls):
                with jax.profiler.TraceAnnotation(CALL):  # where the timeline starts
                    jax.block_until_ready(f(*inputs))
        wall = (time.perf_counter() - start) / args.calls
        path = glob.glob(os.path.join(tmp, "**", "*.xplane.pb"), recursive=True)[0]
        data = jax.profiler.ProfileData.from_file(path)
    print(
        f"{args.what} n={int(args.n)}: wall {wall * 1e3:.3f} ms per call ({args.calls} "
        f"traced, after {warm} warm-up calls; SM clock {clock} before, {sm_clock()} after)"
    )
    planes = list(data.planes)
    print("planes:", ", ".join(f"{p.name} ({len(list(p.lines))} lines)" for p in planes))
    if args.timeline:
        timeline(planes)
    for plane in planes:
        if not plane.name.startswith("/device:"):
            continue
        for line in plane.lines:
            total = collections.Counter()
            count = collections.Counter()
            for ev in line.events:
                total[ev.name] += ev.duration_ns
                count[ev.name] += 1
            busy = sum(total.values())
            if not busy:
                continue
            print(
                f"{plane.name} / {line.name}: {sum(count.values()) / args.calls:.0f} events, "
                f"busy {busy / args.calls / 1e6:.3f} ms per call"
            )
            for name, ns in total.most_common(args.top):
                print(
                    f"  {ns / args.calls / 1e3:10.1f} us  {count[name] / args.calls:7.0f} x  "
                    f"{ns / count[name] / 1e3:8.2f} us  {name[:110]}"
                )


#: the host event that spans a traced call, from its start to its answer waited for
CALL = "profile.py: a call"


def timeline(planes, gap_ns=300_000, host_min_ns=3_000):
    """The last call's events, host and device, by start (one clock), from the start of
    its `CALL` span: the host's events of at least `host_min_ns`. Without that span (an
    older trace), the device's kernels are grouped into calls by idle gaps of `gap_ns`,
    and the last one's events shown from the end of the call before."""
    device, host = [], []
    for plane in planes:
        into = device if plane.name.startswith("/device:") else host
        for line in plane.lines:
            for ev in line.events:
                into.append((ev.start_ns, ev.duration_ns, f"{line.name}: {ev.name}"))
    device.sort()
    spans = sorted(e for e in host if e[2].endswith(": " + CALL))
    if spans:
        since, until = spans[-1][0], spans[-1][0] + spans[-1][1]
        last = [e for e in device if since <= e[0] <= until]
        head = f"{len(spans)} calls traced), us from its start"
    elif device:
        calls, ends = [[device[0]]], [device[0][0] + device[0][1]]
        for ev in device[1:]:
            if ev[0] - ends[-1] > gap_ns:  # the GPU idle long enough: the next call
                calls.append([])
                ends.append(0)
            calls[-1].append(ev)
            ends[-1] = max(ends[-1], ev[0] + ev[1])
        last, until = calls[-1], ends[-1]
        since = ends[-2] if len(calls) > 1 else last[0][0] - 3_000_000
        head = f"{len(calls)} calls traced), us from the call before's end"
    else:
        return
    shown = [("device", *e) for e in last]
    shown += [("host", *e) for e in host if since <= e[0] <= until and e[1] >= host_min_ns]
    shown.sort(key=lambda e: e[1])
    print(f"\nthe last call's timeline ({head}:")
    for where, start, dur, name in shown[:200]:
        print(f"  {(start - since) / 1e3:9.1f} +{dur / 1e3:8.1f}  {where:6s} {name[:120]}")


if __name__ == "__main__":
    main()
