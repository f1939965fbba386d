"""The `jaxkin` command line: ``jaxkin demo``, ``ik``, ``replay`` and ``bench``.

Each subcommand is a function ``_cmd_<name>(args) -> int``; `main` parses, turns
on JAX's on-disk compilation cache (for the command line only: `import jaxkin`
never touches global JAX settings) and reports bad input in one line, exit status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys

from .._errors import JaxkinError


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr (and exit status 2)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


@contextlib.contextmanager
def writing(path: str):
    """Name `path` in an OSError raised inside that names no file (a full disk, ENOSPC,
    fails a write, not the open), so that the error line says which file failed."""
    try:
        yield
    except OSError as exc:
        if exc.filename is not None:
            raise
        raise OSError(exc.errno, exc.strerror or str(exc), os.fspath(path)) from exc


def _cache_dir() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.environ.get("JAXKIN_CACHE_DIR") or os.path.join(base, "jaxkin", "jax")


def _enable_compilation_cache() -> None:
    """Keep compiled programs on disk so that a second run skips most compile time."""
    import jax

    jax.config.update("jax_compilation_cache_dir", _cache_dir())
    # the demo's programs compile in well under the default 1 s threshold
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.05)


def _cmd_demo(args) -> int:
    from . import demo

    if args.out is not None and os.path.exists(args.out) and not os.path.isdir(args.out):
        raise JaxkinError(f"--out: expected a folder, got the file {args.out!r}")
    sections = demo.run(out=args.out, quick=args.quick)
    return 0 if all(s.ok for s in sections) else 1


def _find_bench() -> str:
    """The repository's bench/ folder: in the current folder or one above it, else next to
    the package (an editable install). The installed package does not ship it."""
    here = os.path.abspath(os.getcwd())
    candidates = [here, *_parents(here), _repo_root()]
    for root in candidates:
        folder = os.path.join(root, "bench")
        if os.path.isfile(os.path.join(folder, "_common.py")):
            return folder
    raise JaxkinError(
        "the benchmarks live in jaxkin's source repository, not in the installed package: "
        f"run 'jaxkin bench' in a checkout of it (no bench/ folder with _common.py in {here}, "
        "above it or next to the package)"
    )


def _repo_root() -> str:
    """The folder that holds the jaxkin package (a checkout's root for an editable install)."""
    return os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _parents(path):
    while (parent := os.path.dirname(path)) != path:
        yield parent
        path = parent


def _bench_args(source: str, quick: bool) -> list[str]:
    if not quick:
        return []
    if '"--quick"' in source:
        return ["--quick"]
    if "arg_parser(" in source:  # bench/_common.arg_parser: --sizes and --runs
        return ["--sizes", "1000", "--runs", "3"]
    return []


def _cmd_bench(args) -> int:
    folder = _find_bench()
    scripts = {
        name[len("bench_") : -len(".py")]: os.path.join(folder, name)
        for name in sorted(os.listdir(folder))
        if name.startswith("bench_") and name.endswith(".py")
    }
    names = args.names or list(scripts)
    unknown = [n for n in names if n.removeprefix("bench_").removesuffix(".py") not in scripts]
    if unknown:
        raise JaxkinError(
            f"NAMES: no benchmark {', '.join(map(repr, unknown))} in {folder}; "
            f"choose among {', '.join(scripts)}"
        )
    env = {**os.environ, **({"JAXKIN_QUICK": "1"} if args.quick else {})}
    failed = []
    for name in names:
        name = name.removeprefix("bench_").removesuffix(".py")
        path = scripts[name]
        with open(path, encoding="utf-8") as fh:
            extra = _bench_args(fh.read(), args.quick)
        print(f"## bench/{os.path.basename(path)} {' '.join(extra)}".rstrip(), flush=True)
        # the script prints its own tables; its output goes straight to ours
        status = subprocess.call([sys.executable, path, *extra], cwd=folder, env=env)
        if status:
            failed.append(name)
            print(f"jaxkin bench: {name} exited with status {status}", file=sys.stderr)
    return 1 if failed else 0


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="jaxkin",
        description="jaxkin: differentiable robot kinematics in JAX.",
        epilog="Run 'jaxkin COMMAND --help' for the options of a command.",
    )
    from .. import __version__

    parser.add_argument("--version", action="version", version=f"jaxkin {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    demo = sub.add_parser(
        "demo",
        help="run the course pipeline: Jacobians, torques, IK, trajectories, simulated arm",
        description=(
            "Run the course pipeline and print each check next to its independent reference: "
            "Jacobian rotation rows, the three Jacobian methods, J(q) qdot against a "
            "numerical derivative, joint torques J^T F against lever arms, inverse "
            "kinematics (numeric and closed form), joint and workspace lines, time scaling, "
            "teach and repeat and drawing on the simulated 2-DOF arm (MuJoCo MJX, CPU). "
            "Exit status 0 when every check passes, 1 otherwise."
        ),
    )
    demo.add_argument(
        "--out",
        metavar="DIR",
        help="also write DIR/summary.md and the pictures (PNGs, GIFs) into DIR",
    )
    demo.add_argument("--quick", action="store_true", help="skip or shorten the slow parts")
    demo.set_defaults(func=_cmd_demo)
    from . import ik, replay

    ik.add_parser(sub)
    replay.add_parser(sub)
    bench = sub.add_parser(
        "bench",
        help="run the benchmark scripts in the repository's bench/ folder",
        description=(
            "Run bench/bench_NAME.py for each NAME (default: all of them) from a checkout "
            "of the jaxkin repository, and print their tables. Exit status 1 if one fails."
        ),
    )
    bench.add_argument("names", nargs="*", metavar="NAMES", help="e.g. fk ik scale")
    bench.add_argument(
        "--quick", action="store_true", help="small sizes and few runs (JAXKIN_QUICK=1)"
    )
    bench.set_defaults(func=_cmd_bench)
    return parser


def main(argv=None) -> int:
    """Run the command line with `argv` (default ``sys.argv[1:]``); returns the exit status."""
    args = _parser().parse_args(argv)
    try:
        _enable_compilation_cache()
        return args.func(args)
    except BrokenPipeError:
        # the reader went away (`jaxkin demo | head`): stop quietly, as Unix tools do
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except (JaxkinError, OSError) as exc:
        if isinstance(exc, OSError) and exc.strerror and exc.filename:
            msg = f"{exc.strerror}: {exc.filename}"
        else:
            msg = " ".join(str(exc).split())
        print(f"jaxkin {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("jaxkin: interrupted", file=sys.stderr)
        return 130
