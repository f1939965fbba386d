"""`SpatialTree` from a compiled MuJoCo model: the bodies on the paths base -> each end
effector, their joints in the file's order, coupled joints and a floating base."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .._errors import JaxkinError
from .load import (
    _body_label,
    _check_joint,
    _joint_limits,
    _named,
    _names,
    _quat_to_mat,
    _transform,
    _translate,
)
from .tree import SpatialTree

#: a floating base's six tree joints: (name suffix, letter, world axis).
#: Tree order x, y, z slides then hinges about z, y, x: the base pose is
#: T = Trans(q0, q1, q2) Rz(q5) Ry(q4) Rx(q3) (URDF's roll-pitch-yaw, R = Rz Ry Rx)
FLOATING = (
    ("x", "P", 0), ("y", "P", 1), ("z", "P", 2), ("rz", "R", 2), ("ry", "R", 1), ("rx", "R", 0),
)  # fmt: skip
#: the independent joints of a floating base, in the order of q
FLOATING_DOFS = ("x", "y", "z", "rx", "ry", "rz")


def couplings(model, jnames) -> dict[int, tuple[int, float, float]]:
    """{follower joint id: (leader id or -1, c0, c1)}: the active joint equalities as
    ``q_f = c0 + c1 q_l`` in absolute joint values (MuJoCo's polycoef acts on offsets from
    ``qpos0``); chains of couplings are resolved to their first leader."""
    import mujoco

    raw = {}
    for i in range(model.neq):
        if model.eq_type[i] != mujoco.mjtEq.mjEQ_JOINT or not model.eq_active0[i]:
            continue
        f, lead = int(model.eq_obj1id[i]), int(model.eq_obj2id[i])
        coef = np.asarray(model.eq_data[i, :5], np.float64)
        name = jnames[f] or f"<joint {f}>"
        if np.any(coef[2:] != 0.0):
            raise JaxkinError(
                f"ee: joint {name!r} follows a polynomial coupling {coef.tolist()} (MJCF "
                "polycoef); only linear couplings q_d = c0 + c1 q_m are supported"
            )
        ref_f = float(model.qpos0[model.jnt_qposadr[f]])
        if lead < 0:
            raw[f] = (-1, ref_f + coef[0], 0.0)
        else:
            ref_l = float(model.qpos0[model.jnt_qposadr[lead]])
            raw[f] = (lead, ref_f + coef[0] - coef[1] * ref_l, float(coef[1]))
    out = {}
    for f in raw:
        lead, c0, c1 = raw[f]
        seen = {f}
        while lead in raw:
            if lead in seen:
                raise JaxkinError(f"ee: joint {jnames[f]!r} is coupled in a cycle")
            seen.add(lead)
            nxt, d0, d1 = raw[lead]
            lead, c0, c1 = nxt, c0 + c1 * d0, c1 * d1
        out[f] = (lead, c0, c1)
    return out


def build_tree(model, ees, base_body, *, ranges, floating_base, source, serial):
    """The tree of the paths base -> each end effector.

    **Arguments:**

    - `model`: the compiled `mujoco.MjModel`; `ees`: (name, body id, tip 4x4) per end
      effector; `base_body`: the root body id.
    - `ranges`: the URDF's {joint: (lower, upper)}; `floating_base`: accept a free joint
      at the root; `source`: the file path or text; `serial`: one end effector with a
      serial chain's shapes.

    **Raises:** `JaxkinError` for a base that is not an ancestor of an end effector, a
    ball joint, a free joint without `floating_base` or below the world's children,
    locked joints and non-linear couplings.
    """
    import mujoco

    bodies = _names(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody)
    jnames = _names(model, mujoco.mjtObj.mjOBJ_JOINT, model.njnt)
    parent = [int(p) for p in model.body_parentid]
    base_name = bodies[base_body] or f"<body {base_body}>"
    on_path = set()
    for name, b, _ in ees:
        x = b
        while x != base_body:
            if x == 0:
                anc = [bodies[a] for a in _ancestors(parent, b)]
                raise JaxkinError(
                    f"base: body {base_name!r} is not an ancestor of ee {name!r}; ancestors "
                    f"of {name!r}: {_named(anc)}"
                )
            on_path.add(x)
            x = parent[x]
    coupled = couplings(model, jnames)
    hinge, slide = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
    free = int(mujoco.mjtJoint.mjJNT_FREE)

    rows = []  # per tree joint: A (4, 4), axis, ref, letter, name, body, parent, (mj id, sub)
    last = {base_body: -1}
    end = {base_body: np.eye(4)}
    floating = ""
    for b in sorted(on_path):  # body ids are topological
        acc = end[parent[b]] @ _transform(_quat_to_mat(model.body_quat[b]), model.body_pos[b])
        prev = last[parent[b]]
        for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
            jtype, jname = int(model.jnt_type[j]), jnames[j] or f"<joint {j}>"
            if jtype == free:
                if not floating_base:
                    raise JaxkinError(
                        f"ee: the path from {base_name!r} crosses the free joint {jname!r} of "
                        f"body {_body_label(bodies, b)!r}; pass floating_base=True to move it "
                        "as six leading joints, or choose a base below it"
                    )
                if parent[b] != 0 or base_body != 0:
                    raise JaxkinError(
                        f"floating_base: the free joint {jname!r} must join a child of the "
                        f"world to the world (base=None), got base {base_name!r}"
                    )
                floating = jname
                acc = np.eye(4)  # MuJoCo sets a free body's pose from qpos alone
                for sub, letter, axis in FLOATING:
                    rows.append((np.eye(4), np.eye(3)[axis], 0.0, letter, f"{jname}_{sub}",
                                 _body_label(bodies, b), prev, (j, sub)))  # fmt: skip
                    prev = len(rows) - 1
                continue
            if jtype not in (hinge, slide):
                raise JaxkinError(
                    f"ee: the path from {base_name!r} crosses the ball joint {jname!r} of body "
                    f"{_body_label(bodies, b)!r}; only hinge, slide and (with floating_base) "
                    "free joints are supported"
                )
            _check_joint(jname, ranges)
            anchor = np.asarray(model.jnt_pos[j], np.float64)
            rows.append((acc @ _translate(anchor), np.asarray(model.jnt_axis[j], np.float64),
                         float(model.qpos0[model.jnt_qposadr[j]]), "R" if jtype == hinge else "P",
                         jname, _body_label(bodies, b), prev, (j, "")))  # fmt: skip
            acc = _translate(-anchor)
            prev = len(rows) - 1
        end[b], last[b] = acc, prev
    if floating_base and not floating:
        raise JaxkinError(
            "floating_base: True, but no free joint lies on the paths from "
            f"{base_name!r} to {[e[0] for e in ees]}"
        )

    # independent joints: the tree's uncoupled joints and the leaders of its coupled ones
    indep = set()
    for *_, (j, sub) in rows:
        lead = coupled[j][0] if j in coupled else j
        if lead >= 0:
            indep.add((lead, sub if lead == j else ""))
    indep = sorted(indep, key=lambda t: (t[0], FLOATING_DOFS.index(t[1]) if t[1] else 0))
    index = {t: c for c, t in enumerate(indep)}
    letters, names, limits = [], [], []
    for j, sub in indep:
        if sub:
            letters.append("P" if sub in ("x", "y", "z") else "R")
            names.append(f"{floating}_{sub}")
            limits.append([-np.inf, np.inf])
            continue
        jtype = int(model.jnt_type[j])
        jname = jnames[j] or f"<joint {j}>"
        if jtype not in (hinge, slide):
            raise JaxkinError(f"ee: joint {jname!r} leads a coupled joint but is not a hinge "
                              "or slide")  # fmt: skip
        _check_joint(jname, ranges)
        letters.append("R" if jtype == hinge else "P")
        names.append(jname)
        limits.append(_joint_limits(model, j, jname, ranges))
    if not letters:
        raise JaxkinError(
            f"ee: no hinge or slide joint between {base_name!r} and {[e[0] for e in ees]}"
        )
    columns, scale, offset = [], [], []
    for *_, (j, sub) in rows:
        lead, c0, c1 = coupled.get(j, (j, 0.0, 1.0))
        columns.append(index[(lead, sub)] if lead >= 0 else -1)
        scale.append(c1)
        offset.append(c0)

    n_all = len(rows)
    a = [r[0] for r in rows] + [end[b] @ tip for _, b, tip in ees]
    a = np.stack(a)
    axes = np.stack([r[1] for r in rows])
    axes = axes / np.linalg.norm(axes, axis=-1, keepdims=True)
    parents = [r[6] for r in rows] + [last[b] for _, b, _ in ees]
    assert len(parents) == n_all + len(ees)
    dt = jnp.result_type(float)
    return SpatialTree(
        A_rot=jnp.asarray(a[:, :3, :3], dt),
        A_pos=jnp.asarray(a[:, :3, 3], dt),
        axes=jnp.asarray(axes, dt),
        refs=jnp.asarray(np.array([r[2] for r in rows]), dt),
        limits=jnp.asarray(np.asarray(limits, np.float64).reshape(-1, 2), dt),
        q_scale=jnp.asarray(np.array(scale), dt),
        q_offset=jnp.asarray(np.array(offset), dt),
        joints="".join(letters),
        tree_joints="".join(r[3] for r in rows),
        parents=tuple(parents),
        columns=tuple(columns),
        joint_names=tuple(names),
        full_joint_names=tuple(r[4] for r in rows),
        frame_bodies=tuple(r[5] for r in rows),
        ee_names=tuple(e[0] for e in ees),
        base=base_name,
        serial=serial,
        floating=floating,
        source=source,
    )


def _ancestors(parent, b: int) -> list[int]:
    out = [b]
    while b != 0:
        b = parent[b]
        out.append(b)
    return out
