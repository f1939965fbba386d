"""Closed-form inverse kinematics for the course's planar arms (2R, 3R, PR, RPR).

Every solver returns all branches of its closed form, ``sols`` of shape
(..., branches, n), and ``valid`` of shape (..., branches): True where that branch
reaches the target (to within ``tol`` meters) and lies within the joint range.
Revolute angles are wrapped to (-pi, pi].

An unreachable target never gives NaN: the square roots are clipped, so each
branch is the closest reach (the arm stretched or folded towards the target) with
``valid=False``. A branch that reaches the target but lies outside the joint range
(the slide of a prismatic joint) is returned as computed, with ``valid=False``. A
non-finite target or length (possible only inside `jit`, where values cannot be
checked on the host) gives finite zeros-based output with ``valid=False``. ``valid``
implies finite: a target so far away that its squared distance overflows the dtype
(beyond ~1.8e19 m in float32, ~1.3e154 m in float64) gives ``valid=False`` on every
branch, whatever the branch holds (NaN or inf among them).

The default ``tol`` is ``100 * machine_eps * (arm size + target distance)``, in the
dtype of the inputs: validity means "reached up to rounding". At the workspace
boundary the joint angles are ill-conditioned (an error of ``eps`` in the distance
moves the elbow by about ``sqrt(eps)``) while the tip is not, so a target within
``8 eps`` (relative, and at most `tol`) of the boundary is solved as on it: the
branches then coincide exactly, e.g. [3 pi/4, 0] for unit links and [-sqrt2, sqrt2]
in float32 too.

The arms, matching chains and branch order:

- `two_link`: `jk.planar([l1, l2])`. Branch 0 has theta2 in [0, pi], branch 1 in
  [-pi, 0] (-pi wraps to pi).
- `three_link`: `jk.planar([l1, l2, l3])`, the wrist point solved by `two_link`,
  same branch order.
- `pr`: `pr_chain(l1, d_range)`. Branch 0 has cos(theta) >= 0 (the link points up,
  the smaller slide d), branch 1 cos(theta) <= 0.
- `rpr`: `rpr_chain(l3, d_min)`. Branch 0 has d2 >= 0 (theta1 points at the wrist),
  branch 1 d2 <= 0 (theta1 turned by pi).

Branches coincide at the workspace boundary: 2R/3R at full reach or fully folded,
PR at |x| = l1, RPR when the wrist is at the origin.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from . import _validate as v
from ._errors import JaxkinError
from ._math.trig import wrap
from ._model.planar import PlanarChain, planar

__all__ = ["pr", "pr_chain", "rpr", "rpr_chain", "three_link", "two_link"]

_TOL_EPS = 100.0


# -- numerics with finite values and gradients at the singular points ----------------------


def _safe_sqrt(u):
    """sqrt of u >= 0 whose gradient is 0 (not inf) at u = 0."""
    pos = u > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, u, 1.0)), 0.0)


def _safe_atan2(y, x):
    """atan2 that is 0, with gradient 0, at y = x = 0."""
    zero = (x == 0) & (y == 0)
    return jnp.arctan2(jnp.where(zero, 0.0, y), jnp.where(zero, 1.0, x))


def _safe_norm(x, y):
    return _safe_sqrt(x * x + y * y)


def _fix_pi(angle):
    """Map -pi (atan2 of -0.0, say) to pi, for angles already in [-pi, pi]."""
    return jnp.where(angle <= -np.pi, angle + 2 * np.pi, angle)


# -- host-side input handling --------------------------------------------------------------


def _scalar_like(x, name: str):
    """A float array; Python scalars stay weakly typed so they adopt the target's dtype."""
    if isinstance(x, bool):
        raise JaxkinError(f"{name}: expected a real number or array, got {v.describe(x)}")
    if isinstance(x, int | float):
        return jnp.asarray(float(x))
    return v.as_float(x, name)


def _target(target, name: str, size: int, what: str):
    t = v.as_float(target, name)
    v.check_last_dim(t, name, (size,), what)
    return t


