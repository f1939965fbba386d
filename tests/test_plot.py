"""jk.plot: the figures draw exactly the data they are given, with units, and check input.

References are independent of jaxkin: planar positions from a closed form written here,
end-effector velocities from central differences of that closed form, saturation from
a Replay built by hand with known samples at the limit, GIF frames counted by Pillow.
Figures are rendered once each (to PNG in memory), so drawing errors fail too.
"""

import io
import subprocess
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from PIL import Image  # noqa: E402

import jaxkin as jk  # noqa: E402
from jaxkin.sim import Replay  # noqa: E402
from jaxkin.traj import Trajectory  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
LENGTHS = np.array([1.0, 0.8, 0.5])
BASE = np.array([0.3, -0.2, 0.4])
T = 20


def planar_points(lengths, joints, q, base=(0.0, 0.0, 0.0)):
    """(..., n+2, 2): the base, then the frame origins, by the chain's definition."""
    q = np.asarray(q, float)
    theta = np.full(q.shape[:-1], base[2])
    p = np.broadcast_to(np.asarray(base[:2], float), (*q.shape[:-1], 2)).copy()
    out = [p.copy()]
    for i, kind in enumerate(joints):
        if kind == "R":
            theta = theta + q[..., i]
        u = np.stack([np.cos(theta), np.sin(theta)], -1)
        frame = p if kind == "R" else p + q[..., i, None] * u
        out.append(frame)
        p = frame + lengths[i] * u
    out.append(p)
    return np.stack(out, -2)


def tip(q):
    return planar_points(LENGTHS, "RRR", q, BASE)[..., -1, :]


def fd_jacobian(q, eps=1e-6):
    """(T, 2, n) central differences of the closed-form tip position."""
    cols = [(tip(q + eps * e) - tip(q - eps * e)) / (2 * eps) for e in np.eye(q.shape[-1])]
    return np.stack(cols, -1)


def render(fig):
    fig.savefig(io.BytesIO(), format="png", dpi=40)


def by_gid(ax, gid):
    return [line for line in ax.get_lines() if line.get_gid() == gid]


@pytest.fixture(scope="module")
def arm():
    return jk.planar(LENGTHS, base=BASE)


@pytest.fixture(scope="module")
def motion():
    t = np.linspace(0.0, 1.9, T)
    s = np.sin(np.pi * t / 1.9)
    q = np.stack([0.2 + 0.9 * s, -0.4 + 0.6 * t, 0.8 * np.cos(t)], -1)
    qd = np.stack([0.9 * np.pi / 1.9 * np.cos(np.pi * t / 1.9), 0.6 + 0 * t, -0.8 * np.sin(t)], -1)
    return t, q, qd


def test_import_loads_matplotlib_only_when_drawing():
    code = (
        "import sys, jaxkin as jk\n"
        "jk.plot\n"
        "print('matplotlib' in sys.modules)\n"
        "jk.plot.trajectory(jk.planar([1.0, 1.0]), [[0.0, 0.0], [0.5, 0.5]])\n"
        "print('matplotlib' in sys.modules, 'matplotlib.pyplot' in sys.modules)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, check=True
    )
    # drawing loads matplotlib, but never pyplot unless show=True
    assert out.stdout.split() == ["False", "True", "False"]


