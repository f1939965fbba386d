"""Every examples/*.py and the README's Python snippets run, and print the right numbers.

Each script runs in its own subprocess (float32, as a user runs it; the test session's
x64 setting does not reach it), one at a time from when collection ends (conftest.py),
beside the in-process tests, or one per core when this module runs alone. A
script must exit with status 0; scripts with a checker below also have numbers in their
output compared with an independent reference (closed forms, C MuJoCo). A new example
should add a checker to `CHECKS`.
"""

import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((REPO / "examples").glob("*.py"))
TIMEOUT_S = 240
FLOAT = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def _readme_snippets() -> str:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    return "\n".join(re.findall(r"```python\n(.*?)```", text, re.S))


def _run_all(tmp: Path, done: dict, width: int, nice: int = 0) -> None:
    """Runs every script, `width` at a time, filling `done` {name: CompletedProcess};
    `nice`: their scheduling priority (10: below this process)."""
    readme = tmp / "readme_snippets.py"
    readme.write_text(_readme_snippets(), encoding="utf-8")
    # examples must not depend on the working directory; the README's snippets are
    # written to be run from the repository root
    jobs = [(p.name, p, tmp) for p in EXAMPLES] + [("README.md", readme, REPO)]
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    env["JAXKIN_QUICK"] = "1"  # examples shrink their sizes (each documents how)
    running = []
    while jobs or running:
        while jobs and len(running) < width:
            name, path, cwd = jobs.pop(0)
            proc = subprocess.Popen(
                [sys.executable, str(path)],
                cwd=cwd,
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            if nice:
                os.setpriority(os.PRIO_PROCESS, proc.pid, nice)
            running.append((name, proc, time.monotonic()))
        name, proc, start = running.pop(0)
        try:
            out, err = proc.communicate(timeout=max(1.0, TIMEOUT_S - (time.monotonic() - start)))
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
            err += f"\n[timed out after {TIMEOUT_S} s]"
            proc.returncode = -9
        done[name] = subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


_STARTED: dict = {}


def start_early(width=1, nice=10):
    """(thread, results, folder): the scripts running in a background thread, `width` at a
    time, started once: by conftest.py when collection ends, one at a time and below this
    process's priority so that they take only the cycles the in-process tests leave idle
    (XLA compiles on one thread), or by the fixture (one per core, at full priority)."""
    if not _STARTED:
        tmp = Path(tempfile.mkdtemp(prefix="jaxkin-examples-"))
        done: dict = {}
        thread = threading.Thread(target=_run_all, args=(tmp, done, width, nice), daemon=True)
        thread.start()
        _STARTED["run"] = (thread, done, tmp)
    return _STARTED["run"]


@pytest.fixture(scope="module")
def results():
    """{name: CompletedProcess-like (returncode, stdout, stderr)} for every script."""
    thread, done, tmp = start_early(width=max(1, os.cpu_count() or 1), nice=0)
    thread.join()
    assert len(done) == len(EXAMPLES) + 1, f"the runner stopped early: only {sorted(done)}"
    yield done
    shutil.rmtree(tmp, ignore_errors=True)


def _array(text: str, label: str) -> np.ndarray:
    """The numbers printed after `label` (up to where its brackets close), as floats."""
    start = text.index(label) + len(label)
    rest = text[start:]
    open_at = rest.index("[")
    depth = 0
    for i, ch in enumerate(rest[open_at:], open_at):
        depth += {"[": 1, "]": -1}.get(ch, 0)
        if depth == 0:
            return np.array([float(x) for x in re.findall(FLOAT, rest[open_at : i + 1])])
    raise AssertionError(f"unclosed brackets after {label!r}")


def _scalar(text: str, label: str) -> float:
    m = re.search(re.escape(label) + r"\s*(" + FLOAT + ")", text)
    assert m, f"{label!r} not in the output"
    return float(m.group(1))


def _planar_tip(lengths, q):
    theta = np.cumsum(q)
    p = np.concatenate(
        [[[0.0, 0.0]], np.cumsum(lengths[:, None] * np.c_[np.cos(theta), np.sin(theta)], 0)]
    )
    return p, theta


def _check_01(out: str):
    lengths, q = np.ones(3), np.array([0.3, -0.5, 0.8])
    frames = _array(out, "frames at q = 0 (x, y, theta):").reshape(4, 3)
    np.testing.assert_array_equal(frames, [[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]])
    p, theta = _planar_tip(lengths, q)
    tip = _array(out, "tip pose at q = [ 0.3 -0.5  0.8] :")
    np.testing.assert_allclose(tip, [*p[-1], theta[-1]], atol=2e-4)
    # 5 N upwards at the tip: tau_i = 5 (x_tip - x_i)
    tau = _array(out, "torques for F = [0. 5.] :")
    np.testing.assert_allclose(tau, 5.0 * (p[-1, 0] - p[:-1, 0]), atol=2e-4)
    assert _scalar(out, "max |analytic - autodiff| =") < 1e-5
    assert _scalar(out, "max |analytic - fd| =") < 1e-3
    assert _scalar(out, "spatial max |analytic - fd| =") < 1e-3

    # the spatial arm against C MuJoCo: tool position and J^T f from mj_jacSite
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(REPO / "tests" / "models" / "arm5.xml"))
    data = mujoco.MjData(model)
    data.qpos[:] = [0.2, 0.4, 0.05, -0.3, 0.6]
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    site = model.site("tool").id
    np.testing.assert_allclose(_array(out, "tool position (m):"), data.site_xpos[site], atol=2e-4)
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, jacr, site)
    tau5 = _array(out, "torques for 10 N down at the tool (N m; N for the slide):")
    np.testing.assert_allclose(tau5, jacp.T @ [0.0, 0.0, -10.0], atol=2e-4)


