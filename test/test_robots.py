"""The `urdf:` component (atom_previz.engine.robots through parts.py): a real URDF becomes one component per
body and an axle per revolute joint, placed by forward kinematics; bad specs are one line."""
from __future__ import annotations

import numpy as np
import pytest

from atom_previz.engine import SceneError, World, load_scene_text
from atom_previz.engine import urdf as U
from atom_previz.engine.joints import AtomJoint, JointReader

PENDULUM = "package://example-robot-data/robots/double_pendulum_description/urdf/double_pendulum_simple.urdf"
UR5 = "package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"


def scene(urdf: str, extra: str = "", tau: float = 0.01) -> str:
    return (f"tau: {tau}\ngravity: [0, 0, -9.81]\ncomponents:\n  - name: pend\n    urdf: {{file: {urdf}, "
            f"scale: 200, hold: false, initial: {{joint1: 0.2}}{extra}}}\n    damping: 0.0\n")


def span(model, name) -> np.ndarray:
    c = next(c for c in model.components if c.name == name)
    return np.arange(c.start, c.stop)


def test_a_urdf_becomes_bodies_and_axles_placed_by_forward_kinematics(tmp_path):
    model = load_scene_text(scene(PENDULUM), str(tmp_path / "s.yaml"))
    names = [c.name for c in model.components]
    assert names == ["pend/base_link", "pend/link1", "pend/link2", "pend/joint1.axle", "pend/joint2.axle"]
    assert model.fixed[span(model, "pend/base_link")].all() and not model.fixed[span(model, "pend/link1")].any()
    robot = U.load_robot(U.resolve(PENDULUM, tmp_path / "s.urdf"))
    frames = U.forward(robot, U.positions(robot, {"joint1": 0.2}))
    for link in ("base_link", "link1", "link2"):  # every atom inside its link's box, placed at the start
        (box,) = robot.elements[link]
        f = frames[link] @ box.origin
        local = (model.x0[span(model, f"pend/{link}")] - 200 * f[:3, 3]) @ f[:3, :3]
        assert (np.abs(local) <= 200 * np.asarray(box.size) / 2 + 1e-9).all(), link
    axle = model.x0[span(model, "pend/joint1.axle")]
    joint = robot.joint("joint1")
    point = 200 * (frames["base_link"] @ joint.origin)[:3, 3]
    axis = frames["base_link"][:3, :3] @ joint.axis
    t = (axle - point) @ axis  # on the joint axis, a spacing apart, over the origin a spacing either side at least
    np.testing.assert_allclose(axle - point - np.outer(t, axis), 0, atol=1e-9)
    np.testing.assert_allclose(np.diff(t), 2.0, atol=1e-9)
    assert t.min() <= -2.0 + 1e-9 and t.max() >= 2.0 - 1e-9
    bonded = {frozenset(map(int, b)) for b in model.bonds}  # the axle holds both bodies
    for body in ("pend/base_link", "pend/link1"):
        for a in span(model, "pend/joint1.axle"):
            assert sum(frozenset((int(a), int(k))) in bonded for k in span(model, body)) >= 3


def test_the_limp_pendulum_falls_about_its_axle(tmp_path):
    """Released at 0.2 rad from upright, the first link turns away from the vertical about its axle; the joint
    read from the atoms (engine/joints.py) follows it, and the axle stays on the base."""
    model = load_scene_text(scene(PENDULUM, tau=0.001), str(tmp_path / "s.yaml"))
    w = World(model)
    x0 = w.state.x.copy()
    axle = x0[span(model, "pend/joint1.axle")]
    axis = (axle[-1] - axle[0]) / np.linalg.norm(axle[-1] - axle[0])
    reader = JointReader([AtomJoint("joint1", "revolute", span(model, "pend/base_link"), span(model, "pend/link1"),
                                    axis, axle.mean(axis=0), 0.2)], x0)
    assert reader.positions(x0)[0] == pytest.approx(0.2, abs=1e-9)
    w.step(1500)
    q, rate = reader.positions(w.state.x)[0], reader.velocities(w.state.x, w.state.v)[0]
    assert q > 0.3 and rate > 0, (q, rate)  # falling further from upright (gravity), about the axle
    drift = np.abs(w.state.x[span(model, "pend/joint1.axle")] - axle).max()
    assert drift < 0.5, drift  # the axle atoms stay where the fixed base holds them


def test_the_ur5_loads_from_its_collision_meshes(tmp_path):
    text = ("components:\n  - name: arm\n    urdf: {file: " + UR5 + ", hold: false, "
            "initial: {shoulder_lift_joint: -1.2, elbow_joint: 1.0}}\n")
    model = load_scene_text(text, str(tmp_path / "s.yaml"))
    names = [c.name for c in model.components]
    assert names[:3] == ["arm/base_link", "arm/shoulder_link", "arm/upper_arm_link"]
    assert sum(n.endswith(".axle") for n in names) == 6
    assert all(c.count > 0 for c in model.components)


