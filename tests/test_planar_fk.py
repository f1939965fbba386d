"""Planar forward kinematics against a NumPy closed form written here.

The reference sums link vectors: frame angles are a cumulative sum of joint
angles and offsets, positions the base plus a cumulative sum of link vectors
(and, for P joints, slide vectors). It shares no code with jaxkin.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from planar_specs import PLANAR_SPECS

import jaxkin as jk


def closed_form_frames(lengths, joints, offsets, base, q):
    """(n+1, 3) frame poses [x, y, theta] from cumulative sums (NumPy, complex-safe).

    R joint i: the angle grows by q_i + offsets[i]. P joint i: the angle grows by
    offsets[i] and the frame slides q_i along that direction. Link i then runs
    lengths[i] along the frame angle. Frame i sits after joint i acts, before link i.
    """
    lengths = np.asarray(lengths)
    offsets = np.asarray(offsets)
    q = np.asarray(q)
    rev = np.array([j == "R" for j in joints])
    phi = base[2] + np.cumsum(np.where(rev, q, 0.0) + offsets)  # (n,) angle of frame i
    u = np.stack([np.cos(phi), np.sin(phi)], -1)  # (n, 2) unit x axis of frame i
    slide = np.where(rev, 0.0, q)[:, None] * u  # P joints move their frame along u_i
    link = lengths[:, None] * u
    # frame i: base + links 0..i-1 + slides 0..i;  tip: all links and slides
    before = np.concatenate([np.zeros((1, 2)), np.cumsum(link, 0)[:-1]], 0)
    pos = np.asarray(base[:2]) + before + np.cumsum(slide, 0)
    tip = np.asarray(base[:2]) + link.sum(0) + slide.sum(0)
    pos = np.concatenate([pos, tip[None]], 0)
    ang = np.concatenate([phi, phi[-1:]])
    return np.concatenate([pos, ang[:, None]], -1)


# one compile per chain structure and shape; eager dispatch of many small ops is slower
FK = jax.jit(jk.fk)
END_EFFECTOR = jax.jit(jk.end_effector)


def wrap(a):
    return np.arctan2(np.sin(a), np.cos(a))


def assert_poses_close(got, want, atol):
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape
    np.testing.assert_allclose(got[..., :2], want[..., :2], atol=atol, rtol=0)
    # compare angles modulo 2 pi: wrapping the output is allowed
    np.testing.assert_allclose(wrap(got[..., 2] - want[..., 2]), 0.0, atol=atol)


CHAINS = PLANAR_SPECS


def make(spec, dtype=np.float64):
    n = len(spec["lengths"])
    offsets = np.asarray(spec.get("offsets", np.zeros(n)), dtype)
    base = np.asarray(spec.get("base", np.zeros(3)), dtype)
    chain = jk.planar(
        np.asarray(spec["lengths"], dtype), spec["joints"], offsets=offsets, base=base
    )
    return chain, offsets, base


def test_rrr_unit_links_at_zero_sit_at_0_1_2_3():
    arm = jk.planar([1.0, 1.0, 1.0])
    frames = np.asarray(FK(arm, [0.0, 0.0, 0.0]))
    np.testing.assert_array_equal(frames, [[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]])


def test_hand_worked_poses():
    # RRR, first joint at 90 degrees: the arm points straight up
    arm = jk.planar([1.0, 1.0, 1.0])
    assert_poses_close(
        FK(arm, [np.pi / 2, 0.0, 0.0]),
        [[0, 0, np.pi / 2], [0, 1, np.pi / 2], [0, 2, np.pi / 2], [0, 3, np.pi / 2]],
        atol=1e-12,
    )
    # elbow at 90 degrees: tip at (1, 1 + 1), last link straight up
    assert_poses_close(FK(arm, [0.0, np.pi / 2, 0.0])[-1], [1.0, 2.0, np.pi / 2], atol=1e-12)
    # base pose moves and turns the whole chain
    arm = jk.planar([1.0, 1.0], base=[1.0, 2.0, np.pi / 2])
    assert_poses_close(
        FK(arm, [0.0, 0.0]),
        [[1, 2, np.pi / 2], [1, 3, np.pi / 2], [1, 4, np.pi / 2]],
        atol=1e-12,
    )


def test_prismatic_convention():
    # P joint: slide q along x turned by the offset, then the link runs along x
    arm = jk.planar([0.25, 1.0], "PR")
    assert_poses_close(FK(arm, [0.5, 0.0]), [[0.5, 0, 0], [0.75, 0, 0], [1.75, 0, 0]], atol=1e-12)
    arm = jk.planar([0.25, 1.0], "PR", offsets=[np.pi / 2, 0.0])
    # slides up y by 0.5, link 1 runs 0.25 along y, then joint 2 at q=0 keeps pointing up
    assert_poses_close(
        FK(arm, [0.5, 0.0]),
        [[0, 0.5, np.pi / 2], [0, 0.75, np.pi / 2], [0, 1.75, np.pi / 2]],
        atol=1e-12,
    )
    # RP: the slide follows the direction the R joint set
    arm = jk.planar([0.0, 0.5], "RP")
    assert_poses_close(
        FK(arm, [np.pi / 2, 2.0]),
        [[0, 0, np.pi / 2], [0, 2.0, np.pi / 2], [0, 2.5, np.pi / 2]],
        atol=1e-12,
    )


@pytest.mark.parametrize("name", list(CHAINS))
def test_fk_matches_closed_form(name):
    spec = CHAINS[name]
    chain, offsets, base = make(spec)
    rng = np.random.default_rng(len(name))
    n = chain.dof
    qs = rng.uniform(-2.0, 2.0, size=(6, n))
    got = np.asarray(FK(chain, qs))
    assert got.shape == (6, n + 1, 3)
    want = np.stack(
        [closed_form_frames(spec["lengths"], spec["joints"], offsets, base, q) for q in qs]
    )
    assert_poses_close(got, want, atol=1e-12)
    ee = np.asarray(END_EFFECTOR(chain, qs))
    assert ee.shape == (6, 3)
    assert_poses_close(ee, want[:, -1], atol=1e-12)


def test_fk_float32_keeps_dtype_and_matches():
    spec = CHAINS["PRP"]
    chain, offsets, base = make(spec, np.float32)
    q = np.array([0.3, -1.1, 0.6], np.float32)
    got = FK(chain, q)
    assert got.dtype == jnp.float32
    want = closed_form_frames(spec["lengths"], spec["joints"], offsets.astype(float), base, q)
    assert_poses_close(got, want, atol=2e-6)


def test_integer_and_list_inputs():
    arm = jk.planar([1, 2])  # ints become the default float dtype
    got = FK(arm, [[0, 0], [1, 0]])
    assert jnp.issubdtype(got.dtype, jnp.floating)
    want = [
        closed_form_frames([1.0, 2.0], "RR", [0.0, 0.0], [0.0, 0.0, 0.0], q)
        for q in ([0, 0], [1, 0])
    ]
    assert_poses_close(got, np.stack(want), atol=1e-12)


def test_zero_length_links_stack_frames():
    arm = jk.planar([0.0, 0.0, 2.0])
    frames = np.asarray(FK(arm, [0.3, 0.4, 0.5]))
    np.testing.assert_allclose(frames[:3, :2], 0.0, atol=1e-15)
    np.testing.assert_allclose(
        frames[3, :2], 2.0 * np.array([np.cos(1.2), np.sin(1.2)]), atol=1e-12
    )
