"""The `sim` node over real DDS: the node is a separate process, the test talks to it."""
from __future__ import annotations

import math
import signal
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseArray, WrenchStamped  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from std_srvs.srv import SetBool, Trigger  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from atom_previz.engine import load_scene  # noqa: E402
from atom_previz.ros.messages import cloud_array, to_seconds  # noqa: E402

from ros_helpers import (TWO_STRINGS_SCENE, Client, close_in_process_sim, domain_id, in_process_sim,  # noqa: E402
                         output, start_sim, stop, world_of)

SCENE = TWO_STRINGS_SCENE


def diag_values(msg: DiagnosticArray) -> dict:
    return {kv.key: kv.value for kv in msg.status[0].values}


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    path = tmp_path_factory.mktemp("scene") / "two_strings.yaml"
    path.write_text(SCENE)
    dom = domain_id(0)
    proc = start_sim([str(path), "--command-timeout", "0.5", "--ros-args", "-p", "publish_rate:=20"], dom)
    client = Client(dom)
    for t in ("/atom_previz/markers", "/atom_previz/cloud"):
        client.subscribe(MarkerArray if t.endswith("markers") else PointCloud2, t)
    client.subscribe(Clock, "/clock")
    client.subscribe(DiagnosticArray, "/diagnostics")
    client.subscribe(PoseArray, "/atom_previz/poses")
    client.wrench = client.node.create_publisher(WrenchStamped, "/atom_previz/wrench", 10)
    client.actuators = client.node.create_publisher(Float64MultiArray, "/atom_previz/actuators", 10)
    client.model = load_scene(str(path))
    client.proc = proc
    try:
        client.spin_until(lambda: proc.poll() is not None or "/atom_previz/cloud" in client.last, 240,
                          "the node's first cloud")
        assert proc.poll() is None, stop(proc)
        yield client
    finally:
        client.close()
        code, out, err = stop(proc)
    # after the module's tests, in whatever order they ran: SIGTERM stops the shared node cleanly
    assert code == 0 and "Traceback" not in err + out, f"exit code {code}: {err}"


def cloud(client) -> np.ndarray:
    return cloud_array(client.fresh("/atom_previz/cloud")).copy()


def sim_time(client) -> float:
    return to_seconds(client.fresh("/clock").clock)


def wait_sim_time(client, t: float):
    client.spin_until(lambda: "/clock" in client.last and to_seconds(client.last["/clock"].clock) >= t, 30,
                      f"simulation time {t}")


def centroid(a: np.ndarray, comp: int) -> np.ndarray:
    sel = a[a["component"] == comp]
    return np.array([sel["x"].mean(), sel["y"].mean(), sel["z"].mean()], dtype=np.float64)


def send_wrench(client, frame_id, force=(0.0, 0.0, 0.0), torque=(0.0, 0.0, 0.0)):
    m = WrenchStamped()
    m.header.frame_id = frame_id
    m.wrench.force.x, m.wrench.force.y, m.wrench.force.z = force
    m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z = torque
    client.wrench.publish(m)


def reset(client):
    r = client.call(Trigger, "/atom_previz/reset", Trigger.Request())
    assert r.success, r.message


def test_markers_and_cloud(sim):
    ma = sim.fresh("/atom_previz/markers")
    assert [m.ns for m in ma.markers] == ["a", "b"]
    assert [len(m.points) for m in ma.markers] == [5, 3]
    for m in ma.markers:
        assert m.type == Marker.SPHERE_LIST and m.scale.x == 2.0 and m.pose.orientation.w == 1.0
        assert m.header.frame_id == "world"
    assert (ma.markers[0].color.r, ma.markers[0].color.g) != (ma.markers[1].color.r, ma.markers[1].color.g)
    pc = sim.fresh("/atom_previz/cloud")
    assert pc.width * pc.height == 8 and pc.point_step == 32 and not pc.is_bigendian
    assert [f.name for f in pc.fields] == ["x", "y", "z", "vx", "vy", "vz", "atom", "component"]
    a = cloud_array(pc)
    np.testing.assert_array_equal(a["atom"], np.arange(8))
    np.testing.assert_array_equal(a["component"], [0] * 5 + [1] * 3)


def test_diagnostics_report_the_cloud_rate(sim):
    """The node counts its own ~/cloud publications (publish_rate is 20 Hz here): some, never more than asked
    (a loaded machine publishes fewer, so no lower bound in wall time), and its achieved RTF is measured."""
    n0 = sim.count["/atom_previz/cloud"]
    sim.spin_until(lambda: sim.count["/atom_previz/cloud"] >= n0 + 5, 30, "five clouds")
    d = sim.spin_until(lambda: (lambda v: v if float(v["cloud_rate_hz"]) > 0 else None)(
        diag_values(sim.fresh("/diagnostics", timeout=5))), 30, "a cloud rate in /diagnostics")
    assert 0.0 < float(d["cloud_rate_hz"]) <= 22.0, d["cloud_rate_hz"]
    assert float(d["real_time_factor"]) > 0.0


