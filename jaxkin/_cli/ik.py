"""``jaxkin ik``: batch inverse kinematics over a target file, in chunks, resumable.

The targets are solved `--chunk-size` at a time. Each finished chunk is written at
once to ``OUT.partial/chunk_NNNNNN.npz`` next to ``OUT``, beside a ``manifest.json``
holding a hash of the model (as MuJoCo compiled it, so an ``<include>``d file or a
mesh counts too), the targets and the options. A run that is stopped (Ctrl-C, a
killed job, a lost node) and started again with the same command keeps the chunks
already on disk and solves only the rest (a chunk file that cannot be read back is
solved again); a restart with other inputs or options is refused, naming what
differs. When every chunk is there, ``OUT`` is assembled and the side folder
removed. Every file is written to a temporary name of its own and renamed into
place (`os.replace`), so none is ever seen half-written; while a run writes, it
holds a lock on ``OUT.partial/lock`` (`fcntl.flock`, released when the process
ends, however it ends), and a second run on the same ``OUT`` refuses to start.

Targets are checked on the host before anything is solved: numbers only (a CSV
row that is not a header of names is data, and a malformed one is an error naming
its line), and pose targets must be rigid transforms, as `jk.ik` checks eagerly
(the jitted solve here cannot).

Chunks are laid across all devices (`jk.shard_batch`); a chunk is padded to a
multiple of the device count (and the last chunk to the full chunk size, so the
program compiles once) by repeating its last target, and the padding is dropped.
With ``--restarts K`` chunk i draws its seeds from ``fold_in(key(seed), i)``, so
the seeds, and the answers, do not depend on where a run was resumed.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import secrets
import shutil
import sys
import time

import numpy as np

from .._errors import JaxkinError
from ..io import NPZ_ERRORS, open_npz, read_csv
from .main import writing

try:
    import fcntl
except ImportError:  # not POSIX (Windows): runs on one output are not locked
    fcntl = None

FIELDS = ("q", "success", "pos_error", "rot_error", "iterations", "status")
_KINDS = {
    "q": "f", "success": "b", "pos_error": "f", "rot_error": "f", "iterations": "iu",
    "status": "i",
}  # fmt: skip
_FORMAT = 2  # of the manifest and the chunk files (2: the model hash is of the compiled model)


# -- input files -------------------------------------------------------------------------


def load_targets(path: str) -> np.ndarray:
    """Targets from .npy, .npz (the array "targets", or the only array) or .csv.

    CSV: one target per line, comma-separated; 3 columns (positions) or 16 (a 4x4
    pose, row by row); a first line without any number in it is a header, and blank
    and ``#`` lines are skipped. Returns (N, 3) positions or (N, 4, 4) poses as float64.
    """
    if not os.path.isfile(path):
        raise JaxkinError(f"--targets: no such file {path!r}")
    ext = os.path.splitext(path)[1].lower()
    if ext == ".csv":
        arr = read_csv(path, f"--targets {path!r}", "targets")
    elif ext in (".npy", ".npz"):
        arr = _read_array(path, ext)
    else:
        raise JaxkinError(f"--targets: expected a .npy, .npz or .csv file, got {path!r}")
    if arr.dtype.kind not in "iuf":
        raise JaxkinError(f"--targets: expected numbers, got an array of dtype {arr.dtype}")
    arr = np.asarray(arr, dtype=np.float64)
    if ext == ".csv" and arr.ndim == 2 and arr.shape[1] == 16:
        arr = arr.reshape(-1, 4, 4)
    if not ((arr.ndim == 2 and arr.shape[1] == 3) or (arr.ndim == 3 and arr.shape[1:] == (4, 4))):
        raise JaxkinError(
            "--targets: expected positions (N, 3) or poses (N, 4, 4) (16 columns in a CSV), "
            f"got shape {arr.shape}"
        )
    if len(arr) == 0:
        raise JaxkinError(f"--targets: {path!r} holds no targets")
    return arr


def _read_array(path: str, ext: str) -> np.ndarray:
    """The targets array of a .npy file, or of an .npz archive ("targets" or its only array)."""
    try:
        if ext == ".npy":
            with open(path, "rb") as fh:
                return np.lib.format.read_array(fh, allow_pickle=False)
        with open_npz(path) as data:
            names = list(data.files)
            name = "targets" if "targets" in names else (names[0] if len(names) == 1 else None)
            if name is None:
                raise JaxkinError(
                    f"--targets: {path!r} holds the arrays {names}; name the targets "
                    "array 'targets' (or store only one array)"
                )
            return data[name]
    except JaxkinError:
        raise
    except NPZ_ERRORS as exc:
        raise JaxkinError(f"--targets: cannot read {path!r} ({exc})") from None


def _check_targets(chain, targets, kind: str, rows: int, dtype) -> None:
    """`chain.check_target` on the host (rigid poses), `rows` targets at a time in the
    dtype of the solve: `jk.ik` checks concrete targets eagerly, not under our jit."""
    for lo in range(0, len(targets), rows):
        block = targets[lo : lo + rows].astype(dtype)
        chain.check_target(block, kind, f"--targets (rows {lo} to {lo + len(block) - 1})")


def _model_sha256(path: str) -> str:
    """SHA-256 of the model as MuJoCo compiled it (its binary MJB), so that every file
    the compiler read (an ``<include>``, a mesh) counts, not only the top-level one."""
    import mujoco

    from .._model.load import compile_model

    model = compile_model(os.path.abspath(path))
    buf = np.empty(mujoco.mj_sizeModel(model), np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    return hashlib.sha256(buf).hexdigest()


# -- files on disk -----------------------------------------------------------------------


def _write_atomic(path: str, write) -> None:
    """`write(fh)` to a temporary file beside `path`, then rename it to `path` (atomic on
    POSIX). The temporary name is new to this call (two writers never share one), and
    an OSError names `path` (one from a full disk names no file)."""
    tmp = f"{path}.{os.getpid()}-{secrets.token_hex(4)}.tmp"
    try:
        with writing(path):
            with open(tmp, "xb") as fh:
                write(fh)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _write_npz(path: str, arrays: dict) -> None:
    _write_atomic(path, lambda fh: np.savez(fh, **arrays))


def _write_json(path: str, obj) -> None:
    text = json.dumps(obj, indent=1, sort_keys=True)
    _write_atomic(path, lambda fh: fh.write(text.encode("utf-8")))


def _read_chunk(path: str, rows: int, dof: int):
    """The arrays of a finished chunk, or None if it is missing, unreadable or not one
    (other names, shapes or kinds of dtype)."""
    try:
        with open_npz(path) as data:
            arrays = {name: data[name] for name in FIELDS}
    except (KeyError, *NPZ_ERRORS):
        return None
    if arrays["q"].shape != (rows, dof) or any(arrays[f].shape != (rows,) for f in FIELDS[1:]):
        return None
    if any(arrays[f].dtype.kind not in kinds for f, kinds in _KINDS.items()):
        return None
    return arrays


@contextlib.contextmanager
def _exclusive(folder: str, is_writer: bool):
    """Hold the lock ``folder/lock`` (creating the folder) while the run writes there; a
    second run on the same output is refused. Processes other than the writer do not lock."""
    if not (is_writer and fcntl):
        yield
        return
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, "lock")
    with open(path, "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise JaxkinError(
                f"--out: another jaxkin ik is writing {folder[: -len('.partial')]!r} (it holds "
                f"{path!r}); wait for it to finish, or give another --out"
            ) from None
        yield


# -- progress ----------------------------------------------------------------------------


class Progress:
    """A progress bar on stderr, shown once a job has run for `delay` seconds.

    On a terminal it redraws one line; otherwise (a log file) it prints a line at
    most every 10% of the work.
    """

    def __init__(self, total: int, label: str, *, done: int = 0, delay: float = 2.0):
        self.total, self.label, self.done, self.start_done = total, label, done, done
        self.t0 = time.perf_counter()
        self.delay = delay
        self.tty = sys.stderr.isatty()
        self.shown = False
        self.last_tenth = -1

    def update(self, done: int) -> None:
        self.done = done
        elapsed = time.perf_counter() - self.t0
        if elapsed < self.delay and done < self.total:
            return
        if not self.tty:
            tenth = 10 * done // self.total
            if tenth == self.last_tenth:
                return
            self.last_tenth = tenth
        rate = (done - self.start_done) / elapsed if elapsed > 0 else 0.0
        eta = (self.total - done) / rate if rate > 0 else float("nan")
        width = 30
        fill = width * done // self.total
        bar = "#" * fill + "." * (width - fill)
        line = (
            f"{self.label} [{bar}] {done}/{self.total} ({100 * done / self.total:.0f}%) "
            f"{elapsed:.0f} s, {eta:.0f} s left"
        )
        print(("\r" + line) if self.tty else line, end="" if self.tty else "\n", file=sys.stderr)
        sys.stderr.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown and self.tty:
            print(file=sys.stderr)


# -- the command -------------------------------------------------------------------------


def _init_distributed(args) -> None:
    import jax

    if not (args.distributed or args.coordinator):
        return
    kwargs = {}
    if args.coordinator:
        if args.num_processes is None or args.process_id is None:
            raise JaxkinError("--coordinator: also give --num-processes and --process-id")
        kwargs = dict(
            coordinator_address=args.coordinator,
            num_processes=args.num_processes,
            process_id=args.process_id,
        )
    try:
        jax.distributed.initialize(**kwargs)
    except (RuntimeError, ValueError) as exc:
        msg = " ".join(str(exc).split())[:300]
        raise JaxkinError(f"--distributed: jax.distributed.initialize failed ({msg})") from None


def _check_options(args) -> None:
    if args.chunk_size < 1:
        raise JaxkinError(f"--chunk-size: expected a positive integer, got {args.chunk_size}")
    if args.restarts < 0:
        raise JaxkinError(f"--restarts: expected an integer >= 0, got {args.restarts}")
    if args.tol is not None and not args.tol > 0:
        raise JaxkinError(f"--tol: expected a positive number, got {args.tol}")
    if args.max_iters is not None and args.max_iters < 1:
        raise JaxkinError(f"--max-iters: expected a positive integer, got {args.max_iters}")


def _check_paths(args) -> str:
    """The side folder ``OUT.partial``, once --out and --model are usable."""
    out = args.out
    out_dir = os.path.dirname(os.path.abspath(out))
    if os.path.isdir(out):
        raise JaxkinError(f"--out: {out!r} is a folder; expected a file name (.npz)")
    if not os.path.isdir(out_dir):
        raise JaxkinError(f"--out: the folder {out_dir!r} does not exist")
    folder = out + ".partial"
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise JaxkinError(f"--out: {folder!r} is in the way (a file, not a folder)")
    if not os.path.isfile(args.model):
        raise JaxkinError(f"--model: no such file {args.model!r}")
    return folder


def _manifest(args, chain, kind: str, targets, chunk: int) -> dict:
    """Everything that decides the answers, as stored in (and checked against) the manifest;
    `chunk` is the rows of a chunk file, which the device count can change."""
    import jax

    return {
        "format": _FORMAT,
        "model_sha256": _model_sha256(args.model),
        "ee": args.ee,
        "dof": chain.dof,
        "kind": kind,
        "method": args.method,
        "restarts": args.restarts,
        "seed": args.seed,
        "tol": args.tol,
        "max_iters": args.max_iters,
        "chunk_size": args.chunk_size,
        "x64": bool(jax.config.jax_enable_x64),
        "targets_sha256": hashlib.sha256(np.ascontiguousarray(targets).data).hexdigest(),
        "targets_shape": list(targets.shape),
        "rows_per_chunk": chunk,
    }


def _prepare_partial(folder: str, manifest: dict, is_writer: bool) -> None:
    path = os.path.join(folder, "manifest.json")
    if os.path.exists(path):
        try:
            with open(path, encoding="utf-8") as fh:
                old = json.load(fh)
        except (OSError, ValueError):
            old = None
        if old != manifest:
            differs = (
                sorted(k for k in set(manifest) | set(old) if manifest.get(k) != old.get(k))
                if isinstance(old, dict)
                else ["the manifest is unreadable"]
            )
            raise JaxkinError(
                f"--out: {folder!r} holds an unfinished run with other inputs or options "
                f"({', '.join(differs)} differ); rerun with the same ones to resume, or "
                "delete that folder to start over"
            )
    elif is_writer:
        os.makedirs(folder, exist_ok=True)
        _write_json(path, manifest)


def run(args) -> int:
    """The ``jaxkin ik`` command; returns the exit status."""
    _init_distributed(args)
    _check_options(args)
    folder = _check_paths(args)
    targets = load_targets(args.targets)

    import jax

    import jaxkin as jk

    chain = jk.load(args.model, ee=args.ee)
    kind = "position" if targets.ndim == 2 else "pose"
    devices = jax.device_count()
    chunk = -(-args.chunk_size // devices) * devices  # every device gets equal rows
    dtype = np.float64 if jax.config.jax_enable_x64 else np.float32
    _check_targets(chain, targets, kind, chunk, dtype)
    manifest = _manifest(args, chain, kind, targets, chunk)
    is_writer = jax.process_index() == 0
    with _exclusive(folder, is_writer):
        _prepare_partial(folder, manifest, is_writer)
        if jax.process_count() > 1:
            from jax.experimental import multihost_utils

            multihost_utils.sync_global_devices("jaxkin ik: partial folder ready")
        return _solve_all(args, chain, (targets, dtype, kind), chunk, folder, is_writer)


def _solve_all(args, chain, work, chunk, folder, is_writer) -> int:
    """Solve the chunks that are not on disk yet, then (process 0) assemble OUT and report.
    `work`: the targets (N, ...) float64, the dtype of the solve and the target kind."""
    import jax

    import jaxkin as jk

    from .._shard import pad_rows, shard_batch

    targets, dtype, kind = work
    size, devices = len(targets), jax.device_count()
    n_chunks = -(-size // chunk)
    chunk_path = lambda i: os.path.join(folder, f"chunk_{i:06d}.npz")  # noqa: E731
    rows = lambda i: min(chunk, size - i * chunk)  # noqa: E731
    # decided once, before any chunk is written, so that all processes agree
    done = {i for i in range(n_chunks) if _read_chunk(chunk_path(i), rows(i), chain.dof)}
    resumed = len(done)

    opts = dict(method=args.method, restarts=args.restarts, tol=args.tol)
    solve = jax.jit(lambda t, k: jk.ik(chain, t, key=k, max_iters=args.max_iters, **opts))
    key = jax.random.key(args.seed)
    progress = Progress(n_chunks, "jaxkin ik", done=resumed)
    t0 = time.perf_counter()
    written = solved = 0
    for i in sorted(set(range(n_chunks)) - done):
        block, _ = pad_rows(targets[i * chunk : (i + 1) * chunk].astype(dtype), chunk)
        res = solve(shard_batch(block) if devices > 1 else block, jax.random.fold_in(key, i))
        arrays = {name: _to_host(getattr(res, name))[: rows(i)] for name in FIELDS}
        if is_writer:
            _write_npz(chunk_path(i), arrays)
        written += 1
        solved += rows(i)
        progress.update(resumed + written)
    progress.close()
    elapsed = time.perf_counter() - t0
    if not is_writer:  # process 0 assembles the file and reports
        return 0

    parts = [_read_chunk(chunk_path(i), rows(i), chain.dof) for i in range(n_chunks)]
    if any(p is None for p in parts):
        raise JaxkinError(f"--out: a chunk in {folder!r} went missing while assembling")
    result = {name: np.concatenate([p[name] for p in parts]) for name in FIELDS}
    _write_npz(args.out, result)
    shutil.rmtree(folder, ignore_errors=True)
    _summary(
        result,
        kind,
        (size, n_chunks, chunk, devices),
        (resumed, written, solved),
        elapsed,
        args.out,
    )
    return 0


def _to_host(x) -> np.ndarray:
    if getattr(x, "is_fully_addressable", True):
        return np.asarray(x)
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.process_allgather(x, tiled=True))


def _summary(result, kind, layout, counts, elapsed, out):
    import jax

    from .. import IKStatus

    size, n_chunks, chunk, devices = layout
    resumed, written, solved = counts
    ok = int(result["success"].sum())
    pos, rot, its = result["pos_error"], result["rot_error"], result["iterations"]
    lines = [
        f"jaxkin ik: {size} {kind} targets in {n_chunks} chunk(s) of {chunk} on {devices} "
        f"{jax.default_backend()} device(s)",
        f"  success          {ok} / {size} ({100.0 * ok / size:.1f}%)",
        f"  position error   median {np.median(pos):.3g} m, max {np.max(pos):.3g} m",
    ]
    if kind == "pose":
        lines.append(
            f"  rotation error   median {np.median(rot):.3g} rad, max {np.max(rot):.3g} rad"
        )
    lines.append(f"  iterations       median {np.median(its):.0f}, max {np.max(its)}")
    codes = np.bincount(result["status"].astype(np.int64), minlength=len(IKStatus))
    lines.append(
        "  status           " + ", ".join(f"{c.name} {codes[c]}" for c in IKStatus if codes[c])
    )
    rate = f", {solved / elapsed:.3g} targets/s including compilation" if written else ""
    lines.append(f"  time             {elapsed:.2f} s for {written} chunk(s){rate}")
    if resumed:
        lines.append(f"  resumed          {resumed} chunk(s) already solved in {out}.partial")
    lines.append(f"  wrote            {out}")
    print("\n".join(lines), flush=True)


def add_parser(sub) -> None:
    """The ``ik`` subcommand and its options."""
    p = sub.add_parser(
        "ik",
        help="batch inverse kinematics over a target file (chunked, resumable)",
        description=(
            "Solve inverse kinematics for every target in a file and write an .npz with "
            "q (N, n), success (N,), pos_error (N,) in m, rot_error (N,) in rad, "
            "iterations (N,) and status (N,) (jk.IKStatus codes). The model is an MJCF or "
            "URDF file; targets are positions "
            "(N, 3) or poses (N, 4, 4) in the model's base frame, as .npy, .npz (array "
            "'targets') or .csv (3 or 16 columns). Chunks are written to OUT.partial/ as "
            "they finish; rerunning the same command after an interruption resumes there."
        ),
    )
    p.add_argument("--model", required=True, metavar="FILE", help="MJCF (.xml) or URDF file")
    p.add_argument("--ee", required=True, metavar="NAME", help="end-effector body or site")
    p.add_argument("--targets", required=True, metavar="FILE", help=".npy, .npz or .csv")
    p.add_argument("--out", required=True, metavar="FILE", help="the .npz to write")
    p.add_argument(
        "--chunk-size",
        type=int,
        default=16384,
        metavar="N",
        help="targets per chunk (rounded up to a multiple of the device count; default 16384)",
    )
    p.add_argument("--method", choices=("lm", "gd"), default="lm")
    p.add_argument("--restarts", type=int, default=0, metavar="K", help="random seeds per target")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the random seeds")
    p.add_argument("--tol", type=float, metavar="TOL", help="success threshold (m and rad)")
    p.add_argument("--max-iters", type=int, metavar="N", help="iterations per seed")
    p.add_argument("--x64", action="store_true", help="solve in float64 (default float32)")
    p.add_argument(
        "--distributed",
        action="store_true",
        help="call jax.distributed.initialize() (cluster auto-detection: SLURM, MPI, ...)",
    )
    p.add_argument("--coordinator", metavar="HOST:PORT", help="jax.distributed coordinator")
    p.add_argument("--num-processes", type=int, metavar="N", help="with --coordinator")
    p.add_argument("--process-id", type=int, metavar="I", help="with --coordinator")
    p.set_defaults(func=_cmd_ik)


def _cmd_ik(args) -> int:
    if args.x64:
        import jax

        jax.config.update("jax_enable_x64", True)
    return run(args)
