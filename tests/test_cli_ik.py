"""`jaxkin ik` and `jaxkin bench`: the runs in subprocesses, as a user starts them; the
argument errors in this process (through `_cli.main`).

Targets are C MuJoCo positions (`mj_kinematics`) of random in-limit configurations of
tests/models/arm5.xml; the answers are checked with C MuJoCo again. A run killed
from outside by SIGKILL once its first chunk file is on disk (26 chunks in all) and
started again must write the same file, byte for byte, as an uninterrupted run. The
one- and two-device runs start together, then the killed run (compiled from the cache):
in a thread started when collection ends (conftest.py's `start_early`), beside the
in-process tests; the resume follows in the fixture.
"""

import errno
import fcntl
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

from jaxkin import JaxkinError
from jaxkin._cli import ik as _cli_ik
from jaxkin._cli import main as _cli

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODEL = os.path.join(REPO, "tests", "models", "arm5.xml")
N = 101  # not a multiple of the chunk (4) nor of two devices
CHUNK = ["--chunk-size", "4"]
N_CHUNKS = 26


def mujoco_poses(q):
    model = mujoco.MjModel.from_xml_path(MODEL)
    data = mujoco.MjData(model)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tool")
    out = np.zeros((len(q), 4, 4))
    for i, qi in enumerate(q):
        data.qpos[:] = qi  # arm5's joints are its only degrees of freedom, in order
        mujoco.mj_kinematics(model, data)
        out[i, :3, :3] = data.site_xmat[site].reshape(3, 3)
        out[i, :3, 3] = data.site_xpos[site]
        out[i, 3, 3] = 1.0
    return out