def _check_readme(out: str):
    lines = out.splitlines()
    assert lines[0] == "3 RRR"
    np.testing.assert_array_equal(_array(out, ""), [0, 1, 2, 3])
    assert "True" in lines
    omega = _array(out, "True\n").reshape(4, 3)
    np.testing.assert_array_equal(omega, np.tril(np.ones((4, 3))))
    assert "RRPRR (6, 4, 4) (6, 5)" in lines
    reached = _array(out, "RRPRR (6, 4, 4) (6, 5)\n").reshape(2, 2)
    np.testing.assert_allclose(reached, [[1.2, 0.5], [1.2, 0.5]], atol=1e-5)
    # jk.ik: the course's 2R example by gradient descent, and an unreachable target
    assert "True True" in lines
    far = lines[lines.index("True True") + 1].split()
    assert far[0] == "False"
    assert abs(float(far[1]) - (np.sqrt(10.0) - 2.0)) < 1e-4  # closest reach: |t| - 2
    # the implicit derivative of the 2R solution is the inverse of its Jacobian
    assert lines[lines.index("True True") + 2] == "True"
    # trees: shapes, and position targets of both end effectors reached (one part)
    assert "6 ('l_tool', 'r_hand') (2, 4, 4) (2, 6, 6)" in lines
    assert "True (2,) 1" in lines
    # trajectories: 2 segments of 200 samples at 100 Hz from a start, the last included
    assert "(100, 3) (100, 3) (401, 2) 4.0" in lines
    assert lines[-1].startswith("q:")  # the JaxkinError names the argument


