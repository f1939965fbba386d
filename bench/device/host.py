"""Where a steady top-level `jk.ik` call's wall time goes on the host (issue 19).

    python3 bench/device/host.py --n 2000                # Panda, restarts=32, defaults
    python3 bench/device/host.py --n 2000 --lanes 8,16   # jitted rows at other lanes

For each batch: the default call `jk.ik(chain, T, q0, restarts=32)` at the top level
(best and median of `--runs` calls, each waited for, after half a second of calls that
raise the GPU's clocks), the time it takes to return before its answer is waited for
(the host's share: dispatch, checks, any copy it waits on), and the same call inside a
`jax.jit` of the caller's. Then a cProfile of the top-level calls, by own time and by
cumulative time, so that the host's share is named function by function.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
# this folder's profile.py would stand for the standard library's, which cProfile imports
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != HERE]
import cProfile  # noqa: E402
import pstats  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))
from _common import environment, sm_clock, warm_up  # noqa: E402
from compile import problem  # noqa: E402

import jaxkin as jk  # noqa: E402
from jaxkin import _validate  # noqa: E402
from jaxkin._ik import api  # noqa: E402
from jaxkin._ik.config import settings  # noqa: E402
from jaxkin._model import spatial  # noqa: E402

spent: dict[str, list[float]] = {}


def _clocked(name, f):
    """`f`, with the host time of each of its calls kept in spent[name]."""

    def clocked(*args, **kwargs):
        start = time.perf_counter()
        try:
            return f(*args, **kwargs)
        finally:
            spent.setdefault(name, []).append(time.perf_counter() - start)

    return clocked


def clock_parts():
    """Clock the parts of a top-level jk.ik: the checks, and the three programs of a
    padded solve (the padding, the solve, the slicing; `--programs three`), each to its
    return."""
    spatial.check_rigid = _clocked("check_rigid (target)", spatial.check_rigid)
    _validate.check_finite = _clocked("check_finite (q0)", _validate.check_finite)
    api._flatten = _clocked("_flatten (padding)", api._flatten)
    api._unpad = _clocked("_unpad (slicing)", api._unpad)
    try:  # the checks of arrays on an accelerator, read after the solve's dispatch
        from jaxkin._ik import checks
    except ImportError:  # before them
        checks = None
    if checks is not None:
        checks.start = _clocked("checks: start", checks.start)
        checks.Pending.finish = _clocked("checks: finish", checks.Pending.finish)
    program = api._program
    api._program = lambda options: _clocked("_run (solve)", program(options))
    jk_ik = api.ik
    return _clocked("jk.ik, to its return", jk_ik)


def timed(call, runs):
    """(best, median) wall of `call()` waited for, and the median of its return alone."""
    walls, returns = [], []
    for _ in range(runs):
        start = time.perf_counter()
        out = call()
        back = time.perf_counter()
        jax.block_until_ready(out)
        walls.append(time.perf_counter() - start)
        returns.append(back - start)
    return min(walls), float(np.median(walls)), float(np.median(returns))


def row(label, call, runs):
    jax.block_until_ready(call())
    warm = warm_up(call)
    clock = sm_clock()
    best, median, back = timed(call, runs)
    print(
        f"{label}: best {best * 1e3:.3f} ms, median {median * 1e3:.3f} ms, returns after "
        f"{back * 1e3:.3f} ms (median); {warm} warm-up calls, SM clock {clock}",
        flush=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", default="2000")
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--lanes", default="", help="jitted rows again with these lanes")
    parser.add_argument("--profile-calls", type=int, default=100)
    parser.add_argument("--top", type=int, default=30)
    parser.add_argument(
        "--settle-us", type=float, default=None,
        help="jaxkin._device.SETTLE_S (us): how long a top-level call polls for its answer",
    )  # fmt: skip
    parser.add_argument(
        "--programs", choices=["one", "three"], default=None,
        help="jaxkin._ik.api.ONE_PROGRAM: a padded solve as one program a batch size, or "
        "as three (padding, solve, slicing); default: the library's (one on a GPU)",
    )  # fmt: skip
    args = parser.parse_args()
    if args.programs is not None:
        from jaxkin._ik import api

        api.ONE_PROGRAM = args.programs == "one"
    if args.settle_us is not None:
        from jaxkin import _device

        _device.SETTLE_S = args.settle_us * 1e-6
    for key, value in environment().items():
        print(f"{key}: {value}")
    sizes = [int(float(s)) for s in args.n.split(",") if s]
    chain, targets, q0, _, _ = problem(max(sizes))
    lanes = [int(x) for x in args.lanes.split(",") if x]
    clocked = None
    reads()
    for n in sizes:
        t, q = jax.device_put(targets[:n]), jax.device_put(q0[:n])
        steady_rows(chain, t, q, lanes, args.runs)
        clocked = clocked or clock_parts()  # wrapped once, for every size after
        host_parts(clocked, chain, t, q, args)


def steady_rows(chain, t, q, lanes, runs):
    """The top-level call against the same inside a jit, at the default lanes and `lanes`."""
    n = t.shape[0]

    def top():
        return jk.ik(chain, t, q, restarts=32).q

    jitted = jax.jit(lambda t, q: jk.ik(chain, t, q, restarts=32).q)
    whole = jax.jit(lambda t, q: jk.ik(chain, t, q, restarts=32))
    row(f"batch {n}, top level", top, runs)
    row(f"batch {n}, in a jit", lambda: jitted(t, q), runs)
    row(f"batch {n}, in a jit, the whole IKResult", lambda: whole(t, q), runs)
    for k in lanes:
        with settings(lanes=k):
            at_k = jax.jit(lambda t, q: jk.ik(chain, t, q, restarts=32).q)
            row(f"batch {n}, in a jit, lanes {k}", functools.partial(at_k, t, q), runs)
            row(f"batch {n}, top level, lanes {k}", top, runs)


def reads(runs=300):
    """The host's cost of reading a few numbers that are ready: from pinned host memory (a
    program's output there), from the device after `copy_to_host_async` (done), and
    `block_until_ready` of an array that is ready (median us of `runs`)."""
    from jax.sharding import SingleDeviceSharding

    device = jax.devices()[0]
    x = jax.device_put(np.ones(4, np.float32))
    on_dev = jax.jit(lambda x: x * 2)
    pinned = jax.jit(
        lambda x: x * 2, out_shardings=SingleDeviceSharding(device, memory_kind="pinned_host")
    )
    kinds = {
        "pinned host output": lambda: jax.block_until_ready(pinned(x)),
        "device output, copied": lambda: _copied(on_dev(x)),
    }
    for name, make in kinds.items():
        make()
        took, waits = [], []
        for _ in range(runs):
            y = make()
            time.sleep(1e-4)
            start = time.perf_counter()
            jax.block_until_ready(y)
            mid = time.perf_counter()
            np.asarray(y)
            took.append(time.perf_counter() - mid)
            waits.append(mid - start)
        print(
            f"read of 4 ready floats, {name}: np.asarray {np.median(took) * 1e6:.1f} us, "
            f"block_until_ready {np.median(waits) * 1e6:.1f} us (median of {runs})"
        )


def _copied(y):
    y.copy_to_host_async()
    jax.block_until_ready(y)
    time.sleep(1e-4)
    return y


def host_parts(clocked, chain, t, q, args):
    """The host time of each part of `clocked` (jk.ik, its parts clocked), then cProfile."""
    n, calls = t.shape[0], args.profile_calls
    for _ in range(calls):
        jax.block_until_ready(clocked(chain, t, q, restarts=32).q)
    print(f"\nhost time to return, median of {calls} top-level calls:")
    for name, times in spent.items():
        print(f"  {np.median(times) * 1e3:8.3f} ms  {name}")
    spent.clear()
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(calls):
        jax.block_until_ready(clocked(chain, t, q, restarts=32).q)
    prof.disable()
    spent.clear()
    print(f"\ncProfile of {calls} top-level calls at batch {n}:")
    stats = pstats.Stats(prof)
    stats.sort_stats("tottime").print_stats(args.top)
    stats.sort_stats("cumulative").print_stats(args.top)


if __name__ == "__main__":
    main()
