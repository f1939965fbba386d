"""`jk.load`: the sources it accepts and the errors it raises for bad descriptions."""

from __future__ import annotations

import os
import pathlib

import jax
import mujoco
import numpy as np
import pytest
from oracles import MODELS, PANDA

import jaxkin as jk
from jaxkin._model.load import compile_model

ARM5 = os.path.join(MODELS, "arm5.xml")
ARM6 = os.path.join(MODELS, "arm6.urdf")

FREE = """
<mujoco><worldbody>
  <body name="floating" pos="0 0 1">
    <freejoint name="free"/>
    <geom size="0.1"/>
    <body name="arm" pos="0.2 0 0">
      <joint name="hinge" axis="0 0 1"/>
      <geom size="0.05"/>
    </body>
  </body>
</worldbody></mujoco>
"""
BALL = """
<mujoco><worldbody>
  <body name="upper" pos="0 0 1">
    <joint name="shoulder" type="ball"/>
    <geom size="0.1"/>
    <body name="lower" pos="0.3 0 0">
      <joint name="elbow" axis="0 1 0"/>
      <geom size="0.05"/>
    </body>
  </body>
</worldbody></mujoco>
"""
# two links with no inertia and nothing but a mesh that is nowhere: MuJoCo alone refuses
# the massless moving bodies, and could not read the mesh.
URDF_BARE = """<?xml version="1.0" encoding="utf-8"?>
<robot name="bare">
  <link name="root"/>
  <link name="a"><visual><geometry><mesh filename="package://gone/a.stl"/></geometry></visual></link>
  <link name="b"/>
  <link name="tip"/>
  <joint name="ja" type="revolute">
    <parent link="root"/><child link="a"/>
    <origin xyz="0 0 0.5"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <joint name="jb" type="continuous">
    <parent link="a"/><child link="b"/>
    <origin xyz="0.4 0 0"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="jt" type="fixed">
    <parent link="b"/><child link="tip"/>
    <origin xyz="0.3 0 0"/>
  </joint>
  <mujoco><compiler fusestatic="true"/></mujoco>
</robot>
"""


def _arrays(chain):
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(chain)]


def _same_chain(a, b):
    assert (a.joints, a.joint_names, a.frame_bodies, a.ee, a.base) == (
        b.joints,
        b.joint_names,
        b.frame_bodies,
        b.ee,
        b.base,
    )
    for x, y in zip(_arrays(a), _arrays(b), strict=True):
        np.testing.assert_array_equal(x, y)


# --- sources --------------------------------------------------------------------------


def test_mjcf_from_text_equals_from_path():
    text = pathlib.Path(ARM5).read_text("utf-8")
    from_path = jk.load(ARM5, ee="tool")
    from_text = jk.load(text, ee="tool")
    _same_chain(from_path, from_text)
    assert from_path.source == os.path.abspath(ARM5)
    assert from_text.source == text


def test_path_forms(monkeypatch):
    want = jk.load(ARM5, ee="tool")
    _same_chain(jk.load(pathlib.Path(ARM5), ee="tool"), want)
    monkeypatch.chdir(MODELS)
    relative = jk.load("arm5.xml", ee="tool")
    _same_chain(relative, want)
    assert relative.source == os.path.abspath(ARM5)  # still found after a chdir


def test_urdf_from_text_equals_from_path():
    text = pathlib.Path(ARM6).read_text("utf-8")
    _same_chain(jk.load(ARM6, ee="tool"), jk.load(text, ee="tool"))


def test_mjcf_include_resolves_next_to_the_file(tmp_path):
    (tmp_path / "arm.xml").write_text(
        '<mujoco><body name="link" pos="0 0 0.2"><joint name="j" axis="0 1 0" range="-1 2"/>'
        '<geom size="0.05"/><site name="tip" pos="0.3 0 0"/></body></mujoco>'
    )
    (tmp_path / "main.xml").write_text(
        '<mujoco><compiler angle="radian"/><worldbody><include file="arm.xml"/></worldbody>'
        "</mujoco>"
    )
    chain = jk.load(tmp_path / "main.xml", ee="tip")
    assert chain.joint_names == ("j",)
    np.testing.assert_array_equal(chain.limits, [[-1.0, 2.0]])
    # the site at 0.3 along x, turned about y by 0.5 rad, from a joint 0.2 up
    pose = jk.end_effector(chain, np.array([0.5]))
    np.testing.assert_allclose(pose[:3, 3], [0.3 * np.cos(0.5), 0, 0.2 - 0.3 * np.sin(0.5)])


