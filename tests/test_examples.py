"""Every examples/*.py and the README's Python snippets run, and print the right numbers.

Each script runs in its own subprocess (float32, as a user runs it; the test session's
x64 setting does not reach it), all of them at once so that the cores are shared. A
script must exit with status 0; scripts with a checker below also have numbers in their
output compared with an independent reference (closed forms, C MuJoCo). A new example
should add a checker to `CHECKS`.
"""

import os
import re
import subprocess
import sys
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


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """{name: CompletedProcess-like (returncode, stdout, stderr)} for every script."""
    tmp = tmp_path_factory.mktemp("examples")
    readme = tmp / "readme_snippets.py"
    readme.write_text(_readme_snippets(), encoding="utf-8")
    # examples must not depend on the working directory; the README's snippets are
    # written to be run from the repository root
    jobs = [(p.name, p, tmp) for p in EXAMPLES] + [("README.md", readme, REPO)]
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    env["JAXKIN_QUICK"] = "1"  # examples shrink their sizes (each documents how)
    done, running = {}, []
    width = max(1, os.cpu_count() or 1)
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
    return done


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
    assert lines[-1].startswith("q:")  # the JaxkinError names the argument


CHECKS = {"01_fk_jacobians.py": _check_01, "README.md": _check_readme}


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
