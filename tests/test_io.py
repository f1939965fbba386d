"""`jk.io`: waypoint files (.npz, .csv, .mat) and the shipped sample sets.

The .mat files are written here with scipy directly (the course's convention,
``waypoints`` n x W), not through jaxkin, so the loader is checked against an
independent writer. The samples are checked with NumPy's closed-form fk of the
planar arm and the arm's reach.
"""

import io
import sys

import numpy as np
import pytest
import scipy.io

import jaxkin as jk

A = np.random.default_rng(0).normal(size=(5, 3))  # (W, n): 5 waypoints of 3 joints


def write_all(tmp_path, arr):
    np.savez(tmp_path / "w.npz", waypoints=arr)
    np.savetxt(tmp_path / "w.csv", arr, delimiter=",", fmt="%.17g", header="q1,q2,q3")
    scipy.io.savemat(tmp_path / "w.mat", {"waypoints": arr.T})  # n x W, as the course stores it
    return [tmp_path / f"w.{ext}" for ext in ("npz", "csv", "mat")]


def test_same_array_from_mat_npz_csv(tmp_path):
    for path in write_all(tmp_path, A):
        got = jk.io.load_waypoints(path)
        assert got.shape == (5, 3), path
        np.testing.assert_array_equal(np.asarray(got), A, err_msg=str(path))
        assert got.dtype == np.float64  # x64 is on in the tests


def test_str_path_and_dof(tmp_path):
    path = write_all(tmp_path, A)[1]
    assert jk.io.load_waypoints(str(path), dof=3).shape == (5, 3)


def test_csv_forms(tmp_path):
    p = tmp_path / "a.csv"
    p.write_text("# comment\n\nq1, q2\n1, 2\n 3 ,4.5\n\n")  # a header of names, spaces, blanks
    np.testing.assert_array_equal(np.asarray(jk.io.load_waypoints(p)), [[1, 2], [3, 4.5]])
    p.write_text("0.5,0.25\n")
    assert jk.io.load_waypoints(p).shape == (1, 2)


def test_npz_single_array_and_key(tmp_path):
    p = tmp_path / "one.npz"
    np.savez(p, path=A)
    np.testing.assert_array_equal(np.asarray(jk.io.load_waypoints(p)), A)
    p2 = tmp_path / "two.npz"
    np.savez(p2, a=A, b=2 * A)
    np.testing.assert_array_equal(np.asarray(jk.io.load_waypoints(p2, key="b")), 2 * A)
    with pytest.raises(jk.JaxkinError, match=r"'waypoints'.*\['a', 'b'\]"):
        jk.io.load_waypoints(p2)


def test_mat_key_and_row_vector(tmp_path):
    p = tmp_path / "k.mat"
    scipy.io.savemat(p, {"wp": A.T, "other": np.eye(2)})
    np.testing.assert_array_equal(np.asarray(jk.io.load_waypoints(p, key="wp")), A)
    with pytest.raises(jk.JaxkinError, match=r"k\.mat.*'waypoints'.*\['wp', 'other'\]"):
        jk.io.load_waypoints(p)
    # one joint: MATLAB's 1 x W row is W waypoints of one value
    scipy.io.savemat(p, {"waypoints": np.arange(4.0)[None]})
    assert jk.io.load_waypoints(p).shape == (4, 1)


def test_save_waypoints_round_trip_and_mat_layout(tmp_path):
    for ext in ("npz", "csv", "mat"):
        p = tmp_path / f"s.{ext}"
        jk.io.save_waypoints(p, A)
        np.testing.assert_array_equal(np.asarray(jk.io.load_waypoints(p)), A, err_msg=ext)
    # what save_waypoints writes to .mat is n x W when read by scipy itself
    np.testing.assert_array_equal(scipy.io.loadmat(tmp_path / "s.mat")["waypoints"], A.T)
    with pytest.raises(jk.JaxkinError, match="waypoints"):
        jk.io.save_waypoints(tmp_path / "s.npz", np.zeros(3))
    with pytest.raises(jk.JaxkinError, match="path"):
        jk.io.save_waypoints(tmp_path / "s.txt", A)


