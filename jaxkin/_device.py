"""Whether the default device is one that jaxkin's fused GPU kernels (Pallas, Triton) run
on: `jaxkin._fk_fused` (fk) and `jaxkin._ik.fused` (IK)."""

from __future__ import annotations

import warnings

import jax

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
