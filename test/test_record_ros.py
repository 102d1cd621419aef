"""Recording from the live node (parameter `record`) and `play` over real DDS (separate processes)."""
import signal
import subprocess
import sys
import time

import pytest
import yaml

pytest.importorskip("rclpy")

from ros_helpers import ROOT, Client, domain_id, ros_env, start_sim, stop  # noqa: E402

from atom_previz.record.reader import Bag  # noqa: E402
from atom_previz.record.player import Player  # noqa: E402

NS = "/atom_previz"


def test_node_records_states_and_every_command(tmp_path):
    from geometry_msgs.msg import WrenchStamped
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import Trigger

    dom = domain_id(3)
    bag = tmp_path / "live"
    proc = start_sim(["paper_4_6_nonrigid_strings", "--record", str(bag), "--real-time-factor", "2"], dom)
    c = Client(dom, "record_tester")
    try:
        from rosgraph_msgs.msg import Clock

        c.subscribe(Clock, "/clock")
        c.spin_until(lambda: c.count["/clock"] > 5, 30, "the node's /clock")
        pub = c.node.create_publisher(WrenchStamped, f"{NS}/wrench", 10)
        bad = c.node.create_publisher(Float64MultiArray, f"{NS}/actuators", 10)
        c.spin_until(lambda: pub.get_subscription_count() > 0 and bad.get_subscription_count() > 0, 20,
                     "the node's subscriptions")
        for i in range(5):
            m = WrenchStamped()
            m.header.frame_id = "left" if i != 4 else "no_such_component"  # the rejected one is recorded too
            m.wrench.force.z = 1.0
            pub.publish(m)
            bad.publish(Float64MultiArray(data=[1.0, 2.0]))  # the scene has no actuators: rejected
            c.spin_for(0.1)
        c.spin_for(0.5)
        assert c.call(Trigger, f"{NS}/reset", Trigger.Request()).success
        c.spin_for(0.6)
    finally:
        c.close()
        code, out, err = stop(proc)
    assert code == 0, err
    b = Bag(bag)
    counts = b.counts()
    assert counts[f"{NS}/wrench"] == 5 and counts[f"{NS}/actuators"] == 5
    assert counts["/clock"] == counts[f"{NS}/cloud"] == counts[f"{NS}/markers"] == counts["/diagnostics"] > 10
    assert counts[f"{NS}/poses"] == counts["/clock"]  # the node records ~/poses with every state
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == sum(counts.values())
    # log times: simulation time at 30 Hz (dt 0.01 -> 3 or 4 steps apart), from 0; the last state
    # reached (written on close) may come sooner
    clock = [t for _, _, t, _ in b.raw_messages(["/clock"])]
    assert clock[0] == 0 and all(30_000_000 <= b2 - a <= 40_000_000 for a, b2 in zip(clock[:-1], clock[1:-1]))
    # after ~reset the time starts at 0 again: the next episode is its own bag
    b1 = Bag(tmp_path / "live.reset1")
    assert b1.counts()["/clock"] > 3
    assert next(iter(b1.raw_messages(["/clock"])))[2] == 0


def test_player_schedule_follows_log_times():
    class FakeBag:
        topics = {"/clock": "rosgraph_msgs/msg/Clock", "/x": "std_msgs/msg/Empty"}

        def raw_messages(self, topics=None):
            for i in range(5):
                yield "/clock", "rosgraph_msgs/msg/Clock", i * 500_000_000, b"c"
                yield "/x", "std_msgs/msg/Empty", i * 500_000_000, b"x"

    now = [100.0]
    sent = []

    def sleep(s):
        now[0] += s

    p = Player(FakeBag(), lambda t, ty, d: sent.append((round(now[0] - 100.0, 6), t)), rate=2.0, sleep=sleep,
               clock=lambda: now[0])
    assert p.run() == 10
    assert [s for s, t in sent if t == "/clock"] == [0.0, 0.25, 0.5, 0.75, 1.0]  # 0.5 s of log time at 2x
    stops = iter([False] * 400 + [True] * 100)
    p = Player(FakeBag(), lambda *a: None, loop=True, sleep=sleep, clock=lambda: now[0],
               should_stop=lambda: next(stops))
    p.run()
    assert p.loops >= 1