@pytest.mark.parametrize(
    ("name", "content", "match"),
    [
        ("r.csv", "1,2\n3\n", r"r\.csv.*line 2 has 1.*ragged"),
        ("t.csv", "1,2\n3,x\n", r"t\.csv.*numbers.*'x'"),
        ("e.csv", "# nothing\n", r"e\.csv.*no rows"),
        ("n.csv", "1,2\nnan,4\n", r"n\.csv.*finite.*\(1, 0\)"),
        ("i.csv", "1,inf\n", r"i\.csv.*finite"),
    ],
)
def test_bad_csv(tmp_path, name, content, match):
    p = tmp_path / name
    p.write_text(content)
    with pytest.raises(jk.JaxkinError, match=match):
        jk.io.load_waypoints(p)


def test_bad_files(tmp_path):
    with pytest.raises(jk.JaxkinError, match=r"nope\.npz.*no such file"):
        jk.io.load_waypoints(tmp_path / "nope.npz")
    (tmp_path / "w.txt").write_text("1,2\n")
    with pytest.raises(jk.JaxkinError, match=r"path.*\.npz, \.csv, \.mat.*w\.txt"):
        jk.io.load_waypoints(tmp_path / "w.txt")
    with pytest.raises(jk.JaxkinError, match="path: expected a file path"):
        jk.io.load_waypoints(3)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(jk.JaxkinError, match=r"junk\.npz.*not a readable \.npz"):
        jk.io.load_waypoints(tmp_path / "junk.npz")
    (tmp_path / "junk.mat").write_bytes(b"not a mat file at all, just bytes")
    with pytest.raises(jk.JaxkinError, match=r"junk\.mat"):
        jk.io.load_waypoints(tmp_path / "junk.mat")
    np.savez(tmp_path / "d1.npz", waypoints=np.zeros(3))
    np.savez(tmp_path / "d3.npz", waypoints=np.zeros((2, 2, 2)))
    np.savez(tmp_path / "d0.npz", waypoints=np.zeros((0, 2)))
    for p in ("d1.npz", "d3.npz", "d0.npz"):
        with pytest.raises(jk.JaxkinError, match=rf"{p[:2]}\.npz.*shape \(W, n\)"):
            jk.io.load_waypoints(tmp_path / p)
    scipy.io.savemat(tmp_path / "c.mat", {"waypoints": np.array([[1.0, np.nan]])})
    with pytest.raises(jk.JaxkinError, match=r"c\.mat.*finite"):
        jk.io.load_waypoints(tmp_path / "c.mat")
    scipy.io.savemat(tmp_path / "s.mat", {"waypoints": {"a": 1.0}})
    with pytest.raises(jk.JaxkinError, match=r"s\.mat.*'waypoints'"):
        jk.io.load_waypoints(tmp_path / "s.mat")