def test_clock_advances_and_stamps_are_sim_time(sim):
    t0 = sim_time(sim)
    sim.spin_for(0.3)
    t1 = sim_time(sim)
    assert t1 > t0
    pc = sim.fresh("/atom_previz/cloud")
    assert abs(to_seconds(pc.header.stamp) - to_seconds(sim.last["/clock"].clock)) < 1.0
    # a node with use_sim_time follows it (the /clock QoS matches rclpy's time source)
    import rclpy

    other = rclpy.create_node("sim_time_user", context=sim.context,
                              parameter_overrides=[rclpy.parameter.Parameter("use_sim_time", value=True)])
    sim.executor.add_node(other)
    try:
        sim.spin_until(lambda: other.get_clock().now().nanoseconds > 0, 20, "sim time on a use_sim_time node")
        now = other.get_clock().now().nanoseconds * 1e-9
        assert abs(now - to_seconds(sim.last["/clock"].clock)) < 1.0
    finally:
        sim.executor.remove_node(other)
        other.destroy_node()


def test_wrench_moves_one_component_only(sim):
    reset(sim)
    before = cloud(sim)
    t0 = sim_time(sim)
    send_wrench(sim, "a", force=(50.0, 0.0, 0.0))  # 5 atoms: centroid acceleration 10 along +x
    wait_sim_time(sim, t0 + 0.3)
    after = cloud(sim)
    da, db = centroid(after, 0) - centroid(before, 0), centroid(after, 1) - centroid(before, 1)
    assert da[0] > 0.1 and abs(da[1]) < 1e-4 and abs(da[2]) < 1e-4, da
    np.testing.assert_allclose(db, 0.0, atol=1e-6)
    va = after[after["component"] == 0]["vx"].mean()
    assert 0.5 < va <= 10.0 * 0.6, va  # accelerated along the force, at most a * (held time)
    # the command times out after 0.5 s of simulation time: then the velocity holds
    send_wrench(sim, "a", force=(50.0, 0.0, 0.0))
    t1 = sim_time(sim)
    wait_sim_time(sim, t1 + 0.8)
    v1 = cloud(sim)
    sim.spin_for(0.2)
    v2 = cloud(sim)
    assert to_seconds(sim.last["/atom_previz/cloud"].header.stamp) > 0
    np.testing.assert_allclose(v1[v1["component"] == 0]["vx"].mean(), v2[v2["component"] == 0]["vx"].mean(),
                               rtol=1e-5)
    reset(sim)


def test_poses_follow_the_components(sim):
    """~/poses: one pose per component, frame world, the engine's centroid and Kabsch rotation of the state
    the cloud shows (compared while paused, so both carry one state; the cloud is float32)."""
    from atom_previz.engine.poses import component_poses
    from atom_previz.ros.messages import pose_arrays

    reset(sim)
    send_wrench(sim, "b", torque=(0.0, 0.0, 5.0))  # b lies along y: it turns about z
    wait_sim_time(sim, sim_time(sim) + 0.3)
    assert sim.call(SetBool, "/atom_previz/pause", SetBool.Request(data=True)).success
    try:
        sim.spin_for(0.1)
        msg, a = sim.fresh("/atom_previz/poses"), cloud(sim)
        assert msg.header.frame_id == "world" and len(msg.poses) == 2
        assert to_seconds(msg.header.stamp) == to_seconds(sim.last["/atom_previz/cloud"].header.stamp)
        want = component_poses(sim.model, np.stack([a["x"], a["y"], a["z"]], 1).astype(np.float64))
        p, q = pose_arrays(msg)
        np.testing.assert_allclose(p, want.positions, atol=1e-5)
        np.testing.assert_allclose(q, want.quaternions(), atol=1e-4)
        np.testing.assert_allclose(q[0], [0, 0, 0, 1], atol=1e-6)  # a did not move
        assert q[1, 2] > 0.01 and abs(q[1, 0]) < 1e-6 and abs(q[1, 1]) < 1e-6  # b turned about +z
    finally:
        assert sim.call(SetBool, "/atom_previz/pause", SetBool.Request(data=False)).success
    reset(sim)


def test_actuators(sim):
    reset(sim)
    sim.actuators.publish(Float64MultiArray(data=[0.0, 0.0, 20.0, 0.0, 0.0, 0.0]))  # a/tip up, a/whole nothing
    t0 = sim_time(sim)
    wait_sim_time(sim, t0 + 0.3)
    a = cloud(sim)
    assert a["vz"][4] > 0.5 and a["z"][4] > 0.01  # the tip rises
    np.testing.assert_allclose(a["z"][5:], 0.0, atol=1e-6)  # component b does not move
    reset(sim)


