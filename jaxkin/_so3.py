"""Rotation helpers with gradients that stay finite at the singular points."""

from __future__ import annotations

import jax.numpy as jnp


def vee(w):
    """(..., 3, 3) skew-symmetric part -> (..., 3) vector."""
    return 0.5 * jnp.stack(
        [w[..., 2, 1] - w[..., 1, 2], w[..., 0, 2] - w[..., 2, 0], w[..., 1, 0] - w[..., 0, 1]], -1
    )


def log(rot):
    """The rotation vector (axis times angle, |.| in [0, pi]) of (..., 3, 3) rotations.

    Uses ``atan2(|v|, cos)`` for the angle, which is accurate near 0 and pi, and a
    separate branch near pi where the skew part vanishes. Every branch is evaluated
    on safe inputs ("double where"), so values and gradients stay finite everywhere.
    """
    v = vee(rot)  # sin(theta) * axis
    cos = 0.5 * (jnp.trace(rot, axis1=-2, axis2=-1) - 1.0)
    sin2 = jnp.sum(v * v, -1)
    tiny = jnp.finfo(rot.dtype).eps
    small = sin2 < tiny
    sin = jnp.sqrt(jnp.where(small, 1.0, sin2))
    theta = jnp.arctan2(sin, cos)
    generic = (theta / sin)[..., None] * v
    # near 0: theta / sin(theta) -> 1
    near_zero = v * (1.0 + (1.0 - cos)[..., None] / 3.0)
    # near pi: (R + R^T)/2 - cos I = (1 - cos) u u^T; take the column of the largest diagonal
    sym = 0.5 * (rot + jnp.swapaxes(rot, -1, -2)) - cos[..., None, None] * jnp.eye(
        3, dtype=rot.dtype
    )
    diag = jnp.diagonal(sym, axis1=-2, axis2=-1)
    k = jnp.argmax(diag, -1)
    col = jnp.take_along_axis(sym, k[..., None, None], -1)[..., 0]
    norm = jnp.sqrt(jnp.maximum(jnp.sum(col * col, -1), tiny))
    axis = col / norm[..., None]
    # the sign of the axis: agree with the (tiny) skew part where it has one
    sign = jnp.where(jnp.sum(axis * v, -1) < 0, -1.0, 1.0)
    theta_pi = jnp.arctan2(jnp.sqrt(jnp.maximum(sin2, tiny * tiny)), cos)
    near_pi = (sign * theta_pi)[..., None] * axis
    return jnp.where(small[..., None], jnp.where((cos > 0)[..., None], near_zero, near_pi), generic)
