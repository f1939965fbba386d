"""The package's layers: every import inside jaxkin points down `LAYERS`, never up.

Imports inside functions (lazy imports) count as well: a lazy import upwards is still a
dependency that runs back up.
"""

import ast
import os

import pytest

PACKAGE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "jaxkin")

#: the top-level parts of the package, lowest first: each may import only those before it
LAYERS = (
    "_errors",
    "_validate",
    "_device",
    "_math",
    "_model",
    "_fk_fused",
    "_kinematics",
    "_shard",
    "analytic",
    "_ik",
    "io",
    "traj",
    "_hw",
    "sim",
    "plot",
    "__init__",  # the public surface (the command line uses it as a user does)
    "_cli",
    "__main__",
)


def _modules():
    """(dotted module name, path) of every module of the package (not its data/ scripts)."""
    for root, dirs, files in os.walk(PACKAGE):
        dirs[:] = [d for d in dirs if d not in ("data", "__pycache__")]
        for name in files:
            if name.endswith(".py"):
                path = os.path.join(root, name)
                rel = os.path.relpath(path, os.path.dirname(PACKAGE))[:-3].split(os.sep)
                yield ".".join(rel), path


def _imports(module: str, path: str):
    """The jaxkin modules (dotted names) that a module imports, anywhere in its body."""
    package = module if path.endswith("__init__.py") else module.rsplit(".", 1)[0]
    with open(path, encoding="utf-8") as fh:
        tree = ast.parse(fh.read(), path)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names if a.name.split(".")[0] == "jaxkin")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = parts[: len(parts) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "jaxkin":
                continue
            if target == "jaxkin":  # from jaxkin import x: a part, or a name of the root
                yield from (f"jaxkin.{a.name}" if a.name in LAYERS else target for a in node.names)
            else:
                yield target


def _part(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


MODULES = sorted(_modules())


def test_every_part_is_listed():
    parts = {_part(m) for m, _ in MODULES}
    assert parts <= set(LAYERS), sorted(parts - set(LAYERS))


@pytest.mark.parametrize("module, path", MODULES, ids=[m for m, _ in MODULES])
def test_imports_point_down(module, path):
    here = LAYERS.index(_part(module))
    upward = sorted(
        target
        for target in _imports(module, path)
        if _part(target) != _part(module) and LAYERS.index(_part(target)) >= here
    )
    assert not upward, f"{module} imports {upward}, which are not below {_part(module)}"


def test_the_check_sees_an_upward_import(tmp_path):
    """The parser resolves relative imports: a model importing the IK layer is caught."""
    path = tmp_path / "bad.py"
    path.write_text("from .._ik.api import ik\n\ndef f():\n    from ..sim import replay\n")
    found = set(_imports("jaxkin._model.bad", str(path)))
    assert found == {"jaxkin._ik.api", "jaxkin.sim"}