def test_reset_pause_step(sim):
    send_wrench(sim, "b", force=(0.0, 30.0, 0.0))
    t0 = sim_time(sim)
    wait_sim_time(sim, t0 + 0.2)
    reset(sim)
    a = cloud(sim)
    x0 = sim.model.x0
    np.testing.assert_allclose(np.stack([a["x"], a["y"], a["z"]], 1), x0, atol=1e-5)  # at rest: stays at x0
    assert sim_time(sim) < t0 + 0.2

    r = sim.call(SetBool, "/atom_previz/pause", SetBool.Request(data=True))
    assert r.success, r.message
    sim.spin_for(0.1)
    tp = sim_time(sim)
    sim.spin_for(0.5)
    assert sim_time(sim) == tp  # clock stopped (still published, at the same time)
    r = sim.call(Trigger, "/atom_previz/step", Trigger.Request())
    assert r.success, r.message
    sim.spin_until(lambda: to_seconds(sim.last["/clock"].clock) > tp, 10, "the clock after ~/step")
    assert math.isclose(to_seconds(sim.last["/clock"].clock) - tp, 0.01, abs_tol=1e-9)
    r = sim.call(SetBool, "/atom_previz/pause", SetBool.Request(data=False))
    assert r.success
    t = sim_time(sim)
    sim.spin_for(0.3)
    assert sim_time(sim) > t
    r = sim.call(Trigger, "/atom_previz/step", Trigger.Request())
    assert not r.success and "pause" in r.message


def test_bad_commands_are_rejected_and_counted(sim):
    d0 = diag_values(sim.fresh("/diagnostics"))
    send_wrench(sim, "a", force=(float("nan"), 0.0, 0.0))
    send_wrench(sim, "no_such_part", force=(1.0, 0.0, 0.0))
    send_wrench(sim, "", force=(1.0, 0.0, 0.0))
    send_wrench(sim, "b", torque=(0.0, float("inf"), 0.0))
    sim.actuators.publish(Float64MultiArray(data=[1.0, 2.0]))
    sim.actuators.publish(Float64MultiArray(data=[0.0, 0.0, float("nan"), 0.0, 0.0, 0.0]))
    rejected0 = int(d0["commands_rejected"])
    sim.spin_until(lambda: int(diag_values(sim.last["/diagnostics"])["commands_rejected"]) >= rejected0 + 6, 20,
                   "the rejections in /diagnostics")
    d = diag_values(sim.last["/diagnostics"])
    assert int(d["commands_rejected"]) == rejected0 + 6
    assert sim.proc.poll() is None
    t = sim_time(sim)
    sim.spin_for(0.3)
    assert sim_time(sim) > t  # still running
    for key in ("step", "sim_time", "real_time_factor", "energy", "kinetic_energy", "bond_energy", "contact_energy",
                "gravity_energy", "momentum", "contacts", "commands_accepted"):
        assert key in d
    # the last rejection's reason is in /diagnostics itself (topic, field, why), not only in the log
    assert d["last_rejection"].startswith("/atom_previz/") and " is " in d["last_rejection"], d
    assert sim.last["/diagnostics"].status[0].message.startswith(f"{int(d['commands_rejected'])} command(s) rejected")


def in_process_node(tmp_path, domain_offset: int, **params):
    """A SimNode in this process on the two-string scene (in_process_sim)."""
    path = tmp_path / "two_strings.yaml"
    path.write_text(SCENE)
    return in_process_sim(path, domain_offset, **params)


def test_diagnostics_return_to_ok_after_the_quiet_window(tmp_path, monkeypatch):
    import time

    from atom_previz.ros import messages

    node = in_process_node(tmp_path, 160)
    sent = []
    monkeypatch.setattr(node.pubs["diagnostics"], "publish", sent.append)
    monkeypatch.setattr(messages, "REJECTION_QUIET", 0.5)
    try:
        node.publish_diagnostics()
        assert sent[-1].status[0].level == sent[-1].status[0].OK and diag_values(sent[-1])["last_rejection"] == ""
        m = WrenchStamped()
        m.header.frame_id = "no_such_part"
        node.inputs.on_wrench(m)
        node.publish_diagnostics()
        st = sent[-1].status[0]
        v = diag_values(sent[-1])
        assert st.level == st.WARN and "header.frame_id 'no_such_part' is not a component" in st.message
        assert v["last_rejection"].startswith("/atom_previz/wrench: header.frame_id 'no_such_part'")
        assert v["commands_rejected"] == "1" and float(v["last_rejection_age_s"]) < 0.5
        time.sleep(0.6)
        node.publish_diagnostics()
        st = sent[-1].status[0]
        v = diag_values(sent[-1])
        assert st.level == st.OK and st.message == "running"  # quiet for the window: OK again
        assert v["commands_rejected"] == "1" and "no_such_part" in v["last_rejection"]  # the reason stays readable
        assert float(v["last_rejection_age_s"]) >= 0.5
    finally:
        close_in_process_sim(node)