def _length(x, name: str):
    arr = _scalar_like(x, name)
    v.check_finite(arr, name, nonnegative=True)
    return arr


def _check_batch(target, named: dict):
    """Raise unless the target's batch shape (...) and the parameters' shapes broadcast."""
    try:
        jnp.broadcast_shapes(target.shape[:-1], *(a.shape for a in named.values()))
    except ValueError:
        shapes = ", ".join(f"{k} {tuple(a.shape)}" for k, a in named.items())
        raise JaxkinError(
            f"{', '.join(named)}: expected shapes that broadcast with the target's batch shape "
            f"{tuple(target.shape[:-1])}, got {shapes}"
        ) from None


def _prepare(target, lengths, limits=()):
    """Split a (..., k) target into k arrays; broadcast everything to one batch shape.

    The dtype comes from the target and the lengths; the limits follow it. Non-finite
    targets or lengths are replaced by 0 and flagged in the returned mask.
    """
    dt = jnp.result_type(target, *lengths)
    if not jnp.issubdtype(dt, jnp.floating):
        dt = v.float_dtype()
    parts = [target[..., i] for i in range(target.shape[-1])] + list(lengths)
    batch = jnp.broadcast_shapes(*(p.shape for p in parts), *(a.shape for a in limits))
    parts = [jnp.broadcast_to(p.astype(dt), batch) for p in parts]
    ok = jnp.ones(batch, bool)
    for p in parts:
        ok = ok & jnp.isfinite(p)
    parts = [jnp.where(ok, p, 0.0) for p in parts]
    limits = [jnp.broadcast_to(a.astype(dt), batch) for a in limits]
    return parts, limits, ok


def _tol(tol, dt, scale):
    """The reach tolerance: `tol` (checked by `_check_tol`) or the default for `scale`."""
    if tol is None:
        return _TOL_EPS * float(jnp.finfo(dt).eps) * scale
    return float(tol)


def _within(err, tol):
    """err <= tol, and False where the tolerance overflowed (the default tol grows with
    the target's distance, whose square overflows beyond ~1.8e19 m in float32)."""
    return (err <= tol) & jnp.isfinite(tol)


def _finite(sols, valid):
    """`valid` only for branches whose entries are all finite: valid implies finite."""
    return sols, valid & jnp.all(jnp.isfinite(sols), -1)


def _snap_band(tol, dt, scale):
    """Distance from the workspace boundary treated as on it: a few roundings, <= tol."""
    band = 8.0 * float(jnp.finfo(dt).eps) * scale
    return band if tol is None else jnp.minimum(band, tol)


def _check_tol(tol):
    if tol is not None:
        try:
            t = float(tol)
        except (TypeError, ValueError):
            raise JaxkinError(
                f"tol: expected a number >= 0 (meters), got {v.describe(tol)}"
            ) from None
        if not t >= 0 or not np.isfinite(t):
            raise JaxkinError(f"tol: expected a finite number >= 0 (meters), got {tol!r}")
        return t
    return None


# -- kernels on batch-shaped arrays of one dtype ---------------------------------------------


