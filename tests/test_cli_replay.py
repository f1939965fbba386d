"""`jaxkin replay`: a waypoint file replayed on the simulated arm, checked from its log."""

import errno
import os

import numpy as np
import pytest
from oracles import np_planar_fk

from jaxkin._cli import main as _cli

WAYPOINTS = np.array([[0.5, 0.5], [-0.3, 1.0]])  # rad, 2 joints
# the links of test_sim_replay's and test_pipeline_jit's 2R arm: MJX keeps a bound of each
# link's geometry as static model data, so these lengths (and the 101 ticks of 0.5 s
# segments) give the replay kernel that they compile, once in the suite
LINKS = [1.0, 0.8]


@pytest.fixture
def no_cache(monkeypatch):
    # in-process calls must not point this test session's JAX at an on-disk cache
    monkeypatch.setattr(_cli, "_enable_compilation_cache", lambda: None)


def _tip(q):
    return np_planar_fk(np.array(LINKS), np.asarray(q))[..., :2]


def test_replay_round_trip(no_cache, tmp_path, capsys):
    path = tmp_path / "way.csv"
    np.savetxt(path, WAYPOINTS, delimiter=",")
    out = tmp_path / "out"
    links = ",".join(map(str, LINKS))
    argv = ["replay", "--waypoints", str(path), "--out", str(out), "--segment", "0.5"]
    assert _cli.main([*argv, "--links", links]) == 0
    for name in ("replay.png", "replay.gif"):
        assert (out / name).stat().st_size > 1000
    log = np.load(out / "replay.npz")
    # from rest at q = 0, 0.5 s per segment at 100 Hz: waypoint k commanded at tick 50 (k+1)
    assert log["q_cmd"].shape == (101, 2) and log["t"][-1] == pytest.approx(1.0)
    np.testing.assert_allclose(log["q_cmd"][[50, 100]], WAYPOINTS, atol=1e-6)
    np.testing.assert_allclose(log["ee_cmd"], _tip(log["q_cmd"]), atol=1e-5)
    np.testing.assert_allclose(log["ee"], _tip(log["q"]), atol=1e-5)
    assert np.abs(log["q"] - log["q_cmd"]).max() < 0.1  # computed torque tracks
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--links", "1,1,1"], "--links"),
        (["--links", "1,-1"], "--links"),
        (["--segment", "0"], "--segment"),
    ],
)
def test_replay_bad_arguments(no_cache, tmp_path, capsys, extra, needle):
    path = tmp_path / "way.csv"
    np.savetxt(path, WAYPOINTS, delimiter=",")
    argv = ["replay", "--waypoints", str(path), "--out", str(tmp_path / "o"), *extra]
    assert _cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]


def test_replay_missing_file(no_cache, tmp_path, capsys):
    argv = ["replay", "--waypoints", str(tmp_path / "none.csv"), "--out", str(tmp_path)]
    assert _cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "none.csv" in err[0]


def _one_error_line(capsys):
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err  # no progress line before the error
    return lines[0]


@pytest.mark.parametrize("rate", ["1e12", "1e308"])
def test_replay_rate_too_high_for_memory(no_cache, tmp_path, capsys, rate):
    # 2 segments of 0.5 s at 1e12 Hz: 1e12 samples, terabytes of log before anything else
    path = tmp_path / "way.csv"
    np.savetxt(path, WAYPOINTS, delimiter=",")
    argv = ["replay", "--waypoints", str(path), "--out", str(tmp_path / "o"), "--rate", rate]
    assert _cli.main([*argv, "--segment", "0.5"]) == 2
    line = _one_error_line(capsys)
    assert "--rate" in line and "samples" in line and "memory" in line, line
    if rate == "1e12":
        assert "1e+12 samples" in line
    assert not (tmp_path / "o").exists()


def test_replay_bad_profile_before_any_output(no_cache, tmp_path, capsys):
    path = tmp_path / "way.csv"
    np.savetxt(path, WAYPOINTS, delimiter=",")
    argv = ["replay", "--waypoints", str(path), "--out", str(tmp_path / "o")]
    with pytest.raises(SystemExit) as exc:
        _cli.main([*argv, "--profile", "bogus"])
    assert exc.value.code == 2
    line = _one_error_line(capsys)
    assert "--profile" in line and "bogus" in line and "min_jerk" in line, line
    assert not (tmp_path / "o").exists()


def test_replay_less_than_one_sample_per_segment(no_cache, tmp_path, capsys):
    path = tmp_path / "way.csv"
    np.savetxt(path, WAYPOINTS, delimiter=",")
    argv = ["replay", "--waypoints", str(path), "--out", str(tmp_path / "o"), "--rate", "0.1"]
    assert _cli.main(argv) == 2  # 2 s at 0.1 Hz: 0.2 samples a segment
    assert "--rate" in _one_error_line(capsys)


@pytest.mark.parametrize("damage", ["npy_bytes", "truncated"])
def test_replay_damaged_npz(no_cache, tmp_path, capsys, damage):
    path = tmp_path / "way.npz"
    if damage == "npy_bytes":  # .npy bytes under an .npz name
        with open(path, "wb") as fh:
            np.save(fh, WAYPOINTS)
    else:
        np.savez(path, waypoints=WAYPOINTS)
        path.write_bytes(path.read_bytes()[:100])
    argv = ["replay", "--waypoints", str(path), "--out", str(tmp_path / "o")]
    assert _cli.main(argv) == 2
    line = _one_error_line(capsys)
    assert "way.npz" in line and "not a readable .npz" in line, line


def test_replay_full_disk_names_the_file(no_cache, tmp_path, capsys, monkeypatch):
    # a write that fails for want of space raises an OSError naming no file
    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    path = tmp_path / "way.csv"
    np.savetxt(path, WAYPOINTS, delimiter=",")
    monkeypatch.setattr(np, "savez", full)
    out = tmp_path / "out"
    argv = ["replay", "--waypoints", str(path), "--out", str(out), "--segment", "0.5"]
    argv += ["--links", ",".join(map(str, LINKS))]
    assert _cli.main(argv) == 2  # the same arm and shapes as the round trip: no new compile
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == f"jaxkin replay: error: No space left on device: {out / 'replay.npz'}"
