"""IK of a model in independent parts: each part (`Chain.parts`, end effectors that share
no joint) solved on its own, the answers put back together as one `IKResult`.

A seed of the whole tree must solve every part at once, so its chance is the product of
the parts'; solved apart, each part draws its own seeds until it converges. Where the
parts share no joint the two problems are the same problem, so this is never worse.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from .. import _validate as v
from .._errors import JaxkinError

#: how each field of an `IKResult` combines the parts' values: "joints" (..., n) and
#: "ees" (..., k) put each part's entries back in their places; "all" (logical and),
#: "sum" and "worst" (the largest code: `IKStatus` codes grow with how badly a solve
#: ended, CONVERGED = 0) reduce over the parts
FIELD_RULES = {
    "q": "joints",
    "pos_error": "ees",
    "rot_error": "ees",
    "success": "all",
    "iterations": "sum",
    "status": "worst",
}

#: keyword arguments of the `ik` function given per end effector or per joint: the axis
#: (from the end) that is split between the parts
SPLIT_ARGUMENTS = {"weights": ("ees", -2), "active": ("joints", -1)}

_REDUCE = {"all": jnp.logical_and, "sum": jnp.add, "worst": jnp.maximum}


def solve_parts(ik, robot, target, q0=None, *, parts=None, **kwargs):
    """IK of `robot` by its independent parts, each solved by `ik`.

    **Arguments:**

    - `ik`: the solve, called as ``ik(part_tree, part_target, part_q0, **part_kwargs)``
      and returning an `IKResult` (`jk.ik`, or its inner solve).
    - `robot`: a model; one that is a single part (a serial chain, a tree whose end
      effectors share joints) is passed to `ik` whole.
    - `target`: (..., k, 4, 4) poses or (..., k, 3) positions (m), one per end effector.
    - `q0`: (..., n) initial guesses (rad or m) or None (each part's default).
    - `parts`: `robot.parts()`, where the caller has it already (it builds the parts'
      models).
    - `kwargs`: passed to every part; those of `SPLIT_ARGUMENTS` (``weights``
      (..., k, m), ``active`` (n,)) are split by end effector or joint. A `key` goes to
      every part whole, so a part's answer is the answer of solving it alone.

    **Returns:** an `IKResult` of the whole robot, batch shape (...): `q` (..., n) with
    each part's joints from that part, `pos_error` / `rot_error` (..., k) per end effector,
    `success` where every part succeeded, `iterations` summed over the parts, any other
    field combined by `FIELD_RULES`.
    """
    parts = robot.parts() if parts is None else parts
    if len(parts) == 1:
        return ik(robot, target, q0, **kwargs)
    target = v.as_float(target, "target")
    _, tail = robot.target_kind(target)
    ee_axis = target.ndim - tail
    if q0 is not None:
        q0 = v.joint_config(robot, q0, "q0")
    sizes = {"joints": robot.dof, "ees": len(robot.ee_names)}
    for name, (over, axis) in SPLIT_ARGUMENTS.items():
        x = kwargs.get(name)
        if x is not None and (np.ndim(x) < -axis or np.shape(x)[axis] != sizes[over]):
            raise JaxkinError(
                f"{name}: expected {sizes[over]} entries (one per {over[:-1]}) along axis "
                f"{axis}, got shape {np.shape(x)}"
            )
    results = []
    for part in parts:
        sub = dict(kwargs)
        for name, (over, axis) in SPLIT_ARGUMENTS.items():
            if sub.get(name) is not None:
                index = part.joints if over == "joints" else part.ees
                sub[name] = jnp.take(jnp.asarray(sub[name]), index, axis=axis)
        t = jnp.take(target, part.ees, axis=ee_axis)
        q = None if q0 is None else q0[..., part.joints]
        results.append(ik(part.tree, t, q, **sub))
    return combine(parts, results)


def combine(parts, results):
    """One `IKResult` from the parts' results (in the order of `parts`), by
    `FIELD_RULES`."""
    index = {
        over: np.argsort(np.concatenate([getattr(p, over) for p in parts]), kind="stable")
        for over in ("joints", "ees")
    }
    out = {}
    for field in dataclasses.fields(results[0]):
        rule = FIELD_RULES.get(field.name)
        if rule is None:
            raise TypeError(
                f"IKResult field {field.name!r} has no rule for combining parts: add it to "
                "jaxkin._ik.parts.FIELD_RULES"
            )
        values = [getattr(r, field.name) for r in results]
        if rule in index:
            out[field.name] = jnp.concatenate(values, -1)[..., index[rule]]
        else:
            total = values[0]
            for x in values[1:]:
                total = _REDUCE[rule](total, x)
            out[field.name] = total
    return type(results[0])(**out)
