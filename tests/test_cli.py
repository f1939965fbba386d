"""The `jaxkin` command line: `jaxkin demo` output checked against independent formulas.

The demo runs once, in a subprocess (float32, as a user gets it), with its compilation
cache in a temporary folder, started when collection ends (conftest.py) so that it runs
beside the in-process tests. Its summary.md is parsed and every number compared with a
closed form computed here in NumPy.
"""

import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from oracles import np_planar_fk

from jaxkin._cli import main as _cli

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


IMPORTS = (
    "import sys, jaxkin, jaxkin._cli, jaxkin._cli.demo; "
    "print(sorted({m.split('.')[0] for m in sys.modules} & {'mujoco', 'matplotlib'}))"
)


_STARTED: dict = {}


def start_early():
    """({name: Popen}, demo folder, cache folder): this module's subprocesses, started
    together once (by conftest.py when collection ends, so that they run beside the
    in-process tests, below their priority: they take the cycles those leave idle)."""
    if not _STARTED:
        out = Path(tempfile.mkdtemp(prefix="jaxkin-demo-"))
        cache = Path(tempfile.mkdtemp(prefix="jaxkin-cache-"))
        env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
        commands = {
            "demo": ["-m", "jaxkin", "demo", "--quick", "--out", str(out)],
            "bad_option": ["-m", "jaxkin", "demo", "--no-such-option"],
            "imports": ["-c", IMPORTS],
        }
        started = {
            name: subprocess.Popen(
                [sys.executable, *args],
                cwd=REPO,
                env={**env, "JAXKIN_CACHE_DIR": str(cache)},
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            for name, args in commands.items()
        }
        for proc in started.values():  # below the in-process tests: they take the idle cycles
            os.setpriority(os.PRIO_PROCESS, proc.pid, 10)
        _STARTED["run"] = (started, out, cache)
    return _STARTED["run"]


@pytest.fixture(scope="module")
def procs():
    """The subprocesses of this module, finished: ({name: CompletedProcess}, out, cache)."""
    started, out, cache = start_early()
    done = {}
    for name, proc in started.items():
        try:
            stdout, stderr = proc.communicate(timeout=900)
        except subprocess.TimeoutExpired:
            proc.kill()
            stdout, stderr = proc.communicate()
        done[name] = subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
    yield done, out, cache
    for folder in (out, cache):
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="module")
def demo(procs):
    done, out, cache = procs
    return done["demo"], out, cache


def _cells(line):
    cells = re.split(r"(?<!\\)\|", line.strip())[1:-1]
    return [c.strip().replace("\\|", "|") for c in cells]


def _tables(text):
    """{section title: (header cells, [row cells])} for every '## (k) title' and its table."""
    tables, title, rows = {}, None, []
    for line in text.splitlines():
        m = re.match(r"## \(\d+\) (.*)", line)
        if m:
            title, rows = m.group(1), []
        elif title and line.startswith("|") and not line.startswith("|---"):
            rows.append(_cells(line))
            tables[title] = (rows[0], rows[1:])
    return tables


def _table(tables, words):
    found = [t for t in tables if words in t]
    assert len(found) == 1, f"no single section titled like {words!r}: {list(tables)}"
    return tables[found[0]]


def _vec(cell):
    return np.array([float(x) for x in cell.strip("[]").split(",")])


@pytest.fixture(scope="module")
def tables(demo):
    proc, out, _ = demo
    assert proc.returncode == 0, proc.stderr
    with open(out / "summary.md", encoding="utf-8") as fh:
        return _tables(fh.read())


def test_demo_runs_and_writes_summary(demo):
    proc, out, cache = demo
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert (out / "summary.md").is_file()
    m = re.search(r"(\d+) of (\d+) checks passed", proc.stdout)
    assert m and m.group(1) == m.group(2) and int(m.group(2)) >= 5, proc.stdout[-500:]
    # the persistent compilation cache was written where the CLI was told to put it
    assert any(cache.iterdir())


