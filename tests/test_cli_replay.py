"""`jaxkin replay`: a waypoint file replayed on the simulated arm, checked from its log."""

import numpy as np
import pytest

from jaxkin._cli import main as _cli

WAYPOINTS = np.array([[0.5, 0.5], [-0.3, 1.0]])  # rad, 2 joints


@pytest.fixture
def no_cache(monkeypatch):
    # in-process calls must not point this test session's JAX at an on-disk cache
    monkeypatch.setattr(_cli, "_enable_compilation_cache", lambda: None)


def _tip(q):
    theta = np.cumsum(q, -1)
    return np.stack([np.cos(theta).sum(-1), np.sin(theta).sum(-1)], -1)


def test_replay_round_trip(no_cache, tmp_path, capsys):
    path = tmp_path / "way.csv"
    np.savetxt(path, WAYPOINTS, delimiter=",")
    out = tmp_path / "out"
    argv = ["replay", "--waypoints", str(path), "--out", str(out), "--segment", "0.5"]
    assert _cli.main(argv) == 0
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
