"""How the XLA work queue is laid out: slots, and seeds side by side or in turn."""

from __future__ import annotations

import jax

from .fused import launch_targets
from .kernel_cache import xla_options


def lane_count(size: int) -> int:
    """Slots of the work queue on a CPU: an eighth of the batch, at least 384 (or the batch).

    More slots run fewer, longer loop iterations. A loop iteration of the Panda's solver
    cost ~0.2 ms plus ~0.9 us per slot on a 2-core Xeon (1000 targets, restarts=32: 276,
    161, 117 iterations and 92, 72, 63 ms at 128, 256, 384 slots); the slots that would
    idle at the end run the last targets' seeds side by side (`jaxkin._ik.queue`).
    """
    return min(size, max(384, -(-size // 8)))


#: XLA's compile options for a program whose fusions each run on one thread: its CPU
#: pass that splits a fusion's loop across the thread pool (the only pass that does) off
UNSPLIT = {"xla_disable_hlo_passes": "cpu-parallel-task-assigner"}

#: the most work-queue slots at which a CPU runs each fusion on one thread (`split`)
UNSPLIT_SLOTS = 512


#: the batch sizes up to which a padded batch takes the next power of two (`padded`)
POWERS_UP_TO = 4096


def padded(settings, size: int, n_seeds: int) -> int | None:
    """The rows of the program that solves a batch of `size` targets (of `n_seeds` seeds
    each) called outside any trace, for `settings` (resolved): the CPU's work queue solves
    a batch padded to the next power of two (at least 8; above `POWERS_UP_TO`, the next
    multiple of a quarter of the power of two below), whose extra rows it never takes, so
    that every batch size of a bucket runs one compiled program; the fused GPU kernel a
    batch padded to its launches (`fused.launch_targets`: 65536 targets at the defaults,
    whatever the seeds; every batch up to that shares one program, and the kernel skips
    the padding's blocks); None (the exact size) elsewhere.

    The answers do not change (a target's seeds come from its index, and its answer does
    not depend on the slots); the padding costs memory and the setup of its rows, not
    iterations. Within a bucket a new batch size costs two small programs (the padding
    and the slicing, ~0.1 s) instead of the solver's compile (~2 s on a 2-core Xeon); on
    a GPU, one program that calls the padded solve lowered once (`jaxkin._ik.api._whole`;
    XLA's compile of it, not the kernel's).
    """
    if size < 1:
        return None
    if settings.kernel == "fused" and settings.plan == "accelerator":
        launch = launch_targets(settings, n_seeds)
        return -(-size // launch) * launch
    if settings.plan != "cpu" or settings.kernel != "xla":
        return None
    if size <= POWERS_UP_TO:
        return max(8, 1 << (size - 1).bit_length())
    quarter = 1 << ((size.bit_length() - 1) - 2)
    return -(-size // quarter) * quarter


#: XLA's GPU option that turns its command buffers (CUDA graphs of a program's kernels)
#: off: a top-level `jk.ik` on the fused kernel launches three short programs (padding,
#: solve, slicing), and each one's graph, updated with the call's buffers, costs the host
#: more than the few launches it saves (`launch_options`)
NO_COMMAND_BUFFERS = {"xla_gpu_enable_command_buffer": ""}


def launch_options(settings) -> tuple[tuple[str, object], ...]:
    """XLA's compile options for the programs of a top-level solve with `settings`
    (resolved) that are launched one after another: the fused GPU kernel's without
    command buffers (`NO_COMMAND_BUFFERS`), else none."""
    if settings.kernel == "fused" and jax.default_backend() == "gpu":
        return tuple(NO_COMMAND_BUFFERS.items())
    return ()


def compile_options(settings, size: int) -> tuple[tuple[str, object], ...]:
    """XLA's compile options for the top-level program of a solve of `size` targets (a
    chunk's) with `settings` (resolved): the fused GPU kernel's kept in a file
    (`jaxkin._ik.kernel_cache.xla_options`) and `launch_options`, a small CPU work
    queue's fusions unsplit (`split`), else none."""
    if settings.kernel == "fused" and jax.default_backend() == "gpu":
        return launch_options(settings) + (xla_options() if settings.kernel_file else ())
    return () if split(settings, size) else tuple(UNSPLIT.items())


def split(settings, size: int) -> bool:
    """Whether XLA may split the fusions of a solve of `size` targets (a chunk's) across
    a CPU's threads: not for a work queue of at most `UNSPLIT_SLOTS` slots.

    A loop iteration's fusions over a few hundred slots take microseconds each, and a
    split one waits for its parts on another core. UR5 (an MJCF), restarts=32, 2-core
    Xeon, best of 30 calls, 4 pairs of processes: 1000 targets (384 slots) 13.2-13.9 ->
    11.9-12.3 ms, the Panda 23.4-24.9 -> 20.5-21.1 ms; 4000 targets (500 slots) 42.7-46.4
    -> 36.6-39.2 ms; 8000 (1000 slots) 79-81 ms either way; 20000 (2500 slots) 182-194
    -> 201-207 ms, slower unsplit. The answers are the same (the pass only divides loops).
    """
    return settings.plan != "cpu" or lane_count(size) > UNSPLIT_SLOTS


def plan(settings, size: int, n_seeds: int, batch: int | None = None) -> tuple[int, int]:
    """(groups, lanes): how many seeds of a target run side by side, and the slots, for
    `settings` (`jaxkin._ik.config.Settings`, resolved) and a chunk of `size` targets
    out of a whole `batch` (default `size`). The groups depend on the whole batch only,
    so that a chunked solve gives the answers of one call (the slots change the speed,
    never the answers).

    On a CPU the seeds run one after another (a target stops at its first success, so
    restarts cost only the targets that need them). An accelerator runs a few thousand
    slots in the time of one, and a loop iteration costs launches and a synchronization
    whatever its width: there a small batch runs its seeds side by side, so that it takes
    about max_iters iterations instead of up to (restarts + 1) max_iters. The answers
    then may differ from the CPU's (another seed may win) but meet the same tolerances.
    """
    if settings.plan == "cpu":
        return 1, lane_count(size)
    wide = settings.wide
    groups = max(1, min(n_seeds, wide // max(size if batch is None else batch, 1)))
    items = size * groups
    return groups, min(items, max(wide, -(-items // 8)))
