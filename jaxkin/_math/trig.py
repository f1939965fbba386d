"""Sine and cosine that vectorize on a CPU, and angle wrapping."""

from __future__ import annotations

import contextlib
import contextvars

import jax
import jax.numpy as jnp
import numpy as np


def wrap(angle):
    """Angles wrapped to (-pi, pi], exactly for any finite angle (``jnp.sin`` and ``cos``
    reduce their argument exactly; a subtraction of 2 pi k would not for large angles)."""
    wrapped = jnp.arctan2(jnp.sin(angle), jnp.cos(angle))
    return jnp.where(wrapped <= -np.pi, wrapped + 2 * np.pi, wrapped)  # atan2(-0., -1) = -pi


#: |x| below which the polynomial path of `sincos` is accurate (Cody-Waite reduction:
#: the products k * (piece of pi/2) are exact only for small k)
POLY_RANGE = 8192.0


_range_checked: contextvars.ContextVar[bool] = contextvars.ContextVar(
    "jaxkin_sincos_range_checked", default=True
)


def sincos(x):
    """(sin x, cos x), vectorizable: XLA's CPU backend calls scalar libm for jnp.sin/cos.

    On a CPU, when every |x| is below `POLY_RANGE`, a polynomial (`_sincos_poly`); else,
    and on other backends, ``jnp.sin`` and ``jnp.cos``, which reduce their argument
    exactly. The choice is one `lax.cond` for the whole array (also under `vmap`, whose
    batch it sees whole), so a huge finite angle anywhere costs the libm path for that
    call (its other elements may then move by an ulp) but never a wrong answer: against
    NumPy in float64 the result is within 1 eps (float eps) for any finite x, NaN for NaN
    or +-inf. Traced inside `bounded_angles`, the CPU takes the polynomial without the
    check. The derivative is defined as (cos x, -sin x) of the same values.
    """
    return _sincos_checked(x) if _range_checked.get() else _sincos_bounded(x)


@contextlib.contextmanager
def bounded_angles():
    """Inside this block (while tracing), `sincos` skips its range check on a CPU: for the
    IK solver's loop, whose angles start in the joints' seed box and move by damped steps.
    The check is a `lax.cond` in every iteration: without it the Panda's default solve
    compiles ~0.1 s faster (2.64 against 2.72-2.78 s in one process, 2-core Xeon). Beyond
    `POLY_RANGE` the polynomial loses digits (finite, but no sine at 1e9 in float32);
    the solver's answers are judged outside the loop, with the check."""
    token = _range_checked.set(False)
    try:
        yield
    finally:
        _range_checked.reset(token)


@jax.custom_jvp
def _sincos_checked(x):
    return _sincos_values(x)


@jax.custom_jvp
def _sincos_bounded(x):
    return jax.lax.platform_dependent(x, cpu=_sincos_poly, default=_libm)


def _jvp_of(values):
    def jvp(primals, tangents):
        (x,), (dx,) = primals, tangents
        s, c = values(x)
        return (s, c), (c * dx, -s * dx)

    return jvp


_sincos_checked.defjvp(_jvp_of(_sincos_checked))
_sincos_bounded.defjvp(_jvp_of(_sincos_bounded))


def _libm(x):
    return jnp.sin(x), jnp.cos(x)


def _on_cpu(x):
    # NaN and inf give NaN on either path; they keep the polynomial, so that the other
    # elements of their batch stay bit for bit what they are without them
    in_range = jnp.all((jnp.abs(x) < POLY_RANGE) | ~jnp.isfinite(x))
    return jax.lax.cond(in_range, _sincos_poly, _libm, x)


@jax.custom_batching.custom_vmap
def _sincos_values(x):
    return jax.lax.platform_dependent(x, cpu=_on_cpu, default=_libm)


@_sincos_values.def_vmap
def _sincos_values_vmap(axis_size, in_batched, x):
    """Elementwise: the batched array is computed whole (one range check for the batch;
    a vmapped `lax.cond` would compute both paths)."""
    return _sincos_values(x), (in_batched[0], in_batched[0])


def _sincos_poly(x):
    """Cody-Waite reduction by pi/2, then Cephes' minimax polynomials on [-pi/4, pi/4].

    Measured against long-double references: within 1.6 ulp for |x| < 7, and an
    absolute error under 0.8 eps for |x| < 1e4 (float32) or 1e6 (float64); beyond,
    the reduction loses digits (at 1e9 in float32 it is no sine at all).
    """
    k = jnp.round(x * (2 / np.pi))
    if x.dtype == jnp.float32:
        r = ((x - k * 1.5703125) - k * 4.837512969970703125e-4) - k * 7.54978995489188216e-8
        z = r * r
        s = r + r * z * (-1.6666654611e-1 + z * (8.3321608736e-3 + z * -1.9515295891e-4))
        c = (1.0 - 0.5 * z) + z * z * (
            4.166664568298827e-2 + z * (-1.388731625493765e-3 + z * 2.443315711809948e-5)
        )
    else:
        r = (x - k * 1.57079632673412561417) - k * 6.07710050650619224932e-11
        z = r * r
        s = r + r * z * (
            -1.66666666666666307295e-1
            + z
            * (
                8.33333333332211858878e-3
                + z
                * (
                    -1.98412698295895385996e-4
                    + z
                    * (
                        2.75573136213857245213e-6
                        + z * (-2.50507477628578072866e-8 + z * 1.58962301576546568060e-10)
                    )
                )
            )
        )
        c = (1.0 - 0.5 * z) + z * z * (
            4.16666666666665929218e-2
            + z
            * (
                -1.38888888888730564116e-3
                + z
                * (
                    2.48015872888517045348e-5
                    + z
                    * (
                        -2.75573141792967388112e-7
                        + z * (2.08757008419747316778e-9 + z * -1.13585365213876817300e-11)
                    )
                )
            )
        )
    quadrant = k.astype(jnp.int32) & 3
    odd = (quadrant & 1) == 1
    sin = jnp.where(odd, c, s)
    cos = jnp.where(odd, s, c)
    return jnp.where(quadrant >= 2, -sin, sin), jnp.where(
        (quadrant == 1) | (quadrant == 2), -cos, cos
    )
