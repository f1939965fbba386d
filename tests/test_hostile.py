"""Hostile input for every public function of the core: models, kinematics, IK, analytic.

Each odd input gives either a `JaxkinError` whose message starts with the argument's
name, or a documented result, checked against an independent reference:

- empty batches (0, n) give empty results of the documented shapes, never an error;
- integer arrays and nested lists give the numbers of the float array;
- half precision (float16, bfloat16) is computed in float32;
- bool, complex and string arrays raise;
- a NaN or inf joint value gives non-finite fk, Jacobians and torques for that batch
  element only (NaN in, NaN out; the other elements are exact);
- a NaN or inf target gives `success=False` with a finite `q`; the other targets of the
  batch are solved as if alone;
- huge values (1e6 m) and zero-length links give finite results that match closed forms.

The tables share a few shapes, so the jitted functions compile once per chain.
"""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from oracles import ARM5, MODELS

import jaxkin as jk
import jaxkin._validate


@pytest.fixture(scope="module")
def chains():
    return {
        "planar": jk.planar([1.0, 0.5, 0.25], "RPR", offsets=[0.1, -0.2, 0.3]),
        "spatial": jk.load(ARM5, ee="tool"),
    }


def raises(argument, *fragments):
    # a message about several arguments names them all: "l3, d_min: ..."
    pattern = "^" + argument + "[:,]" + "".join(f"(?=.*{f})" for f in fragments)
    return pytest.raises(jk.JaxkinError, match=pattern)


# -- kinematics: one jitted function gives every public kinematic quantity ---------------


def _all(chain, q, wrench):
    out = {
        "fk": jk.fk(chain, q),
        "end_effector": jk.end_effector(chain, q),
        "jacobian": jk.jacobian(chain, q, frame=1),
        "joint_torques": jk.joint_torques(chain, q, wrench),
    }
    # (autodiff is the forward-mode derivative of the same fk: test_properties)
    for m in ("analytic", "fd"):
        out[f"jacobians_{m}"] = jk.jacobians(chain, q, method=m)
    return out


ALL = jax.jit(_all)


def _wrench(chain):
    return np.arange(1.0, chain.task_dim + 1)


def _good_q(chain):
    return np.linspace(0.3, -0.2, chain.dof)


