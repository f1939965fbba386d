"""The value checks of `jk.ik`'s concrete arguments (rigid pose targets, a finite q0),
made so that a call on an accelerator does not wait on them.

Host data (NumPy, a JAX array on the CPU) is checked on the host at once. Arrays on an
accelerator are checked where they lie: their few numbers (`stats`) come from the
program that pads the batch (`jaxkin._ik.api._flatten`; on a GPU the call's one
program, `jaxkin._ik.api._whole`), which writes them to the device's pinned host
memory, or from one of their own ahead of an unpadded solve, and are read only after
the solve has been dispatched: the read waits for the padding or the checks' own
program alone while the solve runs (with one program, for that program, whose answer
the call then has). (Each check copied its numbers back before the solve: two waits of
~0.3 ms each in a 1.8 ms `jk.ik` of 2000 Panda poses on an H100.) A failed check raises
the same `JaxkinError` either way; the solve dispatched before it is dropped.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .. import _device
from .. import _validate as v


class Pending:
    """The checks left for `finish`: `spec` (static: the target's kind, whether the
    target and q0 are checked here) or None where none is left; `stats`, once a program
    has computed them."""

    def __init__(self, chain, target, kind, q0, on_t, on_q):
        self.chain, self.target, self.q0 = chain, target, q0
        self.spec = (kind, on_t, on_q) if on_t or on_q else None
        self.stats = None

    def dispatch(self):
        """`stats` by a program of their own (ahead of a solve that does not pad)."""
        if self.spec is not None and self.stats is None:
            _, on_t, on_q = self.spec
            t, q = (self.target if on_t else None), (self.q0 if on_q else None)
            self.found(_stats(self.chain, t, q, spec=self.spec))

    def out_shardings(self):
        """The shardings of the padding program's (rows, stats) where it computes
        `stats`: the rows on the checked arrays' device, the numbers in its pinned host
        memory, so that the program's own copy brings them (a copy launched from the host
        cost ~0.1 ms of host time before the solve's launch: a 1.24-1.31 ms median
        `jk.ik` of 2000 Panda poses against 1.18-1.24 ms so, bench/README.md, run 25);
        None where nothing is checked or the device has no pinned host memory."""
        if self.spec is None:
            return None
        _, on_t, _ = self.spec
        (device,) = (self.target if on_t else self.q0).devices()
        return _shardings(device)

    def found(self, stats):
        """Keep `stats` (from the padding's program or `_whole`, or None there), its copy
        to the host started now unless the program wrote them there (`out_shardings`), so
        that `finish` finds it done or nearly (it waited 0.59 to 0.69 ms where the copy
        started there, 0.12 to 0.20 ms so, in a `jk.ik` of 2000 Panda poses on an H100;
        bench/README.md, run 7)."""
        self.stats = stats
        if stats is not None and stats.sharding.memory_kind != "pinned_host":
            stats.copy_to_host_async()

    def finish(self):
        """Read `stats` (on the host, or copied there) and raise the first check that
        fails."""
        if self.spec is None:
            return
        self.dispatch()
        kind, on_t, on_q = self.spec
        _device.settle(self.stats)  # polled: a thread woken by the GPU comes late
        got = np.asarray(self.stats, np.float64)
        if on_t and got.size > 1:  # the target's stats
            self.chain.judge_target_stats(got[:-1], kind, self.target.dtype)
        if on_q and got[-1] > 0:
            v.check_finite(np.asarray(self.q0), "q0")  # the offending values, for the message


@functools.cache
def _shardings(device):
    """(rows on `device`, stats in its pinned host memory), or None where it has none:
    `Pending.out_shardings`."""
    if "pinned_host" not in {m.kind for m in device.addressable_memories()}:
        return None
    on = jax.sharding.SingleDeviceSharding(device)
    return on, jax.sharding.SingleDeviceSharding(device, memory_kind="pinned_host")


def start(chain, target, kind, q0) -> Pending:
    """Check `target` (of `kind`) and `q0` (or None): host data now; returns the checks
    of arrays on an accelerator, for `Pending.finish` once the solve is dispatched."""
    on_t = _on_accelerator(target)
    on_q = q0 is not None and _on_accelerator(q0)
    if not on_t:
        chain.check_target(target, kind)
    if q0 is not None and not on_q:
        v.check_finite(q0, "q0")
    return Pending(chain, target, kind, q0, on_t, on_q)


def _on_accelerator(x) -> bool:
    """A concrete JAX array of floats that lies on a device other than the CPU (with a CPU
    as the default device, none is taken to: an array put on another is left to the
    chain's `check_target`, which checks it where it lies and waits for the answer)."""
    return (
        jax.default_backend() != "cpu"
        and isinstance(x, jax.Array)
        and not v.is_tracer(x)
        and x.dtype.kind == "f"
        and x.size > 0
        and any(d.platform != "cpu" for d in x.devices())
    )


def stats(chain, target, q0, spec):
    """(k + 1,) float32, traced: the maxima of the chain's `target_stats` of `target`
    where `spec` (a `Pending.spec`) checks it (none where the chain has none for its
    kind), then 1 where an entry of `q0` is not finite (0 where `spec` does not check q0).

    Where the poses are q0's rows (a flat batch of one end effector: `jk.ik`'s padding
    program passes it so), both are one reduction: two kernels on a GPU (the numbers and
    their reduction), whose host launches each."""
    kind, on_t, on_q = spec
    found = chain.target_stats(target, kind) if on_t else None
    parts = [] if found is None else [[x.astype(jnp.float32) for x in found]]
    if on_q:
        q = q0.reshape(-1, q0.shape[-1]).T  # (n, Q)
        bad = [(~v.finite_columns(q)).astype(jnp.float32)]
        if parts and parts[0][0].shape == bad[0].shape:  # one reduction of both
            parts = [parts[0] + bad]
        else:
            parts.append(bad)
    else:
        parts.append([jnp.zeros(1)])
    return jnp.concatenate([_maxima(p) for p in parts])


def _maxima(rows):
    """The maxima (k,) of k (P,) arrays (-inf where P is 0), as one reduction of one
    elementwise expression (a stack and a select of whole poses were a kernel each on a
    GPU)."""
    size = rows[0].shape[0]
    which = jax.lax.broadcasted_iota(jnp.int32, (len(rows), size), 0)
    stacked = rows[-1][None]
    for i in reversed(range(len(rows) - 1)):
        stacked = jnp.where(which == i, rows[i][None], stacked)
    return jnp.max(stacked, 1, initial=-jnp.inf)


#: `stats` as a program of its own
_stats = jax.jit(stats, static_argnames=("spec",))