def _two_link(x, y, l1, l2, tol, extra_scale=0.0):
    """theta1, theta2 (..., 2) and reach (..., 2) for the wrist/tip point (x, y)."""
    r = _safe_norm(x, y)
    lsum = l1 + l2
    ldiff = jnp.abs(l1 - l2)
    # tan^2(theta2 / 2) = ((l1+l2)^2 - r^2) / (r^2 - (l1-l2)^2). Factored, the differences
    # lose no digits near the boundary, and clipping them gives the stretched (theta2 = 0)
    # or folded (theta2 = pi) closest reach when the target is out of the annulus. Within
    # rounding of the boundary they snap to 0: theta2 there moves by sqrt(rounding), the
    # tip only by the rounding, and the branches then coincide exactly.
    band = _snap_band(tol, x.dtype, lsum + r + extra_scale)
    outer, inner = lsum - r, r - ldiff
    n2 = jnp.where(outer > band, outer, 0.0) * (lsum + r)
    m2 = jnp.where(inner > band, inner, 0.0) * (r + ldiff)
    n, m = _safe_sqrt(n2), _safe_sqrt(m2)
    t2 = 2.0 * _safe_atan2(n, m)  # [0, pi]
    theta2 = jnp.stack([t2, _fix_pi(-t2)], -1)
    # cos and sin of theta2 from the half-angle tangent n / m
    d2 = n2 + m2
    deg = d2 == 0  # a zero-length link: theta2 is arbitrary, take 0
    d2 = jnp.where(deg, 1.0, d2)
    c2 = jnp.where(deg, 1.0, (m2 - n2) / d2)
    s2 = jnp.where(deg, 0.0, 2.0 * n * m / d2)
    s2 = jnp.stack([s2, -s2], -1)
    # the elbow triangle puts the tip at (p, q) in the frame of link 1; theta1 turns that
    # vector onto (x, y): theta1 = atan2(y, x) - atan2(q, p) in one atan2
    p = (l1 + l2 * c2)[..., None]
    q = l2[..., None] * s2
    xb, yb = x[..., None], y[..., None]
    theta1 = _fix_pi(_safe_atan2(yb * p - xb * q, xb * p + yb * q))
    # the tip lies at distance |(p, q)| from the base, in the target's direction (or
    # anywhere, when r = 0): the residual is the gap between the two distances
    err = jnp.abs(_safe_norm(p, q) - r[..., None])
    tol = _tol(tol, x.dtype, lsum + r + extra_scale)
    reach = _within(err, jnp.asarray(tol, x.dtype)[..., None])
    return theta1, theta2, reach


# -- public solvers -----------------------------------------------------------------------


def two_link(target_xy, l1, l2, *, tol=None):
    """All closed-form solutions of a planar 2R arm (`jk.planar([l1, l2])`) for a point.

    **Arguments:**

    - `target_xy`: (..., 2) tip position [x, y] in meters.
    - `l1`, `l2`: link lengths in meters, >= 0; scalars or arrays broadcasting with the
      target's batch shape (...).
    - `tol`: reach tolerance in meters; default ``100 eps (l1 + l2 + |target|)``.

    **Returns:** `(sols, valid)`: `sols` (..., 2, 2) with rows [theta1, theta2] in
    radians, wrapped to (-pi, pi]; branch 0 has theta2 in [0, pi] (the elbow lies
    clockwise of the line from the base to the target), branch 1 has theta2 in
    [-pi, 0]. `valid` (..., 2) bool: the branch reaches the target. At full reach
    (or fully folded) both branches coincide. Out of reach, both are the closest
    reach (stretched or folded towards the target) with `valid=False`.
    """
    tol = _check_tol(tol)
    t = _target(target_xy, "target_xy", 2, "(a tip position [x, y])")
    a1, a2 = _length(l1, "l1"), _length(l2, "l2")
    _check_batch(t, {"l1": a1, "l2": a2})
    return _two_link_solve(t, a1, a2, tol=tol)


@functools.partial(jax.jit, static_argnames="tol")
def _two_link_solve(t, a1, a2, *, tol):
    (x, y, a1, a2), _, ok = _prepare(t, (a1, a2))
    th1, th2, reach = _two_link(x, y, a1, a2, tol)
    return _finite(jnp.stack([th1, th2], -1), reach & ok[..., None])