def test_rotation_rows_rrr(tables):
    header, rows = _table(tables, "Rotation rows")
    assert header[:5] == ["frame", "x (m)", "dq1", "dq2", "dq3"]
    omega = np.array([[float(c) for c in row[2:5]] for row in rows])
    np.testing.assert_array_equal(omega, [[1, 0, 0], [1, 1, 0], [1, 1, 1], [1, 1, 1]])
    np.testing.assert_array_equal([float(row[1]) for row in rows], [0, 1, 2, 3])


def test_jacobian_methods_agree(tables):
    _, rows = _table(tables, "Jacobian methods")
    diffs = {row[0]: float(row[1]) for row in rows}
    assert set(diffs) == {"analytic vs autodiff", "analytic vs fd", "autodiff vs fd"}
    # float32: exact methods to rounding, central differences to ~eps^(2/3)
    assert diffs["analytic vs autodiff"] < 1e-5
    assert diffs["analytic vs fd"] < 1e-3
    assert diffs["autodiff vs fd"] < 1e-3


def test_sample_velocities_match_closed_form(tables):
    # the demo's path: q(t) = q0 + t (q1 - q0) over 1 s, RRR with unit links
    q0, q1 = np.array([0.0, 0.3, 0.6]), np.array([1.0, -0.4, 1.2])
    qd = q1 - q0
    _, rows = _table(tables, "Sample velocities")
    assert len(rows) >= 3
    for row in rows:
        t = float(row[0])
        theta = np.cumsum(q0 + t * qd)
        rate = np.cumsum(qd)  # d(theta_k)/dt
        v = np.array([-(rate * np.sin(theta)).sum(), (rate * np.cos(theta)).sum(), rate[-1]])
        np.testing.assert_allclose(_vec(row[1]), v, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(_vec(row[2]), v, rtol=0, atol=1e-3)


def test_10r_torques_match_cross_product(tables):
    q = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.0, -0.1, -0.2, -0.3, -0.4])
    force = np.array([0.0, 5.0])
    theta = np.cumsum(q)
    p = np.concatenate([[[0.0, 0.0]], np.cumsum(5.0 * np.c_[np.cos(theta), np.sin(theta)], 0)])
    r = p[-1] - p[:-1]
    tau_ref = r[:, 0] * force[1] - r[:, 1] * force[0]
    header, rows = _table(tables, "Joint torques")
    assert header[2] == "J^T F (N m)"
    assert [int(row[0]) for row in rows] == list(range(1, 11))
    np.testing.assert_allclose([float(row[1]) for row in rows], q, atol=1e-12)
    # 6 significant digits in the table, float32 underneath
    np.testing.assert_allclose([float(row[2]) for row in rows], tau_ref, rtol=2e-5, atol=1e-4)
    np.testing.assert_allclose([float(row[3]) for row in rows], tau_ref, rtol=2e-5, atol=1e-4)


def test_console_shows_the_summary_numbers(demo, tables):
    proc = demo[0]
    _, rows = _table(tables, "Joint torques")
    for row in rows:
        assert row[2] in proc.stdout


def test_bad_option_is_one_line_exit_2(procs):
    proc = procs[0]["bad_option"]
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "--no-such-option" in lines[0]
    assert "Traceback" not in proc.stderr


@pytest.fixture
def no_cache(monkeypatch):
    # in-process calls must not point this test session's JAX at an on-disk cache
    monkeypatch.setattr(_cli, "_enable_compilation_cache", lambda: None)


@pytest.mark.parametrize(
    "argv, needle",
    [([], "COMMAND"), (["nonsense"], "nonsense"), (["demo", "--out"], "--out")],
)
def test_usage_errors_in_process(no_cache, capsys, argv, needle):
    with pytest.raises(SystemExit) as exc:
        _cli.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]