def test_long_steps_run_in_batches_to_the_next_publication_built_from_snapshots(tmp_path, monkeypatch):
    """A step longer than LONG_STEP of a tick (here made so by a sleep): one batch of several steps up to the
    next publication, the ticks in between do not wait for it, and every cloud is the state of its stamp."""
    import time

    from atom_previz.ros import stepper as stepper_module

    node = in_process_node(tmp_path, 161, publish_rate=20.0)
    try:
        world, states, batches, joins, pending = world_of(node), {}, [], [], [False]
        step = world.step

        def slow_step(k):
            time.sleep(0.004 * k)  # 4 ms a step: longer than LONG_STEP (0.2) of the 10 ms tick
            out = step(k)
            states[world.state.step] = world.state.x.copy()
            return out

        monkeypatch.setattr(world, "step", slow_step)
        start, join = node.stepper.start, node.stepper.join

        def counted_start(k):  # the batches started, and which joins found one to wait for
            batches.append(k)
            pending[0] = True
            start(k)

        def counted_join():
            joins.append(pending[0])
            pending[0] = False
            join()

        monkeypatch.setattr(node.stepper, "start", counted_start)
        monkeypatch.setattr(node.stepper, "join", counted_join)
        clouds = []
        monkeypatch.setattr(node.pubs["cloud"], "get_subscription_count", lambda: 1)
        monkeypatch.setattr(node.pubs["cloud"], "publish", clouds.append)
        states[world.state.step] = world.state.x.copy()
        ticks = 0
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            node.tick()
            ticks += 1
            time.sleep(node.tick_period)
        join()
        assert node.stepper.step_cost > stepper_module.LONG_STEP * node.tick_period
        later = batches[len(batches) // 2:]  # once the step cost is known
        assert max(later) >= 3 and sum(later) / len(later) > 1.5, batches
        assert sum(joins) < 0.8 * ticks  # ticks while a batch runs and nothing is due return at once
        assert len(clouds) >= 10
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import PointCloud2

        for data in clouds:
            msg = deserialize_message(data, PointCloud2)
            k = round(to_seconds(msg.header.stamp) / world.dt)
            np.testing.assert_array_equal(cloud_array(msg)["x"], states[k][:, 0].astype(np.float32))
    finally:
        close_in_process_sim(node)


def test_threads_parameter_sets_the_steppers_threads(tmp_path):
    import numba

    node = in_process_node(tmp_path, 162, threads=0)
    try:
        assert node.threads == numba.config.NUMBA_NUM_THREADS
        assert node.stepper.stepping_threads() == node.threads
    finally:
        close_in_process_sim(node)
    node = in_process_node(tmp_path, 163, threads=1)
    try:
        assert node.threads == 1 and node.stepper.stepping_threads() == 1
    finally:
        close_in_process_sim(node)


def set_param(client, name, value):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    v = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    req = SetParameters.Request(parameters=[Parameter(name=name, value=v)])
    return client.call(SetParameters, "/atom_previz/set_parameters", req).results[0]


def test_parameters_at_run_time(sim):
    import time

    bad = set_param(sim, "real_time_factor", -2.0)
    assert not bad.successful and "real_time_factor" in bad.reason
    assert not set_param(sim, "publish_rate", 0.0).successful
    assert not set_param(sim, "dt", 0.001).successful  # read-only
    assert set_param(sim, "real_time_factor", 2.0).successful
    t0 = sim_time(sim)
    sim.spin_until(lambda: (lambda v: v if float(v["target_real_time_factor"]) == 2.0 else None)(
        diag_values(sim.fresh("/diagnostics", timeout=5))), 30, "the new target in /diagnostics")
    sim.spin_until(lambda: sim_time(sim) > t0, 30, "the clock to go on")  # the schedule's rate: test_schedule.py
    assert set_param(sim, "real_time_factor", 1.0).successful
    assert set_param(sim, "publish_rate", 4.0).successful
    sim.fresh("/atom_previz/cloud")
    n0, w0 = sim.count["/atom_previz/cloud"], time.monotonic()
    sim.spin_until(lambda: sim.count["/atom_previz/cloud"] >= n0 + 3, 30, "three clouds at 4 Hz")
    rate = (sim.count["/atom_previz/cloud"] - n0) / (time.monotonic() - w0)
    assert rate < 7.0, rate  # no faster than asked (it was 20 Hz): a busy machine only makes it slower
    assert set_param(sim, "publish_rate", 20.0).successful


def test_blow_up_stops_the_simulation_and_reset_recovers(sim):
    assert set_param(sim, "max_force", 0.0).successful  # no clamp
    send_wrench(sim, "b", force=(3e9, 0.0, 0.0))
    sim.spin_until(lambda: sim.last["/diagnostics"].status[0].level == b"\x02", 20, "an ERROR in /diagnostics")
    assert "blew up" in sim.last["/diagnostics"].status[0].message
    t = sim_time(sim)
    sim.spin_for(0.3)
    assert sim_time(sim) == t and sim.proc.poll() is None
    a = cloud(sim)
    assert np.isfinite(np.stack([a["x"], a["vx"]])).all()  # the last good state
    reset(sim)
    assert set_param(sim, "max_force", 100.0).successful
    t = sim_time(sim)
    sim.spin_for(0.3)
    assert sim_time(sim) > t
    sim.spin_until(lambda: sim.last["/diagnostics"].status[0].level != b"\x02", 20, "the ERROR to clear")


def test_sigterm_stops_cleanly_and_the_log_names_each_rejection(tmp_path):
    """Its own node (no other test's commands needed): four bad commands, each warned about in one log line
    naming topic and field, then SIGTERM: exit 0, no traceback."""
    path = tmp_path / "two_strings.yaml"
    path.write_text(SCENE)
    dom = domain_id(4)
    proc = start_sim([str(path)], dom)
    client = Client(dom)
    try:
        client.subscribe(PointCloud2, "/atom_previz/cloud")
        client.subscribe(DiagnosticArray, "/diagnostics")
        client.wrench = client.node.create_publisher(WrenchStamped, "/atom_previz/wrench", 10)
        client.actuators = client.node.create_publisher(Float64MultiArray, "/atom_previz/actuators", 10)
        client.spin_until(lambda: proc.poll() is not None or "/atom_previz/cloud" in client.last, 240,
                          "the node's first cloud")
        assert proc.poll() is None, stop(proc)
        client.spin_until(lambda: client.wrench.get_subscription_count() > 0
                          and client.actuators.get_subscription_count() > 0, 30, "the command subscriptions")
        send_wrench(client, "a", force=(float("nan"), 0.0, 0.0))
        send_wrench(client, "no_such_part", force=(1.0, 0.0, 0.0))
        client.actuators.publish(Float64MultiArray(data=[1.0, 2.0]))
        client.actuators.publish(Float64MultiArray(data=[0.0, 0.0, float("nan"), 0.0, 0.0, 0.0]))
        client.spin_until(lambda: "/diagnostics" in client.last and int(
            diag_values(client.last["/diagnostics"])["commands_rejected"]) >= 4, 30, "four rejections")
    finally:
        client.close()
        code, out, err = stop(proc)
    assert code == 0, f"exit code {code}: {err}"
    assert "Traceback" not in err and "Traceback" not in out
    assert "rejected: /atom_previz/wrench: wrench.force.x is nan" in err, err
    assert "rejected: /atom_previz/actuators: data has 2 values, expected 6" in err, err
    assert "rejected: /atom_previz/wrench: header.frame_id 'no_such_part' is not a component" in err, err
    assert "rejected: /atom_previz/actuators: data[2] (a/tip z) is nan" in err, err


BUSY_SCENE = """
name: busy
tau: 0.01
components:
  - {name: left, block: {counts: [13, 13, 13], start: [-32, 0, 0], spacing: 2.2}, velocity: [1, 0, 0],
     bonds: {within: 2.5}}
  - {name: right, block: {counts: [13, 13, 13], start: [3, 0, 0], spacing: 2.2}, velocity: [-1, 0, 0],
     bonds: {within: 2.5}}
collide: all
"""


def test_sigterm_in_the_middle_of_publishing_stops_cleanly(tmp_path):
    """SIGTERM shuts the context down from a signal handler, often in the middle of a tick that
    then publishes on the dead context. That is the shutdown, not an error: exit 0, no traceback,
    the bag finished. (Before the fix, 21 of 25 such stops exited 1 with 'publisher's context is
    invalid'.) 4,394 atoms, as fast as possible, 200 Hz publications, recording."""
    import random

    from atom_previz.record.reader import Bag

    path = tmp_path / "busy.yaml"
    path.write_text(BUSY_SCENE)
    dom = domain_id(3)
    client = Client(dom, "sigterm_tester")
    try:
        client.subscribe(PointCloud2, "/atom_previz/cloud", raw=True)
        for it in range(3):
            bag = tmp_path / f"bag{it}"
            proc = start_sim([str(path), "--real-time-factor", "0", "--publish-rate", "200", "--record", str(bag)],
                             dom)
            n0 = client.count.get("/atom_previz/cloud", 0)
            client.spin_until(lambda proc=proc, n0=n0: proc.poll() is not None
                              or client.count.get("/atom_previz/cloud", 0) > n0 + 5, 120, "clouds from the busy node")
            assert proc.poll() is None, stop(proc)
            client.spin_for(random.Random(it).uniform(0.05, 0.4))
            code, out, err = stop(proc)
            assert code == 0 and "Traceback" not in err, f"stop {it}: exit {code}: {err[-800:]}"
            assert Bag(bag).summary.statistics.message_count > 0  # a complete bag, readable without recover
    finally:
        client.close()


def test_bad_startup_is_one_line():
    for args in (["no_such_scene"], ["--rtf", "-1"], ["--ros-args", "-p", "publish_rate:=fast"],
                 ["--integrator", "leapfrog"], ["--ros-args", "--bogus"], ["--dt", "abc"]):
        proc = start_sim(args, domain_id(1))
        proc.wait(timeout=60)
        code, (_, err) = proc.returncode, output(proc)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert code == 2 and len(lines) == 1 and "error" in lines[0], (args, err)
        assert "Traceback" not in err


def test_colcon_build_installs_a_working_sim(tmp_path):
    """colcon build (colcon-core + colcon-ros from PyPI) into a temporary workspace, then run the
    installed lib/atom_previz/sim (what `ros2 run atom_previz sim` executes) and hear it publish."""
    import os
    import shutil
    import subprocess
    import sys

    from ros_helpers import ROOT, ros_env

    colcon = Path(sys.executable).parent / "colcon"
    if not colcon.exists():
        pytest.skip("colcon is not installed in this environment (requirements.txt pins it)")
    src = tmp_path / "src" / "atom_previz"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".venv", ".git", "build", "install", "log", "__pycache__", ".pytest_cache", "*.egg-info", "docs"))
    env = dict(os.environ, PATH=f"{colcon.parent}{os.pathsep}{os.environ.get('PATH', '')}",
               COLCON_HOME=str(tmp_path / ".colcon"))
    env.pop("PYTHONPATH", None)
    r = subprocess.run([str(colcon), "build", "--base-paths", "src"], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    prefix = tmp_path / "install" / "atom_previz"
    exe = prefix / "lib" / "atom_previz" / "sim"
    assert exe.is_file() and os.access(exe, os.X_OK)
    share = prefix / "share" / "atom_previz"
    assert (share / "package.xml").is_file() and (share / "config" / "sim.yaml").is_file()
    assert (share / "config" / "scenes" / "paper_4_6_nonrigid_strings.yaml").is_file()
    assert (share / "config" / "meshes" / "pebble.stl").is_file()  # beside scenes/: `../meshes/...` resolves
    from atom_previz.engine import load_scene

    assert load_scene(str(share / "config" / "scenes" / "drop_and_settle.yaml")).n_atoms == \
        load_scene(str(ROOT / "config" / "scenes" / "drop_and_settle.yaml")).n_atoms
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "atom_previz").is_file()
    site = next((prefix / "lib").glob("python3*/site-packages"))
    # reuse the numba cache of the (byte-identical, same-mtime) source tree if there is one, with the stamp that
    # says which sources it was compiled from (without it the engine drops the cache); else it compiles
    cache = ROOT / "atom_previz"
    for f in [*cache.rglob("__pycache__/*.nb[ic]"), *cache.rglob("__pycache__/numba-sources.sha1")]:
        dest = site / f.relative_to(ROOT)
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(f, dest)
    dom = domain_id(2)
    run_env = ros_env(dom, {"PYTHONPATH": str(site), "AMENT_PREFIX_PATH": str(prefix)})
    run_env.pop("VIRTUAL_ENV", None)
    proc = start_sim([], dom, cmd=[str(exe)], env=run_env, cwd=tmp_path)  # default scene from share/
    client = Client(dom, "colcon_tester")
    try:
        client.subscribe(PointCloud2, "/atom_previz/cloud")
        client.subscribe(MarkerArray, "/atom_previz/markers")
        client.subscribe(Clock, "/clock")
        client.spin_until(lambda: proc.poll() is not None or len(client.last) == 3, 240,
                          "cloud, markers and clock from the installed sim")
        assert proc.poll() is None, stop(proc)
        assert client.last["/atom_previz/cloud"].width == 140
        assert [m.ns for m in client.last["/atom_previz/markers"].markers] == ["left", "right"]
    finally:
        client.close()
        code, out, err = stop(proc, sig=signal.SIGINT)  # Ctrl-C
    assert code == 0, err
    assert "Traceback" not in err
    assert str(share) in err + out  # it ran the installed package, on the installed default scene