def test_trajectory_draws_the_arm_path_and_joints(arm, motion):
    t, q, _ = motion
    fig = jk.plot.trajectory(arm, q, t=t)
    ws, joints = fig.axes
    assert (ws.get_xlabel(), ws.get_ylabel()) == ("x (m)", "y (m)")
    assert (joints.get_xlabel(), joints.get_ylabel()) == ("time (s)", "joint angle (rad)")
    assert ws.get_title() and joints.get_title() and ws.get_aspect() == 1.0

    pts = planar_points(LENGTHS, "RRR", q, BASE)
    arms = by_gid(ws, "arm")
    snaps = np.round(np.linspace(0, T - 1, 9)).astype(int)
    assert len(arms) == 9
    for line, k in zip(arms, snaps, strict=True):
        np.testing.assert_allclose(line.get_xydata(), pts[k], atol=1e-12)
    # light to dark: the snapshots' colours darken with time
    shade = [np.mean(matplotlib.colors.to_rgb(line.get_color())) for line in arms]
    assert np.all(np.diff(shade) < 0)
    np.testing.assert_allclose(by_gid(ws, "ee_path")[0].get_xydata(), pts[:, -1], atol=1e-12)
    np.testing.assert_allclose(by_gid(ws, "base")[0].get_xydata(), [BASE[:2]])
    lines = by_gid(joints, "joint")
    assert [ln.get_label() for ln in lines] == [f"joint {i} (revolute)" for i in (1, 2, 3)]
    for i, line in enumerate(lines):
        np.testing.assert_array_equal(line.get_xydata(), np.c_[t, q[:, i]])
    render(fig)


def test_trajectory_every_trajectory_and_axes(arm, motion):
    t, q, qd = motion
    tr = Trajectory(t=t, q=q, qd=qd, qdd=np.zeros_like(q))
    fig = jk.plot.trajectory(arm, tr, every=6)
    ws, joints = fig.axes
    pts = planar_points(LENGTHS, "RRR", q, BASE)
    arms = by_gid(ws, "arm")
    assert len(arms) == 5  # samples 0, 6, 12, 18 and the last, 19
    np.testing.assert_allclose(arms[-2].get_xydata(), pts[18], atol=1e-12)
    np.testing.assert_array_equal(by_gid(joints, "joint")[0].get_xdata(), t)
    # no times: the x axis says it counts samples
    fig = jk.plot.trajectory(arm, q)
    assert "sample" in fig.axes[1].get_xlabel()
    np.testing.assert_array_equal(by_gid(fig.axes[1], "joint")[2].get_xdata(), np.arange(T))
    # figures stay out of pyplot (nothing to close) unless shown
    import matplotlib.pyplot as plt

    before = set(plt.get_fignums())
    jk.plot.trajectory(arm, q, every=3)
    assert set(plt.get_fignums()) == before
    shown = jk.plot.trajectory(arm, q, show=True)  # Agg: plt.show() returns at once
    assert plt.get_fignums() and plt.fignum_exists(shown.number)
    plt.close(shown)
    # into given axes: only the arm panel
    from matplotlib.figure import Figure

    ax = Figure().add_subplot()
    assert jk.plot.trajectory(arm, q, ax=ax) is ax.figure and len(ax.figure.axes) == 1
    with pytest.raises(jk.JaxkinError, match="^ax"):
        jk.plot.trajectory(arm, q, ax=Figure().add_subplot(projection="3d"))


def test_trajectory_prismatic_units():
    chain = jk.planar([1.0, 0.5, 0.3], joints="RPR")
    q = np.linspace([0.0, 0.0, 0.0], [0.8, 0.4, -0.5], 6)
    fig = jk.plot.trajectory(chain, q)
    ws, joints = fig.axes
    label = joints.get_ylabel()
    assert "rad" in label and "m if prismatic" in label
    assert by_gid(joints, "joint")[1].get_label() == "joint 2 (prismatic)"
    pts = planar_points([1.0, 0.5, 0.3], "RPR", q)
    for line, k in zip(by_gid(ws, "arm"), range(6), strict=True):
        np.testing.assert_allclose(line.get_xydata(), pts[k], atol=1e-12)


def mujoco_frame_origins(path, q, site):
    """(T, n+1, 3) jaxkin's frame origins from C MuJoCo: joint anchors (a slide joint's
    after its motion), then the end-effector site."""
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    slide = (model.jnt_type == mujoco.mjtJoint.mjJNT_SLIDE)[:, None]
    out = []
    for row in q:
        data.qpos[:] = row
        mujoco.mj_kinematics(model, data)
        anchors = data.xanchor + slide * data.xaxis * (row - model.qpos0)[:, None]
        out.append(np.r_[anchors, data.site_xpos[model.site(site).id][None]])
    return np.array(out)


