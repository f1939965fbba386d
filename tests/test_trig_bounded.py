"""`sincos` inside `bounded_angles` (the IK loop's): the same polynomial without the
range check, checked against NumPy, with its derivative."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxkin._math.trig import POLY_RANGE, bounded_angles, sincos


def test_bounded_sincos_is_the_checked_one_in_range():
    x = np.concatenate([np.linspace(-20.0, 20.0, 401), [POLY_RANGE * 0.999, -1e-30, 0.0]])
    x = jnp.asarray(x, jnp.float32)

    def bounded(x):
        with bounded_angles():
            return sincos(x)

    s, c = jax.jit(bounded)(x)
    ref_s, ref_c = jax.jit(sincos)(x)
    np.testing.assert_array_equal(s, ref_s)  # in range the checked path is the polynomial
    np.testing.assert_array_equal(c, ref_c)
    x64 = np.asarray(x, np.float64)
    np.testing.assert_allclose(s, np.sin(x64), atol=2e-7)
    np.testing.assert_allclose(c, np.cos(x64), atol=2e-7)
    # the derivative (cos, -sin), traced inside the block too
    ds = jax.jit(jax.grad(lambda x: bounded(x)[0].sum()))(x)
    np.testing.assert_array_equal(ds, c)
    # outside the block the range check is back: a huge angle is exact again
    big = jnp.asarray([1e9], jnp.float32)
    np.testing.assert_allclose(sincos(big)[0], np.sin(np.float64(np.float32(1e9))), atol=1e-6)