def _check_02(out: str):
    q_end = np.array([np.pi / 2, -np.pi / 3, np.pi / 4])
    p, _ = _planar_tip(np.ones(3), q_end)
    np.testing.assert_allclose(_array(out, "tip at the start (m):"), [3.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(_array(out, "tip at the end (m):"), p[-1], atol=2e-4)
    qd = q_end / 2.0  # at q = 0 the tip moves straight up at qd . (3, 2, 1)
    np.testing.assert_allclose(
        _array(out, "tip speed at the start (m/s):"), [0.0, qd @ [3.0, 2.0, 1.0]], atol=2e-4
    )
    assert _scalar(out, "largest |J qdot - d/dt path| inside the path (m/s):") < 5e-3
    for name in ("trajectory.png", "velocities.png", "motion.gif"):
        wrote = [ln for ln in out.splitlines() if ln.startswith("wrote ") and ln.endswith(name)]
        assert len(wrote) == 1 and Path(wrote[0][len("wrote ") :]).stat().st_size > 1000


def _check_03(out: str):
    # joint line: linear in every joint, exact ends
    assert _scalar(out, "max |second difference| =") < 1e-5
    np.testing.assert_allclose(
        _array(out, "joint line first and last (rad):"),
        [np.pi / 4, np.pi / 2, np.pi / 2],
        atol=1e-4,
    )
    # workspace line to [1, 2] on the unit RRR arm: on the straight line, no jumps
    assert "all reached: True" in out
    assert _scalar(out, "max distance of the tip from the line =") < 3e-4  # float32 IK tol 1e-4
    assert _scalar(out, "largest joint step =") < 0.1
    # unreachable goal [3, 2]: every step with |target| > 3 (the reach) is flagged
    m = re.search(r"unreachable goal \[3, 2\]: (\d+) of (\d+) steps not reached", out)
    bad, steps = int(m.group(1)), int(m.group(2))
    p0 = np.array([-np.sqrt(0.5), np.sqrt(0.5)])  # tip at [pi/4, pi/2, pi/2]
    r = np.linalg.norm(p0 + np.linspace(0, 1, steps)[:, None] * (np.array([3.0, 2.0]) - p0), axis=1)
    assert (r > 3.0 + 1e-4).sum() <= bad <= (r > 2.95).sum()
    assert "raised: goal" in out
    # time scaling, T = 2 s: closed-form peaks of s' and s''
    rate = float(re.search(r"from rest at (\d+) Hz", out).group(1))
    names = ("linear", "trapezoid", "cubic", "quintic", "min_jerk")
    rows = {
        ln.split()[0]: [float(x) for x in ln.split()[1:]]
        for ln in out.splitlines()
        if ln.split() and ln.split()[0] in names and len(ln.split()) == 5
    }
    T = 2.0
    peaks = {
        "linear": (1 / T, 0.0),
        "trapezoid": (1 / (0.75 * T), 1 / (0.25 * 0.75 * T**2)),
        "cubic": (1.5 / T, 6 / T**2),
        "quintic": (1.875 / T, 10 / np.sqrt(3) / T**2),
        "min_jerk": (1.875 / T, 10 / np.sqrt(3) / T**2),
    }
    for kind, (v, a) in peaks.items():
        np.testing.assert_allclose(rows[kind][:2], [v, a], atol=2e-3)
        # the acceleration demanded from rest: the peak, or the linear start's v / dt
        np.testing.assert_allclose(rows[kind][2], a if kind != "linear" else v * rate, rtol=1e-2)
    # bounded jerk (60 / T^3) vs the cubic's step of 6 / T^2 in one sample period
    np.testing.assert_allclose(rows["quintic"][3], 60 / T**3, rtol=2e-2)
    np.testing.assert_allclose(rows["cubic"][3], 6 / T**2 * rate, rtol=1e-3)
    # waypoints: 3 segments x 200 samples + 1, 6 s, each waypoint hit exactly
    for profile in ("linear", "trapezoid", "quintic"):
        line = next(ln for ln in out.splitlines() if ln.startswith(profile + " ") and " s " in ln)
        parts = line.split()
        assert parts[1] == "601" and float(parts[2]) == 6.0 and float(parts[4]) < 1e-6
    # workspace points: the tip reaches both points
    np.testing.assert_allclose(
        _array(out, "tip at the points:").reshape(2, 2), [[1.0, 2.0], [2.0, 0.5]], atol=5e-4
    )
    assert _scalar(out, "max distance from the second segment =") < 3e-4


def _check_04(out: str):
    pattern = (
        rf"^(position|computed_torque): max joint error ({FLOAT}) rad, max tip error ({FLOAT}) m, "
        rf"peak torque ({FLOAT}) ({FLOAT}) N m"
    )
    r = {m[0]: [float(x) for x in m[1:]] for m in re.findall(pattern, out, re.M)}
    assert r["computed_torque"][0] < 0.2 * r["position"][0] and r["position"][0] < 0.15
    # the first waypoint, 1 m and 1 kg rods: computed torque's tick 0 holds gravity there
    q, g = np.array([-1.2, 0.5]), 9.81
    g2 = g * 0.5 * np.cos(q.sum())
    g1 = g * 1.5 * np.cos(q[0]) + g2
    assert r["computed_torque"][2] >= g1 - 1e-2 and r["computed_torque"][3] >= g2 - 1e-2


def _check_05(out: str):
    targets = _array(out, "targets (x, y, heading):").reshape(-1, 3)
    lengths = _array(out, "final link lengths:")
    q = _array(out, "solutions q (rad):").reshape(-1, 3)
    m = re.search(r"loss: start (" + FLOAT + r") end (" + FLOAT + ")", out)
    start, end = float(m.group(1)), float(m.group(2))
    assert end < 0.5 * start
    theta = np.cumsum(q, -1)  # NumPy fk with the fitted lengths
    tip = np.stack([np.sum(lengths * np.cos(theta), -1), np.sum(lengths * np.sin(theta), -1)], -1)
    np.testing.assert_allclose(tip, targets[:, :2], atol=5e-4)
    np.testing.assert_allclose(np.angle(np.exp(1j * (theta[:, -1] - targets[:, 2]))), 0, atol=5e-4)
    motion = np.mean(np.sum((q - [0.3, 0.6, 0.6]) ** 2, -1))  # every target reached
    assert abs(motion - end) < 1e-4 + 1e-3 * end


def _check_06(out: str):
    """Both grippers of Baxter at their targets, by C MuJoCo's fk of the printed q: the
    left one's whole pose, the right one's position and z axis (its spin is free)."""
    from oracles import PANDA, MjFk, rotation_angle

    from jaxkin._model.load import compile_model

    robots = os.path.dirname(os.path.dirname(os.path.dirname(PANDA)))
    model = compile_model(os.path.join(robots, "baxter_description/urdf/baxter.urdf"))
    names = re.search(r"14 joints: (.*)", out).group(1).split(", ")
    targets = _array(out, "targets (2, 4, 4):").reshape(2, 4, 4)
    q = _array(out, "q (rad):")
    assert "success: True" in out and q.shape == (14,)
    assert "left_w2 stayed at q0: True" in out
    for i, ee in enumerate(("left_gripper", "right_gripper")):
        pose = MjFk(model, names, ee)(q)
        assert np.linalg.norm(pose[:3, 3] - targets[i, :3, 3]) < 1e-4, ee
        if i == 0:
            assert rotation_angle(pose[:3, :3], targets[i, :3, :3]) < 1e-4, ee
        else:
            assert np.arccos(min(1.0, pose[:3, 2] @ targets[i, :3, 2])) < 1e-4, ee
    reached = _array(out, "gripper positions reached (m):").reshape(2, 3)
    np.testing.assert_allclose(reached, targets[:, :3, 3], rtol=0, atol=1e-4)


CHECKS = {
    "01_fk_jacobians.py": _check_01,
    "02_plots.py": _check_02,
    "03_trajectories.py": _check_03,
    "04_replay.py": _check_04,
    "05_fit_link_lengths.py": _check_05,
    "06_dual_arm.py": _check_06,
    "README.md": _check_readme,
}


@pytest.mark.parametrize("name", [p.name for p in EXAMPLES] + ["README.md"])
def test_runs(results, name):
    res = results[name]
    assert res.returncode == 0, f"{name} failed:\n{res.stderr[-3000:]}"
    assert "Traceback" not in res.stderr
    assert res.stdout.strip(), f"{name} printed nothing"
    if name in CHECKS:
        CHECKS[name](res.stdout)


def test_examples_exist():
    assert any(p.name.startswith("01_") for p in EXAMPLES)