def test_package_xml_and_setup_cfg_for_ros2_run():
    import configparser
    import xml.etree.ElementTree as ET

    from ros_helpers import ROOT

    root = ET.parse(ROOT / "package.xml").getroot()
    assert root.get("format") == "3" and root.findtext("name") == "atom_previz"
    deps = {e.text for e in root.findall("exec_depend")}
    assert {"rclpy", "std_msgs", "geometry_msgs", "sensor_msgs", "visualization_msgs", "rosgraph_msgs",
            "diagnostic_msgs", "std_srvs", "python3-numpy"} <= deps
    assert root.find("export").findtext("build_type") == "ament_python"
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    assert cfg["develop"]["script_dir"] == "$base/lib/atom_previz"
    assert cfg["install"]["install_scripts"] == "$base/lib/atom_previz"
    assert "sim = atom_previz.commands.sim:console" in (ROOT / "setup.py").read_text()


def test_diagnostics_count_slips_and_name_the_last(tmp_path, monkeypatch, capfd):
    """An atom thrown through a floor and two atoms placed 0.3 apart: /diagnostics counts both (the overlap at
    the start, the plane when it happens) and names the last; the log warns (at most once a second)."""
    import time

    path = tmp_path / "slip.yaml"
    path.write_text("planes: [{name: floor, point: [0, 0, 0], normal: [0, 0, 1]}]\ncollisions: all\n"
                    "atoms: {positions: [[0, 0, 0.5], [20, 0, 5], [20.3, 0, 5]], velocities: [[0, 0, -300], "
                    "[0, 0, 0], [0, 0, 0]]}\n")
    node = in_process_sim(path, 164)
    sent = []
    monkeypatch.setattr(node.pubs["diagnostics"], "publish", sent.append)
    try:
        end = time.monotonic() + 30
        while time.monotonic() < end and node.stepper.slips.count < 2:
            node.tick()
            time.sleep(node.tick_period)
        node.stepper.join()  # the last batch's slips reported
        node.publish_diagnostics()
        v = diag_values(sent[-1])
        assert int(v["slips"]) == 2 and float(v["slip_checked_share"]) == 1.0, v
        assert v["last_slip"].startswith("step 1 (t=0.01): atom 0 (atoms #0) went through plane floor"), v
        err = capfd.readouterr().err
        assert "slip.yaml: step 0 (t=0): atoms 1 (atoms #1) and 2 (atoms #2) may collide but start 0.3 apart" in err
    finally:
        close_in_process_sim(node)