def start(args, tmp, env_extra=None):
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_ENABLE_X64", "XLA_FLAGS")}
    env.update({"JAXKIN_CACHE_DIR": str(tmp / "cache"), **(env_extra or {})})
    return subprocess.Popen(
        [sys.executable, "-m", "jaxkin", *args],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def finish(proc):
    try:
        out, err = proc.communicate(timeout=300)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


_STARTED: dict = {}


def _first_runs(tmp, ik, done):
    """The subprocess runs that need nothing from this process, in order: the one- and
    two-device runs together, then the killed run (compiled from the first's cache)."""
    two = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    first = {
        "full": start([*ik, "--out", str(tmp / "full.npz")], tmp),
        "two_devices": start([*ik, "--out", str(tmp / "two.npz")], tmp, two),
    }
    for proc in first.values():  # below the in-process tests: they take the idle cycles
        os.setpriority(os.PRIO_PROCESS, proc.pid, 10)
    done.update({name: finish(proc) for name, proc in first.items()})
    partial = tmp / "resumed.npz.partial"
    out = ["--out", str(tmp / "resumed.npz")]
    done["killed"] = kill_after_first_chunk(start([*ik, *out], tmp), partial)
    done["partial_files"] = sorted(os.listdir(partial)) if partial.is_dir() else []


def start_early():
    """(thread, {name: result}, folder, targets, ik arguments): the runs of `_first_runs`,
    started once in a thread (by conftest.py when collection ends, so that they run
    beside the in-process tests instead of this module's fixture waiting for them)."""
    if not _STARTED:
        tmp = Path(tempfile.mkdtemp(prefix="jaxkin-cli-ik-"))
        rng = np.random.default_rng(3)
        model = mujoco.MjModel.from_xml_path(MODEL)
        lo = np.where(model.jnt_limited, model.jnt_range[:, 0], -np.pi)
        hi = np.where(model.jnt_limited, model.jnt_range[:, 1], np.pi)
        targets = mujoco_poses(rng.uniform(lo, hi, (N, model.njnt)))[:, :3, 3]
        np.savetxt(tmp / "pos.csv", targets, delimiter=",", header="x,y,z", comments="")
        ik = ["ik", "--model", MODEL, "--ee", "tool", "--targets", str(tmp / "pos.csv"), *CHUNK]
        ik += ["--restarts", "1"]
        done: dict = {}
        thread = threading.Thread(target=_first_runs, args=(tmp, ik, done), daemon=True)
        thread.start()
        _STARTED["run"] = (thread, done, tmp, targets, ik)
    return _STARTED["run"]


@pytest.fixture(scope="module")
def runs():
    thread, done, tmp, targets, ik = start_early()
    thread.join()
    assert {"full", "two_devices", "killed", "partial_files"} <= set(done), "the runs failed"
    # then, in this process and in order: other options on the killed run's partial
    # folder (refused before compiling), and the resume
    out = ["--out", str(tmp / "resumed.npz")]
    done["other_options"] = run_main([*ik[:-1], "2", *out])
    done["resume"] = finish(start([*ik, *out], tmp))
    done["partial_after"] = (tmp / "resumed.npz.partial").exists()
    yield done, tmp, targets
    shutil.rmtree(tmp, ignore_errors=True)


def kill_after_first_chunk(proc, partial):
    """SIGKILL `proc` from outside as soon as its first chunk file is on disk, as a job
    is killed. The run writes its 26 chunks a few ms apart (2.5 to 7 ms measured on
    the CPU), and runs at the lowest priority, so the kill lands well before the last."""
    os.setpriority(os.PRIO_PROCESS, proc.pid, 19)
    first, deadline = partial / "chunk_000000.npz", time.monotonic() + 300
    while proc.poll() is None and not first.exists() and time.monotonic() < deadline:
        time.sleep(0.001)
    proc.kill()
    return finish(proc)


def run_main(argv):
    """`jaxkin ARGV` in this process: (exit status, stderr lines)."""
    import contextlib
    import io

    err = io.StringIO()
    keep = _cli._enable_compilation_cache
    _cli._enable_compilation_cache = lambda: None  # leave this process's JAX settings be
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                status = _cli.main(argv)
            except SystemExit as exc:  # argparse usage errors
                status = exc.code
    finally:
        _cli._enable_compilation_cache = keep
    return status, err.getvalue().strip().splitlines()


def test_uninterrupted_run_solves_targets(runs):
    done, tmp, targets = runs
    r = done["full"]
    assert r.returncode == 0, r.stderr
    with np.load(tmp / "full.npz") as res:
        q, ok = res["q"], res["success"]
        assert q.shape == (N, 5) and ok.shape == (N,)
        pos_err = np.linalg.norm(mujoco_poses(q)[:, :3, 3] - targets, axis=-1)
        # the reported errors are the errors C MuJoCo sees (float32 solve)
        np.testing.assert_allclose(res["pos_error"], pos_err, atol=2e-5)
        assert np.all(pos_err[ok] < 1e-3) and np.all(res["rot_error"] == 0)
        assert ok.mean() > 0.7  # reachable targets, 2 seeds each
        np.testing.assert_array_equal(res["status"] == 0, ok)  # jk.IKStatus.CONVERGED
    assert f"{int(ok.sum())} / {N}" in r.stdout
    assert f"CONVERGED {int(ok.sum())}" in r.stdout


def test_killed_run_resumes_to_the_same_file(runs):
    done, tmp, _ = runs
    assert done["killed"].returncode == -9, done["killed"].stderr
    # the kill came after the first chunk and before the last: the chunks on disk are
    # the first k, beside the manifest and the lock (and maybe one half-written
    # temporary file, which the resume leaves alone)
    files = [f for f in done["partial_files"] if not f.endswith(".tmp")]
    chunks = [f for f in files if f.startswith("chunk_")]
    assert 1 <= len(chunks) < N_CHUNKS, files
    assert chunks == [f"chunk_{i:06d}.npz" for i in range(len(chunks))]
    assert files == [*chunks, "lock", "manifest.json"]
    assert done["resume"].returncode == 0, done["resume"].stderr
    assert f"resumed          {len(chunks)} chunk(s)" in done["resume"].stdout
    assert (tmp / "full.npz").read_bytes() == (tmp / "resumed.npz").read_bytes()
    assert not done["partial_after"]


def test_resume_with_other_options_refuses(runs):
    status, lines = runs[0]["other_options"]
    assert status == 2
    assert len(lines) == 1 and "restarts" in lines[0] and "partial" in lines[0], lines


def test_two_devices_pad_and_match(runs):
    done, tmp, _ = runs
    r = done["two_devices"]
    assert r.returncode == 0, r.stderr
    assert "on 2 cpu device(s)" in r.stdout and f"{N_CHUNKS} chunk(s) of 4" in r.stdout
    with np.load(tmp / "two.npz") as two, np.load(tmp / "full.npz") as one:
        assert two["q"].shape == (N, 5)
        # same seeds per chunk; per-target answers do not depend on the layout (q itself
        # may drift along the null space of this redundant arm within the tolerance)
        np.testing.assert_array_equal(two["success"], one["success"])
        np.testing.assert_allclose(two["pos_error"], one["pos_error"], atol=1e-4)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("targets")
    poses = np.tile(np.eye(4), (3, 1, 1))
    poses[:, :3, 3] = np.arange(9.0).reshape(3, 3)
    np.savez(tmp / "named.npz", targets=poses, other=np.zeros(2))
    np.savez(tmp / "single.npz", poses)
    np.savez(tmp / "two.npz", a=poses, b=poses)
    np.savetxt(tmp / "poses.csv", poses.reshape(3, 16), delimiter=",")
    np.save(tmp / "bad_shape.npy", np.zeros((4, 5)))
    np.save(tmp / "empty.npy", np.zeros((0, 3)))
    (tmp / "notes.txt").write_text("not targets\n")
    return tmp, poses


@pytest.mark.parametrize("name", ["named.npz", "single.npz", "poses.csv"])
def test_target_files(files, name):
    tmp, poses = files
    np.testing.assert_array_equal(_cli_ik.load_targets(str(tmp / name)), poses)


@pytest.mark.parametrize(
    "name, words",
    [
        ("two.npz", ("--targets", "'a'", "'b'")),
        ("bad_shape.npy", ("--targets", "(4, 5)")),
        ("empty.npy", ("--targets", "no targets")),
        ("notes.txt", ("--targets", ".npy")),
        ("none.npy", ("--targets", "no such file")),
    ],
)
def test_bad_target_files(files, name, words):
    with pytest.raises(JaxkinError) as info:
        _cli_ik.load_targets(str(files[0] / name))
    assert all(w in str(info.value) for w in words), str(info.value)


@pytest.mark.parametrize(
    "args, words",
    [
        (["--model", "none.xml", "--ee", "tool"], ("--model", "none.xml")),
        (["--model", MODEL, "--ee", "nosuch"], ("nosuch", "tool")),
        (["--model", MODEL, "--ee", "tool", "--chunk-size", "0"], ("--chunk-size",)),
        (["--model", MODEL], ("required",)),
    ],
)
def test_bad_arguments_one_line_status_2(files, tmp_path, args, words):
    targets = ["--targets", str(files[0] / "poses.csv"), "--out", str(tmp_path / "x.npz")]
    status, lines = run_main(["ik", *args, *targets])
    assert status == 2
    assert len(lines) == 1 and all(w in lines[0] for w in words), lines


def test_bench_unknown_name(monkeypatch):
    monkeypatch.chdir(REPO)
    status, lines = run_main(["bench", "nosuch"])
    assert status == 2 and len(lines) == 1, lines
    assert "nosuch" in lines[0] and "fk" in lines[0]


def test_bench_in_an_installed_package_says_where_the_benchmarks_are(tmp_path):
    # the package as a wheel installs it: a copy in site-packages, with no bench/ beside it,
    # started from a folder outside any checkout
    site = tmp_path / "site-packages"
    shutil.copytree(
        os.path.join(REPO, "jaxkin"), site / "jaxkin", ignore=shutil.ignore_patterns("__pycache__")
    )
    elsewhere = tmp_path / "work"
    elsewhere.mkdir()
    script = (
        "import sys, jaxkin; from jaxkin._cli.main import main\n"
        f"assert jaxkin.__file__.startswith({str(site)!r}), jaxkin.__file__\n"
        "sys.exit(main(['bench']))"
    )
    env = {**os.environ, "PYTHONPATH": str(site), "JAXKIN_CACHE_DIR": str(tmp_path / "cache")}
    r = subprocess.run(
        [sys.executable, "-c", script], cwd=elsewhere, env=env, capture_output=True, text=True
    )
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and not r.stdout, (r.returncode, r.stderr)
    line = lines[0]
    assert line.startswith("jaxkin bench: error: ") and "error: bench:" not in line, line
    # what is missing, where it was looked for, and where it is instead
    assert all(w in line for w in ("installed package", "source repository", str(elsewhere)))


def test_bench_folder_found_from_a_subfolder(monkeypatch):
    monkeypatch.chdir(os.path.join(REPO, "tests", "models"))
    assert _cli._find_bench() == os.path.join(REPO, "bench")


# -- hostile input and files ---------------------------------------------------------------


def ik_argv(targets, out, *extra):
    return [
        "ik",
        "--model",
        MODEL,
        "--ee",
        "tool",
        "--targets",
        str(targets),
        "--out",
        str(out),
        *extra,
    ]


@pytest.mark.parametrize(
    "text, words",
    [
        ("0.3,,0.5\n1,2,3\n", ("line 1 column 2", "''")),  # not a header: data, malformed
        ("0.3,0.5\n1,2,3\n", ("2 values like the first", "line 2 has 3")),  # a short first row
        ("x,y,z\n1,2,3\n4,5\n", ("line 3 has 2",)),
        ("", ("no rows",)),  # and no NumPy warning first (warnings are errors in the tests)
    ],
)
def test_malformed_csv_is_one_line_naming_the_line(tmp_path, text, words):
    (tmp_path / "t.csv").write_text(text)
    status, lines = run_main(ik_argv(tmp_path / "t.csv", tmp_path / "x.npz"))
    assert status == 2
    assert len(lines) == 1 and "--targets" in lines[0], lines
    assert all(w in lines[0] for w in words), lines


@pytest.mark.parametrize("damage", ["scaled", "reflected"])
def test_non_rigid_pose_targets_refused_before_solving(tmp_path, damage):
    poses = np.tile(np.eye(4), (5, 1, 1))
    poses[:, :3, 3] = [0.3, 0.0, 0.4]
    if damage == "scaled":
        poses[3, :3, :3] *= 1.05
    else:
        poses[3, 2, 2] = -1.0  # orthonormal, det -1
    np.save(tmp_path / "p.npy", poses)
    status, lines = run_main(
        [*ik_argv(tmp_path / "p.npy", tmp_path / "x.npz"), "--chunk-size", "2"]
    )
    assert status == 2
    assert len(lines) == 1 and "--targets (rows 2 to 3)" in lines[0], lines
    assert "rigid" in lines[0]
    assert not (tmp_path / "x.npz.partial").exists()


def test_resume_refuses_a_changed_included_file(files, tmp_path, monkeypatch):
    arm = (
        '<mujoco><worldbody><body name="link"><joint name="j" axis="0 0 1"/>'
        '<geom type="capsule" fromto="0 0 0 1 0 0" size="0.05"/>'
        '<site name="tip" pos="{x} 0 0"/></body></worldbody></mujoco>'
    )
    (tmp_path / "arm.xml").write_text(arm.format(x=1))
    (tmp_path / "top.xml").write_text('<mujoco><include file="arm.xml"/></mujoco>')
    targets = tmp_path / "t.csv"
    targets.write_text("1,0,0\n0,1,0\n")

    def interrupted(*args):  # Ctrl-C once the manifest is written, before any chunk
        raise KeyboardInterrupt

    monkeypatch.setattr(_cli_ik, "_solve_all", interrupted)
    argv = ["ik", "--model", str(tmp_path / "top.xml"), "--ee", "tip"]
    argv += ["--targets", str(targets), "--out", str(tmp_path / "x.npz")]
    assert run_main(argv)[0] == 130
    (tmp_path / "arm.xml").write_text(arm.format(x=1.1))  # the top-level file is unchanged
    status, lines = run_main(argv)
    assert status == 2 and len(lines) == 1 and "model_sha256" in lines[0], lines
    (tmp_path / "arm.xml").write_text(arm.format(x=1))
    assert run_main(argv)[0] == 130  # the same model again: resumes


def damaged_npz(path, arrays, damage):
    if damage == "npy_bytes":  # a bare .npy under an .npz name
        with open(path, "wb") as fh:
            np.save(fh, next(iter(arrays.values())))
        return
    np.savez(path, **arrays)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])  # truncated: no zip directory


