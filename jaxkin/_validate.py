"""Host-side checks shared by the public functions.

Everything here runs before tracing. Values that are tracers (inside `jit`,
`grad`, `vmap`) are checked for shape and dtype only; their values are checked
by the traced code itself (non-finite inputs give `success=False`, never a
silent wrong answer).
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np

from ._errors import JaxkinError


def float_dtype():
    """The default float dtype: float32, or float64 when `jax_enable_x64` is on."""
    return jnp.result_type(float)


def is_tracer(x) -> bool:
    return isinstance(x, jax.core.Tracer)


def describe(x) -> str:
    shape = getattr(x, "shape", None)
    dtype = getattr(x, "dtype", None)
    if shape is not None:
        return f"an array of shape {tuple(shape)} and dtype {dtype}"
    return f"{type(x).__name__} {x!r}"[:120]


def as_float(x, name: str):
    """`x` as a JAX float array; lists, NumPy arrays and ints are accepted.

    Floating inputs keep their (canonical) dtype, except half precision (float16,
    bfloat16), which becomes float32: its 3 significant digits cannot resolve a pose,
    and IK tolerances would be met by rounding alone. Ints become the default float
    dtype. Bool, complex, object and string inputs raise `JaxkinError`.
    """
    if isinstance(x, jax.Array):
        if x.dtype == np.float32 or x.dtype == np.float64:
            return x  # as jnp.asarray would give it, without its ~12 us
        arr = x
    elif isinstance(x, list | tuple) and any(map(is_tracer, jax.tree_util.tree_leaves(x))):
        # a list passed through `jit` or `vmap` arrives as a list of tracers
        try:
            arr = jnp.asarray(x)
        except (ValueError, TypeError) as exc:
            raise JaxkinError(
                f"{name}: expected a numeric array, got {describe(x)} ({exc})"
            ) from None
    else:
        try:
            arr = np.asarray(x)
        except (ValueError, TypeError) as exc:
            raise JaxkinError(
                f"{name}: expected a numeric array, got {describe(x)} ({exc})"
            ) from None
    kind = np.dtype(arr.dtype).kind
    if jnp.issubdtype(arr.dtype, jnp.floating):  # bfloat16 has kind "V"
        if np.dtype(arr.dtype).itemsize < 4:
            return jnp.asarray(arr, dtype=jnp.float32)
        return jnp.asarray(arr)
    if kind in "iu":
        return jnp.asarray(arr, dtype=float_dtype())
    raise JaxkinError(f"{name}: expected a real (float or integer) array, got {describe(arr)}")


def check_last_dim(x, name: str, sizes: tuple[int, ...], what: str):
    """Raise unless `x` has rank >= 1 and a last axis whose length is one of `sizes`."""
    if x.ndim == 0 or x.shape[-1] not in sizes:
        want = " or ".join(f"(..., {s})" for s in sizes)
        raise JaxkinError(f"{name}: expected shape {want} {what}, got shape {tuple(x.shape)}")


#: elements from which a check of a JAX array's values runs where the array lives (one
#: reduction on the device and a bool back) instead of copying the array to the host
DEVICE_CHECK_SIZE = 1 << 16


def _on_device(x) -> bool:
    return isinstance(x, jax.Array) and x.size >= DEVICE_CHECK_SIZE


def all_finite(x) -> bool:
    """True when every value of the concrete array `x` is finite."""
    if _on_device(x):
        return bool(jnp.isfinite(x).all())
    return bool(np.all(np.isfinite(np.asarray(x))))


def check_finite(x, name: str, *, nonnegative: bool = False):
    """Raise on NaN/inf (and negative values if asked) when `x` is concrete."""
    if is_tracer(x):
        return
    if _on_device(x) and all_finite(x) and not (nonnegative and bool((x < 0).any())):
        return  # a large array is copied to the host only to describe what is wrong
    arr = np.asarray(x)
    bad = ~np.isfinite(arr)
    if np.any(bad):
        raise JaxkinError(f"{name}: expected finite values, got {_offending(arr, bad)}")
    bad = arr < 0
    if nonnegative and np.any(bad):
        raise JaxkinError(f"{name}: expected values >= 0, got {_offending(arr, bad)}")


def _offending(arr, bad) -> str:
    """The values, or for a large array the count and the first offending entry (a
    message must not print a million numbers)."""
    if arr.size <= 8:
        return str(arr.tolist())
    first = tuple(int(i) for i in np.argwhere(bad)[0])
    return f"{int(bad.sum())} bad of {arr.size} values, the first {arr[first]} at index {first}"


def joint_config(chain, q, name: str = "q"):
    """Check and convert a joint configuration `q` of shape (..., n) for `chain`."""
    q = as_float(q, name)
    n = chain.dof
    if q.ndim == 0 or q.shape[-1] != n:
        raise JaxkinError(
            f"{name}: expected shape (..., {n}) for a chain of {n} joints, "
            f"got shape {tuple(q.shape)}"
        )
    return q


def frame_index(chain, frame, name: str = "frame") -> int:
    """A frame index in [0, F) (negative counts from the end; F = n+1 for a serial chain)."""
    if isinstance(frame, bool) or not isinstance(frame, int | np.integer):
        raise JaxkinError(f"{name}: expected an int frame index, got {describe(frame)}")
    n1 = chain.frame_count
    if not -n1 <= frame < n1:
        raise JaxkinError(
            f"{name}: expected an index in [{-n1}, {n1 - 1}] ({n1} frames), got {frame}"
        )
    return int(frame) % n1


def memory_bytes() -> int:
    """This machine's physical memory in bytes (2^40 where the OS does not say)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 1 << 40


def finite_columns(rows):
    """(B,) bool, traced: whether every entry of each column of `rows` (m, B) is finite,
    as one elementwise expression (XLA fuses it into what reads it; a reduction over the
    m entries would be a GPU kernel of its own)."""
    finite = jnp.isfinite(rows[0])
    for row in rows[1:]:
        finite = finite & jnp.isfinite(row)
    return finite
