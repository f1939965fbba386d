"""`jaxkin demo`, the kinematics sections: rotation rows, Jacobian methods, sampled
velocities, static torques, inverse kinematics (the motions are in `motion`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ... import _kinematics as kin
from ... import analytic
from ..._ik.api import ik
from ..._model.planar import planar
from .report import Context, Section, float_dtype, machine_eps, num, sci, vec

# One compiled function per public call: the demo then compiles a handful of
# programs (cached on disk by the CLI) instead of dispatching hundreds of small ops.
_jacobians = jax.jit(kin.jacobians, static_argnames=("method",))
_end_effector = jax.jit(kin.end_effector)
_jacobian = jax.jit(kin.jacobian)
_joint_torques = jax.jit(kin.joint_torques)


# -- sections ---------------------------------------------------------------------------


def rrr_rotation_rows(ctx: Context) -> Section:
    """The omega rows of the RRR arm's Jacobians at q = 0 (unit links)."""
    arm = planar([1.0, 1.0, 1.0])
    q = jnp.zeros(3, float_dtype())
    jac = np.asarray(_jacobians(arm, q))  # (4, 3, 3): frame, (vx, vy, omega), joint
    x = np.asarray(kin.fk(arm, q))[:, 0]
    omega = jac[:, 2, :]
    # frame i is turned by joints 1..i+1 (the tip, frame 3, by all three)
    expected = np.tril(np.ones((4, 3)))
    names = ["frame 0 (joint 1)", "frame 1 (joint 2)", "frame 2 (joint 3)", "frame 3 (tip)"]
    rows = [(names[i], num(x[i]), *(num(w) for w in omega[i]), vec(expected[i])) for i in range(4)]
    ok = bool(np.array_equal(omega, expected))
    return Section(
        title="Rotation rows of the Jacobians: RRR arm, unit links, q = 0",
        intro=(
            "Row omega of J_i holds d(theta_i)/dq: how fast frame i turns per unit speed of "
            "each joint. Frame i sits at joint i+1 and turns with link i+1, so joints 1..i+1 "
            "turn it and the joints beyond it do not."
        ),
        headers=("frame", "x (m)", "dq1", "dq2", "dq3", "expected"),
        rows=rows,
        check="omega rows equal [1, 0, 0], [1, 1, 0], [1, 1, 1], [1, 1, 1] exactly",
        ok=ok,
        values={"omega_rows": omega, "expected": expected, "frame_x": x},
    )


def jacobian_methods(ctx: Context) -> Section:
    """Finite differences, autodiff and the closed form give the same Jacobians."""
    arm = planar([1.0, 1.0, 1.0])
    q = np.random.default_rng(0).uniform(-np.pi, np.pi, 3)
    q = jnp.asarray(q, float_dtype())
    jacs = {m: np.asarray(_jacobians(arm, q, method=m)) for m in ("analytic", "autodiff", "fd")}
    scale = 3.0  # the arm's reach: Jacobian entries are at most this large
    eps = machine_eps()
    # exact methods differ by rounding only; central differences by ~eps^(2/3) (step eps^(1/3))
    tol_exact = 100 * eps * scale
    tol_fd = 10 * eps ** (2 / 3) * scale
    pairs = [
        ("analytic", "autodiff", tol_exact),
        ("analytic", "fd", tol_fd),
        ("autodiff", "fd", tol_fd),
    ]
    rows, diffs = [], {}
    for a, b, tol in pairs:
        d = float(np.max(np.abs(jacs[a] - jacs[b])))
        diffs[f"{a}-{b}"] = d
        rows.append((f"{a} vs {b}", sci(d), sci(tol), "ok" if d <= tol else "FAIL"))
    ok = all(d <= tol for (_, _, tol), d in zip(pairs, diffs.values(), strict=True))
    return Section(
        title="Three Jacobian methods agree: RRR arm at a random q",
        intro=(
            f"q = {vec(np.asarray(q))} rad (seed 0). 'analytic' is the geometric closed form "
            "(v = z x (p_i - p_j), omega = 1 per revolute joint), 'autodiff' is JAX forward "
            "mode through fk, 'fd' is central differences (f(q+e) - f(q-e)) / 2e. The table "
            "gives the largest entry-wise difference over all four frames."
        ),
        headers=("methods", "max |difference|", "tolerance", "result"),
        rows=rows,
        check=(
            f"exact methods within {sci(tol_exact)} (rounding), "
            f"finite differences within {sci(tol_fd)} ({jnp.dtype(float_dtype()).name})"
        ),
        ok=ok,
        values={"q": np.asarray(q), "max_diff": diffs, "jacobians": jacs},
    )