def test_urdf_without_inertia_or_readable_meshes_loads():
    chain = jk.load(URDF_BARE, ee="tip")
    assert chain.joints == "RR" and chain.joint_names == ("ja", "jb")
    np.testing.assert_allclose(chain.limits[0], [-1, 1])
    assert np.all(np.isinf(chain.limits[1]))
    q = np.array([0.4, -1.1])
    pose = np.asarray(jk.end_effector(chain, q))
    x = 0.4 * np.cos(q[0]) + 0.3 * np.cos(q.sum())
    y = 0.4 * np.sin(q[0]) + 0.3 * np.sin(q.sum())
    np.testing.assert_allclose(pose[:3, 3], [x, y, 0.5], atol=1e-12)
    np.testing.assert_allclose(
        pose[:2, :2],
        [[np.cos(q.sum()), -np.sin(q.sum())], [np.sin(q.sum()), np.cos(q.sum())]],
        atol=1e-12,
    )


def test_model_that_compiles_is_not_touched():
    model = compile_model(ARM6)
    mass = {
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b): model.body_mass[b]
        for b in range(model.nbody)
    }
    assert mass["l1"] == 1.0 and mass["finger"] == 0.05
    assert mass["flange"] == 0.0  # a massless fixed link needs no bound, so it gets none
    bare = compile_model(URDF_BARE)
    assert 0 < bare.body_mass[1] < 1e-6  # only a refused model is bounded


def test_massless_mjcf_body_loads():
    chain = jk.load(
        '<mujoco><worldbody><body name="a"><joint name="j"/></body></worldbody></mujoco>', ee="a"
    )
    assert chain.joint_names == ("j",)


def test_byte_order_mark_and_declaration(tmp_path):
    text = '<?xml version="1.0" encoding="utf-8"?>\n' + pathlib.Path(ARM5).read_text("utf-8")
    want = jk.load(ARM5, ee="tool")
    _same_chain(jk.load("\ufeff" + text, ee="tool"), want)
    path = tmp_path / "bom.xml"
    path.write_text("\ufeff" + text, encoding="utf-8")
    _same_chain(jk.load(path, ee="tool"), want)


def test_fixed_body_as_ee_matches_mujoco():
    chain = jk.load(ARM5, ee="bracket")
    assert chain.joint_names == ("j1", "j2", "j3")
    q = np.array([0.7, -0.4, 0.15])
    model = compile_model(ARM5)
    data = mujoco.MjData(model)
    data.qpos[:3] = q
    mujoco.mj_kinematics(model, data)
    b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "bracket")
    pose = np.asarray(jk.end_effector(chain, q))
    np.testing.assert_allclose(pose[:3, 3], data.xpos[b], atol=1e-12)
    np.testing.assert_allclose(pose[:3, :3], data.xmat[b].reshape(3, 3), atol=1e-12)


def test_body_is_preferred_over_a_site_of_the_same_name():
    xml = (
        '<mujoco><worldbody><body name="a"><joint name="j" axis="0 0 1"/><geom size="0.1"/>'
        '<site name="a" pos="1 0 0"/></body></worldbody></mujoco>'
    )
    pose = np.asarray(jk.end_effector(jk.load(xml, ee="a"), np.array([0.3])))
    np.testing.assert_allclose(pose[:3, 3], 0.0, atol=1e-15)


def test_urdf_mujoco_extension_cannot_fuse_fixed_links():
    # the file asks for fusestatic="true", which would make the fixed link "tip" vanish
    chain = jk.load(URDF_BARE, ee="tip", base="a")
    assert chain.joint_names == ("jb",) and chain.frame_bodies == ("b", "tip")


# --- errors ---------------------------------------------------------------------------


def test_unknown_ee_lists_bodies_and_sites():
    with pytest.raises(jk.JaxkinError, match=r"^ee: no body or site named 'nope'") as err:
        jk.load(ARM5, ee="nope")
    for name in ("world", "base_link", "link3", "bracket", "tool"):
        assert repr(name) in str(err.value)


def test_unknown_base_lists_bodies():
    with pytest.raises(jk.JaxkinError, match=r"^base: no body named 'nope'") as err:
        jk.load(ARM5, ee="tool", base="nope")
    assert "'link2'" in str(err.value) and "'bracket'" in str(err.value)
    # a site is not a body
    with pytest.raises(jk.JaxkinError, match=r"^base: no body named 'tool'"):
        jk.load(ARM5, ee="link5", base="tool")


