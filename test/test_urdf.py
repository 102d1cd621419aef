"""Robots from URDF (atom_previz.engine.urdf): real URDFs from the example-robot-data wheel nobody here wrote,
their forward kinematics against yourdfpy's own, package:// resolution, and every bad input as one line."""
from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest

from atom_previz.engine import SceneError
from atom_previz.engine import urdf as U

ROBOTS = "package://example-robot-data/robots"
PENDULUM = "double_pendulum_description/urdf/double_pendulum_simple.urdf"
UR5 = "ur_description/urdf/ur5_robot.urdf"
PANDA = "panda_description/urdf/panda.urdf"


@pytest.fixture(scope="module")
def data_dir():
    """example-robot-data's robots folder, found as package:// finds it (the wheel's cmeel.prefix/share)."""
    found = [c for c in U.package_candidates("example-robot-data", U.Path("/nowhere/x.urdf")) if c.is_dir()]
    assert found, "example-robot-data is a pinned test dependency (make venv installs it)"
    return found[0] / "robots"


def tree_of(path):
    """yourdfpy's own model with its scene graph: the reference forward kinematics."""
    import yourdfpy

    return yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False, load_collision_meshes=False)


@pytest.mark.parametrize("name", [PENDULUM, UR5, PANDA])
def test_forward_kinematics_equal_yourdfpys_at_random_positions(data_dir, name):
    robot = U.load_robot(data_dir / name)
    ref = tree_of(data_dir / name)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = {}
        for j in robot.moving:
            lo, hi = (j.lower, j.upper) if j.lower is not None else (-math.pi, math.pi)
            q[j.name] = float(rng.uniform(lo, hi))
        q = U.positions(robot, {k: v for k, v in q.items() if robot.joint(k).mimic is None})
        ref.update_cfg({k: q[k] for k in ref.actuated_joint_names})
        frames = U.forward(robot, q)
        for link in robot.links:
            np.testing.assert_allclose(frames[link], ref.get_transform(link, robot.root), atol=1e-12, rtol=0)


def test_the_real_robots_load_as_they_are(data_dir):
    ur5 = U.load_robot(data_dir / UR5)
    assert [j.name for j in ur5.moving] == ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
                                            "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]
    kinds = {link: [(e.kind, e.source) for e in ur5.elements[link]] for link in ur5.links}
    assert kinds["upper_arm_link"] == [("mesh", "collision")] and kinds["ee_link"] == [("box", "collision")]
    assert kinds["world"] == kinds["tool0"] == []  # frames only
    assert all(e.path.is_file() and e.path.suffix == ".stl" for link in ur5.links for e in ur5.elements[link]
               if e.kind == "mesh")
    panda = U.load_robot(data_dir / PANDA)
    kinds = [j.type for j in panda.moving]
    assert kinds.count("revolute") == 7 and kinds.count("prismatic") == 2
    mimic = [j for j in panda.moving if j.mimic is not None]
    assert len(mimic) == 1 and mimic[0].mimic[0] == "panda_finger_joint1"
    q = U.positions(panda, {"panda_finger_joint1": 0.02})
    assert q[mimic[0].name] == pytest.approx(0.02)
    pendulum = U.load_robot(data_dir / PENDULUM)  # revolute with limits [0, 0]: taken as no limits, said so
    assert [j.lower for j in pendulum.moving] == [None, None]
    assert any("joint1 has limits [0, 0]: taken as no limits" in n for n in pendulum.notes)
    assert U.positions(pendulum, {"joint1": 0.2})["joint1"] == 0.2


def test_a_link_without_collision_geometry_falls_back_to_its_visual_one(tmp_path):
    path = tmp_path / "r.urdf"
    path.write_text(robot_xml(extra_link='<link name="tip"><visual><geometry><sphere radius="0.1"/></geometry>'
                                         '</visual></link>', extra_joint=joint_xml("j2", "revolute", "arm", "tip")))
    robot = U.load_robot(path)
    assert [e.source for e in robot.elements["tip"]] == ["visual"]
    assert any("link tip has no collision geometry: its visual geometry is used" in n for n in robot.notes)
    visual = U.load_robot(path, geometry="visual")  # the other way round: arm has collision geometry only
    assert [e.source for e in visual.elements["tip"]] == ["visual"]
    assert [e.source for e in visual.elements["arm"]] == ["collision"]


def joint_xml(name, kind, parent, child, limits=' <limit lower="-1" upper="1" effort="5" velocity="1"/>'):
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>{limits if kind != "fixed" else ""}</joint>')


def robot_xml(extra_link="", extra_joint="", base_geometry='<box size="0.1 0.1 0.1"/>'):
    return textwrap.dedent(f"""\
        <?xml version="1.0"?>
        <robot name="r">
          <link name="base"><collision><geometry>{base_geometry}</geometry></collision></link>
          <link name="arm"><collision><geometry><cylinder radius="0.02" length="0.2"/></geometry></collision></link>
          {joint_xml("j1", "revolute", "base", "arm")}
          {extra_link}
          {extra_joint}
        </robot>
        """)


