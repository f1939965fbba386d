"""Forward kinematics on lists of per-item arrays, unrolled over the joints.

This is the code that the GPU kernels run (`jaxkin._fk_fused`, `jaxkin._ik.fused`): a
value is a Python list of entries, each entry one array of the items a kernel program
holds, and a chain's constants are one vector read entry by entry (``c(i)``). The same
functions run as plain jax on whole batches, which is how the tests check them.

The arithmetic is that of the chains' own kernels (`jaxkin._model.spatial`,
`jaxkin._model.planar`): the same joint tables, in the same order of operations up to
the summation order of the planar running sums.
"""

from __future__ import annotations

import jax.numpy as jnp

from .spatial import joint_constants

# layout of a spatial chain's constants: per joint, the table c1, c0, c2 (27), the fixed
# shift (3), the slide direction w (3), the axis (3), the reference (1), the limits (2)
TABLE, POS, W, AXIS, REF, LO, HI, PER_JOINT = 0, 27, 30, 33, 36, 37, 38, 39
#: after the joints: the end transform (rotation 9, row-major, then shift 3)
END = 12


def spatial_constants(chain, dt):
    """A spatial chain's joints and end transform as one (n PER_JOINT + END,) vector."""
    n = chain.dof
    table, w = joint_constants(chain, dt)
    joints = jnp.concatenate(
        [
            table.reshape(n, 27),
            chain.A_pos[:n].astype(dt),
            w,
            chain.axes.astype(dt),
            chain.refs.astype(dt)[:, None],
            chain.limits.astype(dt),
        ],
        1,
    )
    end = jnp.concatenate([chain.A_rot[n].astype(dt).reshape(9), chain.A_pos[n].astype(dt)])
    return jnp.concatenate([joints.reshape(-1), end])


def compose(x, t):
    """[R | p] x [L | l] as (rot 3x3 lists, pos 3 list) pairs."""
    (r, p), (lr, lp) = x, t
    rot = [[sum(r[i][k] * lr[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
    pos = [p[i] + sum(r[i][k] * lp[k] for k in range(3)) for i in range(3)]
    return rot, pos


def spatial_frames(c, joints, q, axes=False):
    """Every joint's frame and the end effector's, from per-item joint values.

    `c(i)`: entry i of `spatial_constants`; `joints`: the chain's "R"/"P" letters; `q`:
    n arrays. Returns (frames, ee, z): frames a list of n (rot, pos) pairs (rot 3x3
    lists, pos 3 lists), ee the end effector's pair, and z (with `axes`) each joint's
    world axis (3 lists; else None).
    """
    x = None
    frames, z = [], []
    for k, kind in enumerate(joints):
        base = k * PER_JOINT
        table = [[[c(base + TABLE + 9 * s + 3 * i + j) for j in range(3)] for i in range(3)]
                 for s in range(3)]  # fmt: skip
        theta = q[k] - c(base + REF)
        shift = [c(base + POS + i) for i in range(3)]
        if kind == "R":
            sin, cos = jnp.sin(theta), jnp.cos(theta)
            rot = [[table[0][i][j] + table[1][i][j] * cos + table[2][i][j] * sin
                    for j in range(3)] for i in range(3)]  # fmt: skip
        else:
            rot = table[0]
            shift = [shift[i] + c(base + W + i) * theta for i in range(3)]
        x = (rot, shift) if x is None else compose(x, (rot, shift))
        frames.append(x)
        if axes:
            axis = [c(base + AXIS + i) for i in range(3)]
            z.append([sum(x[0][i][m] * axis[m] for m in range(3)) for i in range(3)])
    end0 = len(joints) * PER_JOINT
    end = ([[c(end0 + 3 * i + j) for j in range(3)] for i in range(3)],
           [c(end0 + 9 + i) for i in range(3)])  # fmt: skip
    return frames, compose(x, end), (z if axes else None)


def spatial_jacobian(joints, frames, axes, point, moved_by=None):
    """The geometric Jacobian of a point moved by the joints up to `moved_by` (default:
    every joint): 6 rows (v, omega) of n entries (0.0 for the joints after), from
    `spatial_frames`' frames and axes (z)."""
    jac = [[0.0] * len(joints) for _ in range(6)]
    for k, (kind, z, (_, p)) in enumerate(zip(joints, axes, frames, strict=True)):
        if moved_by is not None and k > moved_by:
            continue
        if kind == "R":
            d = [point[i] - p[i] for i in range(3)]
            lin = [z[1] * d[2] - z[2] * d[1], z[2] * d[0] - z[0] * d[2], z[0] * d[1] - z[1] * d[0]]
            ang = z
        else:
            lin, ang = z, [0.0 * z[0]] * 3
        for i in range(3):
            jac[i][k], jac[3 + i][k] = lin[i], ang[i]
    return jac


def planar_constants(chain, dt):
    """A planar chain's link lengths, offsets and base as one (2 n + 3,) vector."""
    return jnp.concatenate(
        [chain.link_lengths.astype(dt), chain.offsets.astype(dt), chain.base.astype(dt)]
    )


def planar_frames(c, joints, q):
    """Every frame's (x, y, theta), n+1 of each, from per-item joint values `q` (n
    arrays); `c(i)`: entry i of `planar_constants`, `joints` the "R"/"P" letters.

    As `jaxkin._model.planar`: frame i turns by the offsets and R joints up to i, sits at
    the sum of the link vectors before it, and a P joint i slides frame i along its x
    axis by q_i before link i starts.
    """
    n = len(joints)
    th = c(2 * n + 2)
    px, py = c(2 * n), c(2 * n + 1)
    xs, ys, ths = [], [], []
    for i, kind in enumerate(joints):
        th = th + c(n + i) + (q[i] if kind == "R" else 0.0)
        s, co = jnp.sin(th), jnp.cos(th)
        if kind == "P":
            px, py = px + q[i] * co, py + q[i] * s
        xs.append(px)
        ys.append(py)
        ths.append(th)
        px, py = px + c(i) * co, py + c(i) * s
    return xs + [px], ys + [py], ths + [th]


def planar_jacobian(joints, xs, ys, ths, frame=-1):
    """The Jacobian of a frame (default the end effector) from `planar_frames`: 3 rows
    (vx, vy, omega) of n entries (an R joint: z x (p - p_j) and 1; a P joint: its frame's
    x axis and 0; a joint after the frame: 0)."""
    rows = [[], [], []]
    i = frame % len(xs)
    for j, kind in enumerate(joints):
        if j > i:
            col = (0.0, 0.0, 0.0)
        elif kind == "R":
            col = (-(ys[i] - ys[j]), xs[i] - xs[j], 1.0)
        else:
            col = (jnp.cos(ths[j]), jnp.sin(ths[j]), 0.0)
        for r in range(3):
            rows[r].append(col[r])
    return rows