@pytest.mark.parametrize("spec, expected", [
    ("scale: 0, hold: false", "urdf.scale: must be > 0, got 0"),
    ("hold: false, colour: red", "urdf.colour: unknown key"),
    ("motors: {bandwidth: 0}", "urdf.motors.bandwidth: must be > 0, got 0"),
    ("motors: {max_effort: {nope: 1}}", "urdf.motors.max_effort: names 'nope', not a moving joint"),
    ("hold: false, initial: {joint1: 0.2, nope: 1}", "initial names 'nope', not a moving joint"),
    ("hold: false, packages: 3", "urdf.packages: must be a mapping of package: folder"),
    ("hold: false, file: none.urdf", "none.urdf: no such URDF file"),
    ("hold: false, scale: 1000000000", "atoms at scale 1e+09 and spacing 2, over the 20000000 that fit: scale 7.2e+03"),
], ids=["scale", "key", "bandwidth", "max_effort", "initial", "packages", "file", "too_many"])
def test_bad_urdf_specs_are_one_line(tmp_path, spec, expected):
    file = "" if "file:" in spec else f"file: {PENDULUM}, "
    text = f"components:\n  - name: pend\n    urdf: {{{file}{spec}}}\n"
    with pytest.raises(SceneError) as e:
        load_scene_text(text, str(tmp_path / "s.yaml"))
    msg = str(e.value)
    assert expected in msg and "\n" not in msg and msg.startswith(str(tmp_path / "s.yaml")), msg