def test_unnamed_bodies_are_neither_listed_nor_found():
    xml = (
        '<mujoco><worldbody><body><joint axis="0 0 1"/><geom size="0.1"/>'
        '<body name="b"><joint axis="1 0 0"/><geom size="0.1"/></body></body>'
        "</worldbody></mujoco>"
    )
    chain = jk.load(xml, ee="b")
    assert chain.dof == 2 and chain.frame_bodies[0].startswith("<body")
    with pytest.raises(jk.JaxkinError, match=r"^ee: no body or site named") as err:
        jk.load(xml, ee=chain.frame_bodies[0])
    assert "<" not in str(err.value).split("bodies:")[1]


def test_free_joint_on_the_path():
    with pytest.raises(jk.JaxkinError, match=r"^ee: .*free joint 'free' of body 'floating'"):
        jk.load(FREE, ee="arm")
    # rooted at the floating body, the chain is serial again
    assert jk.load(FREE, ee="arm", base="floating").joint_names == ("hinge",)


def test_ball_joint_on_the_path():
    with pytest.raises(jk.JaxkinError, match=r"^ee: .*ball joint 'shoulder' of body 'upper'"):
        jk.load(BALL, ee="lower")
    assert jk.load(BALL, ee="lower", base="upper").joint_names == ("elbow",)


_LINK = (
    '<link name="{}"><inertial><mass value="1"/>'
    '<inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>'
)
_JOINT = (
    '<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
    '<origin xyz="1 0 0"/><axis xyz="0 0 1"/>'
    '<limit lower="{lower}" upper="{upper}" effort="1" velocity="1"/>{extra}</joint>'
)


def _urdf(j2_lower, j2_upper, j2_extra=""):
    """base -> l1 (j1, limits [-1, 1]) -> l2 (j2 as given) -> l3 (j3, limits [-2, 2])."""
    joints = [
        _JOINT.format(name="j1", parent="base", child="l1", lower=-1, upper=1, extra=""),
        _JOINT.format(name="j2", parent="l1", child="l2", lower=j2_lower, upper=j2_upper,
                      extra=j2_extra),
        _JOINT.format(name="j3", parent="l2", child="l3", lower=-2, upper=2, extra=""),
    ]  # fmt: skip
    links = "".join(_LINK.format(n) for n in ("base", "l1", "l2", "l3"))
    return f'<robot name="r">{links}{"".join(joints)}</robot>'


def test_mimic_joint_on_the_path_gives_a_tree_with_serial_shapes():
    mimic = _urdf(-1, 1, '<mimic joint="j1" multiplier="2" offset="0.1"/>')
    tree = jk.load(mimic, ee="l3")
    assert isinstance(tree, jk.SpatialTree) and tree.ee_shape == ()
    assert tree.joint_names == ("j1", "j3") and tree.full_joint_names == ("j1", "j2", "j3")
    # the URDF's mimic: j2 = multiplier * j1 + offset
    np.testing.assert_allclose(tree.full_q(np.array([0.3, -0.5])), [0.3, 0.7, -0.5], atol=1e-15)
    assert jk.end_effector(tree, np.zeros(2)).shape == (4, 4)
    assert jk.jacobian(tree, np.zeros(2)).shape == (6, 2)
    assert jk.load(mimic, ee="l1").joint_names == ("j1",)  # the follower is off the path
    # the Panda's second finger mimics the first: the arm and the first finger still load
    assert isinstance(jk.load(PANDA, ee="panda_hand"), jk.SpatialChain)
    assert jk.load(PANDA, ee="panda_leftfinger").joint_names[-1] == "panda_finger_joint1"
    assert jk.load(PANDA, ee="panda_rightfinger").joint_names[-1] == "panda_finger_joint1"


def test_locked_urdf_joints_load_and_reversed_limits_are_refused():
    # lower == upper (MuJoCo would load it unlimited): the joint is locked at that value,
    # and IK keeps it there
    locked = jk.load(_urdf(0.5, 0.5), ee="l3")
    np.testing.assert_array_equal(np.asarray(locked.limits)[1], [0.5, 0.5])
    goal = jk.end_effector(locked, np.array([0.3, 0.5, -0.4]))
    res = jk.ik(locked, goal[:3, 3], restarts=2)
    assert bool(res.success) and float(res.q[1]) == 0.5
    with pytest.raises(jk.JaxkinError, match=r"^ee: joint 'j2' has lower limit 1.0 > upper"):
        jk.load(_urdf(1, -1), ee="l3")
    assert jk.load(_urdf(1, -1), ee="l1").joint_names == ("j1",)  # off the path
    limits = np.asarray(jk.load(_urdf(-0.5, 0.5), ee="l3").limits)
    np.testing.assert_array_equal(limits, [[-1, 1], [-0.5, 0.5], [-2, 2]])


