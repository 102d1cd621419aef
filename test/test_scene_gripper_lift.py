"""The packaged gripper_lift scene: the scripted grasp lifts the ball, a zero controller leaves it on the floor,
nothing passes through; the same script drives the sim node from the controller node over DDS."""
import subprocess
import sys

import numpy as np
import pytest

from atom_previz.control import Env, Script, ScriptError, ScriptedController
from atom_previz.engine import load_scene

SAMPLE = 5  # control periods between the sampled steps of the distance check


def _run(zero: bool):
    script = Script.load("gripper_lift")
    model = load_scene(script.scene)
    ctl = script.controller(model)
    env = Env(model, observe=ctl.actuators, control_dt=script.control_dt)
    obs = env.reset()
    closest, k = np.inf, 0
    while obs.time < script.duration - 1e-9:
        f = ctl(obs)
        obs = env.step(np.zeros_like(f) if zero else f)
        k += 1
        if k % SAMPLE == 0:
            x = env.world.state.x
            d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(axis=-1)
            np.fill_diagonal(d2, np.inf)
            closest = min(closest, float(np.sqrt(d2.min())))
    ball = model.component("ball")
    return model, env.world.state.x.copy(), ball, closest


@pytest.fixture(scope="module")
def lifted():
    return _run(zero=False)


@pytest.fixture(scope="module")
def resting():
    return _run(zero=True)


RADIUS = 2.9  # the ball's `shape: {sphere: {radius}}` in config/scenes/gripper_lift.yaml


def test_the_scene_is_one_finger_part_used_twice_mirrored():
    m = load_scene("gripper_lift")
    assert [a.name for a in m.actuators] == ["gripper/palm/lift", "gripper/finger_left/bar/drive",
                                             "gripper/finger_left/tip/hook", "gripper/finger_right/bar/drive",
                                             "gripper/finger_right/tip/hook"]
    left, right = (m.component(f"gripper/finger_{s}/bar") for s in ("left", "right"))
    xl, xr = m.x0[left.start:left.stop], m.x0[right.start:right.stop]
    mirrored = xl * [-1, -1, 1]  # yaw by pi: (x, y) -> (-x, -y)
    assert np.allclose(np.sort(mirrored, axis=0), np.sort(xr, axis=0), atol=1e-12)
    assert m.plane_names == ("floor",) and m.gravity[2] < 0


def test_the_script_lifts_the_ball_held_between_the_fingers(lifted):
    model, x, ball, closest = lifted
    xb = x[ball.start:ball.stop]
    assert xb[:, 2].min() - 1.0 >= 3 * RADIUS  # the lowest atom's underside, 3 radii above the floor (z = 0)
    tips = [model.component(f"gripper/finger_{s}/tip") for s in ("left", "right")]
    tl, tr = (x[c.start:c.stop] for c in tips)
    assert tl[:, 0].max() < xb[:, 0].mean() < tr[:, 0].min()  # between the fingers
    assert (tl[:, 2] < xb[:, 2].mean()).all() and (tr[:, 2] < xb[:, 2].mean()).all()  # tips under its middle
    assert np.abs(xb[:, :2].mean(axis=0)).max() < 0.5
    assert closest > 1.0, closest


def test_a_zero_controller_leaves_the_ball_on_the_floor(resting):
    model, x, ball, closest = resting
    xb = x[ball.start:ball.stop]
    assert xb[:, 2].min() < 1.0  # touching the floor plane (contact while z < 1)
    assert closest > 1.0, closest


