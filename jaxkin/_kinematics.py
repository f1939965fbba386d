"""Forward kinematics, Jacobians (finite differences, autodiff, closed form) and torques.

Every function takes a chain (`PlanarChain`, `SpatialChain`, `SpatialTree`) and joint values of
shape (..., n), and broadcasts over the leading axes. The chain supplies the
kernels (``_frames``, ``_jacobians``, ``_end_effector``) and the pose arithmetic of
`jaxkin._model.chain.Chain`; everything here is built on them, so every kind of model
shares one code path.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from . import _device, _fk_fused
from . import _validate as v
from ._errors import JaxkinError
from ._model.chain import check_chain

METHODS = ("analytic", "autodiff", "fd")


def fk(chain, q):
    """Poses of all n+1 frames.

    **Arguments:**

    - `chain`: a chain from `jk.planar` or `jk.load`.
    - `q`: (..., n) joint values (rad for R joints, m for P joints).

    **Returns:** planar: (..., n+1, 3) poses [x, y, theta]; spatial: (..., n+1, 4, 4)
    homogeneous transforms in the base frame. Frame i < n sits at joint i+1 and moves
    with link i+1; frame n is the end effector. A tree (`jk.SpatialTree`): (..., F, 4, 4),
    one frame per tree joint then the k end effectors (``robot.frame_names``).

    On one NVIDIA GPU (compute capability 8.0 or newer), a serial chain's `fk`,
    `end_effector`, `jacobian` and `jacobians` (analytic) each run as one fused kernel
    that reads q once and writes the result once; their derivatives are those of XLA's
    program, which ``JAXKIN_FK_KERNEL=xla`` selects instead (read at each call, or when
    the caller's program is traced). Where the kernel cannot be built, a call outside
    any trace warns and gives XLA's program, which serves from then on.
    """
    check_chain(chain)
    q = v.joint_config(chain, q)
    return _route(lambda fused: _frames(chain, q, fused), chain, q)


def end_effector(chain, q):
    """Pose of the end effector: planar (..., 3) [x, y, theta]; spatial (..., 4, 4); a
    tree's k end effectors (..., k, 4, 4)."""
    check_chain(chain)
    q = v.joint_config(chain, q)
    return _route(lambda fused: _end_effector(chain, q, fused), chain, q)


# The kernels run jitted, also when called eagerly: one compile per chain structure, shape
# and dtype, then cached. Op by op, every eager call re-traced and re-compiled the spatial
# kernel's `lax.scan` (its body is a fresh closure each time) and dispatched dozens of ops.
# Under an outer `jit` these inline. On a GPU, a serial chain's fk, end effector and
# analytic Jacobians are one fused kernel each (`jaxkin._fk_fused`), where `fused`
# (static, so that a kernel that cannot be built has a program without it: `_route`).
@partial(jax.jit, static_argnames=("fused",))
def _frames(chain, q, fused):
    return _fk_fused.run(chain, q, "frames") if fused else chain._frames(q)


@partial(jax.jit, static_argnames=("fused",))
def _end_effector(chain, q, fused):
    return _fk_fused.run(chain, q, "ee") if fused else chain._end_effector(q)


@jax.jit
def _ee_jacobian(chain, q):
    return _fk_fused.run(chain, q, "jacobian")


@partial(jax.jit, static_argnames=("method", "eps", "fused"))
def _jacobians(chain, q, method, eps, fused=False):
    if method == "analytic":
        return _fk_fused.run(chain, q, "jacobians") if fused else chain._jacobians(q)
    if method == "autodiff":
        return _jacobians_autodiff(chain, q)
    return _jacobians_fd(chain, q, eps)


def _default_eps(dtype) -> float:
    # central differences: truncation ~ eps^2, rounding ~ machine_eps / eps
    return float(np.finfo(dtype).eps ** (1.0 / 3.0))


def _check_eps(eps):
    """The finite-difference step as a Python float (None stays None)."""
    if eps is None:
        return None
    if isinstance(eps, bool) or v.is_tracer(eps):
        raise JaxkinError(f"eps: expected a positive finite number (static), got {v.describe(eps)}")
    try:
        value = float(eps)
    except (TypeError, ValueError):
        raise JaxkinError(
            f"eps: expected a positive finite number, got {v.describe(eps)}"
        ) from None
    if not (np.isfinite(value) and value > 0):
        raise JaxkinError(f"eps: expected a positive finite number, got {value}")
    return value


def _jacobians_fd(chain, q, eps):
    n = chain.dof
    mid = chain._frames(q)
    # Step in the dtype the frames are computed in (a float32 q on a float64 chain is
    # computed in float64): a float32 step would add float32 rounding to every column.
    q = q.astype(mid.dtype)
    eps = _default_eps(q.dtype) if eps is None else eps
    # At large |q| (float32: |q| > 1e4) q +- eps rounds to q, or to a step far from eps:
    # the step grows to a few units in the last place of q, and the difference is
    # divided by the step actually taken (so a rounded step costs no accuracy).
    h = jnp.maximum(eps, 4.0 * jnp.finfo(q.dtype).eps * jnp.abs(q))[..., None, :]
    eye = jnp.eye(n, dtype=q.dtype)
    q_plus = q[..., None, :] + h * eye  # (..., n, n): row j steps joint j
    q_minus = q[..., None, :] - h * eye
    taken = jnp.sum((q_plus - q_minus) * eye, -1)  # (..., n), 2h up to rounding
    plus = chain._frames(q_plus)  # (..., n, n+1, ...)
    minus = chain._frames(q_minus)
    diff = chain.pose_difference(plus, minus)
    pose_axes = (None,) * len(chain.pose_shape)
    mid = jnp.expand_dims(mid, -2 - len(chain.pose_shape))  # (..., 1, n+1, *pose)
    per_col = taken[(..., None) + pose_axes]
    cols = chain.twist_rows(mid, diff / per_col)  # (..., n, n+1, task)
    return jnp.moveaxis(cols, -3, -1)


def _jacobians_autodiff(chain, q):
    n = chain.dof
    batch = q.shape[:-1]
    flat = q.reshape((-1, n))
    frames = chain._frames(flat)
    dframes = jax.vmap(jax.jacfwd(chain._frames))(flat)  # (B, n+1, ..., n)
    dframes = jnp.moveaxis(dframes, -1, 1)  # (B, n, n+1, ...)
    cols = chain.twist_rows(frames[:, None], dframes)
    jac = jnp.moveaxis(cols, 1, -1)
    return jac.reshape(batch + jac.shape[1:])


def jacobians(chain, q, *, method="analytic", eps=None):
    """Jacobians of all n+1 frames.

    **Arguments:**

    - `chain`, `q`: as for `fk`; `q` is (..., n).
    - `method`: ``"analytic"`` (geometric, closed form), ``"autodiff"`` (JAX forward
      mode) or ``"fd"`` (central differences ``(f(q+e) - f(q-e)) / 2e``).
    - `eps`: the finite-difference step; default ``machine_eps ** (1/3)`` of q's dtype.
      Where ``|q|`` is so large that ``q +- eps`` would round (float32: ``|q| > 1e4``),
      the step is ``4 |q| machine_eps``; the difference is divided by the step taken.

    **Returns:** planar: (..., n+1, 3, n) with rows (vx, vy, omega); spatial:
    (..., n+1, 6, n) with rows (v, omega) in the base frame, v being the velocity of the
    frame's origin. For the rotation rows, fd and autodiff differentiate the frame angle
    (planar) or the rotation matrix mapped to angular velocity, ``vee(dR R^T)``.
    """
    check_chain(chain)
    q = v.joint_config(chain, q)
    eps = _check_eps(eps)
    if method not in METHODS:
        raise JaxkinError(f"method: expected one of {METHODS}, got {method!r}")
    if method != "analytic":
        return _jacobians(chain, q, method, eps)
    return _route(lambda fused: _jacobians(chain, q, method, eps, fused), chain, q)


def _route(call, chain, q):
    """`call(fused)`, `fused` whether the GPU kernel serves `chain` at `q`
    (`jaxkin._fk_fused.applies`); where the defaults chose it and it cannot be built, a
    top-level call falls back to XLA's program (`jaxkin._device.kernel_or_xla`)."""
    fused = _fk_fused.applies(chain, q)
    if fused and _fk_fused.by_default() and _device.top_level():
        return _device.kernel_or_xla(call, stacklevel=3)  # warns at the public's caller
    return call(fused)


def jacobian(chain, q, *, frame=None, method="analytic", eps=None):
    """The Jacobian of one frame: (..., 3, n) planar, (..., 6, n) spatial.

    `frame`: a frame index (negative counts from the end); None (the default): the end
    effector, or for a tree every end effector, (..., k, 6, n), with zero columns for
    the joints off an end effector's path.
    """
    check_chain(chain)
    if frame is None and chain.ee_shape:
        k = int(np.prod(chain.ee_shape))
        return jacobians(chain, q, method=method, eps=eps)[..., chain.frame_count - k :, :, :]
    i = v.frame_index(chain, -1 if frame is None else frame)
    if method == "analytic" and i == chain.frame_count - 1:
        q = v.joint_config(chain, q)
        _check_eps(eps)

        def call(fused):  # the end effector's alone, by the GPU kernel
            if fused:
                return _ee_jacobian(chain, q)
            return _jacobians(chain, q, method, None)[..., i, :, :]  # checked above

        return _route(call, chain, q)
    return jacobians(chain, q, method=method, eps=eps)[..., i, :, :]


def joint_torques(chain, q, wrench, *, frame=None, method="analytic"):
    """Joint torques that balance a wrench applied at a frame: tau = J^T w.

    **Arguments:**

    - `chain`, `q`: as for `fk`; `q` is (..., n).
    - `wrench`: planar (..., 2) force (fx, fy) or (..., 3) (fx, fy, mz); spatial (..., 3)
      force or (..., 6) (fx, fy, fz, mx, my, mz), in the base frame, N and N m. For a
      tree with the default `frame`, one per end effector: (..., k, 3) or (..., k, 6).
    - `frame`: where the wrench acts (default the end effector, or a tree's end
      effectors, tau = sum_i J_i^T w_i); `method` as in `jacobians`.

    **Returns:** (..., n) joint torques (N m for R joints, N for P joints).
    """
    check_chain(chain)
    w = v.as_float(wrench, "wrench")
    v.check_last_dim(w, "wrench", chain.wrench_sizes, "(force, or force and moment)")
    ee = chain.ee_shape if frame is None else ()
    if w.shape[w.ndim - 1 - len(ee) : -1] != ee:
        sizes = " or ".join(f"(..., {', '.join(map(str, ee + (s,)))})" for s in chain.wrench_sizes)
        raise JaxkinError(
            f"wrench: expected shape {sizes}, one wrench per end effector, got shape "
            f"{tuple(w.shape)}"
        )
    q = v.joint_config(chain, q)
    lead = w.shape[: w.ndim - 1 - len(ee)]
    try:
        jnp.broadcast_shapes(q.shape[:-1], lead)
    except ValueError:
        raise JaxkinError(
            f"wrench: expected leading (batch) axes that broadcast against q's "
            f"{tuple(q.shape[:-1])}, got shape {tuple(w.shape)}"
        ) from None
    jac = jacobian(chain, q, frame=frame, method=method)
    rows = jac[..., : w.shape[-1], :]
    k = int(np.prod(ee))  # -1 would not do: an empty batch leaves it undetermined
    rows = rows.reshape(q.shape[:-1] + (k,) + rows.shape[-2:])  # (..., K, m, n)
    w = w.astype(rows.dtype).reshape(lead + (k, w.shape[-1]))  # (..., K, m)
    return jnp.einsum("...kmn,...km->...n", rows, w)