def three_link(target_pose, l1, l2, l3, *, tol=None):
    """All closed-form solutions of a planar 3R arm (`jk.planar([l1, l2, l3])`) for a pose.

    The wrist point ``(x, y) - l3 (cos phi, sin phi)`` is solved by `two_link`, then
    ``theta3 = phi - theta1 - theta2``.

    **Arguments:**

    - `target_pose`: (..., 3) tip pose [x, y, phi] (m, m, rad); phi is the angle of the
      last link, any real value.
    - `l1`, `l2`, `l3`: link lengths in meters, >= 0; scalars or arrays broadcasting
      with the target's batch shape (...).
    - `tol`: reach tolerance in meters; default ``100 eps (l1 + l2 + l3 + |wrist|)``.

    **Returns:** `(sols, valid)`: `sols` (..., 2, 3) with rows [theta1, theta2, theta3]
    in radians, wrapped to (-pi, pi]; branch 0 has theta2 in [0, pi], branch 1 in
    [-pi, 0], as for `two_link`. `valid` (..., 2) bool: the branch reaches the pose.
    An unreachable wrist gives the closest wrist reach with the requested tip angle,
    `valid=False`.
    """
    tol = _check_tol(tol)
    t = _target(target_pose, "target_pose", 3, "(a tip pose [x, y, phi])")
    a1, a2, a3 = _length(l1, "l1"), _length(l2, "l2"), _length(l3, "l3")
    _check_batch(t, {"l1": a1, "l2": a2, "l3": a3})
    return _three_link_solve(t, a1, a2, a3, tol=tol)


@functools.partial(jax.jit, static_argnames="tol")
def _three_link_solve(t, a1, a2, a3, *, tol):
    (x, y, phi, a1, a2, a3), _, ok = _prepare(t, (a1, a2, a3))
    wx, wy = x - a3 * jnp.cos(phi), y - a3 * jnp.sin(phi)
    th1, th2, reach = _two_link(wx, wy, a1, a2, tol, extra_scale=a3)
    th3 = wrap(phi[..., None] - th1 - th2)
    return _finite(jnp.stack([th1, th2, th3], -1), reach & ok[..., None])


def _d_range(d_range):
    arr = v.as_float(d_range, "d_range")
    v.check_last_dim(arr, "d_range", (2,), "(lower, upper) slide limits in meters")
    if not v.is_tracer(arr):
        a = np.asarray(arr)
        if np.any(np.isnan(a)) or np.any(a[..., 0] > a[..., 1]):
            raise JaxkinError(f"d_range: expected lower <= upper and no NaN, got {a.tolist()}")
    return arr[..., 0], arr[..., 1]


def pr(target_xy, l1, d_range=(0.0, 1.0), *, tol=None):
    """All closed-form solutions of the PR arm (`pr_chain(l1, d_range)`) for a point.

    The arm: a prismatic joint d along world y, then a revolute joint theta carrying a
    link l1 that points along +y at theta = 0, so ``x = -l1 sin(theta)`` and
    ``y = d + l1 cos(theta)``.

    **Arguments:**

    - `target_xy`: (..., 2) tip position [x, y] in meters.
    - `l1`: link length in meters, >= 0; a scalar or an array broadcasting with the
      target's batch shape (...).
    - `d_range`: (lower, upper) slide limits in meters, lower <= upper (+-inf allowed);
      shape (2,) or (..., 2) broadcasting with the batch.
    - `tol`: tolerance in meters for the reach and the slide limits; default
      ``100 eps (l1 + |target|)``.

    **Returns:** `(sols, valid)`: `sols` (..., 2, 2) with rows [d, theta] (m, rad, theta
    wrapped to (-pi, pi]); branch 0 has cos(theta) >= 0 (link up, d = y - sqrt(l1^2 -
    x^2)), branch 1 cos(theta) <= 0 (link down, d = y + sqrt(l1^2 - x^2)). `valid`
    (..., 2) bool: the branch reaches the target and d is within `d_range`. At
    |x| = l1 the branches coincide; for |x| > l1 both are the closest reach (theta =
    -+pi/2, d = y) with `valid=False`. A branch with d out of range is returned as
    computed, with `valid=False`.
    """
    tol = _check_tol(tol)
    t = _target(target_xy, "target_xy", 2, "(a tip position [x, y])")
    a1 = _length(l1, "l1")
    lo, hi = _d_range(d_range)
    _check_batch(t, {"l1": a1, "d_range": lo})
    return _pr_solve(t, a1, lo, hi, tol=tol)