def test_bad_scripts_are_one_line(tmp_path):
    bad = tmp_path / "s.yaml"
    bad.write_text("scene: gripper_lift\nkeyframes: [{time: 1, offsets: {gripper/thumb: [0, 0, 1]}}]\n")
    with pytest.raises(ScriptError, match=r"s\.yaml: keyframes\[0\]\.offsets\.gripper/thumb: no actuator"):
        ScriptedController(load_scene("gripper_lift"), Script.load(str(bad)))
    bad.write_text("scene: gripper_lift\nkeyframes: [{time: 2}, {time: 1}]\n")
    with pytest.raises(ScriptError, match=r"keyframes\[1\]\.time: keyframe times must increase"):
        Script.load(str(bad))
    r = subprocess.run([sys.executable, "-m", "atom_previz", "run", "gripper_lift", "--controller", str(bad)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--controller" in r.stderr, r.stderr


def test_the_controller_node_drives_the_sim_node_to_lift():
    from ros_helpers import Client, domain_id, start_sim, stop_cleanly
    from sensor_msgs.msg import PointCloud2
    from std_srvs.srv import SetBool

    from atom_previz.ros import messages

    model = load_scene("gripper_lift")
    ball = model.component("ball")
    domain = domain_id(113)
    # paused until the controller is up; no force clamp (the servo carries 18-atom bodies against gravity)
    sim = start_sim(["gripper_lift", "--paused", "--max-force", "0"], domain)
    ctl = start_sim(["--script", "gripper_lift"], domain, cmd=[sys.executable, "-m", "atom_previz", "controller"])
    client = Client(domain)
    try:
        from std_msgs.msg import Float64MultiArray

        client.subscribe(Float64MultiArray, "/atom_previz/actuators")
        client.subscribe(PointCloud2, "/atom_previz/cloud")
        # the controller is up once its publisher is in the graph (a paused sim's one cloud may bring one command
        # before this client has matched it, and no more until the sim runs): then the sim runs
        client.spin_until(lambda: client.node.count_publishers("/atom_previz/actuators") > 0, 240,
                          "the controller's publisher")
        assert client.call(SetBool, "/atom_previz/pause", SetBool.Request(data=False)).success
        end = Script.load("gripper_lift").duration

        def done():
            msg = client.last.get("/atom_previz/cloud")
            return msg is not None and messages.to_seconds(msg.header.stamp) >= end

        client.spin_until(done, 120, f"{end:g} s of simulation")
        a = messages.cloud_array(client.last["/atom_previz/cloud"])
        z = a["z"][(a["atom"] >= ball.start) & (a["atom"] < ball.stop)]
        assert z.min() - 1.0 >= 3 * RADIUS, z.min()
        assert ctl.poll() is None and sim.poll() is None
    finally:
        client.close()
        stop_cleanly(ctl, sim)


def test_the_tutorial_builds_the_packaged_scene(tmp_path):
    """docs/tutorial.md's files (written out as a reader would) give the packaged gripper_lift model."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    doc = (root / "docs" / "tutorial.md").read_text()
    files = dict((m.group(1), m.group(2)) for m in re.finditer(r"```yaml\n# (\S+)\n(.*?)```", doc, re.S))
    assert sorted(files) == ["finger.yaml", "gripper.yaml", "lift.yaml", "scene.yaml"]
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    assert files["finger.yaml"] == (root / "config/parts/finger.yaml").read_text()
    assert "joint's friction" not in files["finger.yaml"]  # damping is drag on absolute velocity (Eq. 2)
    assert files["gripper.yaml"] == (root / "config/parts/gripper.yaml").read_text()
    mine, packaged = load_scene(tmp_path / "scene.yaml"), load_scene("gripper_lift")
    assert np.array_equal(mine.x0, packaged.x0) and np.array_equal(mine.bonds, packaged.bonds)
    assert [a.name for a in mine.actuators] == [a.name for a in packaged.actuators]
    a, b = Script.load(str(tmp_path / "lift.yaml")), Script.load("gripper_lift")
    assert a.times == b.times and a.scene == str(tmp_path / "scene.yaml")
    assert all(k1 == k2 and all(np.array_equal(o1[k], o2[k]) for k in o1)
               for o1, o2 in zip(a.offsets, b.offsets) for k1, k2 in [(sorted(o1), sorted(o2))])
