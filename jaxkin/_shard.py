"""Lay a batch across devices: `jk.shard_batch`.

JAX is the distributed engine: a batch laid across the devices of a mesh (a
`NamedSharding` over its leading axis) goes through `jax.jit` as it is, and XLA's
partitioner runs every element where its data lives. `jk.fk` and `jk.jacobians`
are element-wise over the batch, so their outputs come back laid out the same way.
With `jax.distributed` initialized, `jax.devices()` lists the devices of every
process, and the default mesh spans all of them.

The leading axis must be a multiple of the device count: JAX arrays are laid out
in equal blocks, and padding here would change the batch the caller gets back.
`pad_rows` pads a batch for callers (the command line) that drop the padding
themselves.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from . import _validate as v
from ._errors import JaxkinError

_AXIS = "batch"


def default_mesh() -> Mesh:
    """A 1-D mesh (axis "batch") over every device of every process."""
    return Mesh(np.asarray(jax.devices()), (_AXIS,))


def _sharding(mesh) -> NamedSharding:
    if mesh is None:
        mesh = default_mesh()
    if not isinstance(mesh, Mesh):
        raise JaxkinError(
            f"mesh: expected a jax.sharding.Mesh or None (all devices), got {v.describe(mesh)}"
        )
    # the leading axis across every axis of the mesh, so a 2-D mesh uses all its devices
    return NamedSharding(mesh, PartitionSpec(tuple(mesh.axis_names)))


def shard_batch(x, mesh=None):
    """Lay the leading (batch) axis of an array, or of every leaf of a pytree, across devices.

    **Arguments:**

    - `x`: an array (NumPy, JAX or a nested list) or a pytree of arrays, each with a
      leading batch axis of the same length B, a multiple of the number of devices
      of the mesh. Inside `jax.jit` it becomes a sharding constraint.
    - `mesh`: a `jax.sharding.Mesh`; the batch axis is split across all its axes.
      Default: a 1-D mesh over `jax.devices()` (every device of every process once
      `jax.distributed.initialize()` has run; every process must then pass the same
      global `x`).

    **Returns:** the same structure of `jax.Array`s with sharding
    ``NamedSharding(mesh, PartitionSpec(mesh.axis_names))``: device d holds rows
    ``[d B / D, (d + 1) B / D)`` of every leaf. `jk.fk`, `jk.jacobians` and `jk.ik`
    under `jax.jit` return outputs laid out the same way.

    Raises `JaxkinError` if a leaf has no leading axis, if the leaves' leading axes
    differ, or if B is not a multiple of the device count (pad the batch, or use a
    batch size that divides; `jk.ik(..., chunk_size=C)` solves any batch in chunks).
    """
    sharding = _sharding(mesh)
    devices = sharding.mesh.size
    leaves, treedef = jax.tree_util.tree_flatten(x)
    if not leaves:
        raise JaxkinError(f"x: expected an array or a pytree of arrays, got {v.describe(x)}")
    arrays = [_as_array(leaf) for leaf in leaves]
    batch = None
    for arr in arrays:
        if arr.ndim == 0:
            raise JaxkinError(
                "x: expected arrays with a leading batch axis, got a scalar (shape ())"
            )
        if batch is not None and arr.shape[0] != batch:
            raise JaxkinError(
                f"x: every array needs the same leading (batch) axis, got {batch} and "
                f"{arr.shape[0]}"
            )
        batch = arr.shape[0]
    if batch % devices:
        raise JaxkinError(
            f"x: the leading (batch) axis is {batch}, not a multiple of the {devices} devices "
            f"of the mesh; pad it to {-(-batch // devices) * devices} rows or pick a batch "
            "size that divides"
        )
    return jax.tree_util.tree_unflatten(treedef, [_place(a, sharding) for a in arrays])


def _as_array(leaf):
    if isinstance(leaf, jax.Array):
        return leaf  # keys and tracers too
    try:
        arr = np.asarray(leaf)
    except (TypeError, ValueError) as exc:
        raise JaxkinError(f"x: expected numeric arrays, got {v.describe(leaf)} ({exc})") from None
    if arr.dtype.kind not in "biufc":
        raise JaxkinError(f"x: expected numeric arrays, got {v.describe(leaf)}")
    return arr


def _place(arr, sharding):
    if v.is_tracer(arr):
        return jax.lax.with_sharding_constraint(arr, sharding)
    if isinstance(arr, jax.Array):
        return jax.device_put(arr, sharding)
    # a host array: every process builds the blocks of its own devices from it, which
    # works for meshes that span several processes (device_put of a host array may not)
    arr = np.asarray(arr)
    if arr.dtype == np.float64 and not jax.config.jax_enable_x64:
        arr = arr.astype(np.float32)  # what jnp.asarray would make of it
    elif arr.dtype == np.int64 and not jax.config.jax_enable_x64:
        arr = arr.astype(np.int32)
    return jax.make_array_from_callback(arr.shape, sharding, lambda index: arr[index])


def pad_rows(x, multiple: int):
    """(x padded to a multiple of `multiple` rows by repeating its last row, rows added)."""
    x = np.asarray(x)
    pad = -len(x) % multiple
    if pad:
        x = np.concatenate([x, np.repeat(x[-1:], pad, 0)])
    return x, pad
