"""Where a trajectory asks more of the joints than they can give (F = m a, F limited)."""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from .. import _validate as v
from .._errors import JaxkinError
from ._trajectory import Trajectory


@dataclasses.dataclass(frozen=True)
class LimitReport:
    """The outcome of `check_limits` (a pytree); batch axes (...) of the trajectory lead.

    Attributes:
        ok: (...) bool, no limit exceeded anywhere.
        mask: (..., T, n) bool, some limit exceeded at that sample and joint.
        first_time: (...) seconds, the first sample time with a violation (NaN if none).
        velocity, acceleration, jerk: (..., n) the peak |value| per joint.
        velocity_mask, acceleration_mask, jerk_mask: (..., T, n) bool, per quantity.
        velocity_limit, acceleration_limit, jerk_limit: (n,) the limits checked
            (+inf where not checked).
    """

    ok: jax.Array
    mask: jax.Array
    first_time: jax.Array
    velocity: jax.Array
    acceleration: jax.Array
    jerk: jax.Array
    velocity_mask: jax.Array
    acceleration_mask: jax.Array
    jerk_mask: jax.Array
    velocity_limit: jax.Array
    acceleration_limit: jax.Array
    jerk_limit: jax.Array

    def summary(self) -> str:
        """A readable account of what was exceeded, where and by how much (host side)."""
        ok = np.asarray(self.ok)
        if ok.ndim:
            bad = np.flatnonzero(~ok.reshape(-1))
            head = f"{bad.size} of {ok.size} trajectories exceed a limit"
            return head + (f" (first: batch element {bad[0]})" if bad.size else "")
        if ok:
            return "within limits: " + self._peaks()
        lines = [f"limits exceeded, first at t = {float(self.first_time):.4g} s"]
        for name in ("velocity", "acceleration", "jerk"):
            peak = np.asarray(getattr(self, name))
            lim = np.asarray(getattr(self, name + "_limit"))
            mask = np.asarray(getattr(self, name + "_mask"))
            for j in np.flatnonzero(mask.any(0)):
                k = int(np.argmax(mask[:, j]))
                what = (
                    f"peak {peak[j]:.4g} > limit {lim[j]:.4g}"
                    if np.isfinite(peak[j])
                    else f"non-finite values (limit {lim[j]:.4g})"
                )
                lines.append(
                    f"  joint {j} {name}: {what} "
                    f"({int(mask[:, j].sum())} samples, first at sample {k})"
                )
        return "\n".join(lines)

    def _peaks(self) -> str:
        parts = []
        for name in ("velocity", "acceleration", "jerk"):
            lim = np.asarray(getattr(self, name + "_limit"))
            if np.isfinite(lim).any():
                parts.append(f"peak {name} {np.asarray(getattr(self, name)).round(4).tolist()}")
        return "; ".join(parts) or "no limits given"


jax.tree_util.register_dataclass(
    LimitReport, data_fields=[f.name for f in dataclasses.fields(LimitReport)], meta_fields=[]
)


def _limit(x, name: str, n: int, dt):
    if x is None:
        return jnp.full((n,), jnp.inf, dt)
    arr = v.as_float(x, name)
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != n):
        raise JaxkinError(
            f"{name}: expected a number or shape ({n},) (one limit per joint), "
            f"got shape {tuple(arr.shape)}"
        )
    if not v.is_tracer(arr):
        a = np.asarray(arr)
        if np.any(np.isnan(a)) or np.any(a <= 0):
            raise JaxkinError(f"{name}: expected positive limits (+inf: unchecked), got {a}")
    return jnp.broadcast_to(arr.astype(dt), (n,))


def _pad(x, at_rest: bool, rest):
    """x (T, n) with the rest state before and after it (if `at_rest`), and the sample
    each backward difference of the padded sequence belongs to (the step out of the
    last sample counts at the last sample)."""
    if not at_rest:
        return x, jnp.arange(1, x.shape[0])
    x = jnp.concatenate([rest(x[:1]), x, rest(x[-1:])], 0)
    return x, jnp.minimum(jnp.arange(x.shape[0] - 1), x.shape[0] - 3)


def _per_sample(values, index, size):
    """Scatter-max of `values` (K, n) onto samples `index` (K,): (size, n), 0 elsewhere."""
    out = jnp.zeros((size,) + values.shape[1:], values.dtype)
    return out.at[index].max(values)


def _jumps(x, xd, h, at_rest: bool, rest_x):
    """|x jump not explained by its derivative| per sample: the trapezoid-rule residual
    dx - h (xd_prev + xd) / 2 of the step into each sample. It is O(h^3) on a smooth
    motion and the size of the jump where x steps; shape (T, n)."""
    px, index = _pad(x, at_rest, rest_x)
    pd, _ = _pad(xd, at_rest, jnp.zeros_like)
    res = jnp.diff(px, axis=0) - 0.5 * h * (pd[1:] + pd[:-1])
    return _per_sample(jnp.abs(res), index, x.shape[0])


