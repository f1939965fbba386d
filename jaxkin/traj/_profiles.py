"""Time scaling: how fast a path s in [0, 1] is traversed over a duration T.

Every profile is a closed form in tau = t / T, so s, ds/dt and d2s/dt2 are exact,
broadcast over `t` and `duration`, and trace under `jit`, `vmap` and `grad`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .. import _validate as v
from .._errors import JaxkinError

PROFILES = ("linear", "trapezoid", "cubic", "quintic", "min_jerk", "step")


def check_profile(kind, name: str = "kind") -> str:
    if not isinstance(kind, str) or kind not in PROFILES:
        raise JaxkinError(f"{name}: expected one of {PROFILES}, got {kind!r}")
    return kind


def check_blend(blend) -> float:
    try:
        value = float(blend)
    except (TypeError, ValueError):
        value = float("nan")
    if v.is_tracer(blend) or not 0.0 < value <= 0.5:
        raise JaxkinError(
            "blend: expected a number in (0, 0.5] (the fraction of the duration spent "
            f"accelerating, and again decelerating), got {blend!r}"
        )
    return value


def check_positive(x, name: str, what: str) -> float:
    """A positive finite Python float (static: shapes and sample counts depend on it)."""
    if isinstance(x, bool) or v.is_tracer(x):
        raise JaxkinError(f"{name}: expected a positive finite number ({what}), got {x!r}")
    try:
        value = float(x)
    except (TypeError, ValueError):
        value = float("nan")
    if not (np.isfinite(value) and value > 0):
        raise JaxkinError(f"{name}: expected a positive finite number ({what}), got {x!r}")
    return value


def scaling(kind: str, t, duration, blend: float = 0.25):
    """`time_scaling` without the checks: (s, sdot, sddot), all broadcast.

    One compiled function serves every profile (the kind is an array index), so a
    program that compares profiles compiles once per shape.
    """
    return _scaling(jnp.int32(PROFILES.index(kind)), t, duration, blend)


@jax.jit
def _scaling(index, t, duration, blend):
    dt = jnp.result_type(t, duration)
    t = jnp.asarray(t, dt)
    T = jnp.asarray(duration, dt)
    tau = jnp.clip(t / T, 0.0, 1.0)
    inside = (t >= 0) & (t <= T)
    zero = jnp.zeros_like(tau)
    linear = (tau, jnp.where(inside, 1.0 / T, 0.0), zero)
    cubic = (
        tau * tau * (3.0 - 2.0 * tau),
        6.0 * tau * (1.0 - tau) / T,
        jnp.where(inside, (6.0 - 12.0 * tau) / T**2, 0.0),
    )
    # the minimum-jerk rest-to-rest motion (Flash and Hogan 1985) is this quintic
    quintic = (
        tau**3 * (10.0 + tau * (-15.0 + 6.0 * tau)),
        30.0 * tau**2 * (1.0 - tau) ** 2 / T,
        60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / T**2,
    )
    # accelerate for b T, cruise at v, decelerate for b T: v (1 - b) T = 1
    b = jnp.asarray(blend, dt)
    vel = 1.0 / ((1.0 - b) * T)
    acc = vel / (b * T)
    ta = b * T
    tc = jnp.clip(t, 0.0, T)
    up, down = tc < ta, tc > T - ta
    trapezoid = (
        jnp.where(
            up,
            0.5 * acc * tc**2,
            jnp.where(down, 1.0 - 0.5 * acc * (T - tc) ** 2, 0.5 * acc * ta**2 + vel * (tc - ta)),
        ),
        jnp.where(up, acc * tc, jnp.where(down, acc * (T - tc), vel)),
        jnp.where(inside, jnp.where(up, acc, jnp.where(down, -acc, zero)), 0.0),
    )
    step = (jnp.where(t > 0, 1.0, 0.0).astype(dt), zero, zero)
    table = {"linear": linear, "trapezoid": trapezoid, "cubic": cubic, "quintic": quintic,
             "min_jerk": quintic, "step": step}  # fmt: skip
    out = []
    for i in range(3):
        opts = [jnp.broadcast_to(jnp.asarray(table[k][i], dt), tau.shape) for k in PROFILES]
        out.append(jnp.select([index == j for j in range(len(PROFILES))], opts))
    s, ds, dds = out
    s = jnp.where(t >= T, 1.0, jnp.where(t <= 0, 0.0, s)).astype(dt)
    return s, ds, dds


def time_scaling(kind, t, duration, *, blend=0.25):
    """The path parameter s(t) in [0, 1] of a rest-to-rest motion, and its derivatives.

    With tau = t / duration:

    - ``"linear"``: s = tau, constant velocity 1 / T (the velocity jumps at both ends;
      the course's "better than nothing").
    - ``"trapezoid"``: constant acceleration for ``blend * T``, cruise, constant
      deceleration for ``blend * T``; peak velocity 1 / ((1 - b) T), peak acceleration
      1 / (b (1 - b) T^2). ``blend=0.5`` is the triangular (bang-bang acceleration) profile.
    - ``"cubic"``: s = 3 tau^2 - 2 tau^3, zero end velocities.
    - ``"quintic"``: s = 10 tau^3 - 15 tau^4 + 6 tau^5, zero end velocities and
      accelerations.
    - ``"min_jerk"``: the motion that minimizes the integral of squared jerk between rest
      states (Flash and Hogan); it is the same polynomial as ``"quintic"``.
    - ``"step"``: no trajectory at all: s jumps to 1 just after t = 0 (the degenerate case
      to compare against); its derivatives are returned as 0 (the impulse is not
      representable).

    Outside [0, T] the motion rests: s = 0 before, 1 after, derivatives 0. At t = 0 and
    t = T the formulas are used (so ``"linear"`` reports its velocity 1 / T there).

    **Arguments:**

    - `kind`: one of the names above.
    - `t`: (...) seconds.
    - `duration`: (...) seconds, T > 0, broadcast against `t`.
    - `blend`: ``"trapezoid"`` only: the fraction of T spent accelerating (and again
      decelerating), in (0, 0.5].

    **Returns:** `(s, sdot, sddot)`, each of the broadcast shape of `t` and `duration`:
    s (unitless), ds/dt (1/s), d2s/dt2 (1/s^2).
    """
    kind = check_profile(kind)
    blend = check_blend(blend)
    t = v.as_float(t, "t")
    if isinstance(duration, int | float) and not isinstance(duration, bool):
        # a Python number stays weakly typed, so a float32 `t` stays float32
        duration = check_positive(duration, "duration", "seconds")
    else:
        duration = v.as_float(duration, "duration")
    if not v.is_tracer(duration):
        d = np.asarray(duration)
        if not np.all(np.isfinite(d) & (d > 0)):
            raise JaxkinError(f"duration: expected positive finite seconds, got {d.tolist()}")
    try:
        jnp.broadcast_shapes(t.shape, np.shape(duration))
    except ValueError:
        raise JaxkinError(
            f"duration: shape {np.shape(duration)} does not broadcast against t's "
            f"shape {tuple(t.shape)}"
        ) from None
    return scaling(kind, t, duration, blend)