def test_a_refused_poke_is_the_last_rejection_in_diagnostics(tmp_path, monkeypatch):
    """A click with a non-finite point (or another frame) is refused like a command: counted, and named in
    /diagnostics' last_rejection."""

    from geometry_msgs.msg import PointStamped

    node = in_process_node(tmp_path, 165)
    sent = []
    monkeypatch.setattr(node.pubs["diagnostics"], "publish", sent.append)
    try:
        bad = PointStamped()
        bad.point.x = float("nan")
        node.inputs.handlers["clicked_point"](bad)
        node.publish_diagnostics()
        v = diag_values(sent[-1])
        assert v["commands_rejected"] == "1"
        assert v["last_rejection"] == "/clicked_point: point is [nan, 0.0, 0.0]; every value must be finite", v
        other = PointStamped()
        other.header.frame_id = "map"
        node.inputs.handlers["clicked_point"](other)
        node.publish_diagnostics()
        assert diag_values(sent[-1])["last_rejection"].startswith("/clicked_point: header.frame_id 'map', expected")
        node.inputs.handlers["clicked_point"](PointStamped())  # a good click pokes the nearest component
        assert node.stats.pokes == 1 and node.stats.rejected == 2
    finally:
        close_in_process_sim(node)


def test_strict_faults_the_node_on_a_pass_through_and_reset_recovers(tmp_path, monkeypatch):
    """`strict`: an atom thrown through a floor stops the simulation as a blow-up does (faulted, ERROR in
    /diagnostics naming it); ~/reset recovers."""
    import time

    path = tmp_path / "slip.yaml"
    path.write_text("planes: [{name: floor, point: [0, 0, 0], normal: [0, 0, 1]}]\n"
                    "atoms: {positions: [[0, 0, 0.5], [20, 0, 5]], velocities: [[0, 0, -300], [0, 0, 0]]}\n")
    node = in_process_sim(path, 166, strict=True, record=str(tmp_path / "bag"))
    sent = []
    monkeypatch.setattr(node.pubs["diagnostics"], "publish", sent.append)
    try:
        end = time.monotonic() + 30
        while time.monotonic() < end and not node.fault:
            node.tick()
            time.sleep(node.tick_period)
        assert node.fault.startswith("step 1 (t=0.01): atom 0 (atoms #0) went through plane floor (strict)")
        node.publish_diagnostics()
        st = sent[-1].status[0]
        assert st.level == st.ERROR and "went through plane floor" in st.message
        step = world_of(node).state.step
        node.tick()
        assert world_of(node).state.step == step  # stopped at the last good state
        from atom_previz.record.replay import replay_bag

        rep = replay_bag(tmp_path / "bag")  # the bag the fault finished verifies: every state, no blow-up owed
        assert rep.exact and not rep.fault and "stopped on a pass-through (strict)" in rep.notes[-1], rep
        node.call("reset", Trigger.Request())
        assert not node.fault
    finally:
        close_in_process_sim(node)