def _exceeds(x, limit):
    """x > limit, or x not finite (a NaN or inf sample is a violation, limit or none)."""
    return ~(jnp.isfinite(x) & (x <= limit))


def _check_one(tr: Trajectory, vlim, alim, jlim, at_rest: bool):
    h = tr.t[1] - tr.t[0]
    # jumps that the sampled derivatives do not explain: a step in q (a "step" motion,
    # qd = 0) demands a velocity jump / h, and an acceleration jump / h^2; a step in qd
    # (the "linear" profile at a waypoint) an acceleration jump / h and unbounded jerk
    q_jump = _jumps(tr.q, tr.qd, h, at_rest, lambda x: x)
    qd_jump = _jumps(tr.qd, tr.qdd, h, at_rest, jnp.zeros_like)
    pqdd, index = _pad(tr.qdd, at_rest, jnp.zeros_like)
    qdd_step = _per_sample(jnp.abs(jnp.diff(pqdd, axis=0)), index, tr.q.shape[0])
    vel = jnp.maximum(jnp.abs(tr.qd), q_jump / h)
    acc = jnp.maximum(jnp.abs(tr.qdd), jnp.maximum(qd_jump / h, q_jump / h**2))
    jerk = jnp.maximum(qdd_step / h, qd_jump / h**2)
    vm, am, jm = _exceeds(vel, vlim), _exceeds(acc, alim), _exceeds(jerk, jlim)
    mask = vm | am | jm
    anywhere = jnp.any(mask, -1)
    first = jnp.where(jnp.any(anywhere), tr.t[jnp.argmax(anywhere)], jnp.nan)
    return LimitReport(
        ok=~jnp.any(mask),
        mask=mask,
        first_time=first,
        velocity=jnp.max(vel, 0),
        acceleration=jnp.max(acc, 0),
        jerk=jnp.max(jerk, 0),
        velocity_mask=vm,
        acceleration_mask=am,
        jerk_mask=jm,
        velocity_limit=vlim,
        acceleration_limit=alim,
        jerk_limit=jlim,
    )


@partial(jax.jit, static_argnames=("at_rest",))
def _check_batch(flat, vlim, alim, jlim, *, at_rest):
    return jax.vmap(lambda tr: _check_one(tr, vlim, alim, jlim, at_rest))(flat)


def check_limits(trajectory, *, velocity=None, acceleration=None, jerk=None, at_rest=True):
    """Where a trajectory exceeds joint velocity, acceleration or jerk limits.

    Velocities and accelerations are the sampled |`qd`| and |`qdd`|, jerk the change of
    `qdd` from one sample to the next over the spacing h (a finite difference). On top of
    these, jumps that the sampled derivatives do not explain count as what they demand at
    this rate: a step of `q` between two samples (the trapezoid-rule residual
    dq - h (qd_prev + qd) / 2, O(h^3) on a smooth motion) is a velocity step / h and an
    acceleration step / h^2 (a ``"step"`` motion has qd = 0 but jumps); a step of `qd` (the
    ``"linear"`` profile at a waypoint) is an acceleration step / h and a jerk step / h^2.
    With `at_rest` the arm rests (qd = qdd = 0) before the first sample and after the
    last, so starting or stopping in motion counts too (at the first or last sample).
    The samples are taken to be evenly spaced (`t[1] - t[0]`). A NaN or inf sample (of
    `t`, `q`, `qd` or `qdd`) is a violation of every quantity it reaches, with limits
    or without: `ok` is False there.

    **Arguments:**

    - `trajectory`: a `Trajectory` (batch axes allowed: `t (..., T)`, `q (..., T, n)`).
    - `velocity`, `acceleration`, `jerk`: limits, a positive number or (n,) per joint
      (per second, per second^2, per second^3); None (or +inf) leaves it unchecked.
    - `at_rest`: count the jumps from rest into the first sample and out of the last.

    **Returns:** a `LimitReport`: `ok`, the violation `mask (..., T, n)`, `first_time`,
    per-joint peaks, per-quantity masks; ``report.summary()`` describes it in words.
    """
    if not isinstance(trajectory, Trajectory):
        raise JaxkinError(
            f"trajectory: expected a jk.traj.Trajectory, got {type(trajectory).__name__}"
        )
    q = trajectory.q
    if q.ndim < 2 or q.shape[-2] < 2:
        raise JaxkinError(f"trajectory: expected q of shape (..., T, n), T >= 2, got {q.shape}")
    n, dt = q.shape[-1], q.dtype
    given = {"velocity": velocity, "acceleration": acceleration, "jerk": jerk}
    lims = [_limit(x, name, n, dt) for name, x in given.items()]
    batch = q.shape[:-2]
    flat = jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[len(batch) :]), trajectory)
    rep = _check_batch(flat, *lims, at_rest=bool(at_rest))
    out = jax.tree_util.tree_map(lambda x: x.reshape(batch + x.shape[1:]), rep)
    return dataclasses.replace(
        out, velocity_limit=lims[0], acceleration_limit=lims[1], jerk_limit=lims[2]
    )