def sample_velocities(ctx: Context) -> Section:
    """J(q) qdot equals the time derivative of the end-effector path."""
    arm = planar([1.0, 1.0, 1.0])
    duration, steps = 1.0, 101
    q_start = np.array([0.0, 0.3, 0.6])
    q_end = np.array([1.0, -0.4, 1.2])
    t = np.linspace(0.0, duration, steps)
    dt = t[1] - t[0]
    qd = (q_end - q_start) / duration  # a straight line in joint space: constant speed
    path_q = jnp.asarray(q_start + t[:, None] * qd, float_dtype())
    ee = np.asarray(_end_effector(arm, path_q), np.float64)  # (T, 3): x, y, theta
    jac = np.asarray(_jacobian(arm, path_q), np.float64)  # (T, 3, 3)
    v_jac = jac @ qd  # (T, 3)
    # central differences at the interior samples: error ~ dt^2 / 6 |p'''|
    v_num = (ee[2:] - ee[:-2]) / (2 * dt)
    diff = np.abs(v_jac[1:-1] - v_num)  # (T-2, 3)
    lin, ang = float(diff[:, :2].max()), float(diff[:, 2].max())
    speed = float(np.linalg.norm(v_jac[:, :2], axis=-1).max())
    # truncation dt^2/6 |p'''|, with |p'''| <= reach * |qd|_1^3, plus fk rounding / 2 dt
    tol = dt**2 / 6 * 3.0 * np.abs(qd).sum() ** 3 + 10 * machine_eps() * 3.0 / (2 * dt)
    ok = lin <= tol and ang <= tol
    shown = range(10, steps - 1, 20)  # t = 0.1, 0.3, ..., 0.9 s
    rows = [(num(t[k]), vec(v_jac[k]), vec(v_num[k - 1]), sci(diff[k - 1].max())) for k in shown]
    return Section(
        title="Sample velocities: J(q) qdot along a joint path vs the path's derivative",
        intro=(
            f"The RRR arm (unit links) moves in a straight line in joint space from "
            f"q = {vec(q_start)} to {vec(q_end)} rad in {num(duration)} s ({steps} samples, "
            f"dt = {num(dt)} s), so qdot = {vec(qd)} rad/s. At each sample the Jacobian "
            "predicts the tip velocity J(q) qdot = (vx, vy, omega); differentiating the tip "
            "path (x, y, theta) numerically with central differences gives it independently. "
            f"A few samples are shown; the check covers all {steps - 2} interior samples "
            f"(peak tip speed {num(speed)} m/s)."
        ),
        headers=("t (s)", "J(q) qdot", "d/dt (x, y, theta)", "max |difference|"),
        rows=rows,
        check=(
            f"max difference {sci(lin)} m/s (linear), {sci(ang)} rad/s (angular), "
            f"within {sci(tol)} (central-difference error at this dt)"
        ),
        ok=ok,
        values={
            "t": t,
            "q": np.asarray(path_q),
            "qd": qd,
            "v_jacobian": v_jac,
            "v_numeric": v_num,
            "max_diff_linear": lin,
            "max_diff_angular": ang,
            "peak_speed": speed,
        },
    )