@pytest.mark.parametrize("damage", ["npy_bytes", "truncated"])
def test_damaged_target_files(files, tmp_path, damage):
    damaged_npz(tmp_path / "t.npz", {"targets": files[1]}, damage)
    with pytest.raises(JaxkinError, match=r"--targets: cannot read .*t\.npz"):
        _cli_ik.load_targets(str(tmp_path / "t.npz"))
    with open(tmp_path / "zip.npy", "wb") as fh:  # an archive under a .npy name
        np.savez(fh, targets=files[1])
    with pytest.raises(JaxkinError, match=r"--targets: cannot read .*zip\.npy"):
        _cli_ik.load_targets(str(tmp_path / "zip.npy"))


def chunk_arrays(rows, dof):
    return {
        "q": np.zeros((rows, dof), np.float32),
        "success": np.ones(rows, bool),
        "pos_error": np.zeros(rows, np.float32),
        "rot_error": np.zeros(rows, np.float32),
        "iterations": np.ones(rows, np.int32),
        "status": np.zeros(rows, np.int8),
    }


@pytest.mark.parametrize("damage", ["npy_bytes", "truncated", "text_q"])
def test_damaged_chunk_files_are_solved_again(tmp_path, damage):
    good = chunk_arrays(4, 5)
    np.savez(tmp_path / "good.npz", **good)
    assert _cli_ik._read_chunk(str(tmp_path / "good.npz"), 4, 5) is not None
    path = tmp_path / "chunk.npz"
    if damage == "text_q":
        np.savez(path, **{**good, "q": np.full((4, 5), "0.0")})
    else:
        damaged_npz(path, good, damage)
    assert _cli_ik._read_chunk(str(path), 4, 5) is None


