"""Reading and writing waypoint files (.npz, .csv, MATLAB .mat) and the shipped samples.

jaxkin's waypoints are time-major, ``(W, n)``: one row per waypoint, one column
per joint (or per workspace coordinate). The file conventions:

- ``.npz``: the array under the key ``"waypoints"`` (or the only array in the
  file), stored ``(W, n)``, as `numpy.savez` writes it.
- ``.csv``: one waypoint per line, values separated by commas, ``(W, n)``. Blank
  lines and lines starting with ``#`` are skipped; a first line of column names
  (no number in it) is skipped too.
- ``.mat`` (MATLAB, read with `scipy.io.loadmat`; scipy is optional): the
  variable ``waypoints`` stored ``n x W`` (one column per waypoint), as the
  course's files do; it is transposed on load. MATLAB v7.3 (HDF5) files are not
  read: save them with ``save(..., '-v7')``.

``sample_waypoints(name)`` returns one of the small sets shipped in
``jaxkin/data`` (see `sample_names`): a house and a star, as workspace points and
as joint waypoints of 2-link and 3-link arms with unit links.
"""

from __future__ import annotations

import contextlib
import csv
import importlib.resources
import os
import zipfile
import zlib

import jax.numpy as jnp
import numpy as np

from . import _validate as v
from ._errors import JaxkinError

__all__ = ["load_waypoints", "sample_names", "sample_waypoints", "save_waypoints"]

_FORMATS = (".npz", ".csv", ".mat")
_KEY = "waypoints"
#: what reading a damaged .npz raises (a bad zip directory or member, a truncated array)
NPZ_ERRORS = (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error)


def _path(path, name: str = "path") -> str:
    if not isinstance(path, str | os.PathLike):
        raise JaxkinError(
            f"{name}: expected a file path (str or os.PathLike), got {v.describe(path)}"
        )
    path = os.fspath(path)
    suffix = os.path.splitext(path)[1].lower()
    if suffix not in _FORMATS:
        raise JaxkinError(f"{name}: expected a file ending in {', '.join(_FORMATS)}, got {path!r}")
    return path


def _scipy_io(path: str):
    try:
        import scipy.io
    except ImportError:
        raise JaxkinError(
            f"path {path!r}: reading and writing MATLAB .mat files needs scipy "
            "(pip install scipy), which is not installed"
        ) from None
    return scipy.io