def static_torques(ctx: Context) -> Section:
    """Torques that hold a force at the tip of a 10R arm: J^T F vs the lever arms."""
    n, length = 10, 5.0
    arm = planar([length] * n)
    q = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.0, -0.1, -0.2, -0.3, -0.4])
    force = np.array([0.0, 5.0])
    tau = np.asarray(
        _joint_torques(arm, jnp.asarray(q, float_dtype()), jnp.asarray(force, float_dtype()))
    )
    # independent: joint positions from the summed angles, torque = lever arm x force
    theta = np.cumsum(q)
    links = length * np.stack([np.cos(theta), np.sin(theta)], -1)
    joints = np.concatenate([np.zeros((1, 2)), np.cumsum(links, 0)])  # (n+1, 2), last = tip
    lever = joints[-1] - joints[:-1]
    tau_ref = lever[:, 0] * force[1] - lever[:, 1] * force[0]
    diff = np.abs(tau - tau_ref)
    tol = 100 * machine_eps() * length * n * float(np.linalg.norm(force))
    rows = [(str(i + 1), num(q[i]), num(tau[i]), num(tau_ref[i]), sci(diff[i])) for i in range(n)]
    return Section(
        title="Joint torques for a tip force: 10R arm, links of 5 m, F = [0, 5] N",
        intro=(
            "Holding a force F at the tip takes the torques tau = J^T F (J the tip's linear "
            "Jacobian). Independently, joint i feels the moment of F about itself: "
            "tau_i = (p_tip - p_i) x F, with the joint positions p_i summed from the link "
            "vectors in NumPy."
        ),
        headers=("joint", "q (rad)", "J^T F (N m)", "(p_tip - p_i) x F (N m)", "|difference|"),
        rows=rows,
        check=f"max difference {sci(diff.max())} within {sci(tol)}",
        ok=bool(diff.max() <= tol),
        values={"q": q, "force": force, "tau": tau, "tau_reference": tau_ref},
    )


def inverse_kinematics(ctx: Context) -> Section:
    """The course's 2R example: gradient descent, Levenberg-Marquardt and the closed form."""
    arm = planar([1.0, 1.0])
    dt = float_dtype()
    q0 = jnp.asarray([np.pi / 4, np.pi / 2], dt)
    goal = np.array([-np.sqrt(2.0), np.sqrt(2.0)])
    expected = np.array([3 * np.pi / 4, 0.0])
    rows, values, ok = [], {}, True
    for method, tol in (("gd", 1e-3), ("lm", 1e-4 if dt == jnp.float32 else 1e-6)):
        res = ik(arm, jnp.asarray(goal, dt), q0, method=method)
        tip = np.asarray(_end_effector(arm, res.q))[:2]
        err = float(np.linalg.norm(tip - goal))
        ok &= bool(res.success) and err <= tol
        rows.append((method, vec(np.asarray(res.q)), str(int(res.iterations)), sci(err)))
        values[method] = {"q": np.asarray(res.q), "error": err, "iterations": int(res.iterations)}
    sols, valid = analytic.two_link(jnp.asarray(goal, dt), 1.0, 1.0)
    for b in range(2):
        tip = np.asarray(_end_effector(arm, sols[b]))[:2]
        err = float(np.linalg.norm(tip - goal))
        ok &= bool(valid[b]) and err <= 1e-4
        rows.append((f"closed form, branch {b}", vec(np.asarray(sols[b])), "-", sci(err)))
    values["analytic"] = np.asarray(sols)
    return Section(
        title="Inverse kinematics: 2R arm, unit links, from [pi/4, pi/2] to [-sqrt2, sqrt2]",
        intro=(
            "The goal is at full reach, so the answer [3pi/4, 0] is a singular configuration. "
            "Gradient descent (the course's method, step sizes chosen automatically) and "
            "Levenberg-Marquardt both get there; the closed form gives both elbow branches, "
            "which coincide at full reach. Errors are |fk(q) - goal|."
        ),
        headers=("method", "q (rad)", "iterations", "tip error (m)"),
        rows=rows,
        check=f"gd within 1e-3 m, lm within its tolerance; expected q = {vec(expected)}",
        ok=bool(ok),
        values=values,
    )


SECTIONS = (
    rrr_rotation_rows,
    jacobian_methods,
    sample_velocities,
    static_torques,
    inverse_kinematics,
)
