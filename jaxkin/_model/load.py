"""`jk.load`: a spatial serial chain from an MJCF or URDF description, read by MuJoCo."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import jax.numpy as jnp
import numpy as np

from .._errors import JaxkinError
from .spatial import SpatialChain

# Lower bounds for the mass and inertia of moving bodies, applied only to a model that
# MuJoCo would otherwise refuse: kinematics needs no mass.
_MIN_MASS = 1e-9  # kg
_MIN_INERTIA = 1e-12  # kg m^2


def is_xml_text(s: str) -> bool:
    # a byte-order mark may precede text read from a file
    return s.lstrip("\ufeff \t\r\n").startswith("<")


def prepare_urdf(root: ET.Element) -> str:
    """URDF text that MuJoCo compiles for kinematics.

    Fixed links stay bodies of their own (``fusestatic="false"``) so that they can be
    named as `ee` or `base`; mesh geometry is dropped, since kinematics needs none of it
    and ``package://`` paths or mesh formats MuJoCo cannot read would stop the compile.
    Inertias come from the ``<inertial>`` elements. A joint locked by equal limits keeps
    its ``<limit>`` without them: MuJoCo loads such a joint as unlimited either way (and
    `load` reads the range from the file, `urdf_ranges`), but from version 4 it also warns
    and writes ``MUJOCO_LOG.TXT`` into the working directory.
    """
    for joint in root.iter("joint"):
        limit = joint.find("limit")
        if limit is not None and _locked(limit):
            del limit.attrib["lower"], limit.attrib["upper"]
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for el in list(link.findall(tag)):
                if el.find("geometry/mesh") is not None:
                    link.remove(el)
    for old in root.findall("mujoco"):
        root.remove(old)
    ext = ET.SubElement(root, "mujoco")
    ET.SubElement(ext, "compiler", fusestatic="false", discardvisual="true", strippath="false")
    return ET.tostring(root, encoding="unicode")


def _locked(limit: ET.Element) -> bool:
    """Whether a URDF ``<limit>`` gives equal lower and upper bounds."""
    try:
        return float(limit.get("lower", "nan")) == float(limit.get("upper", "nan"))
    except ValueError:  # not numbers: MuJoCo's compile says so
        return False


def compile_model(source: str):
    """A `mujoco.MjModel` from a file path or XML text (MJCF or URDF).

    **Arguments:**

    - `source`: a file path, or the XML text itself.

    **Returns:** the compiled model. URDF goes through `prepare_urdf` first; an MJCF
    file compiles from its path, so that its includes and assets resolve. Moving bodies
    without mass or inertia, which MuJoCo refuses, get tiny ones (`_MIN_MASS`,
    `_MIN_INERTIA`); a model that compiles as it is stays untouched.

    **Raises:** `JaxkinError` for a missing file, malformed XML, a root element other than
    ``<mujoco>`` or ``<robot>``, or a model MuJoCo cannot compile.
    """
    return _compile(*read_source(source))


def _compile(root, text, path):
    """`compile_model` of a source already read by `read_source` (`root` is changed for
    a URDF: its meshes are dropped)."""
    import mujoco

    if root.tag == "robot":
        text, path = prepare_urdf(root), None
    try:
        try:
            if path is not None:
                return mujoco.MjModel.from_xml_path(path)
            return mujoco.MjModel.from_xml_string(text)
        except ValueError as exc:
            # common in URDFs whose only geometry is the meshes dropped above
            if "mass and inertia" not in str(exc):
                raise
        spec = (
            mujoco.MjSpec.from_file(path) if path is not None else mujoco.MjSpec.from_string(text)
        )
        spec.compiler.boundmass = max(spec.compiler.boundmass, _MIN_MASS)
        spec.compiler.boundinertia = max(spec.compiler.boundinertia, _MIN_INERTIA)
        return spec.compile()
    except ValueError as exc:
        raise JaxkinError(f"path_or_xml: MuJoCo could not compile the model: {exc}") from None


def read_source(source: str):
    """(root element, text, absolute path or None) of a file path or XML text.

    **Raises:** `JaxkinError` for a missing file, malformed XML, or a root element other
    than ``<mujoco>`` or ``<robot>``.
    """
    if is_xml_text(source):
        text, path = source, None
    else:
        if not source.strip():
            raise JaxkinError("path_or_xml: expected a path or XML text, got an empty string")
        if os.path.isdir(source):
            raise JaxkinError(f"path_or_xml: {source!r} is a directory, not a model file")
        if not os.path.isfile(source):
            raise JaxkinError(
                f"path_or_xml: no such file {source!r} (nor XML text starting with '<')"
            )
        with open(source, encoding="utf-8-sig") as fh:
            text = fh.read()
        path = os.path.abspath(source)
    try:
        root = ET.fromstring(text.lstrip("\ufeff"))
    except ET.ParseError as exc:
        raise JaxkinError(f"path_or_xml: not well-formed XML ({exc})") from None
    if root.tag not in ("robot", "mujoco"):
        raise JaxkinError(
            f"path_or_xml: expected an MJCF (<mujoco>) or URDF (<robot>) root element, "
            f"got <{root.tag}>"
        )
    return root, text, path


def urdf_ranges(root) -> dict[str, tuple[float, float]]:
    """{joint name: (lower, upper)} of a URDF's joints (`root`, its parsed element) whose
    ``<limit>`` gives both bounds (MuJoCo loads lower >= upper as unlimited, so `load`
    checks them here); {} for MJCF, whose compiler refuses such ranges itself."""
    if root.tag != "robot":
        return {}
    out = {}
    for joint in root.iter("joint"):
        limit = joint.find("limit")
        if limit is not None and {"lower", "upper"} <= set(limit.attrib):
            out[joint.get("name")] = (float(limit.get("lower")), float(limit.get("upper")))
    return out


def _coupled(model) -> dict[int, int]:
    """{follower joint id: leader joint id} of the active joint equalities (a URDF
    ``<mimic>`` becomes one)."""
    import mujoco

    return {
        int(model.eq_obj1id[i]): int(model.eq_obj2id[i])
        for i in range(model.neq)
        if model.eq_type[i] == mujoco.mjtEq.mjEQ_JOINT and model.eq_active0[i]
    }


def _check_joint(jname: str, ranges):
    """Raise for a path joint whose URDF limits are reversed."""
    if jname in ranges:
        lower, upper = ranges[jname]
        if lower > upper:
            raise JaxkinError(
                f"ee: joint {jname!r} has lower limit {lower} > upper limit {upper}; "
                "expected lower < upper"
            )


def _joint_limits(model, j: int, jname: str, ranges) -> np.ndarray:
    """(2,) the limits of joint j: the file's range, +-inf where unlimited. A URDF joint
    with lower == upper (which MuJoCo loads as unlimited) is locked at that value: IK
    keeps it there."""
    if jname in ranges and ranges[jname][0] == ranges[jname][1]:
        return np.asarray(ranges[jname], dtype=np.float64)
    if model.jnt_limited[j]:
        return np.asarray(model.jnt_range[j], dtype=np.float64)
    return np.array([-np.inf, np.inf])


def _names(model, objtype, count) -> list[str | None]:
    """Names of the objects by id; None for an unnamed one (it cannot be asked for)."""
    import mujoco

    return [mujoco.mj_id2name(model, objtype, i) or None for i in range(count)]


def _named(names) -> list[str]:
    return [x for x in names if x is not None]


def _body_label(bodies, b: int) -> str:
    return bodies[b] if bodies[b] is not None else f"<body {b}>"


def _quat_to_mat(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _transform(rot, pos) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rot
    t[:3, 3] = pos
    return t


def _translate(pos) -> np.ndarray:
    return _transform(np.eye(3), pos)


def load(path_or_xml, *, ee, base=None, floating_base=False):
    """A spatial serial chain, or a kinematic tree, from an MJCF or URDF description.

    **Arguments:**

    - `path_or_xml`: a file path, or the XML text itself (MJCF or URDF).
    - `ee`: the name of the end-effector body or site (a body is looked up first), or a
      list or tuple of such names: the end effectors of a tree.
    - `base`: the name of the root body; default the world. Poses are given in this
      body's frame.
    - `floating_base`: accept a free joint at the root (a child of the world, `base`
      None) as six leading joints: x, y, z slides along the world axes, then roll, pitch,
      yaw (q3, q4, q5) with the base's rotation R = Rz(q5) Ry(q4) Rx(q3).

    **Returns:** for one name, a `SpatialChain` of the hinge and slide joints on the path
    from `base` to `ee`, with limits from the file; fixed joints (bodies without joints)
    fold into the fixed transforms between frames. Where that path needs what only a
    tree has (a coupled joint, a floating base), a `SpatialTree` with a serial chain's
    shapes (one end effector, no k axis). For a list of names, a `SpatialTree` of the
    joints on the paths from `base` to each end effector (shared joints once, in the
    file's order); its `dof` joints are the independent ones (a coupled joint follows
    its leader).

    **Raises:** `JaxkinError` for an unknown name (the message lists those that exist), a
    name that is not a string, a repeated name, a `base` that is not an ancestor of
    `ee`, ball joints on the path, free joints without `floating_base`, a joint coupled
    by a non-linear polynomial, a URDF joint
    with ``lower > upper``, a path without joints, and the source errors of
    `compile_model`.
    """
    import mujoco

    from .tree_load import build_tree

    if not isinstance(path_or_xml, str | os.PathLike):
        raise JaxkinError(
            f"path_or_xml: expected a path or XML text (str), got {type(path_or_xml).__name__}"
        )
    _check_ee_names(ee)
    if base is not None and not isinstance(base, str):
        raise JaxkinError(f"base: expected a body name (str) or None, got {type(base).__name__}")
    if not isinstance(floating_base, bool):
        raise JaxkinError(
            f"floating_base: expected True or False, got {type(floating_base).__name__}"
        )
    source = os.fsdecode(path_or_xml)
    if not is_xml_text(source) and os.path.isfile(source):
        source = os.path.abspath(source)
    root, text, path = read_source(source)  # read once: the ranges and the model
    ranges = urdf_ranges(root)
    model = _compile(root, text, path)
    coupled = _coupled(model)

    bodies = _names(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody)
    sites = _names(model, mujoco.mjtObj.mjOBJ_SITE, model.nsite)
    names_in = [ee] if isinstance(ee, str) else list(ee)
    ees = [(name, *_find_ee(model, name, bodies, sites)) for name in names_in]
    if base is None:
        base_body, base_name = 0, bodies[0]
    elif base in bodies:
        base_body, base_name = bodies.index(base), base
    else:
        raise JaxkinError(f"base: no body named {base!r}; bodies: {_named(bodies)}")
    if not isinstance(ee, str):
        return build_tree(model, ees, base_body, ranges=ranges, floating_base=floating_base,
                          source=source, serial=False)  # fmt: skip
    _, ee_body, tip = ees[0]
    if floating_base or _crosses_coupled(model, ee_body, base_body, coupled):
        return build_tree(model, ees, base_body, ranges=ranges,
                          floating_base=floating_base, source=source, serial=True)  # fmt: skip

    path = []  # bodies from ee up to (excluding) base
    b = ee_body
    while b != base_body:
        if b == 0:
            raise JaxkinError(
                f"base: body {base_name!r} is not an ancestor of ee {ee!r}, so the path between "
                f"them branches; ancestors of {ee!r}: "
                f"{_named(bodies[a] for a in _ancestors(model, ee_body))}"
            )
        path.append(b)
        b = int(model.body_parentid[b])
    path.reverse()

    kinds = {int(mujoco.mjtJoint.mjJNT_HINGE): "R", int(mujoco.mjtJoint.mjJNT_SLIDE): "P"}
    a_list, axes, refs, limits, letters, jnames, fbodies = [], [], [], [], [], [], []
    acc = np.eye(4)  # from the last frame (or the base) to the current point
    for b in path:
        acc = acc @ _transform(_quat_to_mat(model.body_quat[b]), model.body_pos[b])
        for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
            jtype = int(model.jnt_type[j])
            jname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"<joint {j}>"
            if jtype not in kinds:
                kind = "free" if jtype == int(mujoco.mjtJoint.mjJNT_FREE) else "ball"
                raise JaxkinError(
                    f"ee: the path from {base_name!r} to {ee!r} crosses the {kind} joint "
                    f"{jname!r} of body {_body_label(bodies, b)!r}; only hinge and slide "
                    "joints form a serial chain (choose a base below it; for a free joint "
                    "at the root, pass floating_base=True)"
                )
            _check_joint(jname, ranges)
            anchor = np.asarray(model.jnt_pos[j], dtype=np.float64)
            a_list.append(acc @ _translate(anchor))
            acc = _translate(-anchor)
            axes.append(np.asarray(model.jnt_axis[j], dtype=np.float64))
            refs.append(float(model.qpos0[model.jnt_qposadr[j]]))
            limits.append(_joint_limits(model, j, jname, ranges))
            letters.append(kinds[jtype])
            jnames.append(jname)
            fbodies.append(_body_label(bodies, b))
    if not letters:
        raise JaxkinError(f"ee: no hinge or slide joint between {base_name!r} and {ee!r}")
    a_list.append(acc @ tip)
    a = np.stack(a_list)
    axes = np.stack(axes)
    axes = axes / np.linalg.norm(axes, axis=-1, keepdims=True)
    dt = jnp.result_type(float)
    return SpatialChain(
        A_rot=jnp.asarray(a[:, :3, :3], dt),
        A_pos=jnp.asarray(a[:, :3, 3], dt),
        axes=jnp.asarray(axes, dt),
        refs=jnp.asarray(np.array(refs), dt),
        limits=jnp.asarray(np.stack(limits), dt),
        joints="".join(letters),
        joint_names=tuple(jnames),
        frame_bodies=tuple(fbodies) + (_body_label(bodies, ee_body),),
        ee=ee,
        base=base_name,
        source=source,
    )


def _check_ee_names(ee):
    """A `JaxkinError` unless `ee` is a name or a non-empty list / tuple of distinct names."""
    if isinstance(ee, str):
        return
    if not isinstance(ee, list | tuple):
        raise JaxkinError(
            f"ee: expected a body or site name (str) or a list / tuple of them, got "
            f"{type(ee).__name__}"
        )
    if not ee:
        raise JaxkinError("ee: expected at least one end-effector name, got an empty list")
    for i, name in enumerate(ee):
        if not isinstance(name, str):
            raise JaxkinError(
                f"ee: expected body or site names (str), got {type(name).__name__} "
                f"{name!r} at index {i}"
            )
    repeated = sorted({name for name in ee if ee.count(name) > 1})
    if repeated:
        raise JaxkinError(f"ee: expected distinct names, got {repeated} more than once")


def _find_ee(model, ee, bodies, sites):
    """(body id, tip transform (4, 4)) of an end-effector body or site name."""
    if ee in bodies:
        return bodies.index(ee), np.eye(4)
    if ee in sites:
        sid = sites.index(ee)
        tip = _transform(_quat_to_mat(model.site_quat[sid]), model.site_pos[sid])
        return int(model.site_bodyid[sid]), tip
    raise JaxkinError(
        f"ee: no body or site named {ee!r}; bodies: {_named(bodies)}; sites: {_named(sites)}"
    )


def _crosses_coupled(model, b, base_body, coupled) -> bool:
    """Whether a joint on the path from `base_body` down to body `b` is coupled."""
    while b not in (base_body, 0):
        first = int(model.body_jntadr[b])
        if any(j in coupled for j in range(first, first + int(model.body_jntnum[b]))):
            return True
        b = int(model.body_parentid[b])
    return False


def _ancestors(model, b: int) -> list[int]:
    out = [b]
    while b != 0:
        b = int(model.body_parentid[b])
        out.append(b)
    return out