def test_trajectory_spatial_draws_frames_in_3d():
    model = REPO / "tests" / "models" / "arm5.xml"
    robot = jk.load(model, ee="tool")
    q = np.linspace(np.zeros(5), [0.6, 0.4, 0.05, -0.5, 0.3], 5)
    fig = jk.plot.trajectory(robot, q, every=1)
    ws = fig.axes[0]
    assert ws.name == "3d" and ws.get_zlabel() == "z (m)"
    origins = mujoco_frame_origins(model, q, "tool")
    arms = by_gid(ws, "arm")
    assert len(arms) == 5
    for line, k in zip(arms, range(5), strict=True):
        xyz = np.array(line.get_data_3d()).T
        np.testing.assert_array_equal(xyz[0], [0.0, 0.0, 0.0])  # the base: the world origin
        np.testing.assert_allclose(xyz[1:], origins[k], atol=1e-10)
    np.testing.assert_allclose(
        np.array(by_gid(ws, "ee_path")[0].get_data_3d()).T, origins[:, -1], atol=1e-10
    )
    render(fig)


def test_sample_velocities_arrows_are_j_qdot(arm, motion):
    t, q, qd = motion
    fig = jk.plot.sample_velocities(arm, q, qd, t=t)
    ws, vel = fig.axes
    (arrows,) = ws.collections
    idx = np.round(np.linspace(0, T - 1, 11)).astype(int)
    v = np.einsum("tij,tj->ti", fd_jacobian(q), qd)  # (T, 2) from fk alone
    np.testing.assert_allclose(np.c_[arrows.U, arrows.V], v[idx], atol=1e-7)
    np.testing.assert_allclose(arrows.X, tip(q)[idx, 0], atol=1e-12)
    np.testing.assert_allclose(arrows.Y, tip(q)[idx, 1], atol=1e-12)
    path_v = np.gradient(tip(q), t, axis=0)
    for c, name in enumerate("xy"):
        np.testing.assert_allclose(
            by_gid(vel, f"v_jac_{name}")[0].get_xydata(), np.c_[t, v[:, c]], atol=1e-7
        )
        np.testing.assert_allclose(
            by_gid(vel, f"v_path_{name}")[0].get_xydata(), np.c_[t, path_v[:, c]], atol=1e-12
        )
    # the two coincide up to the O(dt^2) error of central differences inside the path
    gap = np.abs(v - path_v)[1:-1].max()
    assert gap < 0.05 * np.abs(v).max()
    assert "m/s" in vel.get_ylabel() and vel.get_xlabel() == "time (s)"
    render(fig)


def test_sample_velocities_derives_qd_and_reads_trajectories(arm, motion):
    t, q, qd = motion
    fig = jk.plot.sample_velocities(arm, q, t=t, every=4)
    (arrows,) = fig.axes[0].collections
    idx = np.r_[0:T:4, T - 1]
    v = np.einsum("tij,tj->ti", fd_jacobian(q), np.gradient(q, t, axis=0))
    np.testing.assert_allclose(np.c_[arrows.U, arrows.V], v[idx], atol=1e-7)
    # a Trajectory's own qd is used, not a finite difference
    tr = Trajectory(t=t, q=q, qd=qd, qdd=np.zeros_like(q))
    (arrows,) = jk.plot.sample_velocities(arm, tr, every=4).axes[0].collections
    v = np.einsum("tij,tj->ti", fd_jacobian(q), qd)
    np.testing.assert_allclose(np.c_[arrows.U, arrows.V], v[idx], atol=1e-7)


