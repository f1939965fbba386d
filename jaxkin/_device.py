"""Whether the default device is one that jaxkin's fused GPU kernels (Pallas, Triton) run
on: `jaxkin._fk_fused` (fk) and `jaxkin._ik.fused` (IK)."""

from __future__ import annotations

import jax


def fused_kernels() -> bool:
    """One NVIDIA GPU that Pallas' Triton backend supports (compute capability 8.0,
    Ampere, or newer) is the default device. Several devices take XLA's programs, which
    XLA partitions across them (a kernel's custom call would run on one)."""
    if jax.default_backend() != "gpu" or jax.device_count() != 1:
        return False
    return capability() >= 8.0 and triton()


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