def test_locked_urdf_joint_leaves_no_mujoco_log(tmp_path, monkeypatch):
    # MuJoCo >= 4 warns of equal limits and writes MUJOCO_LOG.TXT into the working
    # directory; load hands it the locked joint without its bounds (unlimited as before)
    monkeypatch.chdir(tmp_path)
    locked = jk.load(_urdf(0.5, 0.5), ee="l3")
    assert list(tmp_path.iterdir()) == []
    np.testing.assert_array_equal(np.asarray(locked.limits)[1], [0.5, 0.5])
    model = compile_model(_urdf(0.5, 0.5))
    assert model.jnt_limited.tolist() == [1, 0, 1]
    assert list(tmp_path.iterdir()) == []


def test_base_not_an_ancestor_of_ee():
    with pytest.raises(jk.JaxkinError, match=r"^base: body 'side' is not an ancestor") as err:
        jk.load(ARM6, ee="tool", base="side")
    assert "'l2'" in str(err.value) and "'tool'" in str(err.value)
    with pytest.raises(jk.JaxkinError, match=r"^base: body 'link5' is not an ancestor"):
        jk.load(ARM5, ee="link2", base="link5")  # below ee, not above


@pytest.mark.parametrize(
    ("ee", "base"), [("base_link", None), ("bracket", "link3"), ("link2", "link2")]
)
def test_path_without_joints(ee, base):
    with pytest.raises(jk.JaxkinError, match=r"^ee: no hinge or slide joint between"):
        jk.load(ARM5, ee=ee, base=base)


def test_missing_file_directory_and_empty_string(tmp_path):
    missing = str(tmp_path / "missing.xml")
    with pytest.raises(jk.JaxkinError, match=r"^path_or_xml: no such file .*missing\.xml"):
        jk.load(missing, ee="tool")
    with pytest.raises(jk.JaxkinError, match=r"^path_or_xml: .* is a directory"):
        jk.load(tmp_path, ee="tool")
    with pytest.raises(jk.JaxkinError, match=r"^path_or_xml: .*empty string"):
        jk.load("", ee="tool")


def test_malformed_xml(tmp_path):
    with pytest.raises(jk.JaxkinError, match=r"^path_or_xml: not well-formed XML"):
        jk.load("<mujoco><worldbody></mujoco>", ee="tool")
    path = tmp_path / "broken.urdf"
    path.write_text('<robot name="r"><link name="a"></robot>')
    with pytest.raises(jk.JaxkinError, match=r"^path_or_xml: not well-formed XML"):
        jk.load(path, ee="a")


def test_root_element_neither_mjcf_nor_urdf():
    with pytest.raises(jk.JaxkinError, match=r"^path_or_xml: expected an MJCF .* got <sdf>"):
        jk.load('<sdf version="1.6"><model name="m"/></sdf>', ee="link")


def test_model_mujoco_cannot_compile():
    with pytest.raises(jk.JaxkinError, match=r"^path_or_xml: MuJoCo could not compile"):
        jk.load(
            '<mujoco><worldbody><body name="a"><joint type="spin"/></body></worldbody></mujoco>',
            ee="a",
        )


@pytest.mark.parametrize("ee", [3, None, b"tool", {"tool"}])
def test_ee_not_a_string(ee):
    with pytest.raises(jk.JaxkinError, match=r"^ee: expected a body or site name \(str\)"):
        jk.load(ARM5, ee=ee)


def test_a_list_of_one_ee_is_a_tree():
    tree = jk.load(ARM5, ee=["tool"])
    assert isinstance(tree, jk.SpatialTree) and tree.ee_shape == (1,)
    assert jk.end_effector(tree, np.zeros(tree.dof)).shape == (1, 4, 4)


@pytest.mark.parametrize("base", [0, ["link1"]])
def test_base_not_a_string(base):
    with pytest.raises(jk.JaxkinError, match=r"^base: expected a body name \(str\)"):
        jk.load(ARM5, ee="tool", base=base)


@pytest.mark.parametrize("source", [3, None, b"<mujoco/>"])
def test_source_not_a_string(source):
    with pytest.raises(jk.JaxkinError, match=r"^path_or_xml: expected a path or XML text"):
        jk.load(source, ee="tool")
