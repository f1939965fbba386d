"""Kinematic trees: several end effectors, shared and coupled joints, a floating base.

A tree has n_all joints ("tree joints", hinges and slides in topological order) and k end
effectors. Tree joint j hangs from tree joint ``parents[j]`` (-1: the base); a fixed
transform ``(A_rot[j], A_pos[j])`` takes that joint's frame to the frame just before
joint j acts, which then turns about (slides along) its unit axis ``axes[j]`` by
``theta_j - refs[j]``, as in `jaxkin._model.spatial`. End effector i hangs from tree
joint ``parents[n_all + i]`` through ``(A_rot[n_all + i], A_pos[n_all + i])``.

The solver moves the n = ``dof`` independent joints: tree joint j takes
``theta_j = q_offset[j] + q_scale[j] * q[columns[j]]`` (an independent joint: offset 0,
scale 1; a coupled one (MuJoCo joint equality, URDF ``<mimic>``): its polynomial's c0 and
c1; ``columns[j] = -1``: a joint held at ``q_offset[j]``). So a leader's Jacobian column
holds c1 times each follower's geometric column, added to its own.

Frames (F = n_all + k): one per tree joint, at its anchor with the orientation of the body
it moves (after it moves), then the k end effectors. The kernel keeps the flattened batch
last and runs the tree joints as one `lax.scan` in topological order whose carry holds
every frame computed so far; each step gathers its parent's frame (a dynamic index) and
writes its own (`_tree_frames`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .. import _validate as v
from .._errors import JaxkinError
from .._math.trig import sincos
from .chain import Chain, Part
from .spatial import (
    RigidPoses,
    interpolate,
    joint_constants_of,
    path_tangent,
    pose_error,
    pose_rows,
    scan_unroll,
    twist_rows,
)


@dataclasses.dataclass(frozen=True)
class SpatialTree(RigidPoses, Chain):
    """A kinematic tree (a pytree: structure and names static, geometry arrays).

    Attributes (n_all tree joints, k end effectors, n = dof independent joints):
        A_rot: (n_all + k, 3, 3) fixed rotation from the parent frame to the frame before
            each tree joint, then to each end effector.
        A_pos: (n_all + k, 3) the matching translations, meters.
        axes: (n_all, 3) unit joint axes in the frame before each tree joint.
        refs: (n_all,) reference values (MuJoCo's ``qpos0``; 0 for a floating base).
        limits: (n, 2) bounds of the independent joints, +-inf when unlimited.
        q_scale, q_offset: (n_all,) tree joint j = q_offset[j] + q_scale[j] q[columns[j]].
        joints: "R"/"P" letters of the independent joints; tree_joints: of the tree joints.
        parents: (n_all + k) ints, the tree joint each joint / end effector hangs from
            (-1: the base). columns: (n_all) ints, the independent joint of each tree
            joint (-1: none, held at q_offset).
        joint_names: the independent joints; full_joint_names: the tree joints (the
            order of `full_q`); frame_bodies: the body of each tree joint's frame.
        ee_names, base: the names given to `jk.load`; serial: one end effector with a
            serial chain's shapes (ee_shape ()); floating: the free joint's name ("": none).
        source: the model's file path or XML text (used by the simulator).
        unroll: as `SpatialChain.unroll`.
    """

    A_rot: jax.Array
    A_pos: jax.Array
    axes: jax.Array
    refs: jax.Array
    limits: jax.Array
    q_scale: jax.Array
    q_offset: jax.Array
    joints: str = dataclasses.field(metadata={"static": True}, default="")
    tree_joints: str = dataclasses.field(metadata={"static": True}, default="")
    parents: tuple = dataclasses.field(metadata={"static": True}, default=())
    columns: tuple = dataclasses.field(metadata={"static": True}, default=())
    joint_names: tuple = dataclasses.field(metadata={"static": True}, default=())
    full_joint_names: tuple = dataclasses.field(metadata={"static": True}, default=())
    frame_bodies: tuple = dataclasses.field(metadata={"static": True}, default=())
    ee_names: tuple = dataclasses.field(metadata={"static": True}, default=())
    base: str = dataclasses.field(metadata={"static": True}, default="")
    serial: bool = dataclasses.field(metadata={"static": True}, default=False)
    floating: str = dataclasses.field(metadata={"static": True}, default="")
    source: str = dataclasses.field(metadata={"static": True}, default="", repr=False)
    unroll: int | bool | None = dataclasses.field(
        metadata={"static": True}, default=None, repr=False
    )

    task_dim = 6
    position_dim = 3
    pose_shape = (4, 4)
    wrench_sizes = (3, 6)

    def __repr__(self) -> str:
        return (
            f"SpatialTree(ee_names={self.ee_names}, base={self.base!r}, dof={self.dof}, "
            f"joint_names={self.joint_names})"
        )

    # -- structure ---------------------------------------------------------------------

    @property
    def ee_shape(self) -> tuple[int, ...]:
        return () if self.serial else (len(self.ee_names),)

    @property
    def periodic(self) -> np.ndarray:
        """(n,) bool: the R joints that drive one tree joint alone (a leader of coupled
        joints moves its followers by its polynomial, which need not repeat every turn)."""
        drives = np.bincount([c for c in self.columns if c >= 0], minlength=self.dof)
        return self.revolute & (drives[: self.dof] == 1)

    @property
    def frame_count(self) -> int:
        return len(self.tree_joints) + len(self.ee_names)

    @property
    def frame_names(self) -> tuple[str, ...]:
        """(F,) the body of each tree joint's frame, then the end-effector names."""
        return tuple(self.frame_bodies) + tuple(self.ee_names)

    @property
    def ee_frames(self) -> tuple[int, ...]:
        """The frame indices of the end effectors (the last k)."""
        n_all = len(self.tree_joints)
        return tuple(range(n_all, n_all + len(self.ee_names)))

    def branches(self) -> list[list[int]]:
        """Per end effector, its frames from the base down: the points a plot joins."""
        return [_ancestry(self.parents, f)[::-1] for f in self.ee_frames]

    def draw_order(self) -> tuple[int, ...]:
        """Each branch from the base (-1) down to its end effector and, but for the last,
        back up again: one line that draws every branch and ends at the last end
        effector."""
        order = [-1]
        branches = self.branches()
        for i, branch in enumerate(branches):
            order += branch
            if i < len(branches) - 1:
                order += branch[-2::-1] + [-1]
        return tuple(order)

    def parts(self) -> tuple[Part, ...]:
        """The independent parts of the tree: its end effectors grouped so that no two
        groups share an independent joint (baxter's two arms; a humanoid on a floating
        base is one part), each group as a tree of its own.

        Two end effectors fall in one part when the tree joints above them (a coupled
        joint's leader included) share an independent joint. A part's tree keeps the tree
        joints above its end effectors, in the whole tree's order, and the independent
        joints they follow; its arrays are the whole tree's rows, so it is the tree that
        `jk.load` gives for those end effectors alone. A serial tree is one part.

        **Returns:** a tuple of `Part` (`tree`, `joints` (n_p,) and `ees` (k_p,) int
        arrays: the part's joints and end effectors in the whole tree's q and ee order),
        ordered by their first end effector; every joint and end effector in one part.
        """
        n_all, k = len(self.tree_joints), len(self.ee_names)
        above = [[j for j in _ancestry(self.parents, f) if j < n_all] for f in self.ee_frames]
        cols = [{self.columns[j] for j in a} - {-1} for a in above]
        groups: list[list[int]] = []
        for i in range(k):  # merge every group sharing a column with end effector i
            linked = [g for g in groups if any(cols[i] & cols[e] for e in g)]
            merged = sorted({i}.union(*linked))
            groups = [g for g in groups if g not in linked] + [merged]
        groups.sort()
        if len(groups) == 1 or self.serial:
            return (Part(self, np.arange(self.dof), np.arange(k)),)
        return tuple(self._part(sorted({j for e in g for j in above[e]}), g) for g in groups)

    def _part(self, rows, ees) -> Part:
        """The part of tree joints `rows` (sorted) and end effectors `ees`."""
        n_all = len(self.tree_joints)
        joints = np.array(sorted({self.columns[j] for j in rows} - {-1}), np.int64)
        new_col = {int(c): i for i, c in enumerate(joints)}
        new_row = {-1: -1, **{j: i for i, j in enumerate(rows)}}
        frames = list(rows) + [n_all + e for e in ees]
        take, rows_ = np.asarray(frames), np.asarray(rows)
        tree = dataclasses.replace(
            self,
            A_rot=self.A_rot[take],
            A_pos=self.A_pos[take],
            axes=self.axes[rows_],
            refs=self.refs[rows_],
            limits=self.limits[joints],
            q_scale=self.q_scale[rows_],
            q_offset=self.q_offset[rows_],
            joints="".join(self.joints[c] for c in joints),
            tree_joints="".join(self.tree_joints[j] for j in rows),
            parents=tuple(new_row[self.parents[f]] for f in frames),
            columns=tuple(new_col.get(self.columns[j], -1) for j in rows),
            joint_names=tuple(self.joint_names[c] for c in joints),
            full_joint_names=tuple(self.full_joint_names[j] for j in rows),
            frame_bodies=tuple(self.frame_bodies[j] for j in rows),
            ee_names=tuple(self.ee_names[e] for e in ees),
        )  # floating, source, base: the whole tree's (a floating base is never split)
        return Part(tree, joints, np.asarray(ees, np.int64))

    def full_q(self, q):
        """Every tree joint's value (..., n_all), in the order of `full_joint_names`, from
        (..., n) independent joint values (rad or m): coupled joints expanded."""
        q = v.joint_config(self, q)
        return _full_q(self, q)

    # -- kinematics kernels --------------------------------------------------------------

    def _frames(self, q):
        """(..., F, 4, 4) homogeneous poses of the tree joints' and end effectors' frames."""
        x, ee = _tree_frames(self, q)
        return _batch_first(_homogeneous(jnp.concatenate([x, ee])), q.shape[:-1])

    def _end_effector(self, q):
        _, ee = _tree_frames(self, q)
        return self._ee_axes(_batch_first(_homogeneous(ee), q.shape[:-1]))

    def _jacobians(self, q):
        """(..., F, 6, n) geometric Jacobians (rows v, omega; world frame)."""
        x, ee = _tree_frames(self, q)
        frames = jnp.concatenate([x, ee])
        jac = _geometric_jacobian(self, x, frames[:, :, 3], range(self.frame_count))
        return _batch_first(jac, q.shape[:-1])

    def _ee_pose_jacobian(self, q):
        """End-effector poses (..., k, 4, 4) and Jacobians (..., k, 6, n), one fk (no k
        axis for a serial tree)."""
        x, ee = _tree_frames(self, q)
        jac = _geometric_jacobian(self, x, ee[:, :, 3], self.ee_frames)
        batch = q.shape[:-1]
        pose = _batch_first(_homogeneous(ee), batch)
        return self._ee_axes(pose), self._ee_axes(_batch_first(jac, batch))

    def _residual_last(self, kind, target, q):
        # batch-last rows from the frames, one end effector after another (the order of
        # `target_error` and `task_jacobian`)
        x, ee = _tree_frames(self, q)
        jac = _geometric_jacobian(self, x, ee[:, :, 3], self.ee_frames)[:, self.task_rows(kind)]
        targets = [target] if self.serial else [target[:, i] for i in range(len(self.ee_names))]
        e = jnp.concatenate([pose_rows(kind, t, ee[i]) for i, t in enumerate(targets)])
        return e, jac.reshape((-1,) + jac.shape[2:])

    def _ee_axes(self, x):
        """(..., k, ...) -> (..., ...) for a serial tree (its one end effector)."""
        return x[..., 0, :, :] if self.serial else x

    # -- poses and targets -------------------------------------------------------------

    def position(self, pose):
        return pose[..., :3, 3]

    def base_position(self) -> np.ndarray:
        return np.zeros(3)

    def twist_rows(self, pose, dpose):
        return twist_rows(pose, dpose)

    def target_kind(self, target, name="target"):
        k = () if self.serial else (len(self.ee_names),)
        nk = len(k)
        if target.ndim >= 2 + nk and target.shape[target.ndim - 2 - nk :] == k + (4, 4):
            return "pose", 2 + nk
        if target.ndim >= 1 + nk and target.shape[target.ndim - 1 - nk :] == k + (3,):
            return "position", 1 + nk
        ks = "".join(f"{d}, " for d in k)
        raise JaxkinError(
            f"{name}: expected shape (..., {ks}3) (positions) or (..., {ks}4, 4) (homogeneous "
            f"poses) for a tree of {len(self.ee_names)} end effectors {list(self.ee_names)}, "
            f"got shape {tuple(target.shape)}"
        )

    def target_error(self, kind, target, pose):
        e = pose_error(kind, target, pose)  # (..., k, m)
        return e if self.serial else e.reshape(e.shape[:-2] + (-1,))

    def task_jacobian(self, kind, jac):
        rows = jac[..., self.task_rows(kind), :]  # (..., k, m, n)
        return rows if self.serial else rows.reshape(rows.shape[:-3] + (-1, rows.shape[-1]))

    def interpolate(self, kind, a, b, s):
        if self.serial:
            return interpolate(kind, a, b, s)
        return jax.vmap(lambda x, y: interpolate(kind, x, y, s))(a, b)

    def path_tangent(self, kind, a, b):
        if self.serial:
            return path_tangent(kind, a, b)
        return jax.vmap(lambda x, y: path_tangent(kind, x, y))(a, b).reshape(-1)

    def reach(self):
        # the longest path from the base to an end effector (not the whole tree: the span
        # of a floating base's random seeds)
        return jnp.maximum(jnp.max(self._path_lengths(0)), 1.0)

    def reach_bound(self):
        # per end effector, from its path's first joint (fixed whatever q, as for a serial
        # chain): the distances between the anchors below it and the end effector; none
        # (an infinite radius) where a slide is on the path
        n_all = len(self.tree_joints)
        anchors, radii = [], []
        for f in self.ee_frames:
            path = _ancestry(self.parents, f)[::-1]  # the first joint first, f last
            slide = any(j < n_all and self.tree_joints[j] == "P" for j in path)
            anchors.append(self.A_pos[path[0]])
            radius = jnp.sum(jnp.linalg.norm(self.A_pos[jnp.asarray(path[1:])], axis=-1))
            radii.append(jnp.where(slide, jnp.inf, radius) if len(path) > 1 else 0.0 * radius)
        anchor, radius = jnp.stack(anchors), jnp.stack(radii)
        return (anchor[0], radius[0]) if self.serial else (anchor, radius)

    def _path_lengths(self, first):
        """(k,) per end effector the sum of |A_pos| along its path, from the path's joint
        `first` (0: from the base) down."""
        return jnp.stack(
            [
                jnp.sum(jnp.linalg.norm(self.A_pos[jnp.asarray(p[::-1][first:])], axis=-1))
                for p in (_ancestry(self.parents, f) for f in self.ee_frames)
            ]
        )

    def mujoco_model(self, *, gravity=True, torque_limit=None):
        from .mjcf import loaded_model

        if self.floating:
            raise JaxkinError(
                f"chain: the simulator drives fixed-base models; this tree's base moves on "
                f"the free joint {self.floating!r} (load it with floating_base=False and a "
                "base below the free joint)"
            )
        model = loaded_model(self, gravity=gravity, torque_limit=torque_limit)
        return model, list(self.joint_names)


jax.tree_util.register_dataclass(
    SpatialTree,
    data_fields=["A_rot", "A_pos", "axes", "refs", "limits", "q_scale", "q_offset"],
    meta_fields=[
        "joints", "tree_joints", "parents", "columns", "joint_names", "full_joint_names",
        "frame_bodies", "ee_names", "base", "serial", "floating", "source", "unroll",
    ],
)  # fmt: skip


def _ancestry(parents, f) -> list[int]:
    """Frame f and the tree joints above it, nearest first."""
    out = [f]
    while parents[out[-1]] >= 0:
        out.append(parents[out[-1]])
    return out


def _batch_first(x, batch):
    """(..., B) with the flat batch last -> (*batch, ...)."""
    return jnp.moveaxis(x, -1, 0).reshape(batch + x.shape[:-1])


def _homogeneous(x):
    """(..., 3, 4, B) rows [R | p] -> (..., 4, 4, B)."""
    row = np.zeros((1, 4, 1), x.dtype)
    row[0, 3, 0] = 1.0
    return jnp.concatenate([x, jnp.broadcast_to(row, x.shape[:-3] + (1, 4, x.shape[-1]))], -3)


def _compose(x, t):
    """[R | p] (..., 3, 4, B) times [[L, l], [0, 1]] given as t = [L | l] (..., 3, 4, B or
    1): broadcast products, no small matrix products."""
    row = np.zeros((1, 4, 1), x.dtype)
    row[0, 3, 0] = 1.0
    out = x[..., 3:4, :] * row
    for m in range(3):
        out = out + x[..., m : m + 1, :] * t[..., m : m + 1, :, :]
    return out


def _full_q(tree, q):
    """(..., n) independent joints -> (..., n_all) tree joints."""
    cols = np.maximum(np.asarray(tree.columns, np.int64), 0)
    dt = jnp.result_type(q, tree.q_scale)
    if tree.dof == 0:
        return jnp.broadcast_to(tree.q_offset.astype(dt), q.shape[:-1] + cols.shape)
    return tree.q_offset.astype(dt) + tree.q_scale.astype(dt) * q.astype(dt)[..., cols]


def _tree_frames(tree, q):
    """Tree joint frames (n_all, 3, 4, B) and end-effector frames (k, 3, 4, B), [R | p]
    rows, B the flattened batch of q (..., n)."""
    n_all = len(tree.tree_joints)
    dt = jnp.result_type(q, tree.A_pos)
    theta = _full_q(tree, q).reshape((-1, n_all)).T - tree.refs.astype(dt)[:, None]
    size = theta.shape[1]
    table, w = joint_constants_of(
        tree.A_rot[:n_all], tree.axes, [j == "R" for j in tree.tree_joints], dt
    )
    sin, cos = sincos(theta)
    a_pos = tree.A_pos.astype(dt)
    parents = np.asarray(tree.parents, np.int32)

    def step(buf, xs):
        rot = xs["table"][0][..., None] + xs["table"][1][..., None] * xs["cos"]
        rot = rot + xs["table"][2][..., None] * xs["sin"]
        shift = xs["pos"][:, None] + xs["w"][:, None] * xs["theta"]
        local = jnp.concatenate([rot, shift[:, None]], 1)
        x = _compose(jax.lax.dynamic_index_in_dim(buf, xs["parent"], 0, keepdims=False), local)
        return jax.lax.dynamic_update_index_in_dim(buf, x, xs["slot"], 0), None

    # slot 0 holds the base frame, slot j + 1 tree joint j
    buf = jnp.zeros((n_all + 1, 3, 4, size), dt).at[0].set(np.eye(3, 4, dtype=dt)[..., None])
    xs = dict(
        table=table, pos=a_pos[:n_all], w=w, theta=theta, sin=sin, cos=cos,
        parent=jnp.asarray(parents[:n_all] + 1), slot=jnp.arange(1, n_all + 1),
    )  # fmt: skip
    buf, _ = jax.lax.scan(step, buf, xs, unroll=scan_unroll(tree))
    ends = jnp.concatenate([tree.A_rot[n_all:].astype(dt), a_pos[n_all:, :, None]], 2)
    ee = _compose(buf[parents[n_all:] + 1], ends[..., None])
    return buf[1:], ee


def _geometric_jacobian(tree, x, points, frames):
    """(f, 6, n, B) Jacobians of the points (f, 3, B) of `frames`, from the tree joint
    frames x (n_all, 3, 4, B): per tree joint, a hinge's column (z x (p - p_j), z), a
    slide's (z, 0), where it is an ancestor of (or is) the frame; then each independent
    joint's column sums its tree joints' columns times their ``q_scale``."""
    n_all = len(tree.tree_joints)
    frames = list(frames)
    axes = tree.axes.astype(x.dtype)
    z = [sum(x[:, i, m] * axes[:, m, None] for m in range(3))[None] for i in range(3)]
    d = [points[:, i, None] - x[None, :, i, 3] for i in range(3)]  # (f, n_all, B)
    lin = [z[1] * d[2] - z[2] * d[1], z[2] * d[0] - z[0] * d[2], z[0] * d[1] - z[1] * d[0]]
    ang = [jnp.broadcast_to(zi, lin[0].shape) for zi in z]
    hinge = np.array([j == "R" for j in tree.tree_joints])[None, :, None]
    if not hinge.all():
        lin = [jnp.where(hinge, li, zi) for li, zi in zip(lin, ang, strict=True)]
        ang = [jnp.where(hinge, zi, 0.0) for zi in ang]
    moved = np.zeros((len(frames), n_all), bool)
    for r, f in enumerate(frames):
        moved[r, [j for j in _ancestry(tree.parents, f) if j < n_all]] = True
    full = jnp.stack([jnp.where(moved[:, :, None], r, 0.0) for r in lin + ang], 1)
    cols = np.asarray(tree.columns)
    if sorted(cols.tolist()) == list(range(tree.dof)):  # one tree joint per column
        return full[:, :, np.argsort(cols)] * tree.q_scale.astype(x.dtype)[np.argsort(cols), None]
    scaled = full * tree.q_scale.astype(x.dtype)[:, None]
    zero = jnp.zeros(full.shape[:2] + full.shape[3:], full.dtype)
    out = [sum((scaled[:, :, j] for j in np.flatnonzero(cols == c)), zero) for c in range(tree.dof)]
    return jnp.stack(out, 2)