@pytest.mark.parametrize("kind", ["planar", "spatial"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("joint", [0, -1])
def test_non_finite_q_stays_in_its_batch_element(chains, kind, bad, joint):
    chain = chains[kind]
    q = np.stack([_good_q(chain), _good_q(chain)])
    q[1, joint] = bad
    out = ALL(chain, q, _wrench(chain))
    ref = ALL(chain, q[:1].repeat(2, 0), _wrench(chain))  # good elements only, same shapes
    for name, value in out.items():
        value = np.asarray(value)
        np.testing.assert_array_equal(value[0], np.asarray(ref[name])[0], err_msg=name)
        if name == "jacobian" and joint == -1 and np.all(np.isfinite(value[1])):
            # frame 1 does not move with the last joint: then it must be the exact value
            np.testing.assert_array_equal(value[1], value[0])
            continue
        # NaN in, NaN out: the bad element does not pass for a configuration
        assert not np.all(np.isfinite(value[1])), name


@pytest.mark.parametrize("kind", ["planar", "spatial"])
def test_empty_batch_gives_empty_results(chains, kind):
    chain = chains[kind]
    n, k = chain.dof, chain.task_dim
    pose = (3,) if isinstance(chain, jk.PlanarChain) else (4, 4)
    want = {
        "fk": (n + 1, *pose),
        "end_effector": pose,
        "jacobian": (k, n),
        "joint_torques": (n,),
        **{f"jacobians_{m}": (n + 1, k, n) for m in ("analytic", "fd")},
    }
    for batch in [(0,), (2, 0)]:
        # the shapes of everything (traced, not compiled: compiles cost seconds each)
        out = jax.eval_shape(_all, chain, np.zeros(batch + (n,)), _wrench(chain))
        for name, value in out.items():
            assert value.shape == batch + want[name], name
    # and real runs, eagerly, of the kernels everything else is built on
    assert jk.fk(chain, np.zeros((0, n))).shape == (0, *want["fk"])
    assert jk.jacobians(chain, np.zeros((0, n))).shape == (0, *want["jacobians_analytic"])
    # an empty batch of wrenches against one configuration
    assert jk.joint_torques(chain, np.zeros(n), np.zeros((0, k))).shape == (0, n)


@pytest.mark.parametrize("kind", ["planar", "spatial"])
def test_ints_lists_and_half_precision(chains, kind):
    chain = chains[kind]
    q_float = np.array([1.0, 0.0, -1.0, 2.0, 0.0][: chain.dof])
    fk = np.asarray(jk.fk(chain, q_float))
    tau = np.asarray(jk.joint_torques(chain, q_float, _wrench(chain)))
    # int arrays of any width, and nested lists: the numbers of the float array
    for q in (q_float.astype(int), q_float.astype(np.int8), q_float.tolist()):
        np.testing.assert_array_equal(np.asarray(jk.fk(chain, q)), fk)
    w_int = _wrench(chain).astype(np.int32)
    np.testing.assert_array_equal(np.asarray(jk.joint_torques(chain, q_float.tolist(), w_int)), tau)
    # a list through jit arrives as a list of tracers
    np.testing.assert_array_equal(np.asarray(jax.jit(jk.fk)(chain, q_float.tolist())), fk)
    # half precision: computed in float32, at float32 accuracy (not float16's 1e-3)
    chain32 = jax.tree.map(lambda x: x.astype(jnp.float32), chain)
    q = np.array([0.3, -0.7, 0.2, 0.1, 0.5][: chain.dof])
    for half in (np.float16, jnp.bfloat16):
        out = jk.fk(chain32, jnp.asarray(q, half))
        assert out.dtype == jnp.float32
        exact = np.asarray(jk.fk(chain, np.asarray(jnp.asarray(q, half), np.float64)))
        np.testing.assert_allclose(np.asarray(out), exact, atol=2e-6)


@pytest.mark.parametrize("kind", ["planar", "spatial"])
@pytest.mark.parametrize(
    "q, fragment",
    [
        (np.array([True, False, True, False, True]), "bool"),
        (np.ones(5, complex), "complex"),
        (np.array(["0"] * 5), "real"),
        (np.zeros((2, 0)), r"\(2, 0\)"),
        (np.zeros((0, 1)), r"\(0, 1\)"),
        (np.float64(0.3), r"shape \(\)"),
    ],
    ids=["bool", "complex", "str", "no-joints", "empty-wrong-n", "scalar"],
)
def test_bad_q_every_function(chains, kind, q, fragment):
    chain = chains[kind]
    q = q[..., : chain.dof] if q.ndim and q.shape[-1] == 5 else q
    for fn in (
        jk.fk,
        jk.end_effector,
        jk.jacobians,
        jk.jacobian,
        lambda c, x: jk.jacobians(c, x, method="fd"),
        lambda c, x: jk.joint_torques(c, x, _wrench(c)),
    ):
        with raises("q", fragment):
            fn(chain, q)
    with raises("q0", fragment):
        jk.ik(chain, np.zeros(3), q)


def test_huge_values_and_zero_length_links():
    # closed forms: a straight arm of lengths L ends at sum(L); a slide of d along x
    # (structure "RPR", as the module's planar chain: the compiled function is reused)
    big = jk.planar([1e6, 1e6, 1e6], "RPR")
    out = ALL(big, np.array([[0.0, 1e6, 0.0], [np.pi / 2, -1e6, 0.0]]), np.ones(3))
    for value in out.values():
        assert np.all(np.isfinite(np.asarray(value)))
    np.testing.assert_allclose(np.asarray(out["end_effector"][0]), [4e6, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(
        np.asarray(out["end_effector"][1]), [0.0, 2e6, np.pi / 2], rtol=1e-15, atol=1e-9
    )
    # fd at 1e6 m: the step is relative to the slide's value, not lost to rounding
    np.testing.assert_allclose(
        np.asarray(out["jacobians_fd"]), np.asarray(out["jacobians_analytic"]), atol=1e-4
    )
    zero = jk.planar([0.0, 0.0, 0.0], "RPR")
    out = ALL(zero, np.array([[0.3, 0.0, 2.0], [0.0, 0.0, 0.0]]), np.ones(3))
    for value in out.values():
        assert np.all(np.isfinite(np.asarray(value)))
    np.testing.assert_array_equal(np.asarray(out["fk"])[..., :2], 0.0)
    jac = np.asarray(out["jacobians_analytic"])
    rev = [0, 2]
    np.testing.assert_array_equal(jac[..., :2, rev], 0.0)  # turning a point does not move it
    np.testing.assert_array_equal(jac[:, -1, 2, rev], 1.0)  # but turns the frame
    np.testing.assert_allclose(jac[0, -1, :2, 1], [np.cos(0.3), np.sin(0.3)])  # the slide


def test_fd_jacobian_at_large_joint_values_float32():
    # float32 resolves 1e5 rad only to ~0.008 rad: a step of eps^(1/3) ~ 5e-3 rounds
    arm5 = jk.load(ARM5, ee="tool")
    arm32 = jax.tree.map(lambda x: x.astype(jnp.float32), arm5)
    q = np.array([1e5, 0.1, 0.05, 0.4, -0.3], np.float32)
    fd = np.asarray(jk.jacobians(arm32, q, method="fd"))
    ref = np.asarray(jk.jacobians(arm5, q.astype(np.float64)))
    assert np.abs(fd - ref).max() < 5e-3


# -- jk.planar and jk.load ---------------------------------------------------------------


def test_planar_model_inputs():
    ref = jk.planar([1.0, 2.0], "RP", offsets=[0.0, 1.0], base=[1.0, 0.0, 0.0])
    for lengths, offsets, base in [
        ([1, 2], [0, 1], [1, 0, 0]),  # ints
        ((1.0, 2.0), (0.0, 1.0), (1.0, 0.0, 0.0)),  # tuples
        (jnp.array([1.0, 2.0]), np.array([0.0, 1.0]), jnp.array([1.0, 0.0, 0.0])),
    ]:
        chain = jk.planar(lengths, "rp", offsets=offsets, base=base)
        assert chain.joints == "RP"
        for a, b in zip(jax.tree.leaves(chain), jax.tree.leaves(ref), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert jk.planar(np.float16([1.0, 2.0])).link_lengths.dtype == jnp.float32
    big = np.ones(1000)
    big[517] = np.inf
    with raises("link_lengths", "1 bad of 1000", "517"):  # a short message
        jk.planar(big)


@pytest.mark.parametrize(
    "kwargs, argument, fragment",
    [
        (dict(link_lengths=[[1.0, 1.0]]), "link_lengths", r"\(1, 2\)"),
        (dict(link_lengths=[]), "link_lengths", "non-empty"),
        (dict(link_lengths=np.zeros((0, 2))), "link_lengths", "non-empty"),
        (dict(link_lengths=[1.0, np.nan]), "link_lengths", "finite"),
        (dict(link_lengths=[1e6, -1e-9]), "link_lengths", ">= 0"),
        (dict(link_lengths=[1 + 0j, 1.0]), "link_lengths", "complex"),
        (dict(link_lengths=[1.0, 1.0], joints=["R", "R"]), "joints", "list"),
        (dict(link_lengths=[1.0, 1.0], base=[0.0, 0.0, np.nan]), "base", "finite"),
        (dict(link_lengths=[1.0, 1.0], base=[[0.0, 0.0, 0.0]]), "base", r"\(1, 3\)"),
        (dict(link_lengths=[1.0, 1.0], offsets=[True, False]), "offsets", "bool"),
        (dict(link_lengths=[1.0, 1.0], limits=[[0, 1], [1, np.nan]]), "limits", "NaN"),
        (dict(link_lengths=[1.0, 1.0], limits=[[np.inf, np.inf], [0, 1]]), "limits", "< inf"),
        (dict(link_lengths=[1.0, 1.0], limits=[[0, 1], [-np.inf, -np.inf]]), "limits", "> -inf"),
        (dict(link_lengths=[1.0, 1.0], limits=np.zeros((0, 2))), "limits", r"\(0, 2\)"),
        (dict(link_lengths=[1.0, 1.0], link_masses=[1.0, -1.0]), "link_masses", ">= 0"),
        (dict(link_lengths=[1.0, 1.0], ee_mass=np.inf), "ee_mass", "finite"),
    ],
)
def test_bad_planar_model(kwargs, argument, fragment):
    kwargs = dict(kwargs)
    lengths = kwargs.pop("link_lengths")
    with raises(argument, fragment):
        jk.planar(lengths, **kwargs)


@pytest.mark.parametrize(
    "source, kwargs, argument, fragment",
    [
        (["<mujoco/>"], dict(ee="tool"), "path_or_xml", "list"),
        (b"<mujoco/>", dict(ee="tool"), "path_or_xml", "bytes"),
        (None, dict(ee="tool"), "path_or_xml", "NoneType"),
        ("", dict(ee="tool"), "path_or_xml", "empty"),
        (MODELS, dict(ee="tool"), "path_or_xml", "directory"),
        ("<mujoco><worldbody>", dict(ee="tool"), "path_or_xml", "well-formed"),
        ("<html/>", dict(ee="tool"), "path_or_xml", "html"),
        ("<mujoco><worldbody/></mujoco>", dict(ee="tool"), "ee", "no body or site"),
        (ARM5, dict(ee=[["tool"]]), "ee", "list"),
        (ARM5, dict(ee=None), "ee", "NoneType"),
        (ARM5, dict(ee="tool", base=0), "base", "int"),
        (ARM5, dict(ee="link1", base="link2"), "base", "not an ancestor"),
    ],
)
def test_bad_load(source, kwargs, argument, fragment):
    with raises(argument, fragment):
        jk.load(source, **kwargs)


# -- jk.ik: batches of [good, hostile] share one compile ---------------------------------

IK = dict(restarts=0, max_iters=100)


@pytest.fixture(scope="module")
def planar_good(chains):
    chain = chains["planar"]
    q_star = np.array([0.4, 0.2, -0.5])
    return chain, np.asarray(jk.end_effector(chain, q_star))[:2]


def _solve_alone(chain, target, **kw):
    """The good target solved in a batch of two good ones (same compiled shapes)."""
    return jk.ik(chain, np.stack([target, target]), **kw)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_ik_non_finite_target_fails_alone(planar_good, bad):
    chain, good = planar_good
    res = jk.ik(chain, np.stack([good, [bad, 0.5]]), **IK)
    alone = _solve_alone(chain, good, **IK)
    np.testing.assert_array_equal(np.asarray(res.q[0]), np.asarray(alone.q[0]))
    assert bool(res.success[0]) and not bool(res.success[1])
    assert np.all(np.isfinite(np.asarray(res.q)))
    tip = np.asarray(jk.end_effector(chain, res.q[0]))[:2]
    assert np.linalg.norm(tip - good) <= 1e-6


def test_ik_huge_and_integer_targets(planar_good):
    chain, good = planar_good
    far = np.array([1e6, -1e6])  # 1.4e6 m of unlimited slide away from the start
    res = jk.ik(chain, np.stack([good, far]), **IK)
    assert bool(res.success[0])
    assert np.all(np.isfinite(np.asarray(res.q))) and np.isfinite(float(res.pos_error[1]))
    tip = np.asarray(jk.end_effector(chain, res.q[1]))[:2]
    np.testing.assert_allclose(float(res.pos_error[1]), np.linalg.norm(tip - far), rtol=1e-9)
    assert bool(res.success[1]) == (np.linalg.norm(tip - far) <= 1e-6)
    # integer targets and lists solve like the float array
    ints = np.array([[1, 0], [0, 1]])
    a = jk.ik(chain, ints, **IK)
    b = jk.ik(chain, ints.tolist(), **IK)
    c = jk.ik(chain, ints.astype(float), **IK)
    for x, y in ((a, c), (b, c)):
        for u, w in zip(jax.tree.leaves(x), jax.tree.leaves(y), strict=True):
            np.testing.assert_array_equal(np.asarray(u), np.asarray(w))


def test_ik_zero_length_and_huge_chains():
    zero = jk.planar([0.0, 0.0, 0.0], "RPR")
    res = jk.ik(zero, np.array([[0.0, 0.0], [1.0, 1.0]]), **IK)
    assert bool(res.success[0])  # the base is reached
    # only the slide moves the tip (along the turned x axis): [1, 1] is reachable
    tip = np.asarray(jk.end_effector(zero, res.q[1]))[:2]
    assert np.all(np.isfinite(np.asarray(res.q)))
    assert bool(res.success[1]) == (np.linalg.norm(tip - [1.0, 1.0]) <= 1e-6)
    big = jk.planar([1e6, 5e5, 2.5e5], "RPR")
    q_star = np.array([[0.4, 3e5, -0.5], [-1.0, -2e5, 2.0]])
    target = np.asarray(jk.end_effector(big, q_star))[:, :2]
    res = jk.ik(big, target, **IK)
    tip = np.asarray(jk.end_effector(big, res.q))[:, :2]
    err = np.linalg.norm(tip - target, axis=-1)
    # the tolerance is absolute (1e-6 m): at 1e6 m that is 1e-12 relative, still within
    # float64 rounding; success must agree with the error computed here
    np.testing.assert_array_equal(np.asarray(res.success), err <= 1e-6)


def test_ik_empty_batches(chains, planar_good):
    chain, good = planar_good
    res = jk.ik(chain, np.zeros((0, 2)), **IK)
    assert res.q.shape == (0, 3) and res.success.shape == (0,) and res.pos_error.shape == (0,)
    res = jk.ik(chain, good, np.zeros((0, 3)), **IK)
    assert res.q.shape == (0, 3) and res.iterations.shape == (0,)
    res = jk.ik(chains["spatial"], np.zeros((2, 0, 3)), restarts=2, chunk_size=3)
    assert res.q.shape == (2, 0, 5) and res.rot_error.shape == (2, 0)


def test_ik_non_finite_q0_is_refused(planar_good):
    chain, good = planar_good
    with raises("q0", "finite"):
        jk.ik(chain, np.stack([good, good]), np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]]))


@pytest.mark.parametrize(
    "kwargs, argument",
    [
        (dict(target=[True, False]), "target"),
        (dict(target=[1j, 0.0]), "target"),
        (dict(target=np.zeros((2, 4))), "target"),
        (dict(target=np.zeros((0, 5))), "target"),
        (dict(target=0.5), "target"),
        (dict(q0=np.zeros((3, 3)), target=np.zeros((2, 2))), "q0"),
        (dict(tol=[1e-6, 1e-6, 1e-6]), "tol"),
        (dict(tol=-1.0), "tol"),
        (dict(max_iters=0), "max_iters"),
        (dict(max_iters=2.5), "max_iters"),
        (dict(max_iters=2**31), "max_iters"),  # more than int32 counters hold
        (dict(max_iters=2**30, restarts=4), "max_iters"),
        (dict(restarts=-1), "restarts"),
        (dict(restarts=True), "restarts"),
        (dict(chunk_size=0), "chunk_size"),
        (dict(key=np.array([1, 2])), "key"),
        (dict(key=jax.random.split(jax.random.key(0), 2)), "key"),  # one key, not a batch
        (dict(method="newton"), "method"),
        (dict(step=0.1), "step"),
    ],
)
def test_bad_ik_arguments(planar_good, kwargs, argument):
    chain, good = planar_good
    kwargs = dict(kwargs)
    target = kwargs.pop("target", good)
    with raises(argument):
        jk.ik(chain, target, **kwargs)


@pytest.fixture(scope="module")
def arm5_pose(chains):
    chain = chains["spatial"]
    return chain, np.asarray(jk.end_effector(chain, np.array([0.3, -0.2, 0.05, 0.4, 0.1])))


def test_ik_non_finite_pose_fails_alone(arm5_pose):
    chain, pose = arm5_pose
    bad = pose.copy()
    bad[1, 2] = np.nan
    res = jk.ik(chain, np.stack([pose, bad]), **IK)
    assert bool(res.success[0]) and not bool(res.success[1])
    assert np.all(np.isfinite(np.asarray(res.q)))


@pytest.mark.parametrize("defect", ["scaled", "last-row", "reflected"])
def test_ik_refuses_a_pose_that_is_not_rigid(arm5_pose, defect):
    chain, pose = arm5_pose
    bad = pose.copy()
    if defect == "scaled":
        bad[:3, :3] *= 2.0
    elif defect == "last-row":
        bad[3] = [1.0, 2.0, 3.0, 4.0]
    else:  # orthonormal, but det -1
        bad[:3, :3] = np.diag([1.0, 1.0, -1.0]) @ bad[:3, :3]
    with raises("target", "rotation|last row"):
        jk.ik(chain, np.stack([pose, bad]), **IK)


def test_rigid_stats_of_a_small_batch_match_the_rows():
    """A small host batch's stats (`_small_stats`: matrix products) are those of the
    rows (`_rigid_stats`: column dot products and a triple product), NaN poses left out,
    on rigid, scaled, shifted and reflected poses; so are those of a traced float32 batch
    (`rigid_stats`, an accelerator's)."""
    from jaxkin._model import spatial

    rng = np.random.default_rng(3)
    rot, _ = np.linalg.qr(rng.normal(size=(6, 3, 3)))
    rot *= np.sign(np.linalg.det(rot))[:, None, None]  # det +1
    poses = np.tile(np.eye(4), (6, 1, 1))
    poses[:, :3, :3], poses[:, :3, 3] = rot, rng.normal(size=(6, 3))
    poses[1, :3, :3] *= 1.02
    poses[2, 3, 1] = 0.03
    poses[3, :3, :3] = np.diag([1.0, -1.0, 1.0]) @ poses[3, :3, :3]
    poses[4, 0, 0] = np.nan
    for sel in ([0], [0, 1], [0, 2], [0, 3], [0, 4], [0, 1, 2, 3, 4, 5]):
        rows = np.ascontiguousarray(poses[sel].reshape(-1, 16).T)
        finite = np.isfinite(rows.sum(0))
        want = spatial._rigid_stats(rows, None if finite.all() else finite)
        got = spatial._small_stats(poses[sel])
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        traced = jax.jit(spatial.rigid_stats)(jnp.asarray(poses[sel], jnp.float32))
        np.testing.assert_allclose(np.asarray(traced), want, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("defect", [None, "scaled", "last-row", "reflected"])
def test_rigid_check_where_the_targets_lie(arm5_pose, defect, monkeypatch):
    """On an accelerator the check runs where the targets lie (a jitted program that
    gives the host 3 numbers): forced here on the CPU, it refuses what the host check
    refuses, and skips a NaN pose as the host check does."""
    from jaxkin._model import spatial

    _, pose = arm5_pose
    poses = np.stack([pose, pose, pose]).astype(np.float32)
    poses[2, 1, 2] = np.nan
    if defect == "scaled":
        poses[1, :3, :3] *= 1.01
    elif defect == "last-row":
        poses[1, 3, 0] = 0.01
    elif defect == "reflected":
        poses[1, :3, :3] = np.diag([1.0, 1.0, -1.0]) @ poses[1, :3, :3]
    monkeypatch.setattr(spatial, "_on_cpu", lambda x: False)
    if defect is None:
        spatial.check_rigid(jnp.asarray(poses), "target")
        return
    with raises("target", "rotation|last row"):
        spatial.check_rigid(jnp.asarray(poses), "target")


@pytest.mark.parametrize(
    "defect, chunk",
    [(None, None), ("nan-pose", None), ("scaled", None), ("nan-q0", None), ("scaled", 2)],
)
def test_ik_checks_accelerator_arrays_where_they_lie(arm5_pose, defect, chunk, monkeypatch):
    """jk.ik checks arrays on an accelerator where they lie, its numbers read after the
    solve is dispatched (`jaxkin._ik.checks`), from the program that pads the batch or
    (with `chunk_size`, no padding) one of their own: forced here on the CPU, it refuses
    what the host checks refuse, with their messages, and never runs the pose's."""
    from jaxkin._ik import checks
    from jaxkin._model import spatial

    chain, pose = arm5_pose
    poses = np.stack([pose, pose]).astype(np.float32)
    q0 = np.zeros((2, chain.dof), np.float32)
    if defect == "nan-pose":
        poses[1, 0, 3] = np.nan
    elif defect == "scaled":
        poses[1, :3, :3] *= 1.01
    elif defect == "nan-q0":
        q0[1, 2] = np.nan
    monkeypatch.setattr(checks, "_on_accelerator", lambda x: isinstance(x, jax.Array))
    monkeypatch.setattr(spatial, "check_rigid", lambda *a: pytest.fail("a host check"))
    kinds, found = [], checks.Pending.found
    monkeypatch.setattr(
        checks.Pending, "found",
        lambda self, stats: kinds.append(stats.sharding.memory_kind) or found(self, stats),
    )  # fmt: skip
    t, q = jnp.asarray(poses), jnp.asarray(q0)
    # the padding's program writes the numbers to host memory; the checks' own, to the device's
    expect = ["pinned_host" if chunk is None else t.sharding.memory_kind]
    if defect in ("scaled", "nan-q0"):
        which = "target" if defect == "scaled" else "q0"
        with raises(which, "rotation" if defect == "scaled" else "finite"):
            jk.ik(chain, t, q, chunk_size=chunk, **IK)
        assert kinds == expect
        return
    res = jk.ik(chain, t, q, chunk_size=chunk, **IK)
    assert bool(res.success[0]) and bool(res.success[1]) == (defect is None)
    assert kinds == expect


def test_a_trees_poses_are_checked_where_they_lie(monkeypatch):
    """A tree's pose targets (..., k, 4, 4) on an accelerator are checked there too
    (`SpatialTree.target_stats`, as `jk.ik` runs the checks, without a solve): a scaled
    rotation of one end effector is refused with the host check's message, good poses
    pass, and the host check never runs."""
    from jaxkin._ik import checks
    from jaxkin._model import spatial

    tree = jk.load(os.path.join(MODELS, "tree.xml"), ee=["l_tool", "r_hand"])
    lo, hi = np.asarray(tree.limits).T
    poses = np.array(jk.end_effector(tree, np.stack([lo + 0.4 * (hi - lo)] * 2)))
    monkeypatch.setattr(checks, "_on_accelerator", lambda x: isinstance(x, jax.Array))
    monkeypatch.setattr(spatial, "check_rigid", lambda *a: pytest.fail("a host check"))

    def check(p):
        pending = checks.start(tree, jnp.asarray(p), "pose", None)
        assert pending.spec == ("pose", True, False)
        pending.finish()

    check(poses)
    poses[1, 0, :3, :3] *= 1.01
    with raises("target", "rotation"):
        check(poses)


# -- jk.analytic -----------------------------------------------------------------------

SOLVERS = {
    "two_link": (lambda t, a: jk.analytic.two_link(t, a, 0.5 * a), 2),
    "three_link": (lambda t, a: jk.analytic.three_link(t, a, 0.5 * a, 0.25 * a), 3),
    "pr": (lambda t, a: jk.analytic.pr(t, a, d_range=(-3 * a, 3 * a)), 2),
    "rpr": (lambda t, a: jk.analytic.rpr(t, a, d_min=-np.inf), 3),
}


def _tip(name, sol, a):
    """Closed-form tip [x, y(, angle)] of each solver's arm (from the API's definitions)."""
    if name == "two_link":
        t1, t2 = sol[..., 0], sol[..., 1]
        return np.stack(
            [
                a * np.cos(t1) + 0.5 * a * np.cos(t1 + t2),
                a * np.sin(t1) + 0.5 * a * np.sin(t1 + t2),
            ],
            -1,
        )
    if name == "three_link":
        t1, t2, t3 = sol[..., 0], sol[..., 1], sol[..., 2]
        x = a * np.cos(t1) + 0.5 * a * np.cos(t1 + t2) + 0.25 * a * np.cos(t1 + t2 + t3)
        y = a * np.sin(t1) + 0.5 * a * np.sin(t1 + t2) + 0.25 * a * np.sin(t1 + t2 + t3)
        return np.stack([x, y, t1 + t2 + t3], -1)
    if name == "pr":
        d, th = sol[..., 0], sol[..., 1]
        return np.stack([-a * np.sin(th), d + a * np.cos(th)], -1)
    t1, d2, t3 = sol[..., 0], sol[..., 1], sol[..., 2]
    return np.stack(
        [d2 * np.cos(t1) + a * np.cos(t1 + t3), d2 * np.sin(t1) + a * np.sin(t1 + t3), t1 + t3],
        -1,
    )


def _close(name, tip, target, atol):
    gap = np.where(np.isfinite(target), tip - target, np.inf)
    if gap.shape[-1] == 3:
        ang = np.where(np.isfinite(gap[..., 2]), gap[..., 2], 0.0)
        gap[..., 2] = np.where(
            np.isfinite(gap[..., 2]), np.arctan2(np.sin(ang), np.cos(ang)), np.inf
        )
    return np.all(np.abs(gap) <= atol, -1)


@pytest.mark.parametrize("name", list(SOLVERS))
@pytest.mark.parametrize("scale", [1.0, 1e6])
def test_analytic_batches_with_hostile_rows(name, scale):
    solve, k = SOLVERS[name]
    good = np.array([0.9, 0.3, 0.2][:k]) * scale
    if k == 3:
        good[2] = 0.2  # an angle, not a length
    far = np.full(k, 1e3 * scale)
    far[2:] = 0.2  # (an angle of 1e9 rad would test XLA's cos, not jaxkin)
    rows = [good, np.full(k, np.nan), np.full(k, np.inf), far]
    sols, valid = (np.asarray(x) for x in solve(np.stack(rows), scale))
    assert sols.shape[:2] == (4, 2) and valid.shape == (4, 2)
    assert np.all(np.isfinite(sols))
    alone = np.asarray(solve(good, scale)[0])
    np.testing.assert_array_equal(sols[0], alone)
    assert valid[0].any() and not valid[1:3].any()  # non-finite rows: never valid
    tip = _tip(name, sols, scale)
    target = np.stack(rows)[:, None, :]
    reached = _close(name, tip, target, 1e-9 * scale)
    # valid means reached (and, for the slides, within range); far targets are not valid
    assert np.all(reached[valid])
    if name != "rpr":  # an unlimited slide reaches everything
        assert not valid[3].any()
    # integer and list targets solve like the float array
    ints = np.round(good).astype(int)
    np.testing.assert_array_equal(
        np.asarray(solve(ints, scale)[0]), np.asarray(solve(ints.astype(float), scale)[0])
    )
    np.testing.assert_array_equal(
        np.asarray(solve(good.tolist(), scale)[0]), np.asarray(solve(good, scale)[0])
    )
    # empty batches
    sols, valid = solve(np.zeros((0, k)), scale)
    assert sols.shape == (0, 2, 3 if name in ("three_link", "rpr") else 2)
    assert valid.shape == (0, 2)


def test_analytic_zero_length_links():
    sols, valid = (np.asarray(x) for x in jk.analytic.two_link([[0.0, 0.0], [1.0, 0.0]], 0.0, 0.0))
    assert np.all(np.isfinite(sols)) and valid[0].all() and not valid[1].any()
    sols, valid = (np.asarray(x) for x in jk.analytic.pr([[0.0, 0.5], [0.5, 0.5]], 0.0))
    assert np.all(np.isfinite(sols)) and valid[0].all() and not valid[1].any()
    sols, valid = jk.analytic.rpr([[0.3, 0.4, 1.0]], 0.0)
    np.testing.assert_allclose(np.abs(np.asarray(sols)[0, :, 1]), 0.5)


@pytest.mark.parametrize(
    "call, argument",
    [
        (lambda: jk.analytic.two_link(np.ones((2, 2)), [1.0, 2.0, 3.0], 1.0), "l1"),
        (lambda: jk.analytic.two_link([0.5, 0.5], 1.0, np.nan), "l2"),
        (lambda: jk.analytic.two_link([0.5, 0.5], 1.0, 1j), "l2"),
        (lambda: jk.analytic.two_link([0.5, 0.5], True, 1.0), "l1"),
        (lambda: jk.analytic.two_link([[True, False]], 1.0, 1.0), "target_xy"),
        (lambda: jk.analytic.two_link(np.zeros((0, 3)), 1.0, 1.0), "target_xy"),
        (lambda: jk.analytic.three_link([0.5, 0.5], 1.0, 1.0, 1.0), "target_pose"),
        (lambda: jk.analytic.three_link([0.5, 0.5, 0.0], 1.0, 1.0, -1.0), "l3"),
        (lambda: jk.analytic.pr([0.5, 0.5], 1.0, d_range=(1.0, 0.0)), "d_range"),
        (lambda: jk.analytic.pr([0.5, 0.5], 1.0, d_range=[np.nan, 1.0]), "d_range"),
        (lambda: jk.analytic.pr([0.5, 0.5], 1.0, tol=np.inf), "tol"),
        (lambda: jk.analytic.rpr([0.5, 0.5, 0.0], 1.0, d_min=np.inf), "d_min"),
        (lambda: jk.analytic.rpr([0.5, 0.5, 0.0], 1.0, d_min=1j), "d_min"),
        (lambda: jk.analytic.rpr(np.ones((2, 3)), np.ones(3)), "l3"),
        (lambda: jk.analytic.pr_chain([1.0, 1.0]), "l1"),
        (lambda: jk.analytic.pr_chain(np.inf), "l1"),
        (lambda: jk.analytic.pr_chain(1.0, d_range=np.zeros((2, 2))), "d_range"),
        (lambda: jk.analytic.rpr_chain(-1.0), "l3"),
        (lambda: jk.analytic.rpr_chain(1.0, d_min=[0.0, 1.0]), "d_min"),
        (lambda: jk.analytic.rpr_chain(1.0, d_min=np.nan), "d_min"),
    ],
)
def test_bad_analytic_arguments(call, argument):
    with raises(argument):
        call()


def test_analytic_chains_accept_ints_and_huge_lengths():
    for l1 in (1, np.float64(1.0), 1e6):
        chain = jk.analytic.pr_chain(l1, d_range=[0, 2])
        tip = np.asarray(jk.end_effector(chain, np.array([0.5, 0.3])))
        np.testing.assert_allclose(
            tip, [-l1 * np.sin(0.3), 0.5 + l1 * np.cos(0.3), np.pi / 2 + 0.3], rtol=1e-14
        )
    chain = jk.analytic.rpr_chain(1e6, d_min=-1)
    tip = np.asarray(jk.end_effector(chain, np.array([0.2, 3.0, -0.4])))
    want = [3 * np.cos(0.2) + 1e6 * np.cos(-0.2), 3 * np.sin(0.2) + 1e6 * np.sin(-0.2), -0.2]
    np.testing.assert_allclose(tip, want, rtol=1e-14)


# -- jk.traj (the cheap, compile-free checks; IK-based paths only as far as validation) ---


def test_traj_hostile_values():
    traj = jk.traj
    q = np.asarray(traj.linear_joint([0, 0], [1, 2], 5))  # ints
    np.testing.assert_allclose(q, np.linspace([0.0, 0.0], [1.0, 2.0], 5), atol=1e-15)
    np.testing.assert_allclose(
        np.asarray(traj.linear_joint([0.0, 1e6], [1.0, -1e6], 3))[1], [0.5, 0.0], atol=1e-9
    )
    assert traj.linear_joint(np.zeros((0, 2)), np.ones((0, 2)), 4).shape == (0, 4, 2)
    s, sd, sdd = traj.time_scaling("cubic", np.zeros(0), 2.0)
    assert s.shape == sd.shape == sdd.shape == (0,)
    # closed form of the cubic 3 u^2 - 2 u^3, from integer times
    s, _, _ = traj.time_scaling("cubic", [0, 1, 2], 2)
    np.testing.assert_allclose(np.asarray(s), [0.0, 0.5, 1.0], atol=1e-15)
    tr = traj.through_waypoints(np.zeros((0, 2, 3)), rate_hz=10.0, segment_duration=0.5)
    assert tr.q.shape[0] == 0 and tr.q.shape[-1] == 3


@pytest.mark.parametrize(
    "call, argument",
    [
        (lambda: jk.traj.linear_joint([0.0, np.nan], [1.0, 1.0], 5), "q_start"),
        (lambda: jk.traj.linear_joint([0.0, 0.0], [1j, 1.0], 5), "q_end"),
        (lambda: jk.traj.linear_joint([True, False], [1.0, 1.0], 5), "q_start"),
        (lambda: jk.traj.linear_joint([0.0, 0.0], [1.0, 1.0, 1.0], 5), "q_end"),
        (lambda: jk.traj.linear_joint([0.0, 0.0], [1.0, 1.0], 1), "steps"),
        (lambda: jk.traj.linear_joint([0.0, 0.0], [1.0, 1.0], 2.5), "steps"),
        (lambda: jk.traj.time_scaling("cubic", [0.0, 1.0], np.nan), "duration"),
        (lambda: jk.traj.time_scaling("cubic", [True], 1.0), "t"),
        (lambda: jk.traj.time_scaling("cubc", [0.0], 1.0), "kind"),
        (lambda: jk.traj.through_waypoints(np.zeros(3)), "waypoints"),
        (lambda: jk.traj.through_waypoints(np.zeros((1, 2))), "waypoints"),
        (lambda: jk.traj.through_waypoints([[0.0, 0.0], [np.inf, 1.0]]), "waypoints"),
        (lambda: jk.traj.through_waypoints(np.zeros((2, 2), bool)), "waypoints"),
        (lambda: jk.traj.through_waypoints([[0.0, 0.0], [1.0, 1.0]], rate_hz=0), "rate_hz"),
        (
            lambda: jk.traj.through_waypoints([[0, 0], [1, 1]], segment_duration=-1),
            "segment_duration",
        ),
        (lambda: jk.traj.through_waypoints([[0, 0], [1, 1]], start=[0, 0, 0]), "start"),
        (lambda: jk.traj.through_waypoints([[0, 0], [1, 1]], profile="x"), "profile"),
        (lambda: jk.traj.linear_workspace(jk.planar([1, 1]), [0, 0], [1, 1, 1, 1], 5), "goal"),
        (lambda: jk.traj.linear_workspace(jk.planar([1, 1]), [0, 0], [np.nan, 1], 5), "goal"),
        (lambda: jk.traj.linear_workspace(jk.planar([1, 1]), [0, 0, 0], [1, 1], 5), "q_start"),
        (
            lambda: jk.traj.through_workspace_points(jk.planar([1, 1]), np.zeros((0, 2)), [0, 0]),
            "points",
        ),
        (
            lambda: jk.traj.through_workspace_points(
                jk.planar([1, 1]), np.zeros((3, 2), bool), [0, 0]
            ),
            "points",
        ),
    ],
)
def test_bad_traj_arguments(call, argument):
    with raises(argument):
        call()


def test_traj_sizes_that_cannot_fit_are_refused(monkeypatch):
    """Outputs larger than the machine's memory are refused, naming the argument and the
    sample count (before: a MemoryError, or an array whose first use aborted)."""
    with raises("steps", "1000000000000 samples", "GiB"):
        jk.traj.linear_joint([0.0, 0.0], [1.0, 1.0], 10**12)
    with raises("rate_hz", "2000000000001 samples", "GiB"):
        jk.traj.through_waypoints(np.zeros((2, 2)), rate_hz=1e12)
    with raises("rate_hz", "samples"):
        jk.traj.through_workspace_points(jk.planar([1, 1]), [[1.0, 1.0]], [0, 0], rate_hz=1e12)
    # the bound is the output's bytes against the memory: 2 float64 joints take 16 B a step
    monkeypatch.setattr(jaxkin._validate, "memory_bytes", lambda: 1000)
    assert jk.traj.linear_joint([0.0, 0.0], [1.0, 1.0], 62).shape == (62, 2)
    with raises("steps", "63 samples"):
        jk.traj.linear_joint([0.0, 0.0], [1.0, 1.0], 63)


def test_traj_waypoints_without_joints():
    with raises("waypoints"):
        jk.traj.through_waypoints(np.zeros((3, 0)))