@functools.partial(jax.jit, static_argnames="tol")
def _pr_solve(t, a1, lo, hi, *, tol):
    (x, y, a1), (lo, hi), ok = _prepare(t, (a1,), (lo, hi))
    dt = x.dtype
    ok = ok & ~jnp.isnan(lo) & ~jnp.isnan(hi)
    ax = jnp.abs(x)
    # l1 cos(theta), clipped to 0 beyond |x| = l1 (the link horizontal, closest reach)
    # (snapped to 0 within rounding of |x| = l1, as for two_link)
    gap = a1 - ax
    band = _snap_band(tol, dt, a1 + _safe_norm(x, y))
    lc = _safe_sqrt(jnp.where(gap > band, gap, 0.0) * (a1 + ax))
    lcb = jnp.stack([lc, -lc], -1)
    xb = jnp.broadcast_to(-x[..., None], lcb.shape)
    theta = _fix_pi(_safe_atan2(xb, lcb))
    d = y[..., None] - lcb
    # the tip reaches (x, y) exactly when |x| <= l1; beyond, it stops |x| - l1 short
    err = jnp.maximum(ax - a1, 0.0)[..., None]
    tol = jnp.asarray(_tol(tol, dt, a1 + _safe_norm(x, y)), dt)[..., None]
    valid = _within(err, tol) & (d >= lo[..., None] - tol) & (d <= hi[..., None] + tol)
    return _finite(jnp.stack([d, theta], -1), valid & ok[..., None])


def rpr(target_pose, l3, d_min=0.0, *, tol=None):
    """All closed-form solutions of the RPR arm (`rpr_chain(l3, d_min)`) for a pose.

    The arm: a revolute joint theta1 at the origin, a prismatic joint d2 along that
    link to the second revolute joint, then theta3 with a link l3 to the tip. The tip
    angle is theta1 + theta3, the wrist ``(x, y) - l3 (cos theta_e, sin theta_e)`` lies
    at ``d2 (cos theta1, sin theta1)``.

    **Arguments:**

    - `target_pose`: (..., 3) tip pose [x, y, theta_e] (m, m, rad).
    - `l3`: last link length in meters, >= 0; a scalar or an array broadcasting with
      the target's batch shape (...).
    - `d_min`: the slide's lower limit d2 >= d_min in meters (no upper limit); a scalar
      or an array broadcasting with the batch.
    - `tol`: tolerance in meters for the slide limit; default ``100 eps (l3 + |target|)``.

    **Returns:** `(sols, valid)`: `sols` (..., 2, 3) with rows [theta1, d2, theta3]
    (rad, m, rad, angles wrapped to (-pi, pi]); branch 0 has d2 = |wrist| >= 0, branch 1
    d2 = -|wrist| with theta1 turned by pi. `valid` (..., 2) bool: d2 >= d_min. Every
    pose is reachable by one of the branches when d_min <= 0; a branch with d2 < d_min
    is returned as computed, with `valid=False`. With the wrist at the origin the
    branches coincide (theta1 = 0 and pi).
    """
    tol = _check_tol(tol)
    t = _target(target_pose, "target_pose", 3, "(a tip pose [x, y, theta_e])")
    a3 = _length(l3, "l3")
    dm = _scalar_like(d_min, "d_min")
    if not v.is_tracer(dm):
        arr = np.asarray(dm)
        if np.any(np.isnan(arr)) or np.any(arr == np.inf):
            raise JaxkinError(f"d_min: expected a lower slide limit < inf, got {arr.tolist()}")
    _check_batch(t, {"l3": a3, "d_min": dm})
    return _rpr_solve(t, a3, dm, tol=tol)


