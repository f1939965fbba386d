"""The real-hardware seam: play a trajectory on a HEBI arm through ``hebi-py``.

``hebi`` (the ``hebi-py`` package) is imported only here and only when asked
for. Nothing in jaxkin imitates hardware: without the package, or when no module
answers the lookup within the timeout, the call raises `JaxkinError` saying
what it looked for.

The loop runs on the host at the trajectory's rate. At tick k it waits for the
tick time, reads the group's feedback (position, velocity, effort) into row k
of the log and then sends the position command ``q_cmd[k]``, so row k holds the
state measured before the command it is compared with, as in `jk.sim.replay`.
The modules run their own position controllers; `tau` is the effort they
report (measured, not commanded).
"""

from __future__ import annotations

import time

import jax.numpy as jnp
import numpy as np

from .. import _validate as v
from .._errors import JaxkinError
from .._kinematics import end_effector
from .._model.chain import check_chain
from ..traj._log import Replay

#: seconds to wait for the modules to answer the lookup, by default
LOOKUP_TIMEOUT = 5.0
#: radians (meters for prismatic joints): the largest distance between the arm
#: and the trajectory's first sample that the player accepts before moving
MAX_START_ERROR = 0.1


def _ids(family, names, dof: int | None):
    """(families list, names list) as `hebi.Lookup.get_group_from_names` takes them."""
    if family is None or names is None:
        raise JaxkinError(
            "use_simulator=False drives a HEBI arm: pass family= (str) and names= "
            f"(one module name per joint), got family={family!r}, names={names!r}"
        )
    if isinstance(names, str):
        names = [names]
    if not isinstance(names, list | tuple) or not all(isinstance(s, str) and s for s in names):
        raise JaxkinError(f"names: expected a list of module names (str), got {names!r}")
    if dof is not None and len(names) != dof:
        raise JaxkinError(
            f"names: expected one module name per joint ({dof}), got {len(names)}: {list(names)}"
        )
    families = [family] if isinstance(family, str) else family
    if (
        not isinstance(families, list | tuple)
        or not all(isinstance(s, str) and s for s in families)
        or len(families) not in (1, len(names))
    ):
        raise JaxkinError(f"family: expected a family name (str) or one per module, got {family!r}")
    return list(families), list(names)


def _looked_for(families, names) -> str:
    return f"family {families[0]!r}" if len(families) == 1 else f"families {families}"


def _import_hebi(families, names):
    try:
        import hebi
    except ImportError as exc:
        missing = getattr(exc, "name", None) == "hebi"
        raise JaxkinError(
            "use_simulator=False needs the HEBI Python API (pip install hebi-py), which is "
            + ("not installed" if missing else f"installed but does not import ({exc})")
            + f"; it would look up modules {names} of {_looked_for(families, names)}"
        ) from None
    return hebi


def connect(family, names, *, timeout=LOOKUP_TIMEOUT, dof=None):
    """Look up a group of HEBI modules by family and names.

    **Arguments:**

    - `family`: the modules' family (str), or one family per module.
    - `names`: the module names, one per joint, from base to tip.
    - `timeout`: seconds to wait for all the modules to answer.
    - `dof`: if given, the number of joints the names must match.

    **Returns:**

    A ``hebi`` Group of ``len(names)`` modules.

    Raises `JaxkinError` when ``hebi-py`` is not installed or no matching group
    answers within `timeout` (the message names the family, the names and the
    modules that did answer).
    """
    families, names = _ids(family, names, dof)
    if isinstance(timeout, bool) or not isinstance(timeout, int | float) or not timeout > 0:
        raise JaxkinError(f"timeout: expected seconds > 0, got {v.describe(timeout)}")
    hebi = _import_hebi(families, names)
    lookup = hebi.Lookup()
    deadline = time.monotonic() + float(timeout)
    group = None
    while group is None:
        left_ms = int(1000 * (deadline - time.monotonic()))
        if left_ms <= 0:
            break
        # the lookup's module list fills in over the first second or two: ask again until then
        group = lookup.get_group_from_names(families, names, timeout_ms=min(left_ms, 500))
    if group is None:
        try:
            seen = [f"{e.family}/{e.name}" for e in lookup.entrylist]
        except Exception:  # the listing is only a hint for the message
            seen = []
        raise JaxkinError(
            f"no HEBI modules {names} of {_looked_for(families, names)} answered within "
            f"{timeout} s (modules seen on the network: {seen or 'none'})"
        )
    return group