@contextlib.contextmanager
def open_npz(path: str):
    """`np.load` of an .npz archive, as a context (the `NpzFile`); raises one of
    `NPZ_ERRORS` for a damaged file or one that is not an archive (a bare .npy)."""
    with open(path, "rb") as fh:  # ours to close, also when np.load fails
        data = np.load(fh, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise ValueError("it holds a single .npy array, not an .npz archive of named arrays")
        with data:
            yield data


def _read_npz(path: str, key: str | None):
    try:
        with open_npz(path) as f:
            keys = list(f.files)
            want = key if key is not None else _KEY
            if want in keys:
                return np.asarray(f[want])
            if key is None and len(keys) == 1:
                return np.asarray(f[keys[0]])
    except NPZ_ERRORS as exc:
        raise JaxkinError(f"path {path!r}: not a readable .npz file ({exc})") from None
    raise JaxkinError(
        f"path {path!r}: expected an array named {want!r}"
        + (" or a single array" if key is None else "")
        + f" in the .npz file, found {keys}"
    )


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def read_csv(path: str, label: str | None = None, what: str = "waypoints"):
    """The numbers of a CSV file, (rows, columns) float64; errors start with `label`
    (default ``path 'PATH'``) and name the line. Blank lines and ``#`` lines are
    skipped, and so is a first row without any number in it (a header); any other
    row must be as long as the first and hold only numbers."""
    label = label or f"path {path!r}"
    rows, lines = [], []
    try:
        with open(path, newline="") as f:
            reader = csv.reader(f)
            for row in reader:
                cells = [c.strip() for c in row]
                if not any(cells) or cells[0].startswith("#"):
                    continue
                if not rows and not any(map(_is_number, cells)):
                    continue  # a header of column names
                rows.append(cells)
                lines.append(reader.line_num)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise JaxkinError(f"{label}: not a readable .csv file ({exc})") from None
    if not rows:
        raise JaxkinError(f"{label}: expected {what} (one per line), found no rows")
    width = len(rows[0])
    for cells, lineno in zip(rows, lines, strict=True):
        if len(cells) != width:
            raise JaxkinError(
                f"{label}: expected every row to have {width} values like the first, "
                f"line {lineno} has {len(cells)} (ragged rows)"
            )
        bad = [(col, c) for col, c in enumerate(cells, start=1) if not _is_number(c)]
        if bad:
            col, cell = bad[0]
            raise JaxkinError(f"{label}: expected numbers, line {lineno} column {col} has {cell!r}")
    return np.asarray([[float(c) for c in cells] for cells in rows])


def _read_mat(path: str, key: str | None):
    sio = _scipy_io(path)
    want = key if key is not None else _KEY
    try:
        data = sio.loadmat(path)
    except NotImplementedError as exc:  # scipy's answer to a v7.3 (HDF5) file
        raise JaxkinError(
            f"path {path!r}: MATLAB v7.3 (HDF5) files are not supported ({exc}); "
            "save it with save(..., '-v7')"
        ) from None
    except Exception as exc:  # scipy fails on a damaged file with anything from IndexError up
        raise JaxkinError(
            f"path {path!r}: not a readable MATLAB .mat file ({type(exc).__name__}: {exc})"
        ) from None
    names = [k for k in data if not k.startswith("__")]
    if want not in names:
        raise JaxkinError(
            f"path {path!r}: expected a variable named {want!r} (n x W) in the .mat file, "
            f"found {names}"
        )
    arr = np.asarray(data[want])
    if arr.dtype == object or arr.dtype.names is not None:
        raise JaxkinError(
            f"path {path!r}: expected {want!r} to be a numeric n x W matrix, "
            "got a cell array or struct"
        )
    if arr.ndim != 2:
        raise JaxkinError(
            f"path {path!r}: expected {want!r} to be an n x W matrix, got shape {arr.shape}"
        )
    return arr.T  # MATLAB stores one waypoint per column


def _check(arr, path: str, dof):
    if arr.dtype == object or np.dtype(arr.dtype).kind not in "fiu":
        raise JaxkinError(f"path {path!r}: expected real numbers, got dtype {arr.dtype}")
    if arr.ndim != 2 or 0 in arr.shape:
        raise JaxkinError(
            f"path {path!r}: expected waypoints of shape (W, n) with W, n >= 1, "
            f"got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        where = np.argwhere(~np.isfinite(arr))[0].tolist()
        raise JaxkinError(
            f"path {path!r}: expected finite waypoints, got {arr[tuple(where)]} at (row, column) "
            f"{tuple(where)}"
        )
    if dof is not None and arr.shape[1] != dof:
        hint = " (the file may hold its waypoints transposed)" if arr.shape[0] == dof else ""
        raise JaxkinError(
            f"path {path!r}: expected waypoints of {dof} values each (dof), got shape "
            f"{arr.shape}{hint}"
        )
    return arr


def load_waypoints(path, *, key=None, dof=None):
    """Read waypoints from a ``.npz``, ``.csv`` or MATLAB ``.mat`` file.

    The conventions of each format are in the module docstring: ``.npz`` and
    ``.csv`` store ``(W, n)``; the ``.mat`` variable is ``n x W`` and is
    transposed.

    **Arguments:**

    - `path`: str or path-like, ending in ``.npz``, ``.csv`` or ``.mat``.
    - `key`: the array (``.npz``) or variable (``.mat``) to read; default
      ``"waypoints"`` (for ``.npz``, the only array when there is no such key).
      Ignored for ``.csv``.
    - `dof`: if given, the expected number of values per waypoint n.

    **Returns:**

    A JAX array of shape (W, n) in the default float dtype (float64 when
    `jax_enable_x64` is on), in the file's units (radians, meters).

    Raises `JaxkinError`, naming the path, for a missing or unreadable file (a
    damaged ``.npz``, or one that holds a bare ``.npy``), an unknown extension, a
    missing variable, a CSV line that is ragged or holds a non-number (naming the
    line), wrong dimensions or non-finite values; for a ``.mat`` file without scipy
    installed.
    """
    path = _path(path)
    if key is not None and not isinstance(key, str):
        raise JaxkinError(f"key: expected a variable name (str) or None, got {v.describe(key)}")
    if dof is not None and (isinstance(dof, bool) or not isinstance(dof, int | np.integer)):
        raise JaxkinError(f"dof: expected an int or None, got {v.describe(dof)}")
    if not os.path.isfile(path):
        raise JaxkinError(f"path {path!r}: no such file (expected a waypoint file)")
    suffix = os.path.splitext(path)[1].lower()
    if suffix == ".npz":
        arr = _read_npz(path, key)
    elif suffix == ".csv":
        arr = read_csv(path)
    else:
        arr = _read_mat(path, key)
    arr = _check(np.asarray(arr), path, dof)
    return jnp.asarray(arr, dtype=v.float_dtype())


def save_waypoints(path, waypoints, *, key="waypoints"):
    """Write waypoints ``(W, n)`` to a ``.npz``, ``.csv`` or MATLAB ``.mat`` file.

    Uses the conventions that `load_waypoints` reads: ``(W, n)`` in ``.npz``
    and ``.csv`` (full float64 precision), ``n x W`` in the ``.mat`` variable.

    **Arguments:**

    - `path`: str or path-like, ending in ``.npz``, ``.csv`` or ``.mat``.
    - `waypoints`: (W, n) array.
    - `key`: the array or variable name (``.npz``, ``.mat``).

    **Returns:**

    None.
    """
    path = _path(path)
    if not isinstance(key, str) or not key:
        raise JaxkinError(f"key: expected a non-empty name (str), got {v.describe(key)}")
    arr = np.asarray(v.as_float(waypoints, "waypoints"), dtype=np.float64)
    if arr.ndim != 2 or 0 in arr.shape:
        raise JaxkinError(f"waypoints: expected shape (W, n), got shape {arr.shape}")
    v.check_finite(arr, "waypoints")
    suffix = os.path.splitext(path)[1].lower()
    if suffix == ".npz":
        np.savez(path, **{key: arr})
    elif suffix == ".csv":
        np.savetxt(path, arr, delimiter=",", fmt="%.17g")
    else:
        _scipy_io(path).savemat(path, {key: arr.T})


def _data_dir():
    return importlib.resources.files("jaxkin") / "data"


def sample_names() -> list[str]:
    """The names of the waypoint sets shipped with jaxkin (for `sample_waypoints`)."""
    return sorted(p.name[: -len(".csv")] for p in _data_dir().iterdir() if p.name.endswith(".csv"))


def sample_waypoints(name: str):
    """One of the small waypoint sets shipped in ``jaxkin/data``.

    Every set traces a house (drawn in one stroke, 8 edges) or a five-pointed
    star (closed), inside the reach of `jk.planar([1, 1])`:

    - ``"house_xy"`` (9, 2), ``"star_xy"`` (6, 2): workspace points, meters, for
      `play_through_workspace_waypoints` on any arm of unit links.
    - ``"house_2dof"``, ``"star_2dof"``: joint waypoints (radians) of
      `jk.planar([1, 1])` whose tip is at those points (elbow branch 0 of
      `jk.analytic.two_link`). The same angles draw the shape scaled by L on
      `jk.planar([L, L])`.
    - ``"house_3dof"``, ``"star_3dof"``: joint waypoints of `jk.planar([1, 1, 1])`
      whose tip is at those points with the tip angle ``"house_pose"`` /
      ``"star_pose"`` give.
    - ``"house_pose"``, ``"star_pose"`` (W, 3): ``[x, y, theta]`` tip poses for
      the 3-link arm.

    ``jaxkin/data/make_samples.py`` writes the files and checks them with
    `jk.analytic`.

    **Arguments:**

    - `name`: one of `sample_names()`.

    **Returns:**

    A JAX array of shape (W, n), as `load_waypoints` reads it.
    """
    names = sample_names()
    if not isinstance(name, str) or name not in names:
        raise JaxkinError(f"name: expected one of {names}, got {v.describe(name)}")
    with importlib.resources.as_file(_data_dir() / f"{name}.csv") as p:
        return load_waypoints(p)