@pytest.fixture(scope="module")
def replay_data():
    steps, t = 40, np.linspace(0.0, 0.78, 40)
    q_cmd = np.stack([np.sin(t), np.cos(t)], -1)
    q = q_cmd + 0.01 * np.sin(7 * t)[:, None]
    tau = np.stack([0.5 * np.sin(9 * t), 3.0 * np.cos(5 * t)], -1)
    tau[[3, 17, 30], 0] = [1.5, -1.5, 1.5]  # exactly at the limit
    tau[[5, 25], 0] = [1.4999, -1.4999]  # just under: not marked
    ee_cmd = np.stack([np.cos(t), np.sin(t)], -1)
    fields = dict(
        t=t,
        q_cmd=q_cmd,
        q=q,
        qd=np.gradient(q, t, axis=0),
        tau=tau,
        ee=ee_cmd + 0.002,
        ee_cmd=ee_cmd,
        tau_limit=np.array([1.5, np.inf]),
    )
    assert len(t) == steps
    return fields


def test_replay_marks_torque_limits(replay_data):
    r = replay_data
    fig = jk.plot.replay(Replay(**r), chain=jk.planar([1.0, 1.0]))
    ws, ax_q, ax_qd, ax_tau = fig.axes
    assert (ws.get_xlabel(), ws.get_ylabel(), ws.get_aspect()) == ("x (m)", "y (m)", 1.0)
    assert ax_q.get_ylabel() == "joint angle (rad)"
    assert ax_qd.get_ylabel() == "joint velocity (rad/s)"
    assert ax_tau.get_ylabel() == "joint torque (N m)"
    assert all(ax.get_xlabel() == "time (s)" for ax in (ax_q, ax_qd, ax_tau))
    np.testing.assert_array_equal(by_gid(ws, "ee")[0].get_xydata(), r["ee"])
    np.testing.assert_array_equal(by_gid(ws, "ee_cmd")[0].get_xydata(), r["ee_cmd"])
    for i in range(2):
        np.testing.assert_array_equal(
            by_gid(ax_q, "q")[i].get_xydata(), np.c_[r["t"], r["q"][:, i]]
        )
        cmd = by_gid(ax_q, "q_cmd")[i]
        assert cmd.get_linestyle() == "--"
        np.testing.assert_array_equal(cmd.get_xydata(), np.c_[r["t"], r["q_cmd"][:, i]])
        np.testing.assert_array_equal(by_gid(ax_qd, "qd")[i].get_ydata(), r["qd"][:, i])
        np.testing.assert_array_equal(by_gid(ax_tau, "tau")[i].get_ydata(), r["tau"][:, i])
    limits = sorted(line.get_ydata()[0] for line in by_gid(ax_tau, "tau_limit_0"))
    assert limits == [-1.5, 1.5]
    assert not by_gid(ax_tau, "tau_limit_1") and not by_gid(ax_tau, "saturated_1")
    (marks,) = by_gid(ax_tau, "saturated_0")
    hit = [3, 17, 30]
    np.testing.assert_array_equal(marks.get_xydata(), np.c_[r["t"][hit], [1.5, -1.5, 1.5]])
    render(fig)


def test_replay_batch_picks_index(replay_data):
    r = replay_data
    other = {**r, "q": r["q"] + 1.0}
    batch = Replay(**{k: np.stack([r[k], other[k]]) for k in r})
    for index, src in ((0, r), (1, other), (-1, other)):
        fig = jk.plot.replay(batch, index=index)
        np.testing.assert_array_equal(by_gid(fig.axes[1], "q")[0].get_ydata(), src["q"][:, 0])
    assert "m if prismatic" in fig.axes[1].get_ylabel()  # no chain: units of both kinds
    # times and limits shared by the batch may come without its axis
    shared = Replay(
        **{k: r[k] if k in ("t", "tau_limit") else np.stack([r[k], other[k]]) for k in r}
    )
    fig = jk.plot.replay(shared, index=1)
    np.testing.assert_array_equal(
        by_gid(fig.axes[1], "q")[0].get_xydata(), np.c_[r["t"], other["q"][:, 0]]
    )
    with pytest.raises(jk.JaxkinError, match="^index"):
        jk.plot.replay(batch, index=2)
    with pytest.raises(jk.JaxkinError, match="^index"):
        jk.plot.replay(Replay(**r), index=1)


