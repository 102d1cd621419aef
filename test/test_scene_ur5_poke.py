"""The packaged ur5_poke scene: a held UR5 from its URDF follows the scripted joint trajectory
(config/controllers/ur5_poke.yaml), presses its wrist into the soft block, which gives, and lifts away;
nothing passes through, the joints end where the trajectory does."""
import numpy as np
import pytest

from atom_previz.control import Script
from atom_previz.control.scripted import ScriptedRun
from atom_previz.engine import World, load_scene
from atom_previz.engine.slips import SlipWatch


@pytest.fixture(scope="module")
def poked():
    script = Script.load("ur5_poke")
    model = load_scene(script.scene)
    world = World(model)
    run = ScriptedRun(world, script.controller(model))
    block = model.component("block")
    b = np.arange(block.start, block.stop)
    arm = np.arange(0, block.start)
    watch = SlipWatch(world)
    closest, dent, before = np.inf, 0.0, None
    while world.state.time < script.duration - 1e-9:
        watch.advance(run.step, 20)
        x = world.state.x
        if before is None and world.state.time >= 3.0:  # above the block, not yet touching
            before = x[b].copy()
        closest = min(closest, float(np.linalg.norm(x[b][:, None] - x[arm][None], axis=2).min()))
        if before is not None:
            dent = max(dent, float((before[:, 2] - x[b][:, 2]).max()))
    return model, world, watch, closest, dent


def test_the_wrist_presses_the_block_which_gives(poked):
    model, world, watch, closest, dent = poked
    assert closest < 2.0  # in contact (atoms touch at 2)
    assert dent > 0.5, dent  # 1.5 radii on 2026-12-21


def test_nothing_passes_through(poked):
    _, _, watch, closest, _ = poked
    assert watch.count == 0, watch.summary(poked[0])
    assert closest > 1.0


def test_the_arm_ends_where_its_trajectory_does(poked):
    model, world, _, _, _ = poked
    m = world.motors
    last = {"shoulder_lift_joint": -1.2, "elbow_joint": 1.2, "wrist_1_joint": -0.2}
    for name, q in last.items():
        assert m.positions[m.index[name]] == pytest.approx(q, abs=0.02), name


def test_the_controller_node_drives_the_sim_through_its_joint_trajectory():
    """`controller --script ur5_poke` sends the script's joint keyframes to `sim ur5_poke` as one
    ~/joint_trajectory: over DDS the elbow follows it (up to 1.58 rad at the press, from 1.0)."""
    import sys

    from sensor_msgs.msg import JointState
    from std_srvs.srv import SetBool

    from atom_previz.ros import messages
    from ros_helpers import Client, domain_id, start_sim, stop_cleanly

    domain = domain_id(172)
    sim = start_sim(["ur5_poke", "--paused"], domain)
    ctl = start_sim(["--script", "ur5_poke"], domain, cmd=[sys.executable, "-m", "atom_previz", "controller"])
    client = Client(domain)
    try:
        client.subscribe(JointState, "/joint_states")
        client.spin_until(lambda: client.node.count_publishers("/atom_previz/joint_trajectory") > 0, 240,
                          "the controller's publisher")
        assert client.call(SetBool, "/atom_previz/pause", SetBool.Request(data=False)).success

        highest = []  # the elbow over the run: the trajectory starts when the sim takes it, a cloud or two late

        def pressed():
            msg = client.last.get("/joint_states")
            if msg is None:
                return False
            highest.append(msg.position[list(msg.name).index("elbow_joint")])
            return messages.to_seconds(msg.header.stamp) >= 8.5

        client.spin_until(pressed, 180, "8.5 s of simulation")
        assert max(highest) == pytest.approx(1.5783, abs=0.03), max(highest)  # the press keyframe, held 1 s
        assert ctl.poll() is None and sim.poll() is None
    finally:
        client.close()
        stop_cleanly(ctl, sim)
