"""What the tests compare jaxkin with, shared: the robot files that ship with the tests
(paths built from this file's location, so the suite runs from any folder), a NumPy
planar fk written from API.md, C MuJoCo's end-effector poses, and the angle between
rotations. Each is independent of jaxkin's own kinematics.
"""

import os
import sysconfig

import mujoco
import numpy as np

MODELS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "models")
#: a 5-joint MJCF arm with a slide (RRPRR), site "tool"
ARM5 = os.path.join(MODELS, "arm5.xml")
#: a 6-joint URDF arm
ARM6 = os.path.join(MODELS, "arm6.urdf")
#: the Franka Panda URDF that example-robot-data (a test dependency) ships
PANDA = os.path.join(
    sysconfig.get_paths()["purelib"],
    "cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf",
)


#: the folder of example-robot-data's robots
ROBOTS = os.path.dirname(os.path.dirname(os.path.dirname(PANDA)))
#: a dual-arm robot (14 arm joints) and a humanoid (29 joints) from example-robot-data
BAXTER = os.path.join(ROBOTS, "baxter_description/urdf/baxter.urdf")
G1 = os.path.join(ROBOTS, "g1_description/urdf/g1_29dof_rev_1_0.urdf")
G1_EES = ["left_rubber_hand", "right_rubber_hand", "left_ankle_roll_link", "right_ankle_roll_link"]


def g1_floating_mjcf():
    """The G1 URDF as MJCF text with a free joint "root" on its pelvis (MjSpec, at test
    time)."""
    from jaxkin._model.load import prepare_urdf, read_source

    root, _, _ = read_source(G1)
    spec = mujoco.MjSpec.from_string(prepare_urdf(root))
    spec.body("pelvis").add_freejoint(name="root")
    spec.compiler.boundmass = 1e-9
    spec.compiler.boundinertia = 1e-12
    spec.compile()
    return spec.to_xml()


def np_planar_fk(lengths, q, joints=None):
    """(..., 3) tip pose [x, y, theta] of a planar chain with base at the origin (NumPy).

    From API.md: an R joint turns the frame by q_i, a P joint slides it by q_i along
    its x axis; then the link runs along the frame's x axis.
    """
    q = np.asarray(q, np.float64)
    joints = joints or "R" * len(lengths)
    x = np.zeros(q.shape[:-1])
    y = np.zeros(q.shape[:-1])
    th = np.zeros(q.shape[:-1])
    for i, (length, kind) in enumerate(zip(lengths, joints, strict=True)):
        if kind == "R":
            th = th + q[..., i]
        else:
            x, y = x + q[..., i] * np.cos(th), y + q[..., i] * np.sin(th)
        x, y = x + length * np.cos(th), y + length * np.sin(th)
    return np.stack([x, y, th], -1)


class MjFk:
    """End-effector poses from C MuJoCo (`mj_kinematics`) of a chain's joints."""

    def __init__(self, model, joint_names, ee):
        self.model = model
        self.data = mujoco.MjData(model)
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in joint_names]
        assert min(ids) >= 0
        self.adr = [model.jnt_qposadr[j] for j in ids]
        self.site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, ee)
        self.body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ee)
        assert self.site >= 0 or self.body >= 0

    def __call__(self, q):
        """(..., 4, 4) poses of (..., n) joint values."""
        q = np.asarray(q, np.float64)
        out = np.zeros(q.shape[:-1] + (4, 4))
        for i in np.ndindex(q.shape[:-1]):
            self.data.qpos[:] = self.model.qpos0
            self.data.qpos[self.adr] = q[i]
            mujoco.mj_kinematics(self.model, self.data)
            if self.site >= 0:
                pos, rot = self.data.site_xpos[self.site], self.data.site_xmat[self.site]
            else:
                pos, rot = self.data.xpos[self.body], self.data.xmat[self.body]
            out[i][:3, :3] = rot.reshape(3, 3)
            out[i][:3, 3] = pos
            out[i][3, 3] = 1.0
        return out


def rotation_angle(ra, rb):
    """Angle (rad) of ra^T rb, accurate near 0 (atan2 of the sine and cosine parts)."""
    m = np.swapaxes(ra, -1, -2) @ rb
    skew = m - np.swapaxes(m, -1, -2)
    sin = 0.5 * np.linalg.norm(
        np.stack([skew[..., 2, 1], skew[..., 0, 2], skew[..., 1, 0]]), axis=0
    )
    cos = 0.5 * (np.trace(m, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(sin, cos)


def axis_rotation(axis, a):
    """(3, 3) the rotation by `a` rad about the world axis `axis` (0: x, 1: y, 2: z)."""
    c, s = np.cos(a), np.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


class MjTreeFk:
    """End-effector poses from C MuJoCo (`mj_kinematics`) of a tree's independent joints:
    the joints set by name, a floating base's six (position, then rotations q3, q4, q5)
    as MuJoCo's free joint with R = Rz(q5) Ry(q4) Rx(q3), the tree's documented
    convention. Coupled joints are not handled (asserted)."""

    def __init__(self, model, tree):
        assert len(tree.full_joint_names) == tree.dof, "coupled joints are not handled here"
        self.model, self.data = model, mujoco.MjData(model)
        obj = mujoco.mjtObj
        self.start = 6 if tree.floating else 0
        self.free = (
            mujoco.mj_name2id(model, obj.mjOBJ_JOINT, tree.floating) if tree.floating else -1
        )
        ids = [mujoco.mj_name2id(model, obj.mjOBJ_JOINT, n) for n in tree.joint_names[self.start :]]
        assert min(ids) >= 0
        self.adr = [model.jnt_qposadr[j] for j in ids]
        self.ees = []
        for name in tree.ee_names:
            body = mujoco.mj_name2id(model, obj.mjOBJ_BODY, name)
            site = mujoco.mj_name2id(model, obj.mjOBJ_SITE, name)
            assert body >= 0 or site >= 0
            self.ees.append((body, site))

    @staticmethod
    def base_rotation(rx, ry, rz):
        return axis_rotation(2, rz) @ axis_rotation(1, ry) @ axis_rotation(0, rx)

    def __call__(self, q):
        """(..., k, 4, 4) end-effector poses of (..., n) joint values (float64)."""
        q = np.asarray(q, np.float64)
        m, d = self.model, self.data
        out = np.zeros(q.shape[:-1] + (len(self.ees), 4, 4))
        out[..., 3, 3] = 1.0
        for i in np.ndindex(q.shape[:-1]):
            d.qpos[:] = m.qpos0
            d.qpos[self.adr] = q[i][self.start :]
            if self.free >= 0:
                a = m.jnt_qposadr[self.free]
                d.qpos[a : a + 3] = q[i][:3]
                mujoco.mju_mat2Quat(d.qpos[a + 3 : a + 7], self.base_rotation(*q[i][3:6]).ravel())
            mujoco.mj_kinematics(m, d)
            for e, (body, site) in enumerate(self.ees):
                if body >= 0:
                    pos, rot = d.xpos[body], d.xmat[body]
                else:
                    pos, rot = d.site_xpos[site], d.site_xmat[site]
                out[i + (e,)][:3, :3] = rot.reshape(3, 3)
                out[i + (e,)][:3, 3] = pos
        return out
