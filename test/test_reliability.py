"""Reliability: fuzzed commands, the faulted state, replay and determinism. Short; the heavy
load and memory checks are `make reliability` (test/reliability/), the soak is `make soak`."""
from __future__ import annotations

import json
import math
import os
import random
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from atom_previz.engine import World, load_scene_text
from atom_previz.control.commands import CommandError, Commands

from ros_helpers import ROOT, TWO_STRINGS_SCENE, close_in_process_sim, in_process_sim, world_of

SCENE = TWO_STRINGS_SCENE
NAMES = ["a", "b", "a/tip", "a/whole", "tip", "whole"]
FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, 1.0, -1.0, 1e308, -1e308,
                                                                                     5e-324, 1e30, 99.9, 100.1]))
VEC = st.tuples(FLOATS, FLOATS, FLOATS)
FRAME = st.one_of(st.sampled_from(NAMES + ["", " a", "A", "a/", "/a", "a/tip/x", "b/tip"]), st.text(max_size=40))
DATA = st.one_of(st.lists(FLOATS, max_size=12), st.lists(st.sampled_from([0.0, 1.0, 1e9]), min_size=6, max_size=6),
                 st.integers(0, 200_000).map(lambda n: [1.0] * n))
COMMAND = st.one_of(st.tuples(st.just("wrench"), FRAME, VEC, VEC), st.tuples(st.just("actuators"), DATA))


@pytest.fixture(scope="module")
def model():
    return load_scene_text(SCENE, "two_strings.yaml")


def one_line(text: str, topic: str) -> None:
    assert "\n" not in text and text.startswith(topic + ": "), text
    assert "Traceback" not in text


# --- commands, pure (no ROS) ------------------------------------------------------------------------
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cmds=st.lists(COMMAND, min_size=1, max_size=8))
def test_fuzzed_commands_are_accepted_clamped_or_rejected_in_one_line(model, cmds):
    c = Commands(model, timeout=0.5, max_force=100.0, wrench_topic="/w", actuators_topic="/act")
    world = World(model)
    for cmd in cmds:
        before = (dict(c.wrenches), c.actuator_forces)
        try:
            if cmd[0] == "wrench":
                c.set_wrench(cmd[1], cmd[2], cmd[3], world.state.time)
            else:
                c.set_actuators(cmd[1], world.state.time)
        except CommandError as e:
            one_line(str(e), "/w" if cmd[0] == "wrench" else "/act")
            assert e.field
            assert (dict(c.wrenches), c.actuator_forces) == before  # nothing changed
        c.apply(world.state.x, world.state.time, world.control.force)
        assert np.isfinite(world.control.force).all()
        for f, tq, _ in c.wrenches.values():
            assert np.linalg.norm(f) <= 100.0 * (1 + 1e-12) and np.linalg.norm(tq) <= 100.0 * (1 + 1e-12)
        world.step(5)  # clamped commands never blow the scene up
        assert np.isfinite(world.state.x).all() and np.isfinite(world.state.v).all()


# --- the node's handlers, in process (no DDS traffic needed) ---------------------------------------
@pytest.fixture(scope="module")
def node(tmp_path_factory):
    pytest.importorskip("rclpy")
    path = tmp_path_factory.mktemp("scene") / "two_strings.yaml"
    path.write_text(SCENE)
    n = in_process_sim(path, 150, publish_rate=20.0)
    n.scene_path = path
    yield n
    close_in_process_sim(n)


def wrench_msg(frame, force, torque):
    from geometry_msgs.msg import WrenchStamped

    m = WrenchStamped()
    m.header.frame_id = frame
    m.wrench.force.x, m.wrench.force.y, m.wrench.force.z = force
    m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z = torque
    return m


def actuators_msg(data):
    from std_msgs.msg import Float64MultiArray

    return Float64MultiArray(data=[float(v) for v in data])