def test_second_run_on_one_output_refuses(files, tmp_path):
    partial = tmp_path / "x.npz.partial"
    partial.mkdir()
    with open(partial / "lock", "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a run in progress holds it
        status, lines = run_main(ik_argv(files[0] / "poses.csv", tmp_path / "x.npz"))
    assert status == 2
    assert len(lines) == 1 and "another jaxkin ik is writing" in lines[0], lines
    assert os.listdir(partial) == ["lock"]


def test_writers_of_one_file_do_not_share_a_temporary_file(tmp_path):
    # two writers of one process (or of two hosts with the same pid) at once
    path, errors = str(tmp_path / "c.npz"), []

    def write(value):
        try:
            for _ in range(30):
                _cli_ik._write_npz(path, {"a": np.full(20000, value)})
        except Exception as exc:  # noqa: BLE001 - any failure is the collision
            errors.append(exc)

    threads = [threading.Thread(target=write, args=(v,)) for v in (1.0, 2.0)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    with np.load(path) as data:
        assert np.all(data["a"] == data["a"][0]) and data["a"][0] in (1.0, 2.0)
    assert os.listdir(tmp_path) == ["c.npz"]


def test_full_disk_names_the_file(tmp_path, monkeypatch):
    def full(*args, **kwargs):  # a write that fails for want of space names no file
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(np, "savez", full)
    path = str(tmp_path / "chunk_000000.npz")
    with pytest.raises(OSError) as info:
        _cli_ik._write_npz(path, chunk_arrays(2, 5))
    assert info.value.errno == errno.ENOSPC and info.value.filename == path
    assert os.listdir(tmp_path) == []  # no temporary file left behind