def test_animate_writes_a_gif(arm, motion, tmp_path):
    t, q, _ = motion
    path = tmp_path / "arm.gif"
    fig = jk.plot.animate(arm, q[:12], path, t=t[:12], dpi=30)
    with Image.open(path) as gif:
        assert gif.n_frames == 12 and gif.size == (150, 150)
    # the returned figure shows the last frame
    (line,) = [ln for ln in fig.axes[0].get_lines() if ln.get_label() == "arm"]
    np.testing.assert_allclose(line.get_xydata(), planar_points(LENGTHS, "RRR", q[11], BASE))
    jk.plot.animate(arm, q, str(path), every=6, fps=5, dpi=30)
    with Image.open(path) as gif:
        assert gif.n_frames == 5  # samples 0, 6, 12, 18, 19
        assert gif.info["duration"] == 200


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda a, q, t: jk.plot.trajectory(a, q[:, :2]), "Q"),
        (lambda a, q, t: jk.plot.trajectory(a, q[None]), "Q"),
        (lambda a, q, t: jk.plot.trajectory(a, np.where(q > 1.0, np.nan, q)), "Q"),
        (lambda a, q, t: jk.plot.trajectory(a, "abc"), "Q"),
        (lambda a, q, t: jk.plot.trajectory(a, np.full((5, 3), 1e30)), "Q"),
        (lambda a, q, t: jk.plot.trajectory(a, q, t=t * 1e300), "t"),
        (lambda a, q, t: jk.plot.sample_velocities(a, q, np.full_like(q, -1e300)), "qd"),
        (lambda a, q, t: jk.plot.trajectory(a, q, t=t[:-1]), "t"),
        (lambda a, q, t: jk.plot.trajectory(a, q, t=t[::-1]), "t"),
        (lambda a, q, t: jk.plot.trajectory(a, q, every=0), "every"),
        (lambda a, q, t: jk.plot.trajectory("arm", q), "chain"),
        (lambda a, q, t: jk.plot.sample_velocities(a, q[:1]), "Q"),
        (lambda a, q, t: jk.plot.sample_velocities(a, q, q[:, :2]), "qd"),
        (lambda a, q, t: jk.plot.replay(q), "rep"),
        (lambda a, q, t: jk.plot.animate(a, q, "/tmp/arm.png"), "path"),
        (lambda a, q, t: jk.plot.animate(a, q, "/no/such/folder/arm.gif"), "path"),
        (lambda a, q, t: jk.plot.animate(a, q, "/tmp/arm.gif", fps=0), "fps"),
    ],
)
def test_bad_input_names_the_argument(arm, motion, call, name):
    t, q, _ = motion
    with pytest.raises(jk.JaxkinError, match=f"^{name}:"):
        call(arm, q, t)


def test_bad_replay_fields(replay_data):
    for field, value in (("tau", np.nan), ("ee", np.inf)):
        bad = {**replay_data, field: np.full_like(replay_data[field], value)}
        with pytest.raises(jk.JaxkinError, match=f"^rep.{field}:"):
            jk.plot.replay(Replay(**bad))
    short = {**replay_data, "qd": replay_data["qd"][:-1]}
    with pytest.raises(jk.JaxkinError, match="^rep.qd:"):
        jk.plot.replay(Replay(**short))
    with pytest.raises(jk.JaxkinError, match="^chain:"):
        jk.plot.replay(Replay(**replay_data), chain=jk.planar([1.0, 1.0, 1.0]))
