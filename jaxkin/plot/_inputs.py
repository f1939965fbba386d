"""Host-side checks for the plots: every input becomes a float64 NumPy array once, here."""

from __future__ import annotations

from typing import NamedTuple

import jax
import numpy as np

from .._errors import JaxkinError
from .._kinematics import fk, jacobian
from .._model.chain import check_chain
from .._validate import check_finite

# One compiled program per chain and padded length (see `_padded`), instead of the
# dozens of small eager compiles a new length costs otherwise.
_fk = jax.jit(fk)
_jacobian = jax.jit(jacobian)

REPLAY_FIELDS = ("t", "q_cmd", "q", "qd", "tau", "ee", "ee_cmd", "tau_limit")

#: the largest |value| a plot takes: float64 still resolves 0.1 there, while larger
#: angles overflow float32 fk and matplotlib's axis arithmetic
PLOT_BOUND = 1e15


def array(x, name: str, *, finite: bool = True) -> np.ndarray:
    """`x` as a float64 NumPy array; non-numeric or (if `finite`) NaN/inf data, or values
    beyond +-`PLOT_BOUND`, raise."""
    try:
        arr = np.asarray(x)
    except (TypeError, ValueError) as exc:
        raise JaxkinError(
            f"{name}: expected a numeric array, got {type(x).__name__} ({exc})"
        ) from None
    if arr.dtype.kind not in "fiu":
        raise JaxkinError(f"{name}: expected a real array, got dtype {arr.dtype}")
    arr = arr.astype(np.float64)
    if finite:
        check_finite(arr, name)
        big = np.abs(arr) > PLOT_BOUND
        if big.any():
            first = tuple(int(i) for i in np.argwhere(big)[0])
            raise JaxkinError(
                f"{name}: expected values within +-{PLOT_BOUND:g} to plot, got {arr[first]:g} "
                f"at index {first} ({int(big.sum())} of {arr.size} beyond)"
            )
    return arr


def positive_int(x, name: str) -> int:
    if isinstance(x, bool) or not isinstance(x, int | np.integer) or x < 1:
        raise JaxkinError(f"{name}: expected a positive int, got {x!r}")
    return int(x)


class Motion(NamedTuple):
    """One joint motion: `t` (T,) (sample indices when `timed` is False), `q` and `qd` (T, n)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray | None
    timed: bool


def _is_trajectory(x) -> bool:
    return all(hasattr(x, f) for f in ("t", "q", "qd", "qdd"))


def motion(chain, Q, t=None, qd=None, *, min_steps: int = 1) -> Motion:
    """Check a motion given as a (T, n) array or a `jk.traj.Trajectory` (its t and qd)."""
    check_chain(chain)
    n = chain.dof
    if _is_trajectory(Q):
        for given, name in ((t, "t"), (qd, "qd")):
            if given is not None:
                raise JaxkinError(f"{name}: the Trajectory passed as Q has its own {name}")
        t, qd, Q = Q.t, Q.qd, Q.q
    q = array(Q, "Q")
    if q.ndim != 2 or q.shape[1] != n or q.shape[0] < min_steps:
        hint = "; plot one motion of a batch, e.g. Q[0]" if q.ndim == 3 else ""
        raise JaxkinError(
            f"Q: expected shape (T, {n}) with T >= {min_steps} for a chain of {n} joints, "
            f"got shape {q.shape}{hint}"
        )
    steps = q.shape[0]
    if qd is not None:
        qd = array(qd, "qd")
        if qd.shape != q.shape:
            raise JaxkinError(f"qd: expected the shape of Q, {q.shape}, got {qd.shape}")
    if t is None:
        return Motion(np.arange(steps, dtype=np.float64), q, qd, False)
    t = array(t, "t")
    if t.shape != (steps,):
        raise JaxkinError(f"t: expected shape ({steps},), one time per row of Q, got {t.shape}")
    if steps > 1 and not np.all(np.diff(t) > 0):
        raise JaxkinError("t: expected strictly increasing times (seconds)")
    return Motion(t, q, qd, True)


def _padded(f, chain, q: np.ndarray) -> np.ndarray:
    """`f(chain, q)` for (T, n) `q`, computed on T rounded up to a power of two (>= 16)."""
    steps = len(q)
    size = max(16, 1 << (steps - 1).bit_length())
    q = np.concatenate([q, np.repeat(q[-1:], size - steps, axis=0)])
    return np.asarray(f(chain, q))[:steps]


def frame_points(chain, q: np.ndarray) -> np.ndarray:
    """(T, P, d) points to draw an arm through: the base, then the frame origins in the
    chain's `draw_order` (a serial chain: its n+1 frames, P = n+2; a tree: every branch)."""
    frames = _padded(_fk, chain, q)
    pos, base = np.asarray(chain.position(frames)), chain.base_position()
    base = np.broadcast_to(base, (*pos.shape[:-2], 1, pos.shape[-1]))
    return np.concatenate([base, pos], axis=-2)[:, np.asarray(chain.draw_order()) + 1]


def ee_jacobian(chain, q: np.ndarray) -> np.ndarray:
    """(T, task_dim, n) end-effector Jacobians."""
    return _padded(_jacobian, chain, q)


def replay_arrays(rep, index) -> dict[str, np.ndarray]:
    """The fields of one (T-long) replay; `index` picks one of a batch."""
    missing = [f for f in REPLAY_FIELDS if not hasattr(rep, f)]
    if missing:
        raise JaxkinError(
            f"rep: expected a jk.sim.Replay (fields {', '.join(REPLAY_FIELDS)}), "
            f"got {type(rep).__name__}"
        )
    # tau_limit may be inf (unlimited); NaN is checked below
    data = {f: array(getattr(rep, f), f"rep.{f}", finite=f != "tau_limit") for f in REPLAY_FIELDS}
    if data["q"].ndim == 3:
        size = data["q"].shape[0]
        if isinstance(index, bool) or not isinstance(index, int | np.integer):
            raise JaxkinError(f"index: expected an int, got {index!r}")
        if not -size <= index < size:
            raise JaxkinError(f"index: expected an index into a batch of {size}, got {index}")
        # a field shared by the batch (t, tau_limit) may come without the batch axis
        data = {
            f: a[index] if a.ndim > (1 if f in ("t", "tau_limit") else 2) else a
            for f, a in data.items()
        }
    elif index != 0:
        raise JaxkinError(f"index: rep is a single replay, so index must be 0, got {index!r}")
    if data["q"].ndim != 2:
        raise JaxkinError(f"rep.q: expected shape (T, n), got {data['q'].shape}")
    steps, n = data["q"].shape
    d = data["ee"].shape[-1] if data["ee"].ndim == 2 and data["ee"].shape[-1] == 3 else 2
    want = {"t": (steps,), "q_cmd": (steps, n), "qd": (steps, n), "tau": (steps, n)}
    want |= {"ee": (steps, d), "ee_cmd": (steps, d), "tau_limit": (n,)}
    for f, shape in want.items():
        if data[f].shape != shape:
            raise JaxkinError(
                f"rep.{f}: expected shape {shape} to match rep.q {data['q'].shape}, "
                f"got {data[f].shape}"
            )
    lim = data["tau_limit"]
    if np.isnan(lim).any() or (lim <= 0).any():
        raise JaxkinError(f"rep.tau_limit: expected positive limits (inf: none), got {lim}")
    return data