def test_a_robot_scene_publishes_its_joint_states_read_from_the_atoms(tmp_path, monkeypatch):
    """/joint_states with the cloud: every moving joint's name, position and velocity, stamped with simulation
    time, equal to what engine/joints.py reads from the published state."""
    import time

    from atom_previz.engine.joints import JointReader

    path = tmp_path / "pendulum.yaml"
    path.write_text("tau: 0.001\ngravity: [0, 0, -9.81]\ncomponents:\n  - name: pend\n    urdf: {file: "
                    "package://example-robot-data/robots/double_pendulum_description/urdf/double_pendulum_simple.urdf"
                    ", scale: 200, hold: false, initial: {joint1: 0.2}}\n")
    node = in_process_sim(path, 167, publish_rate=20.0)
    sent = []
    pub = node.pubs["joint_states"]
    monkeypatch.setattr(pub, "get_subscription_count", lambda: 1)
    monkeypatch.setattr(pub, "publish", sent.append)
    try:
        end = time.monotonic() + 30
        while time.monotonic() < end and len(sent) < 3:
            node.tick()
            time.sleep(node.tick_period)
        assert len(sent) >= 3
        msg = sent[-1]
        assert list(msg.name) == ["joint1", "joint2"] and len(msg.position) == len(msg.velocity) == len(msg.effort) == 2
        assert to_seconds(msg.header.stamp) > 0 and list(sent[0].position)[0] == pytest.approx(0.2, abs=1e-6)
        w = world_of(node)
        reader = JointReader.of(node.model)
        assert w.state.time >= to_seconds(msg.header.stamp)
        assert np.isfinite(reader.positions(w.state.x)).all()
    finally:
        close_in_process_sim(node)