def damaged_npz(arr):
    """name -> bytes of .npz files that NumPy's zip reader fails on in different ways."""
    plain, packed, bare = io.BytesIO(), io.BytesIO(), io.BytesIO()
    np.savez(plain, waypoints=arr)
    np.savez_compressed(packed, waypoints=arr)
    np.save(bare, arr)
    plain, packed = plain.getvalue(), bytearray(packed.getvalue())
    crc = bytearray(plain)
    crc[len(plain) // 3] ^= 0xFF  # a byte of the array's data: the CRC check fails
    packed[100] ^= 0xFF  # inside the deflate stream: zlib fails
    return {
        "npy_bytes": bare.getvalue(),  # np.load gives an ndarray, not an archive
        "truncated": plain[: len(plain) // 2],  # no zip directory
        "bad_crc": bytes(crc),
        "bad_deflate": bytes(packed),
    }


@pytest.mark.parametrize("name", list(damaged_npz(A)))
def test_damaged_npz(tmp_path, name):
    p = tmp_path / f"{name}.npz"
    p.write_bytes(damaged_npz(np.random.default_rng(1).normal(size=(50, 3)))[name])
    with pytest.raises(jk.JaxkinError, match=rf"{name}\.npz.*not a readable \.npz"):
        jk.io.load_waypoints(p)


def test_csv_bad_first_row_names_its_line(tmp_path):
    # a first row with a number in it is data, not a header: an empty cell or a short
    # row is an error naming the line, never a row silently dropped
    p = tmp_path / "f.csv"
    p.write_text("0.3,,0.5\n1,2,3\n")
    with pytest.raises(jk.JaxkinError, match=r"f\.csv.*line 1 column 2 has ''"):
        jk.io.load_waypoints(p)
    p.write_text("# x, y\n1,2\n3,4,5\n")
    with pytest.raises(jk.JaxkinError, match=r"f\.csv.*2 values.*line 3 has 3"):
        jk.io.load_waypoints(p)


def test_bad_arguments_and_dof(tmp_path):
    p = write_all(tmp_path, A)[0]
    with pytest.raises(jk.JaxkinError, match=r"dof.*shape \(5, 3\)$"):
        jk.io.load_waypoints(p, dof=2)
    with pytest.raises(jk.JaxkinError, match="transposed"):
        jk.io.load_waypoints(p, dof=5)
    with pytest.raises(jk.JaxkinError, match="dof"):
        jk.io.load_waypoints(p, dof=2.0)
    with pytest.raises(jk.JaxkinError, match="key"):
        jk.io.load_waypoints(p, key=1)


def test_mat_without_scipy(tmp_path, monkeypatch):
    p = write_all(tmp_path, A)[2]
    monkeypatch.setitem(sys.modules, "scipy", None)
    monkeypatch.setitem(sys.modules, "scipy.io", None)
    with pytest.raises(jk.JaxkinError, match=r"w\.mat.*pip install scipy"):
        jk.io.load_waypoints(p)
    # the other formats do not need scipy
    assert jk.io.load_waypoints(tmp_path / "w.npz").shape == (5, 3)


# -- the shipped samples ----------------------------------------------------------------------


def fk_unit_links(q):
    a = np.cumsum(q, axis=-1)
    return np.stack([np.cos(a).sum(-1), np.sin(a).sum(-1), a[..., -1]], axis=-1)


def test_sample_names_and_shapes():
    names = jk.io.sample_names()
    assert names == sorted(
        f"{s}_{k}" for s in ("house", "star") for k in ("xy", "pose", "2dof", "3dof")
    )
    for name in names:
        arr = jk.io.sample_waypoints(name)
        want = {"xy": 2, "2dof": 2, "pose": 3, "3dof": 3}[name.split("_")[1]]
        assert arr.ndim == 2 and arr.shape[1] == want, name
    with pytest.raises(jk.JaxkinError, match=r"name.*house_xy.*'castle'"):
        jk.io.sample_waypoints("castle")


@pytest.mark.parametrize("shape", ["house", "star"])
def test_samples_draw_the_shape_within_reach(shape):
    xy = np.asarray(jk.io.sample_waypoints(f"{shape}_xy"))
    pose = np.asarray(jk.io.sample_waypoints(f"{shape}_pose"))
    q2 = np.asarray(jk.io.sample_waypoints(f"{shape}_2dof"))
    q3 = np.asarray(jk.io.sample_waypoints(f"{shape}_3dof"))
    assert len(xy) == len(pose) == len(q2) == len(q3) >= 6
    np.testing.assert_allclose(pose[:, :2], xy, atol=0)
    # the joint waypoints put the tip of the unit-link arms on the points
    np.testing.assert_allclose(fk_unit_links(q2)[:, :2], xy, atol=1e-12)
    np.testing.assert_allclose(fk_unit_links(q3)[:, :2], xy, atol=1e-12)
    np.testing.assert_allclose(np.cos(fk_unit_links(q3)[:, 2] - pose[:, 2]), 1.0, atol=1e-12)
    # every straight segment between points stays well inside the 2R reach (0, 2) m
    s = np.linspace(0, 1, 50)[:, None, None]
    along = xy[:-1] * (1 - s) + xy[1:] * s
    r = np.linalg.norm(along, axis=-1)
    assert r.min() > 0.5 and r.max() < 1.7
    _, valid = jk.analytic.two_link(along.reshape(-1, 2), 1.0, 1.0)
    assert np.all(np.asarray(valid))
    # a drawing: no point repeats except the closing one, and the edges have some length
    assert np.linalg.norm(np.diff(xy, axis=0), axis=1).min() > 0.2
    # no joint jumps a turn between waypoints (joint-space moves stay short)
    assert np.abs(np.diff(q2, axis=0)).max() < np.pi / 2
    assert np.abs(np.diff(q3, axis=0)).max() < np.pi / 2
