"""Bad input raises `jk.JaxkinError` on the host, with a message that starts with the
argument's name. (Unknown names in spatial models are tested with the loader.)"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from oracles import ARM5

import jaxkin as jk


@pytest.fixture(scope="module")
def arm():
    return jk.planar([1.0, 1.0, 1.0])


@pytest.fixture(scope="module")
def arm5():
    return jk.load(ARM5, ee="tool")


def raises(argument, *fragments):
    """Expect a JaxkinError whose message starts with `argument:` and contains `fragments`."""
    pattern = "^" + argument + ":" + "".join(f"(?=.*{f})" for f in fragments)
    return pytest.raises(jk.JaxkinError, match=pattern)


def test_error_type_is_a_value_error():
    assert issubclass(jk.JaxkinError, ValueError)


# -- jk.planar ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "lengths, fragment",
    [
        ([1.0, np.nan], "finite"),
        ([1.0, np.inf], "finite"),
        ([1.0, -0.5], ">= 0"),
        ([[1.0, 1.0]], r"\(1, 2\)"),
        ([], "non-empty"),
        (3.0, "1-D"),
        ([True, False], "bool"),
        ([1 + 1j, 1.0], "complex"),
        (["a", "b"], "real"),
    ],
)
def test_bad_link_lengths(lengths, fragment):
    with raises("link_lengths", fragment):
        jk.planar(lengths)


@pytest.mark.parametrize(
    "joints, fragment",
    [("RXR", "'RXR'"), ("RR", "3 letters"), ("RRRR", "3 letters"), ("", "3 letters"), (3, "int")],
)
def test_bad_joints(joints, fragment):
    with raises("joints", fragment):
        jk.planar([1.0, 1.0, 1.0], joints)


@pytest.mark.parametrize(
    "kwargs, argument, fragment",
    [
        (dict(offsets=[0.0, 0.0]), "offsets", r"\(2,\)"),
        (dict(offsets=[[0.0, 0.0, 0.0]]), "offsets", r"\(1, 3\)"),
        (dict(offsets=[0.0, np.nan, 0.0]), "offsets", "finite"),
        (dict(base=[0.0, 0.0]), "base", r"\(2,\)"),
        (dict(base=np.eye(3)), "base", r"\(3, 3\)"),
        (dict(base=[0.0, np.inf, 0.0]), "base", "finite"),
        (dict(limits=[-1.0, 1.0]), "limits", r"\(2,\)"),
        (dict(limits=np.zeros((2, 2))), "limits", r"\(2, 2\)"),
        (dict(limits=np.zeros((3, 3))), "limits", r"\(3, 3\)"),
        (dict(limits=[[-1, 1], [2, 1], [0, 1]]), "limits", "lower <= upper"),
        (dict(limits=[[-1, 1], [np.nan, 1], [0, 1]]), "limits", "NaN"),
        (dict(joint_masses=[1.0, -1.0, 0.0]), "joint_masses", ">= 0"),
        (dict(ee_mass=[1.0]), "ee_mass", "scalar"),
    ],
)
def test_bad_planar_options(kwargs, argument, fragment):
    with raises(argument, fragment):
        jk.planar([1.0, 1.0, 1.0], **kwargs)


def test_one_sided_limits_are_fine():
    chain = jk.planar([1.0, 1.0], limits=[[-np.inf, 1.0], [0.0, np.inf]])
    np.testing.assert_array_equal(np.asarray(chain.limits), [[-np.inf, 1.0], [0.0, np.inf]])


# -- q --------------------------------------------------------------------------------

FUNCTIONS = {
    "fk": lambda c, q: jk.fk(c, q),
    "end_effector": lambda c, q: jk.end_effector(c, q),
    "jacobians": lambda c, q: jk.jacobians(c, q),
    "jacobian": lambda c, q: jk.jacobian(c, q),
    "joint_torques": lambda c, q: jk.joint_torques(c, q, [1.0, 0.0]),
}


@pytest.mark.parametrize("name", list(FUNCTIONS))
@pytest.mark.parametrize(
    "q, fragment",
    [
        (np.zeros(4), r"\(\.\.\., 3\).*\(4,\)"),
        (np.zeros(2), r"\(2,\)"),
        (np.float64(0.0), r"shape \(\)"),
        (np.zeros((5, 2)), r"\(5, 2\)"),
        (np.zeros((3, 0)), r"\(3, 0\)"),
        (np.array([True, False, True]), "bool"),
        (np.array([1j, 0.0, 0.0]), "complex"),
        (["a", "b", "c"], "real"),
        ([[0.0, 0.0, 0.0], [0.0]], "numeric"),
    ],
    ids=["long", "short", "scalar", "wrong-last-axis", "empty", "bool", "complex", "str", "ragged"],
)
def test_bad_q(arm, name, q, fragment):
    with raises("q", fragment):
        FUNCTIONS[name](arm, q)


def test_bad_q_under_jit_raises_while_tracing(arm):
    with raises("q", r"\(4,\)"):
        jax.jit(jk.fk)(arm, jnp.zeros(4))
    with raises("q", "bool"):
        jax.jit(jk.jacobians)(arm, jnp.array([True, False, True]))
    with raises("q", r"\(\.\.\., 3\)"):
        jax.vmap(jk.fk, (None, 0))(arm, jnp.zeros((5, 2)))


def test_bad_q_spatial(arm5):
    with raises("q", r"\(\.\.\., 5\).*\(3,\)"):
        jk.fk(arm5, np.zeros(3))
    with raises("q", "complex"):
        jk.jacobians(arm5, np.zeros(5, complex))


def test_not_a_chain():
    with raises("chain", "str"):
        jk.fk("arm", np.zeros(3))
    with raises("chain", "dict"):
        jk.jacobians({"joints": "RR"}, np.zeros(2))


# -- method, eps, frame -----------------------------------------------------------------


@pytest.mark.parametrize("method", ["numeric", "FD", "", None, 1])
def test_bad_method(arm, method):
    with raises("method", "analytic"):
        jk.jacobians(arm, np.zeros(3), method=method)
    with raises("method", "fd"):
        jk.jacobian(arm, np.zeros(3), method=method)
    with raises("method", "autodiff"):
        jk.joint_torques(arm, np.zeros(3), [0.0, 1.0], method=method)


@pytest.mark.parametrize("eps", [0.0, -1e-3, np.nan, np.inf, "small", True, [1e-3, 1e-3]])
def test_bad_eps(arm, eps):
    with raises("eps", "positive"):
        jk.jacobians(arm, np.zeros(3), method="fd", eps=eps)


@pytest.mark.parametrize(
    "frame, fragment",
    [
        (4, r"\[-4, 3\].*4"),
        (-5, "-5"),
        (1.0, "float"),
        (True, "bool"),
        ("ee", "str"),
    ],
)
def test_bad_frame(arm, frame, fragment):
    with raises("frame", fragment):
        jk.jacobian(arm, np.zeros(3), frame=frame)
    with raises("frame", fragment):
        jk.joint_torques(arm, np.zeros(3), [0.0, 1.0], frame=frame)


def test_frame_none_is_the_end_effector(arm):
    """frame=None (the default, which for a tree means every end effector) is frame -1."""
    q = np.array([0.3, -0.2, 0.5])
    np.testing.assert_array_equal(jk.jacobian(arm, q, frame=None), jk.jacobian(arm, q, frame=-1))
    w = [0.0, 1.0]
    np.testing.assert_array_equal(
        jk.joint_torques(arm, q, w, frame=None), jk.joint_torques(arm, q, w, frame=-1)
    )


# -- wrench ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "wrench, fragment",
    [
        ([1.0], r"\(\.\.\., 2\) or \(\.\.\., 3\).*\(1,\)"),
        ([1.0, 2.0, 3.0, 4.0], r"\(4,\)"),
        (5.0, r"shape \(\)"),
        (np.zeros((4, 2)), r"broadcast.*\(2,\).*\(4, 2\)"),
        ([True, False], "bool"),
        ([1j, 0.0], "complex"),
    ],
)
def test_bad_planar_wrench(arm, wrench, fragment):
    with raises("wrench", fragment):
        jk.joint_torques(arm, np.zeros((2, 3)), wrench)


@pytest.mark.parametrize("size", [2, 4, 5])
def test_bad_spatial_wrench_size(arm5, size):
    with raises("wrench", r"\(\.\.\., 3\) or \(\.\.\., 6\)"):
        jk.joint_torques(arm5, np.zeros(5), np.ones(size))


# -- large arrays are checked on their device ----------------------------------------------


def test_large_arrays_checked_where_they_live():
    """Arrays of DEVICE_CHECK_SIZE elements or more are reduced on their device; the
    verdict and the message must be those of the host check."""
    from jaxkin import _validate as v

    size = v.DEVICE_CHECK_SIZE + 3
    good = jnp.linspace(0.0, 1.0, size)
    v.check_finite(good, "x", nonnegative=True)  # nothing to say
    assert v.all_finite(good)
    bad = good.at[size - 2].set(jnp.nan)
    assert not v.all_finite(bad)
    with pytest.raises(jk.JaxkinError, match=rf"x: expected finite values, got 1 bad of {size}"):
        v.check_finite(bad, "x")
    negative = good.at[7].set(-1.0)
    v.check_finite(negative, "x")  # finite, and negatives allowed
    with pytest.raises(jk.JaxkinError, match=r"x: expected values >= 0, got 1 bad .* \(7,\)"):
        v.check_finite(negative, "x", nonnegative=True)


def test_replay_checks_a_large_batch_on_its_device():
    """jk.sim.replay's trajectory checks (finite values, even spacing) on a batch too large
    to copy to the host: the same errors as for a small one (no simulation runs)."""
    from jaxkin.sim._replay import _check_trajectory

    arm = jk.planar([1.0, 1.0])
    batch, steps = 400, 201  # 80400 samples per field: checked on the device
    t = jnp.broadcast_to(jnp.arange(steps) * 0.01, (batch, steps))
    q = jnp.zeros((batch, steps, 2))
    traj = jk.traj.Trajectory(t=t, q=q, qd=q, qdd=q)
    times, *_, tick = _check_trajectory(arm, traj)
    np.testing.assert_allclose(tick, 0.01, rtol=1e-6)
    np.testing.assert_allclose(times, np.arange(steps) * 0.01, atol=1e-6)
    nan_qd = jk.traj.Trajectory(t=t, q=q, qd=q.at[batch - 1, 5, 1].set(jnp.nan), qdd=q)
    with pytest.raises(jk.JaxkinError, match="qd has NaN or inf"):
        _check_trajectory(arm, nan_qd)
    uneven = jk.traj.Trajectory(t=t.at[batch - 1, 100].add(0.004), q=q, qd=q, qdd=q)
    with pytest.raises(jk.JaxkinError, match="evenly spaced"):
        _check_trajectory(arm, uneven)
