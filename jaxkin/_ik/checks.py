"""The value checks of `jk.ik`'s concrete arguments (rigid pose targets, a finite q0),
made so that a call on an accelerator does not wait on them.

Host data (NumPy, a JAX array on the CPU) is checked on the host at once. Arrays on an
accelerator are checked where they lie, by one small program whose few numbers are read
only after the solve has been dispatched: the copy then waits for that program alone,
while the solve runs. (Each check copied its numbers back before the solve: two waits of
~0.3 ms each in a 1.8 ms `jk.ik` of 2000 Panda poses on an H100.) A failed check raises
the same `JaxkinError` either way; the solve dispatched before it is dropped.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .. import _validate as v


def start(chain, target, kind, q0):
    """Check `target` (of `kind`) and `q0` (or None): host data now; returns a callable
    that finishes the checks of arrays on an accelerator (raises the first that fails),
    to be called once the solve is dispatched."""
    on_t = _on_accelerator(target)
    on_q = q0 is not None and _on_accelerator(q0)
    if not on_t:
        chain.check_target(target, kind)
    if q0 is not None and not on_q:
        v.check_finite(q0, "q0")
    if not (on_t or on_q):
        return _done
    stats = _stats(chain, target if on_t else None, q0 if on_q else None, kind=kind)

    def finish():
        got = np.asarray(stats, np.float64)  # the one copy to the host
        if got.size > 1:  # the target's stats
            chain.judge_target_stats(got[:-1], kind, target.dtype)
        if on_q and not got[-1]:
            v.check_finite(np.asarray(q0), "q0")  # the offending values, for the message

    return finish


def _done():
    pass


def _on_accelerator(x) -> bool:
    """A concrete JAX array of floats that lies on a device other than the CPU."""
    return (
        isinstance(x, jax.Array)
        and not v.is_tracer(x)
        and x.dtype.kind == "f"
        and x.size > 0
        and any(d.platform != "cpu" for d in x.devices())
    )


@functools.partial(jax.jit, static_argnames=("kind",))
def _stats(chain, target, q0, *, kind):
    """(k + 1,) float32: the chain's `target_stats` of `target` (none where it is None or
    the chain has none for `kind`), then whether every entry of `q0` is finite (1 where it
    is None)."""
    stats = None if target is None else chain.target_stats(target, kind)
    parts = [] if stats is None else [stats.astype(jnp.float32)]
    finite = jnp.ones(()) if q0 is None else jnp.all(jnp.isfinite(q0)).astype(jnp.float32)
    return jnp.concatenate(parts + [finite[None]])