def _feedback(hebi, group, fbk, timeout_s: float, what: str):
    got = group.get_next_feedback(timeout_ms=max(1, int(1000 * timeout_s)), reuse_fbk=fbk)
    if got is None:
        raise JaxkinError(f"the HEBI modules sent no feedback within {timeout_s:.3g} s ({what})")
    return got


def current_position(group, *, timeout=1.0):
    """The joint positions (n,) the modules report now (radians or meters)."""
    import hebi

    fbk = hebi.GroupFeedback(group.size)
    got = _feedback(hebi, group, fbk, timeout, "reading the arm's position")
    return np.array(got.position, dtype=np.float64)


def _ee_position(chain, q):
    return chain.position(end_effector(chain, q))


def play(chain, trajectory, group, *, max_start_error=MAX_START_ERROR):
    """Send a trajectory's positions to a HEBI group at its rate and log the feedback.

    **Arguments:**

    - `chain`: the arm's chain (`jk.planar` or `jk.load`), used for the logged
      end-effector paths; its joints map to the group's modules in order.
    - `trajectory`: one `Trajectory` (T >= 2 samples, equally spaced in `t`).
    - `group`: from `connect`.
    - `max_start_error`: the largest |q_arm - q[0]| accepted before moving, so
      the arm never jumps to a trajectory that starts somewhere else.

    **Returns:**

    A `Replay` (t, q_cmd, q, qd, tau, ee, ee_cmd; tau_limit inf).
    """
    import hebi

    q_cmd = np.asarray(trajectory.q, dtype=np.float64)
    t = np.asarray(trajectory.t, dtype=np.float64)
    if q_cmd.ndim != 2 or t.shape != q_cmd.shape[:1] or len(t) < 2:
        raise JaxkinError(
            "trajectory: expected one trajectory of T >= 2 samples (no batch on hardware), "
            f"got q of shape {q_cmd.shape}"
        )
    n = chain.dof
    if q_cmd.shape[1] != n or group.size != n:
        raise JaxkinError(
            f"trajectory: expected {n} joints like the chain and the HEBI group "
            f"({group.size} modules), got q of shape {q_cmd.shape}"
        )
    dt = float(t[1] - t[0])
    fbk = hebi.GroupFeedback(n)
    cmd = hebi.GroupCommand(n)
    group.feedback_frequency = 1.0 / dt
    here = np.array(_feedback(hebi, group, fbk, 1.0, "before moving").position)
    gap = float(np.max(np.abs(here - q_cmd[0])))
    if not gap <= max_start_error:
        raise JaxkinError(
            f"trajectory: starts {gap:.3g} from where the arm is ({here.tolist()}), more than "
            f"max_start_error={max_start_error}; start it from the arm's configuration"
        )
    q, qd, tau = (np.empty_like(q_cmd) for _ in range(3))
    t0 = time.perf_counter()
    for k in range(len(t)):
        wait = t0 + (t[k] - t[0]) - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        got = _feedback(hebi, group, fbk, max(10 * dt, 0.1), f"tick {k} of {len(t)}")
        q[k], qd[k], tau[k] = got.position, got.velocity, got.effort
        cmd.position = q_cmd[k]
        group.send_command(cmd)
    dtype = v.float_dtype()
    q_j, q_cmd_j = jnp.asarray(q, dtype), jnp.asarray(q_cmd, dtype)
    return Replay(
        t=jnp.asarray(t, dtype),
        q_cmd=q_cmd_j,
        q=q_j,
        qd=jnp.asarray(qd, dtype),
        tau=jnp.asarray(tau, dtype),
        ee=_ee_position(chain, q_j),
        ee_cmd=_ee_position(chain, q_cmd_j),
        tau_limit=jnp.full((n,), jnp.inf, dtype),
    )


def replay_hebi(
    chain, trajectory, *, family, names, timeout=LOOKUP_TIMEOUT, max_start_error=MAX_START_ERROR
):
    """Play a trajectory on a real HEBI arm and log what it did (``hebi-py`` needed).

    **Arguments:**

    - `chain`: the arm's chain; joint i is module ``names[i]``.
    - `trajectory`: one `Trajectory`, starting where the arm is (within
      `max_start_error`, radians or meters).
    - `family`, `names`: the modules to look up (`connect`).
    - `timeout`: seconds to wait for the modules to answer.

    **Returns:**

    A `Replay`, like `jk.sim.replay`'s (tau is the measured effort).
    """
    check_chain(chain)
    group = connect(family, names, timeout=timeout, dof=chain.dof)
    return play(chain, trajectory, group, max_start_error=max_start_error)