def diag(node) -> dict:
    from atom_previz.ros import messages

    w = world_of(node)
    msg = messages.diagnostics(w, messages.time_msg(w.state.time), accepted=node.stats.accepted,
                               rejected=node.stats.rejected)
    return {kv.key: kv.value for kv in msg.status[0].values}


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cmds=st.lists(COMMAND, min_size=1, max_size=6))
def test_fuzzed_payloads_into_the_node_handlers_keep_it_running_and_counted(node, cmds):
    ref = Commands(node.model, node.p["command_timeout"], node.p["max_force"])
    a0, r0 = node.stats.accepted, node.stats.rejected
    bad = 0
    for cmd in cmds:
        try:
            if cmd[0] == "wrench":
                ref.set_wrench(cmd[1], cmd[2], cmd[3], 0.0)
                node.inputs.on_wrench(wrench_msg(*cmd[1:]))
            else:
                ref.set_actuators(cmd[1], 0.0)
                node.inputs.on_actuators(actuators_msg(cmd[1]))
        except CommandError:
            bad += 1
            if cmd[0] == "wrench":
                node.inputs.on_wrench(wrench_msg(*cmd[1:]))
            else:
                node.inputs.on_actuators(actuators_msg(cmd[1]))
        node.tick()
    assert node.stats.rejected - r0 == bad and node.stats.accepted - a0 == len(cmds) - bad
    assert not node.fault
    w = world_of(node)
    assert np.isfinite(w.state.x).all() and np.isfinite(w.state.v).all() and np.isfinite(w.control.force).all()
    d = diag(node)
    assert int(d["commands_rejected"]) == node.stats.rejected


def test_the_node_kept_stepping_through_the_fuzz(node):
    s0 = world_of(node).state.step
    end = time.monotonic() + 0.3
    while time.monotonic() < end:
        node.tick()
        time.sleep(0.005)
    assert world_of(node).state.step > s0 and not node.fault


