"""Packaging: pyproject.toml declares version ranges (installs beside the user's jax),
constraints.txt pins the exact set that `make test` and CI install, inside those ranges
and at their lower ends, and `make` reinstalls when the pins move.

References: the requirement grammar of `packaging` (PEP 440 / PEP 508) and make's own
dry run.
"""

import os
import shutil
import subprocess
import tomllib

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# the packages whose releases a user's GPU setup or Python version decides
CORE = ("jax", "mujoco", "mujoco-mjx")


@pytest.fixture(scope="module")
def project():
    with open(os.path.join(REPO, "pyproject.toml"), "rb") as fh:
        return tomllib.load(fh)["project"]


@pytest.fixture(scope="module")
def pins():
    """constraints.txt as {canonical name: version}."""
    out = {}
    with open(os.path.join(REPO, "constraints.txt"), encoding="utf-8") as fh:
        for line in fh:
            line = line.split("#")[0].strip()
            if line:
                name, _, version = line.partition("==")
                assert version, f"constraints.txt: {line!r} is not an exact pin"
                out[canonicalize_name(name)] = version
    return out


def requirements(project, extra=None):
    listed = project["optional-dependencies"][extra] if extra else project["dependencies"]
    return {canonicalize_name(r.name): r for r in map(Requirement, listed)}


def test_dependencies_are_ranges_not_pins(project):
    deps = requirements(project)
    for req in deps.values():
        assert not any(s.operator in ("==", "===") for s in req.specifier), req
    for name in CORE:
        ops = {s.operator for s in deps[name].specifier}
        assert ops == {">=", "<"}, (name, str(deps[name].specifier))


def test_constraints_pin_every_requirement_inside_its_range(project, pins):
    deps = requirements(project)
    assert set(deps) <= set(pins), set(deps) - set(pins)
    for extra in (None, "test", "cuda"):
        for name, req in requirements(project, extra).items():
            if name in pins:
                assert req.specifier.contains(pins[name], prereleases=True), (req, pins[name])


def test_constraints_are_the_lowest_tested_end_of_the_range(project, pins):
    # CI tests the constraints, so the declared floor is a tested release
    for name in CORE:
        (low,) = [s.version for s in requirements(project)[name].specifier if s.operator == ">="]
        assert pins[name] == low, (name, pins[name], low)


def test_cuda_extra_brings_jax_cuda13_of_the_same_range(project):
    cuda = requirements(project, "cuda")
    assert set(cuda) == {"jax"} and cuda["jax"].extras == {"cuda13"}, cuda
    assert cuda["jax"].specifier == requirements(project)["jax"].specifier


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_make_reinstalls_with_the_constraints_when_they_change(tmp_path):
    # a venv that is installed and up to date: only a newer constraints.txt reinstalls it
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    (venv / "bin" / "python").touch(mode=0o755)
    (venv / ".installed").touch()
    make = ["make", "-n", "-C", REPO, f"VENV={venv}", str(venv / ".installed")]

    def dry_run(*extra):
        return subprocess.run([*make, *extra], capture_output=True, text=True, check=True).stdout

    assert "pip install" not in dry_run()
    install = [line for line in dry_run("-W", "constraints.txt").splitlines() if "pip" in line]
    assert len(install) == 1 and "-c constraints.txt" in install[0], install