def test_play_republishes_a_bag_at_recorded_speed(tmp_path):
    from geometry_msgs.msg import PoseArray
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import PointCloud2

    bag = tmp_path / "b"
    r = subprocess.run([sys.executable, "-m", "atom_previz", "run", "paper_4_1_bond", "--steps", "100",
                        "--record", str(bag)], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    dom = domain_id(2)
    c = Client(dom, "play_tester")
    try:
        c.subscribe(Clock, "/clock")
        c.subscribe(PointCloud2, f"{NS}/cloud")
        c.subscribe(PoseArray, f"{NS}/poses")
        # 1 s of simulation at 4x, looped so that discovery delays cannot lose the test
        proc = subprocess.Popen([sys.executable, "-m", "atom_previz", "play", str(bag), "--rate", "4", "--loop"],
                                cwd=ROOT, env=ros_env(dom, {"PYTHONPATH": str(ROOT)}), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        try:
            c.spin_until(lambda: c.count[f"{NS}/cloud"] >= 40, 30, "played clouds")
            t0, n0 = time.monotonic(), c.count["/clock"]
            c.spin_for(1.0)
            rate = (c.count["/clock"] - n0) / (time.monotonic() - t0)
        finally:
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=15)
        assert proc.returncode == 0, err
        assert "Traceback" not in err and err.startswith("playing ")
        assert 0 < rate < 250  # 30 Hz of sim time at 4x = 120 /clock messages per second, at most (a busy
        # machine sends fewer); that the clock follows the bag's log times: test_player_schedule_follows_log_times
        assert c.last[f"{NS}/cloud"].width == 2
        assert c.count[f"{NS}/poses"] > 0 and len(c.last[f"{NS}/poses"].poses) == 1  # ~/poses replays too
    finally:
        c.close()


def test_play_and_render_bad_input_is_one_line(tmp_path):
    for args in (["play", str(tmp_path / "missing")], ["render", str(tmp_path / "missing"), "-o", "x.png"],
                 ["render", "paper_4_1_bond", "-o", str(tmp_path / "no" / "x.png")],
                 ["render", "paper_4_1_bond", "--plot", "w", "-o", "x.png"],
                 ["render", "paper_4_1_bond", "--atoms", "7", "--plot", "y", "-o", str(tmp_path / "x.png")],
                 ["play", str(tmp_path), "--rate", "0"]):
        p = subprocess.run([sys.executable, "-m", "atom_previz", *args], cwd=ROOT, capture_output=True, text=True)
        assert p.returncode == 2, (args, p.stderr)
        assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr, (args, p.stderr)


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_sigint_and_sigterm_finish_the_nodes_bag(tmp_path, sig):
    """`sim --record` stopped by Ctrl-C or SIGTERM: exit 0, the bag complete (summary, metadata.yaml) with
    every message the node wrote, the last state reached included."""
    from rosbags.rosbag2 import Reader

    from ros_helpers import TWO_STRINGS_SCENE, output

    scene = tmp_path / "two.yaml"
    scene.write_text(TWO_STRINGS_SCENE)
    bag = tmp_path / "bag"
    proc = start_sim([str(scene), "--record", str(bag), "--publish-rate", "50"], domain_id(2))
    end = time.monotonic() + 240
    while proc.poll() is None and "recording into" not in output(proc)[1] and time.monotonic() < end:
        time.sleep(0.1)
    time.sleep(1.5)
    code, out, err = stop(proc, sig=getattr(signal, sig))
    assert code == 0 and "Traceback" not in err, err[-2000:]
    b = Bag(bag)  # complete: readable without `recover`
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    n = b.summary.statistics.message_count
    assert info["message_count"] == n > 0 and f"closed: {n} messages" in err
    with Reader(bag) as r:
        assert sum(1 for _ in r.messages()) == n
    counts = b.counts()
    assert counts["/clock"] == counts[f"{NS}/cloud"] == counts[f"{NS}/markers"] == counts["/diagnostics"] > 10
    clock = [t for _, _, t, _ in b.raw_messages(["/clock"])]
    # the state at the signal: 1.5 s of wall time after recording began (less of simulation time while the first
    # steps warm up), written on close when it was not due yet
    assert clock == sorted(clock) and clock[-1] >= 500_000_000