# --- the faulted state ------------------------------------------------------------------------------
def run_for(n, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        n.tick()
        time.sleep(0.002)


def test_a_blow_up_faults_finishes_the_recording_and_reset_recovers(node, tmp_path):
    from std_srvs.srv import Trigger

    from atom_previz.record.reader import Bag
    from atom_previz.record.replay import replay_bag
    from atom_previz.ros.messages import cloud_array

    bag_dir = tmp_path / "bag"
    n = in_process_sim(node.scene_path, 151, record=str(bag_dir), max_force=0.0, real_time_factor=4.0)
    published = []
    orig = n.pubs["cloud"].publish
    n.pubs["cloud"].publish = lambda m: (published.append(m), orig(m))
    try:
        run_for(n, 0.3)
        n.inputs.on_wrench(wrench_msg("b", (3e9, 0.0, 0.0), (0.0, 0.0, 0.0)))
        run_for(n, 0.5)
        assert n.fault and "blew up" in n.fault
        step = world_of(n).state.step
        assert np.isfinite(world_of(n).state.x).all()
        n.publish_state(force=True)  # the faulted node keeps publishing the last good state
        a = cloud_array(published[-1])
        assert np.isfinite(np.stack([a["x"], a["vx"]])).all()
        run_for(n, 0.2)
        assert world_of(n).state.step == step  # stopped
        msgs = []
        n.pubs["diagnostics"].publish = msgs.append
        n.publish_diagnostics()
        status = msgs[-1].status[0]
        values = {kv.key: kv.value for kv in status.values}
        assert status.level == status.ERROR and "blew up" in status.message
        assert values["faulted"] == "true" and values["paused"] == "true" and values["real_time_factor"] == "0"
        # the bag is finished (no recover needed), ends at the last good state, names the fault
        assert not n.recording.active
        bag = Bag(bag_dir)
        assert "blew up" in bag.info["fault"] and int(bag.info["fault_step"]) == step + 1
        assert "blew up" in bag.metadata["custom_data"]["fault"]
        rep = replay_bag(bag_dir)  # and replays to the same state and the same blow-up
        assert rep.exact and rep.fault and rep.last_step == step, rep
        # ~/reset recovers: running again, a new bag for the new episode
        r = n.call("reset", Trigger.Request())
        assert r.success and not n.fault
        run_for(n, 0.3)
        assert world_of(n).state.step > 0 and n.recording.active
        assert n.recording.bag.recorder.directory.name == "bag.reset1"
    finally:
        close_in_process_sim(n)
    assert "fault" not in Bag(tmp_path / "bag.reset1").info


# --- replay and determinism ----------------------------------------------------------------------------
def test_replaying_a_bags_commands_reproduces_every_recorded_state(node, tmp_path):
    from atom_previz.record.replay import replay_bag

    bag_dir = tmp_path / "bag"
    n = in_process_sim(node.scene_path, 152, record=str(bag_dir), real_time_factor=3.0, record_rate=50.0,
                  command_timeout=0.2)
    rng = random.Random(0)
    try:
        end = time.monotonic() + 1.2
        while time.monotonic() < end:
            r = rng.random()
            if r < 0.15:
                n.inputs.on_wrench(wrench_msg(rng.choice(NAMES[:4] + ["nope"]),
                                        tuple(rng.uniform(-300, 300) for _ in range(3)), (0.0, 0.0, 0.0)))
            elif r < 0.3:
                n.inputs.on_actuators(actuators_msg([rng.uniform(-50, 50) for _ in range(rng.choice([6, 6, 6, 5]))]))
            n.tick()
            time.sleep(rng.choice([0.0, 0.001, 0.004]))
    finally:
        close_in_process_sim(n)
    rep = replay_bag(bag_dir)
    assert rep.commands > 20 and rep.rejected > 0 and rep.states_compared > 100, rep
    assert rep.exact, rep


DIGEST = textwrap.dedent("""\
    import json, sys
    from atom_previz.engine import World, load_scene
    from atom_previz.record.replay import Command, run_commands, state_digest
    log = json.load(open(sys.argv[2]))
    w = World(load_scene(sys.argv[1]))
    cmds = [Command(c["step"], c["kind"], c.get("frame_id", ""), tuple(c.get("force", (0, 0, 0))),
                    tuple(c.get("torque", (0, 0, 0))), tuple(c.get("data", ()))) for c in log]
    run_commands(w, cmds, 600, 0.3, 100.0)
    print(state_digest(w))
    """)


def test_same_scene_and_command_log_give_bit_identical_states_across_processes(tmp_path):
    rng = random.Random(1)
    log = []
    for step in sorted(rng.sample(range(500), 40)):
        if rng.random() < 0.5:
            log.append({"step": step, "kind": "wrench", "frame_id": rng.choice(["left", "right", "x"]),
                        "force": [rng.uniform(-80, 80) for _ in range(3)],
                        "torque": [rng.uniform(-5, 5) for _ in range(3)]})
        else:  # no actuators in this scene: rejected, and that must not change anything either
            log.append({"step": step, "kind": "actuators", "data": [1.0, 2.0, 3.0]})
    (tmp_path / "log.json").write_text(json.dumps(log))
    (tmp_path / "d.py").write_text(DIGEST)
    digests = {subprocess.run([sys.executable, str(tmp_path / "d.py"), "paper_4_6_nonrigid_strings",
                               str(tmp_path / "log.json")], capture_output=True, text=True, timeout=120, cwd=ROOT,
                              env={**os.environ, "PYTHONPATH": str(ROOT)}).stdout.strip()
               for _ in range(2)}
    assert len(digests) == 1 and len(next(iter(digests))) == 64, digests


def test_verify_command_one_line_errors(tmp_path):
    r = subprocess.run([sys.executable, "-m", "atom_previz", "verify", str(tmp_path / "missing")],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode != 0 and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_verify_a_headless_bag_without_commands(tmp_path):
    d = tmp_path / "bag"
    run = [sys.executable, "-m", "atom_previz"]
    assert subprocess.run(run + ["run", "paper_4_2_string_2bonds", "--steps", "300", "--record", str(d)], cwd=ROOT,
                          capture_output=True, timeout=120).returncode == 0
    r = subprocess.run(run + ["verify", str(d)], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0 and "0 commands" in r.stdout and "reproduced exactly" in r.stdout, r.stdout + r.stderr


def test_huge_forces_are_clamped_keeping_their_direction(model):
    c = Commands(model, timeout=0.0, max_force=100.0)
    assert c.set_wrench("a", (1e308, 1e308, 0.0), (0.0, 0.0, 0.0), 0.0)
    f = c.wrenches["a"][0]
    np.testing.assert_allclose(f, [100 / math.sqrt(2), 100 / math.sqrt(2), 0.0])
    assert c.set_actuators([0.0, -1e308, 0.0, 3.0, 4.0, 0.0], 0.0)
    np.testing.assert_allclose(c.actuator_forces[0], [[0.0, -100.0, 0.0], [3.0, 4.0, 0.0]])


# --- over DDS: garbage from another process ---------------------------------------------------------------
def random_payloads(rng: random.Random, n: int):
    weird = [float("nan"), float("inf"), -float("inf"), 1e308, -1e308, 5e-324, 0.0, 1.0, -3.5, 150.0]
    def num():
        return rng.choice(weird) if rng.random() < 0.3 else rng.uniform(-200, 200)
    out = []
    for _ in range(n):
        if rng.random() < 0.5:
            frame = rng.choice(NAMES + ["", "nope", "a/", "ä/☃", "x" * 300])
            out.append(("wrench", frame, tuple(num() for _ in range(3)),
                        tuple(num() if rng.random() < 0.3 else 0.0 for _ in range(3))))
        else:
            size = rng.choice([0, 1, 3, 5, 6, 6, 6, 7, 12, 5000])
            out.append(("actuators", [num() for _ in range(size)]))
    return out


def test_garbage_over_dds_is_counted_and_the_node_stays_up(tmp_path):
    pytest.importorskip("rclpy")
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray, String

    from ros_helpers import Client, domain_id, start_sim, stop

    path = tmp_path / "two_strings.yaml"
    path.write_text(SCENE)
    dom = domain_id(153)
    proc = start_sim([str(path)], dom)
    client = Client(dom)
    other = Client(dom, "wrong_type")  # one participant cannot hold two types on one topic
    try:
        client.subscribe(DiagnosticArray, "/diagnostics")
        client.subscribe(Clock, "/clock")
        wrench = client.node.create_publisher(WrenchStamped, "/atom_previz/wrench", 10)
        act = client.node.create_publisher(Float64MultiArray, "/atom_previz/actuators", 10)
        wrong_type = other.node.create_publisher(String, "/atom_previz/wrench", 10)  # never matches: ignored
        client.spin_until(lambda: proc.poll() is not None or (wrench.get_subscription_count()
                                                               and act.get_subscription_count()), 120, "the sim")
        assert proc.poll() is None, stop(proc)
        client.spin_until(lambda: "/diagnostics" in client.last, 60, "the first /diagnostics")
        client.spin_for(1.0)  # discovery settles both ways (a reader may drop samples of a writer it has not seen)
        ref = Commands(load_scene_text(SCENE, str(path)), 0.5, 100.0)
        payloads = random_payloads(random.Random(8), 400)
        bad = 0
        for p in payloads:
            try:
                if p[0] == "wrench":
                    ref.set_wrench(p[1], p[2], p[3], 0.0)
                else:
                    ref.set_actuators(p[1], 0.0)
            except CommandError:
                bad += 1
            (wrench.publish(wrench_msg(*p[1:])) if p[0] == "wrench" else act.publish(actuators_msg(p[1])))
            wrong_type.publish(String(data="garbage"))
            client.spin_for(0.02)  # paced: KEEP_LAST 10 may drop a burst (by design: latest wins), and a busy
            # machine (make test runs two test files at a time) may hold the node's executor up for a while

        def counted():
            d = client.last.get("/diagnostics")
            v = {kv.key: kv.value for kv in d.status[0].values} if d else {}
            return v and int(v["commands_rejected"]) + int(v["commands_accepted"]) >= len(payloads) and v

        try:
            v = client.spin_until(counted, 20, "all commands counted in /diagnostics")
        except AssertionError:
            d = client.last.get("/diagnostics")
            raise AssertionError(f"{bad} bad of {len(payloads)}: "
                                 f"{[(kv.key, kv.value) for kv in d.status[0].values]}") from None
        assert (int(v["commands_rejected"]), int(v["commands_accepted"])) == (bad, len(payloads) - bad)
        assert 50 < bad < 350
        t0 = client.fresh("/clock").clock
        client.spin_for(0.3)
        t1 = client.fresh("/clock").clock  # one message: the seconds and nanoseconds of the same time
        assert (t1.sec, t1.nanosec) > (t0.sec, t0.nanosec)
        assert proc.poll() is None
    finally:
        client.close()
        other.close()
        code, out, err = stop(proc)
    assert code == 0 and "Traceback" not in err + out, err
    assert "rejected: /atom_previz/wrench:" in err and "rejected: /atom_previz/actuators:" in err


# --- recording faults in the node (the recorder's own tests: test_record.py) -----------------------------
@pytest.mark.parametrize("case", ["disk_full", "unwritable"])
def test_a_recording_fault_in_the_node_is_one_line_and_the_simulation_goes_on(tmp_path, case):
    pytest.importorskip("rclpy")
    import resource
    import subprocess as sp

    from rosgraph_msgs.msg import Clock

    from atom_previz.record.reader import Bag, recover
    from atom_previz.record.replay import replay_bag
    from ros_helpers import Client, domain_id, stop

    # unwritable: the parent is a regular file (chmod would not stop root, who runs CI here)
    bag = tmp_path / "bag" if case == "disk_full" else tmp_path / "a_file" / "bag"
    (tmp_path / "a_file").write_text("")
    dom = domain_id(154 if case == "disk_full" else 155)

    def limit():  # the kernel refuses writes past 400 kB (EFBIG), like a full disk
        resource.setrlimit(resource.RLIMIT_FSIZE, (400_000, 400_000))

    from ros_helpers import ros_env

    err_f = open(tmp_path / "err", "w+")
    proc = sp.Popen([sys.executable, "-m", "atom_previz", "sim", "paper_4_6_nonrigid_strings", "--record", str(bag),
                     "--rtf", "3"], cwd=ROOT, env=ros_env(dom, {"PYTHONPATH": str(ROOT)}), stdout=sp.DEVNULL,
                    stderr=err_f, text=True, preexec_fn=limit if case == "disk_full" else None)
    proc.out_file, proc.err_file = tempfile_for(tmp_path), err_f
    client = Client(dom)
    try:
        client.subscribe(Clock, "/clock")
        client.spin_until(lambda: proc.poll() is not None or "recording:" in read(err_f)
                          and "/clock" in client.last, 60, "the recording error")
        t0 = client.fresh("/clock").clock.sec
        client.spin_for(1.5)
        assert client.fresh("/clock").clock.sec > t0 and proc.poll() is None  # the simulation goes on
    finally:
        client.close()
        code, _, err = stop(proc)
    assert code == 0 and "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if "recording:" in ln]
    assert len(lines) == 1, err
    if case == "unwritable":
        assert "cannot record to" in lines[0] and "Not a directory" in lines[0], lines
        return
    assert "File too large" in lines[0] and "recover" in lines[0]
    r = recover(bag)
    assert r["messages"] > 0 and Bag(bag).counts()["/clock"] > 10
    rep = replay_bag(bag)  # the part kept replays exactly
    assert rep.exact, rep


def tempfile_for(tmp_path):
    return open(tmp_path / "out", "w+")


def read(f) -> str:
    f.flush()
    f.seek(0)
    return f.read()


TOO_LARGE_DT = textwrap.dedent("""\
    name: too_large_dt
    description: a stretched string with dt twenty times tau (reliability tests)
    tau: 0.01
    dt: 0.2
    components:
      - name: s
        string: {count: 5, start: [0, 0, 0], step: [1.5, 0, 0]}
        bonds: {nearest: 1, rest: 1.0}
    collide: none
    """)


def test_a_scene_that_blows_up_by_itself_faults_at_startup_with_its_bag_finished(tmp_path):
    from atom_previz.record.reader import Bag
    from atom_previz.record.replay import replay_bag

    path = tmp_path / "too_large_dt.yaml"
    path.write_text(TOO_LARGE_DT)
    n = in_process_sim(path, 156, record=str(tmp_path / "bag"))
    try:
        run_for(n, 2.0)
        assert "blew up at step 4" in n.fault and world_of(n).state.step == 3 and not n.recording.active
    finally:
        close_in_process_sim(n)
    assert "blew up at step 4" in Bag(tmp_path / "bag").info["fault"]
    rep = replay_bag(tmp_path / "bag")
    assert rep.exact and "blew up at step 4" in rep.fault, rep


def test_added_info_survives_close_and_recover(tmp_path):
    pytest.importorskip("rclpy")
    from atom_previz.engine import load_scene
    from atom_previz.record.reader import Bag, recover
    from atom_previz.ros.recording import WorldRecorder

    w = World(load_scene("paper_4_1_bond"))
    rec = WorldRecorder(w, tmp_path / "closed")
    rec.record_state()
    assert rec.add_info({"fault": "test fault"})
    rec.close()
    assert Bag(tmp_path / "closed").info["fault"] == "test fault"
    assert Bag(tmp_path / "closed").metadata["custom_data"]["fault"] == "test fault"
    rec = WorldRecorder(w, tmp_path / "killed")  # never closed: as after SIGKILL
    rec.record_state()
    rec.add_info({"fault": "killed fault"})
    rec.flush()
    recover(tmp_path / "killed")
    assert Bag(tmp_path / "killed").info["fault"] == "killed fault"