def test_out_is_a_file(no_cache, capsys, tmp_path):
    path = tmp_path / "taken"
    path.write_text("x")
    assert _cli.main(["demo", "--out", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "taken" in err[0]
    assert _cli.main(["demo", "--out", str(path / "below")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "below" in err[0]


def test_help_lists_subcommands(no_cache, capsys):
    with pytest.raises(SystemExit) as exc:
        _cli.main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert re.search(r"^\s+demo\s", out, re.M)


def test_cli_and_demo_load_neither_mujoco_nor_matplotlib(procs):
    proc = procs[0]["imports"]
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_inverse_kinematics_reaches_the_goal(tables):
    # the course's 2R example: fk of each reported answer, by the closed form, hits the goal
    _, rows = _table(tables, "Inverse kinematics")
    goal = np.array([-np.sqrt(2.0), np.sqrt(2.0)])
    methods = {row[0]: _vec(row[1]) for row in rows}
    assert {"gd", "lm", "closed form, branch 0", "closed form, branch 1"} <= set(methods)
    for name, q in methods.items():
        tip = np.array([np.cos(q[0]) + np.cos(q[0] + q[1]), np.sin(q[0]) + np.sin(q[0] + q[1])])
        limit = 1e-3 if name == "gd" else 1e-4
        assert np.linalg.norm(tip - goal) < limit, name
    for b in ("closed form, branch 0", "closed form, branch 1"):
        np.testing.assert_allclose(methods[b], [3 * np.pi / 4, 0.0], atol=1e-3)


def _tip(q):
    q = np.asarray(q)
    return np_planar_fk(np.ones(q.shape[-1]), q)[..., :2]


def test_workspace_line_is_straight(tables):
    # the course's check: from [pi/4, pi/2, pi/2] to the point [1, 2], unit RRR
    _, rows = _table(tables, "straight line in the workspace")
    start = _tip(np.array([np.pi / 4, np.pi / 2, np.pi / 2]))
    goal = np.array([1.0, 2.0])
    d = (goal - start) / np.linalg.norm(goal - start)
    fractions = []
    for row in rows:
        tip = _tip(_vec(row[1]))  # fk of the reported joints, here in NumPy
        np.testing.assert_allclose(_vec(row[2]), tip, atol=1e-4)
        rel = tip - start
        assert abs(rel[0] * d[1] - rel[1] * d[0]) < 1e-3  # on the line
        fractions.append(rel @ d / np.linalg.norm(goal - start))
    assert np.all(np.diff(fractions) > 0)
    np.testing.assert_allclose([fractions[0], fractions[-1]], [0.0, 1.0], atol=1e-3)


def test_joint_line_steps(tables):
    _, rows = _table(tables, "straight line in joint space")
    q_a = np.array([np.pi / 4, np.pi / 2, np.pi / 2])
    q_b = np.array([0.0, np.pi / 2, 0.0])
    np.testing.assert_allclose([float(r[3]) for r in rows], (q_b - q_a) / 99, atol=1e-6)


def test_profile_peaks_and_torque(tables, demo):
    _, rows = _table(tables, "Time scaling")
    peaks = {row[0]: (float(row[1]), float(row[3])) for row in rows}
    # closed forms: cubic 3t^2 - 2t^3, quintic 10t^3 - 15t^4 + 6t^5 on [0, 1]
    np.testing.assert_allclose(peaks["cubic"], [1.5, 6.0], rtol=1e-3)
    np.testing.assert_allclose(peaks["quintic"], [1.875, 10 / np.sqrt(3)], rtol=1e-3)
    text = (demo[1] / "summary.md").read_text(encoding="utf-8")
    m = re.search(r"peak torque of ([\d.]+) N m with it, against ([\d.]+) N m", text)
    assert m and float(m.group(1)) > 1.5 * float(m.group(2))


def test_teach_and_repeat_and_drawing(tables, demo):
    _, rows = _table(tables, "Teach and repeat")
    assert {row[0] for row in rows} == {"position", "computed_torque"}
    for row in rows:
        # quick: 3 waypoints from rest, 2 s each at 100 Hz, and the final sample
        assert int(row[1]) == 3 * 200 + 1
    ct = next(row for row in rows if row[0] == "computed_torque")
    assert float(ct[3]) < 1e-2
    _, rows = _table(tables, "Drawing through")
    assert len(rows) == 3
    for row in rows:
        assert float(row[2]) < 1e-3 and float(row[3]) < 1e-2
    out = demo[1]
    for name in ("joint_line.png", "workspace_line.png", "workspace_line.gif",
                 "teach_and_repeat.png", "drawing.png", "drawing.gif"):  # fmt: skip
        assert (out / name).stat().st_size > 1000, name