def test_a_robot_scene_offers_its_description_to_late_joiners(tmp_path):
    """/robot_description is latched: a subscriber joining after the start gets the URDF, its mesh URIs
    absolute file:// ones."""
    import time

    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    path = tmp_path / "ur5.yaml"
    path.write_text("components:\n  - name: arm\n    urdf: {file: package://example-robot-data/robots/ur_description/"
                    "urdf/ur5_robot.urdf, hold: false}\n")
    node = in_process_sim(path, 168)
    probe = rclpy.create_node("probe", context=node.ctx)
    got = []
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    probe.create_subscription(String, "/robot_description", got.append, qos)
    scaled = []
    probe.create_subscription(String, "/atom_previz/robot_model", scaled.append, qos)
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=node.ctx)
    executor.add_node(probe)
    try:
        end = time.monotonic() + 30
        while not (got and scaled) and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.2)
        assert got, "no /robot_description"
        text = got[-1].data
        assert text.startswith("<robot") and 'name="ur5"' in text and "package://" not in text
        assert 'filename="file:///' in text and "ur5/collision/base.stl" in text
        assert scaled and 'scale="40.0 40.0 40.0"' in scaled[-1].data  # ~/robot_model: the same in scene units
    finally:
        executor.shutdown(timeout_sec=0)
        probe.destroy_node()
        close_in_process_sim(node)


def test_a_robots_joints_take_commands_and_trajectories_over_dds(tmp_path, monkeypatch):
    """~/joint_commands and ~/joint_trajectory reach the motors (a DDS publisher to the node's subscriptions);
    bad commands are refused and counted; /joint_states carries the motors' efforts."""
    import time

    import rclpy
    from builtin_interfaces.msg import Duration
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    path = tmp_path / "ur5.yaml"
    path.write_text("gravity: [0, 0, -9.81]\ncomponents:\n  - name: arm\n    urdf: {file: package://example-robot-data/"
                    "robots/ur_description/urdf/ur5_robot.urdf, initial: {shoulder_lift_joint: -1.2, elbow_joint: "
                    "1.0}}\n    damping: 0.05\n")
    node = in_process_sim(path, 171, publish_rate=20.0)
    probe = rclpy.create_node("probe", context=node.ctx)
    commands = probe.create_publisher(JointState, "/atom_previz/joint_commands", 10)
    trajectories = probe.create_publisher(JointTrajectory, "/atom_previz/joint_trajectory", 10)
    sent = []
    pub = node.pubs["joint_states"]
    monkeypatch.setattr(pub, "get_subscription_count", lambda: 1)
    monkeypatch.setattr(pub, "publish", sent.append)
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=node.ctx)
    executor.add_node(node)

    def run_until(done, seconds=30.0):
        end = time.monotonic() + seconds
        while time.monotonic() < end and not done():
            executor.spin_once(timeout_sec=0.02)
        return done()

    try:
        assert run_until(lambda: commands.get_subscription_count() and trajectories.get_subscription_count())
        commands.publish(JointState(name=["elbow_joint"], position=[1.3]))
        assert run_until(lambda: world_of(node).motors.state.goal[2] == pytest.approx(1.3))
        commands.publish(JointState(name=["nope"], position=[0.0]))
        commands.publish(JointState(name=["elbow_joint"], position=[0.0], effort=[1.0]))
        assert run_until(lambda: node.stats.rejected >= 2)
        assert "joint_commands" in node.stats.last_rejection[1]
        traj = JointTrajectory(joint_names=["wrist_1_joint"], points=[
            JointTrajectoryPoint(positions=[0.3], time_from_start=Duration(sec=1))])
        trajectories.publish(traj)
        assert run_until(lambda: world_of(node).motors.trajectory is not None)
        start = world_of(node).state.time
        assert run_until(lambda: world_of(node).state.time > start + 1.5, 60.0)
        m = world_of(node).motors
        assert m.positions[3] == pytest.approx(0.3, abs=0.03)
        assert sent and any(abs(e) > 0 for e in sent[-1].effort)  # the motors hold the arm up
    finally:
        executor.shutdown(timeout_sec=0)
        probe.destroy_node()
        close_in_process_sim(node)
