"""`jaxkin ik` and `jaxkin bench`: the runs in subprocesses, as a user starts them; the
argument errors in this process (through `_cli.main`).

Targets are C MuJoCo positions (`mj_kinematics`) of random in-limit configurations of
tests/models/arm5.xml; the answers are checked with C MuJoCo again. A run killed
by SIGKILL after its first chunk (``JAXKIN_IK_KILL_AFTER=1``) and started again must
write the same file, byte for byte, as an uninterrupted run. The one- and two-device
runs start together; the killed run and its resume follow, compiled from the cache.
"""

import importlib
import os
import shutil
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from jaxkin import JaxkinError
from jaxkin._cli import ik as _cli_ik

# the module, not the function `jaxkin._cli.main` that the package exports under its name
_cli = importlib.import_module("jaxkin._cli.main")

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODEL = os.path.join(REPO, "tests", "models", "arm5.xml")
N = 101  # not a multiple of the chunk (40) nor of two devices
CHUNK = ["--chunk-size", "40"]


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


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cli_ik")
    rng = np.random.default_rng(3)
    model = mujoco.MjModel.from_xml_path(MODEL)
    lo = np.where(model.jnt_limited, model.jnt_range[:, 0], -np.pi)
    hi = np.where(model.jnt_limited, model.jnt_range[:, 1], np.pi)
    targets = mujoco_poses(rng.uniform(lo, hi, (N, model.njnt)))[:, :3, 3]
    np.savetxt(tmp / "pos.csv", targets, delimiter=",", header="x,y,z", comments="")
    ik = ["ik", "--model", MODEL, "--ee", "tool", "--targets", str(tmp / "pos.csv"), *CHUNK]
    ik += ["--restarts", "1"]
    two = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    first = {
        "full": start([*ik, "--out", str(tmp / "full.npz")], tmp),
        "two_devices": start([*ik, "--out", str(tmp / "two.npz")], tmp, two),
    }
    done = {name: finish(proc) for name, proc in first.items()}
    # after "full": the compiled program comes from the cache
    out = ["--out", str(tmp / "resumed.npz")]
    done["killed"] = finish(start([*ik, *out], tmp, {"JAXKIN_IK_KILL_AFTER": "1"}))
    partial = tmp / "resumed.npz.partial"
    done["partial_files"] = sorted(os.listdir(partial)) if partial.is_dir() else []
    done["other_options"] = run_main([*ik[:-1], "2", *out])  # refuses before compiling
    done["resume"] = finish(start([*ik, *out], tmp))
    done["partial_after"] = partial.exists()
    return done, tmp, targets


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
    assert f"{int(ok.sum())} / {N}" in r.stdout


def test_killed_run_resumes_to_the_same_file(runs):
    done, tmp, _ = runs
    assert done["killed"].returncode == -9, done["killed"].stderr
    # the kill came after the first chunk: it is on disk, complete, beside the manifest
    assert done["partial_files"] == ["chunk_000000.npz", "manifest.json"]
    assert done["resume"].returncode == 0, done["resume"].stderr
    assert "resumed          1 chunk(s)" in done["resume"].stdout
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
    assert "on 2 cpu device(s)" in r.stdout and "chunk(s) of 40" in r.stdout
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
