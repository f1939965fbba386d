"""Chains as MuJoCo models: what `Chain.mujoco_model` builds for the simulator (`jk.sim`).

A planar chain becomes an MJCF model of its own (`planar_mjcf`): the arm moves in the
world's x-y plane (hinges about z, slides along the link), so with ``gravity=True`` it
hangs in a vertical plane (gravity along -y) and with ``gravity=False`` it lies on a
horizontal table (no gravity in its plane). A chain made by `jk.load` keeps its file's
own model (bodies, inertias, joint damping and armature), with the file's actuators
replaced by motors on the chain's joints.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET

import numpy as np

from .._errors import JaxkinError

#: m/s^2, standard gravity (along -y for a planar arm)
GRAVITY = 9.81
#: N m s/rad (N s/m for P joints), viscous joint friction of each joint of a planar arm,
#: like a geared servo's back-drive friction
DAMPING = 0.1
#: kg m^2 (kg for P joints), rotor inertia reflected through the gearbox, added to each
#: joint of a planar arm; it also keeps the mass matrix regular for massless links
ARMATURE = 1e-3
#: m, radius of the drawn links (visual only: links do not collide)
LINK_RADIUS = 0.02
#: lower bounds (kg, kg m^2) for a moving body that would otherwise have no mass
_MIN_MASS = 1e-6
_MIN_INERTIA = 1e-9


def _num(x: float) -> str:
    return repr(float(x))


def _vec(*xs: float) -> str:
    return " ".join(_num(x) for x in xs)


def _zquat(angle: float) -> str:
    return _vec(math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2))


def _body_inertial(length, m_rod, m_joint, m_tip):
    """Mass, center of mass along x and principal inertias of one planar link body.

    The link is a uniform thin rod of `m_rod` kg from the body origin to (length, 0, 0)
    (m L^2 / 12 about its center, m L^2 / 3 about its end), `m_joint` a point mass at the
    origin and `m_tip` a point mass at the far end; all lie on the x axis, so the axes
    are principal. The inertia about x (along the rod) only matters out of the plane;
    it gets a small floor so that MuJoCo accepts the body.
    """
    mass = m_rod + m_joint + m_tip
    if mass <= 0.0:
        return _MIN_MASS, 0.0, (_MIN_INERTIA,) * 3
    com = (m_rod * length / 2 + m_tip * length) / mass
    izz = (
        m_rod * length**2 / 12
        + m_rod * (length / 2 - com) ** 2
        + m_joint * com**2
        + m_tip * (length - com) ** 2
    )
    izz = max(izz, _MIN_INERTIA)
    ixx = max(1e-3 * izz, _MIN_INERTIA)
    return mass, com, (ixx, izz, izz)


def planar_mjcf(chain, *, gravity=True, torque_limit=None, damping=DAMPING, armature=ARMATURE):
    """MJCF text of a planar chain as a torque-driven arm in the world's x-y plane.

    **Arguments:**

    - `chain`: a `PlanarChain` with concrete arrays.
    - `gravity`: True: gravity `GRAVITY` along -y (a vertical arm); False: none (an arm
      lying on a horizontal table).
    - `torque_limit`: (n,) N m (N for P joints), the motors' control range +-limit;
      inf or None: unlimited.
    - `damping`, `armature`: per joint, scalars or (n,); defaults `DAMPING` and
      `ARMATURE`.

    **Returns:** the XML text. Body ``link{i}`` carries joint ``joint{i}`` (a hinge about
    z, or a slide along the body's x) at its origin, which sits at frame i-1 of the chain
    turned by ``offsets[i-1]``; it holds link i as a uniform rod of ``link_masses[i-1]``
    plus ``joint_masses[i-1]`` at its origin (it moves with the joint) and, on the last
    link, ``ee_mass`` at the tip, where the site ``ee`` is. Motor ``motor{i}`` (gear 1)
    drives joint i. Joint limits are not simulated (the trajectories respect them; a
    constraint solver would slow every step) and links do not collide.
    """
    n = chain.dof
    lengths = np.asarray(chain.link_lengths, np.float64)
    offsets = np.asarray(chain.offsets, np.float64)
    base = np.asarray(chain.base, np.float64)
    m_rod = np.asarray(chain.link_masses, np.float64)
    m_joint = np.asarray(chain.joint_masses, np.float64)
    m_tip = float(np.asarray(chain.ee_mass, np.float64))
    limit = np.full(n, np.inf) if torque_limit is None else np.asarray(torque_limit, np.float64)
    damping = np.broadcast_to(np.asarray(damping, np.float64), (n,))
    armature = np.broadcast_to(np.asarray(armature, np.float64), (n,))

    root = ET.Element("mujoco", model="jaxkin_planar")
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    opt = ET.SubElement(
        root, "option", gravity=_vec(0.0, -GRAVITY if gravity else 0.0, 0.0), integrator="Euler"
    )
    # nothing touches anything: skipping collision keeps MJX's step small
    ET.SubElement(opt, "flag", contact="disable")
    parent = ET.SubElement(root, "worldbody")
    pos, turn = (base[0], base[1], 0.0), base[2]
    for i in range(n):
        body = ET.SubElement(
            parent, "body", name=f"link{i + 1}", pos=_vec(*pos), quat=_zquat(turn + offsets[i])
        )
        kind = "hinge" if chain.joints[i] == "R" else "slide"
        axis = "0 0 1" if kind == "hinge" else "1 0 0"
        ET.SubElement(
            body,
            "joint",
            name=f"joint{i + 1}",
            type=kind,
            axis=axis,
            damping=_num(damping[i]),
            armature=_num(armature[i]),
        )
        mass, com, diag = _body_inertial(
            lengths[i], m_rod[i], m_joint[i], m_tip if i == n - 1 else 0.0
        )
        ET.SubElement(
            body, "inertial", pos=_vec(com, 0, 0), mass=_num(mass), diaginertia=_vec(*diag)
        )
        geom = {"contype": "0", "conaffinity": "0", "size": _num(LINK_RADIUS)}
        if lengths[i] > 0:
            geom.update(type="capsule", fromto=_vec(0, 0, 0, lengths[i], 0, 0))
        else:
            geom.update(type="sphere")
        ET.SubElement(body, "geom", geom)
        parent, pos, turn = body, (lengths[i], 0.0, 0.0), 0.0
    ET.SubElement(parent, "site", name="ee", pos=_vec(*pos))
    actuator = ET.SubElement(root, "actuator")
    for i in range(n):
        attrs = {"name": f"motor{i + 1}", "joint": f"joint{i + 1}", "gear": "1"}
        if np.isfinite(limit[i]):
            attrs["ctrlrange"] = _vec(-limit[i], limit[i])
        ET.SubElement(actuator, "motor", attrs)
    return ET.tostring(root, encoding="unicode")


def _loaded_spec(chain):
    """The `mujoco.MjSpec` of a chain made by `jk.load`, read as `jk.load` read it."""
    import mujoco

    from .load import is_xml_text, prepare_urdf, read_source

    source = chain.source
    if not source:
        raise JaxkinError("chain: this SpatialChain keeps no model source (make it with jk.load)")
    if not is_xml_text(source) and not os.path.isfile(source):
        raise JaxkinError(f"chain: the model file {source!r} of this chain no longer exists")
    root, text, path = read_source(source)
    if root.tag == "robot":
        spec = mujoco.MjSpec.from_string(prepare_urdf(root))
    elif path is None:
        spec = mujoco.MjSpec.from_string(text)
    else:
        spec = mujoco.MjSpec.from_file(path)  # includes and assets resolve from its folder
    spec.compiler.boundmass = max(spec.compiler.boundmass, _MIN_MASS)
    spec.compiler.boundinertia = max(spec.compiler.boundinertia, _MIN_INERTIA)
    return spec


def loaded_model(chain, *, gravity=True, torque_limit=None):
    """The file's own model of a chain made by `jk.load`, driven by motors on its joints.

    **Arguments:**

    - `chain`: a `SpatialChain` from `jk.load`.
    - `gravity`: True keeps the file's gravity (MuJoCo's default: -z); False turns it off.
    - `torque_limit`: (n,) N m (N for slides), each motor's control range; inf: none.

    **Returns:** a `mujoco.MjModel`. The file's actuators are replaced by one motor
    (gear 1) per chain joint, in the chain's order; contacts are off (no geom collides);
    other joints of the file (a gripper, say) stay passive.
    """
    import mujoco

    spec = _loaded_spec(chain)
    for act in list(spec.actuators):
        spec.delete(act)
    # no contacts: MJX refuses some geom pairs (cylinder-box, say) even when they never touch
    for pair in list(spec.pairs):
        spec.delete(pair)
    for geom in spec.geoms:
        geom.contype = 0
        geom.conaffinity = 0
    limit = np.full(chain.dof, np.inf) if torque_limit is None else np.asarray(torque_limit)
    for i, name in enumerate(chain.joint_names):
        act = spec.add_actuator()
        act.name = f"jaxkin_motor{i + 1}"
        act.target = name
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_motor()
        if np.isfinite(limit[i]):
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.ctrlrange = [-float(limit[i]), float(limit[i])]
    try:
        model = spec.compile()
    except ValueError as exc:
        raise JaxkinError(f"chain: MuJoCo could not compile the chain's model: {exc}") from None
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    if not gravity:
        model.opt.gravity[:] = 0.0
    return model