@functools.partial(jax.jit, static_argnames="tol")
def _rpr_solve(t, a3, dm, *, tol):
    (x, y, th_e, a3), (dm,), ok = _prepare(t, (a3,), (dm,))
    dt = x.dtype
    ok = ok & ~jnp.isnan(dm)
    wx, wy = x - a3 * jnp.cos(th_e), y - a3 * jnp.sin(th_e)
    rho = _safe_norm(wx, wy)
    th1_0 = _fix_pi(_safe_atan2(wy, wx))
    th1 = jnp.stack([th1_0, jnp.where(th1_0 > 0, th1_0 - np.pi, th1_0 + np.pi)], -1)
    d2 = jnp.stack([rho, -rho], -1)
    th3 = wrap(th_e[..., None] - th1)
    tol = jnp.asarray(_tol(tol, dt, a3 + _safe_norm(x, y)), dt)[..., None]
    valid = (d2 >= dm[..., None] - tol) & jnp.isfinite(tol)
    return _finite(jnp.stack([th1, d2, th3], -1), valid & ok[..., None])


# -- the matching chains ------------------------------------------------------------------


def _scalar_length(x, name: str):
    arr = v.as_float(x, name)
    if arr.shape != ():
        raise JaxkinError(f"{name}: expected a scalar link length, got shape {tuple(arr.shape)}")
    v.check_finite(arr, name, nonnegative=True)
    return arr


def pr_chain(l1, d_range=(0.0, 1.0)) -> PlanarChain:
    """The PR arm solved by `pr`, as a `jk.planar` chain.

    **Arguments:**

    - `l1`: link length in meters (a scalar >= 0).
    - `d_range`: (lower, upper) limits of the slide d in meters, shape (2,).

    **Returns:** a `PlanarChain` with joints "PR", q = [d, theta]: the base turned by
    pi/2 so the slide runs along world y and the link points along +y at theta = 0; the
    tip pose is [-l1 sin(theta), d + l1 cos(theta), pi/2 + theta]. Limits: d in
    `d_range`, theta unlimited.
    """
    a1 = _scalar_length(l1, "l1")
    lo, hi = _d_range(d_range)
    if lo.shape != ():
        raise JaxkinError(f"d_range: expected shape (2,), got shape {tuple(lo.shape) + (2,)}")
    dt = a1.dtype
    inf = jnp.asarray(jnp.inf, dt)
    limits = jnp.stack([jnp.stack([lo.astype(dt), hi.astype(dt)]), jnp.stack([-inf, inf])])
    return planar(
        jnp.stack([jnp.zeros_like(a1), a1]), "PR", base=(0.0, 0.0, np.pi / 2), limits=limits
    )


def rpr_chain(l3, d_min=0.0) -> PlanarChain:
    """The RPR arm solved by `rpr`, as a `jk.planar` chain.

    **Arguments:**

    - `l3`: last link length in meters (a scalar >= 0).
    - `d_min`: lower limit of the slide d2 in meters (a scalar; no upper limit).

    **Returns:** a `PlanarChain` with joints "RPR", q = [theta1, d2, theta3] and link
    lengths [0, 0, l3]: the tip pose is [d2 cos(theta1) + l3 cos(theta1 + theta3),
    d2 sin(theta1) + l3 sin(theta1 + theta3), theta1 + theta3]. Limits: d2 in
    [d_min, inf), the revolute joints unlimited.
    """
    a3 = _scalar_length(l3, "l3")
    dt = a3.dtype
    dm = v.as_float(d_min, "d_min")
    if dm.shape != ():
        raise JaxkinError(f"d_min: expected a scalar, got shape {tuple(dm.shape)}")
    if not v.is_tracer(dm) and not (np.asarray(dm) < np.inf):
        raise JaxkinError(f"d_min: expected a lower slide limit < inf, got {float(dm)}")
    inf = jnp.asarray(jnp.inf, dt)
    limits = jnp.stack(
        [jnp.stack([-inf, inf]), jnp.stack([dm.astype(dt), inf]), jnp.stack([-inf, inf])]
    )
    zero = jnp.zeros_like(a3)
    return planar(jnp.stack([zero, zero, a3]), "RPR", limits=limits)