def test_package_uris_resolve_from_the_scenes_map_ros_package_path_and_an_ancestor(tmp_path, monkeypatch):
    pkg = tmp_path / "ws" / "my_robot"
    (pkg / "urdf").mkdir(parents=True)
    (pkg / "meshes").mkdir()
    urdf = pkg / "urdf" / "r.urdf"
    assert U.resolve("package://my_robot/meshes/a.stl", urdf) == pkg / "meshes" / "a.stl"  # an ancestor named so
    other = tmp_path / "elsewhere" / "my_robot"
    other.mkdir(parents=True)
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "elsewhere"))
    assert U.resolve("package://my_robot/meshes/a.stl", urdf) == other / "meshes" / "a.stl"
    mapped = tmp_path / "mapped"
    mapped.mkdir()
    assert U.resolve("package://my_robot/a.stl", urdf, {"my_robot": str(mapped)}) == mapped / "a.stl"
    assert U.resolve("file:///abs/a.stl", urdf) == U.Path("/abs/a.stl")
    assert U.resolve("meshes/a.stl", urdf) == pkg / "urdf" / "meshes" / "a.stl"
    with pytest.raises(SceneError) as e:
        U.resolve("package://no_such_pkg/a.stl", urdf)
    msg = str(e.value)
    assert "unknown package 'no_such_pkg'" in msg and "looked in" in msg and "\n" not in msg
    assert "urdf.packages: {no_such_pkg: DIR}" in msg


BAD = [
    (lambda p: p.with_name("missing.urdf"), None, "no such URDF file"),
    (None, "<robot name='r'><link name='a'></robot>", "not valid XML"),
    (None, robot_xml(extra_joint=joint_xml("j2", "revolute", "arm", "ghost")),
     "joint j2 names an unknown child link 'ghost'"),
    (None, robot_xml(extra_link='<link name="loose"/>'), "2 root links (base, loose): a URDF is one tree"),
    (None, robot_xml(extra_link='<link name="x"/>', extra_joint=joint_xml("j2", "fixed", "base", "x")
                     + joint_xml("j3", "fixed", "arm", "x")), "link x is the child of two joints (a kinematic loop)"),
    (None, robot_xml(extra_link='<link name="x"/>', extra_joint=joint_xml("j2", "floating", "arm", "x")),
     "joint j2 is floating: this model builds revolute, continuous, prismatic and fixed joints only"),
    (None, robot_xml(base_geometry='<mesh filename="meshes/none.stl"/>'), "link base: mesh file"),
    (None, robot_xml(base_geometry='<mesh filename="package://nope_pkg/none.stl"/>'), "unknown package 'nope_pkg'"),
]


@pytest.mark.parametrize("where, text, expected", BAD, ids=["missing", "xml", "unknown-link", "two-roots", "loop",
                                                             "floating", "mesh-file", "package"])
def test_bad_urdfs_are_one_line_naming_the_file(tmp_path, where, text, expected):
    path = tmp_path / "r.urdf"
    path.write_text(text or robot_xml())
    target = where(path) if where else path
    with pytest.raises(SceneError) as e:
        U.load_robot(target)
    msg = str(e.value)
    assert expected in msg and msg.startswith(str(target)) and "\n" not in msg, msg


def test_initial_positions_are_checked_against_the_joints(tmp_path):
    path = tmp_path / "r.urdf"
    path.write_text(robot_xml())
    robot = U.load_robot(path)
    assert U.positions(robot, {"j1": 0.5}) == {"j1": 0.5}
    with pytest.raises(SceneError, match=r"initial names 'elbow', not a moving joint \(moving joints: j1\)"):
        U.positions(robot, {"elbow": 0.1})
    with pytest.raises(SceneError, match=r"initial j1 = 1.5 is beyond its limits \[-1, 1\]"):
        U.positions(robot, {"j1": 1.5})
    with pytest.raises(SceneError, match="initial j1: must be a finite number"):
        U.positions(robot, {"j1": float("nan")})


def test_a_xacro_file_is_expanded(tmp_path):
    pytest.importorskip("xacro")
    path = tmp_path / "r.urdf.xacro"
    path.write_text(textwrap.dedent("""\
        <?xml version="1.0"?>
        <robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro">
          <xacro:property name="len" value="0.2"/>
          <link name="base"><collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
          <link name="arm"><collision><geometry><cylinder radius="0.02" length="${len}"/></geometry></collision></link>
          <joint name="j1" type="continuous"><parent link="base"/><child link="arm"/><axis xyz="0 1 0"/></joint>
        </robot>
        """))
    path = path.rename(tmp_path / "r.xacro")
    robot = U.load_robot(path)
    assert robot.elements["arm"][0].length == pytest.approx(0.2) and robot.moving[0].type == "continuous"


def test_the_robot_model_is_the_urdf_in_scene_units():
    """urdf.scaled: every origin, size, radius, length and mesh scale times the scale; limits as they are."""
    from lxml import etree

    text = ('<robot name="r"><link name="a"><visual><origin xyz="0.1 0 -0.2" rpy="0 1 0"/><geometry><box size="0.1 '
            '0.2 0.3"/></geometry></visual><collision><geometry><mesh filename="file:///m.stl"/></geometry>'
            '</collision></link><link name="b"><visual><geometry><cylinder radius="0.05" length="0.4"/></geometry>'
            '</visual></link><joint name="j" type="prismatic"><parent link="a"/><child link="b"/>'
            '<origin xyz="0 0.5 0"/><axis xyz="1 0 0"/><limit lower="0" upper="0.04" effort="1" velocity="1"/>'
            '</joint></robot>')
    root = etree.fromstring(U.scaled(text, 40.0).encode())
    origins = [o.get("xyz") for o in root.iter("origin")]
    assert origins == ["4.0 0.0 -8.0", "0.0 20.0 0.0"] and root.find(".//origin").get("rpy") == "0 1 0"
    assert root.find(".//box").get("size") == "4.0 8.0 12.0"
    assert root.find(".//mesh").get("scale") == "40.0 40.0 40.0"
    cyl = root.find(".//cylinder")
    assert (cyl.get("radius"), cyl.get("length")) == ("2.0", "16.0")
    assert root.find(".//limit").get("upper") == "0.04"
