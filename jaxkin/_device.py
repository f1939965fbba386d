"""Whether the default device is one that jaxkin's fused GPU kernels (Pallas, Triton) run
on: `jaxkin._fk_fused` (fk) and `jaxkin._ik.fused` (IK)."""

from __future__ import annotations

import functools
import importlib
import time
import warnings

import jax
import numpy as np
from jax._src import core as jax_core

#: why the kernels are off for this process (`give_up`), or None
_failed: str | None = None


def fused_kernels() -> bool:
    """One NVIDIA GPU that Pallas' Triton backend supports (compute capability 8.0,
    Ampere, or newer) is the default device, and no kernel has failed to build in this
    process (`give_up`). Several devices take XLA's programs, which XLA partitions
    across them (a kernel's custom call would run on one)."""
    if _failed is not None or jax.default_backend() != "gpu" or jax.device_count() != 1:
        return False
    return capability() >= 8.0 and triton()


def give_up(exc: BaseException, stacklevel: int = 2) -> None:
    """Turn the kernels off for the rest of the process, with a warning that names `exc`:
    a first call that chose a kernel by default failed where XLA's program did not (a
    Triton or jaxlib that refuses the kernel), so the defaults keep working, slower.
    `stacklevel`: `warnings.warn`'s, counted from the caller of `give_up`."""
    global _failed
    _failed = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:300]
    warnings.warn(
        f"jaxkin: the fused GPU kernel could not be built ({type(exc).__name__}: {_failed}); "
        "jaxkin uses XLA's programs instead for the rest of this process "
        "(JAXKIN_IK_KERNEL=xla chooses them from the start)",
        RuntimeWarning,
        stacklevel=stacklevel + 1,
    )


def capability() -> float:
    """The CUDA compute capability of the first device (0 where it has none: ROCm, CPU)."""
    try:
        return float(jax.devices()[0].compute_capability)
    except (AttributeError, TypeError, ValueError):
        return 0.0


def triton() -> bool:
    """Whether this jax has Pallas' Triton (GPU) backend."""
    try:
        from jax.experimental.pallas import triton  # noqa: F401
    except ImportError:  # pragma: no cover - a jax without Pallas' GPU backend
        return False
    return True


def kernels_chosen(chosen: bool) -> bool:
    """`chosen`, after loading Pallas where it is (`load_pallas`): asked before a program
    whose trace may build a kernel."""
    if chosen:
        load_pallas()
    return chosen


@functools.cache
def load_pallas() -> None:
    """Import Pallas and the module of its fuser, which register states of JAX's tracing
    context (jax 0.12: two in `jax._src.pallas.core`, one in the fuser's `fusible`). Where
    a kernel's trace imported them, the context that JAX's jit caches are keyed by
    changed under the programs traced before, so the next call of each traced and
    compiled it again (on jax 0.12.1, a padded batch of another size)."""
    for name in ("jax.experimental.pallas", "jax._src.pallas.fuser"):
        try:
            importlib.import_module(name)
        except Exception:  # pragma: no cover - a jax without them: only a retrace at stake
            pass


def top_level() -> bool:
    """Whether no JAX transformation is tracing: a call here compiles and runs its own
    program (and may carry compile options, which JAX refuses on a nested one)."""
    clean = getattr(jax_core, "trace_state_clean", None)
    return clean is not None and clean()


def scalar(value, dtype):
    """`jnp.asarray(value, dtype)` for a Python number, made once per value, dtype and
    default device and kept (concrete also under a trace): a call's scalar arguments
    then cost no operation and no copy to the device (four eager conversions took ~0.3 ms
    of a 2.9 ms `jk.ik` of 8 targets on a 2-core AMD EPYC)."""
    return _scalar(value, dtype, jax.config.jax_default_device)


@functools.lru_cache(maxsize=256)
def _scalar(value, dtype, device):
    with jax.ensure_compile_time_eval():  # a copy, no operation to compile
        return jax.device_put(np.asarray(value, dtype))


#: how long `settle` polls for an answer (s)
SETTLE_S = 1e-3


def settle(tree, seconds: float | None = None) -> bool:
    """Poll the arrays of `tree` (the outputs of one program) until they are ready, for
    at most `seconds` (default `SETTLE_S`); whether they are.

    A top-level `jk.ik` on the fused kernel returns this way: a short solve comes back
    ready, so that a caller who reads it (or waits for it) at once is not paced by the
    wake of a thread blocked on the GPU, which took ~0.2 ms on the cloud hosts measured
    (batch 2000 of the Panda on an H200, median of 300 calls: 1.23-1.25 ms waited for by
    `block_until_ready`, 0.97-1.11 ms polled; bench/README.md, run 27). A longer solve
    returns after `seconds`, still running, as JAX's dispatch does."""
    leaves = [x for x in jax.tree_util.tree_leaves(tree) if hasattr(x, "is_ready")]
    if not leaves:
        return True
    last = leaves[-1]  # one program's outputs are ready together
    until = time.perf_counter() + (SETTLE_S if seconds is None else seconds)
    while not last.is_ready():
        if time.perf_counter() > until:
            return False
    return all(x.is_ready() for x in leaves)


def kernel_or_xla(call, stacklevel: int = 2):
    """`call(True)`, through a fused kernel that the defaults chose; where that fails (a
    jaxlib or Triton that cannot build the kernel) but `call(False)`, XLA's program, does
    not, the latter's answer, and the kernels off for the rest of the process with a
    warning (`give_up`; `stacklevel` as its, from the caller). Where both fail, the
    kernel's error. Only a top-level call (`top_level`) compiles here, so only it can
    fall back."""
    try:
        return call(True)
    except Exception as exc:
        try:
            out = call(False)
        except Exception:
            raise exc from None
        give_up(exc, stacklevel + 1)
        return out