def test_run_json_adds_the_joints(tmp_path):
    import json
    import subprocess
    import sys

    path = tmp_path / "pendulum.yaml"
    path.write_text(scene(PENDULUM, tau=0.001))
    r = subprocess.run([sys.executable, "-m", "atom_previz", "run", str(path), "--steps", "300", "--json"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    joints = json.loads(r.stdout)["joints"]
    assert joints["names"] == ["joint1", "joint2"]
    assert len(joints["positions"]) == len(joints["velocities"]) == 2 and joints["positions"][0] > 0.2


def test_a_limp_pendulum_swings_with_the_period_of_rigid_body_theory():
    """A rod on a continuous joint (scripts/robot_pendulum.py), released from 0.2 rad without damping at
    dt = tau = 0.01, g = 9.81: its period within 2 % of 2 pi sqrt(I / (g |sum r_perp|)) from its own atoms
    (+1.93 %: only just; +0.51 % at tau = dt = 0.001)."""
    import runpy
    from pathlib import Path

    script = Path(__file__).resolve().parent.parent / "scripts" / "robot_pendulum.py"
    r = runpy.run_path(str(script))["period_error"](40.0, 3.0, 0.01, 0.01)
    assert abs(r["error"]) < 0.02, r
    assert r["atoms"] == 36


def test_a_robots_bag_holds_its_joint_states_and_description_and_verifies(tmp_path):
    import subprocess
    import sys

    from atom_previz.record.reader import Bag

    path = tmp_path / "pendulum.yaml"
    path.write_text(scene(PENDULUM, tau=0.001))
    bag = tmp_path / "bag"
    r = subprocess.run([sys.executable, "-m", "atom_previz", "run", str(path), "--steps", "300", "--record", str(bag)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    counts = Bag(bag).counts()
    assert counts["/joint_states"] == counts["/atom_previz/cloud"] > 5 and counts["/robot_description"] == 1
    states = [m for _, _, m in Bag(bag).messages(["/joint_states"])]
    assert list(states[0].name) == ["joint1", "joint2"] and states[0].position[0] == pytest.approx(0.2, abs=1e-9)
    assert "package://" not in next(m for _, _, m in Bag(bag).messages(["/robot_description"])).data
    v = subprocess.run([sys.executable, "-m", "atom_previz", "verify", str(bag)], capture_output=True, text=True,
                       timeout=300)
    assert v.returncode == 0 and "reproduced exactly" in v.stdout, v.stdout + v.stderr


def test_link_frames_follow_the_atoms_from_forward_kinematics(tmp_path):
    """Every link's frame at the start is the URDF's forward kinematics at the initial positions (scaled and
    posed); after any rigid motion of the robot it moves with it; and the frames agree with the joints read
    from the same atoms."""
    from atom_previz.engine.joints import link_frames, twist
    from atom_previz.engine.parts import rpy_matrix

    text = scene(PENDULUM, tau=0.001) + "    pose: {position: [5, -3, 2], rpy: [0.3, -0.2, 1.0]}\n"
    model = load_scene_text(text, str(tmp_path / "s.yaml"))
    robot = U.load_robot(U.resolve(PENDULUM, tmp_path / "s.urdf"))
    fk = U.forward(robot, U.positions(robot, {"joint1": 0.2}))
    r, t = rpy_matrix(0.3, -0.2, 1.0), np.array([5.0, -3.0, 2.0])
    frames = link_frames(model, np.asarray(model.x0))
    assert set(frames) == {"base_link", "link1", "link2", "link3"}  # link3: frames only, on link2's body
    for link, f in frames.items():
        np.testing.assert_allclose(f[:3, :3], r @ fk[link][:3, :3], atol=1e-12)
        np.testing.assert_allclose(f[:3, 3], r @ (200 * fk[link][:3, 3]) + t, atol=1e-6 * 200)
    m = np.eye(4)  # a rigid motion of everything (the fixed base's frame stays: fixed atoms never move)
    m[:3, :3] = rpy_matrix(1.1, 0.4, -0.7)
    m[:3, 3] = [10.0, 20.0, -5.0]
    moved = link_frames(model, np.asarray(model.x0) @ m[:3, :3].T + m[:3, 3])
    for link in ("link1", "link2", "link3"):
        np.testing.assert_allclose(moved[link], m @ frames[link], atol=1e-9)
    w = World(model)
    w.step(800)
    now = link_frames(model, w.state.x)
    rel = (now["base_link"][:3, :3].T @ now["link1"][:3, :3]) @ (frames["base_link"][:3, :3].T
                                                                  @ frames["link1"][:3, :3]).T
    axis = frames["base_link"][:3, :3].T @ model.joints[0].axis
    q = JointReader.of(model).positions(w.state.x)[0]
    assert twist(rel, axis) == pytest.approx(q - 0.2, abs=1e-9)


def test_tf_carries_every_link_frame_as_ros_decodes_it(tmp_path):
    """/tf is encoded here (tf2_msgs is not on PyPI); rosbags' Jazzy types decode it to the link frames."""
    from rosbags.typesys import Stores, get_typestore

    from atom_previz.engine.joints import link_frames
    from atom_previz.engine.poses import rotation_matrices
    from atom_previz.ros.messages import time_msg, tf_cdr

    model = load_scene_text(scene(PENDULUM, tau=0.001), str(tmp_path / "s.yaml"))
    w = World(model)
    w.step(300)
    frames = link_frames(model, w.state.x)
    data = tf_cdr(frames, time_msg(w.state.time), "world")
    msg = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(data, "tf2_msgs/msg/TFMessage")
    assert [t.child_frame_id for t in msg.transforms] == list(frames)
    for t in msg.transforms:
        assert t.header.frame_id == "world" and t.header.stamp.sec + t.header.stamp.nanosec * 1e-9 == pytest.approx(0.3)
        f = frames[t.child_frame_id]
        tr, q = t.transform.translation, t.transform.rotation
        np.testing.assert_allclose([tr.x, tr.y, tr.z], f[:3, 3], atol=1e-12)
        np.testing.assert_allclose(rotation_matrices(np.array([[q.x, q.y, q.z, q.w]]))[0], f[:3, :3], atol=1e-12)


def test_saving_a_robot_scene_is_refused_before_any_work(tmp_path):
    """A saved scene would continue without the joints and their motors: one line, exit 2, nothing written."""
    import subprocess
    import sys

    path = tmp_path / "pendulum.yaml"
    path.write_text(scene(PENDULUM))
    r = subprocess.run([sys.executable, "-m", "atom_previz", "run", str(path), "--steps", "10", "--save-scene",
                        str(tmp_path / "saved" / "s.yaml")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "--save-scene" in r.stderr and "robot joints" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "saved").exists()


def test_every_example_robot_data_urdf_loads_or_says_why_in_one_line(tmp_path):
    """The 69 URDFs of the example-robot-data wheel, untidy as they come (open meshes, visual-only links,
    frames-only links between joints, missing mesh files): each loads and holds for 20 steps, or is refused
    in one line naming the file. 61 load on 2026-12-21; the rest name a missing mesh, a mimic of an unknown
    joint, a joint moving nothing, or a file yourdfpy cannot read."""
    from pathlib import Path

    root = Path(U.resolve(PENDULUM, tmp_path / "s.urdf")).parents[2]
    files = sorted(root.glob("*/urdf/*.urdf")) + sorted(root.glob("*/robots/*.urdf"))
    assert len(files) == 69
    loaded = 0
    for f in files:
        text = (f"tau: 0.005\ngravity: [0, 0, -0.5]\ncomponents:\n  - name: r\n    urdf: {{file: '{f}', scale: 40}}\n"
                "    damping: 0.05\n")
        try:
            model = load_scene_text(text, str(tmp_path / "s.yaml"))
        except SceneError as e:
            msg = str(e)
            assert "\n" not in msg and f.name in msg, msg
            continue
        World(model).step(20)
        loaded += 1
    assert loaded >= 61, loaded
