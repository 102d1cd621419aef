"""The node's Foxglove server, driven by Foxglove's own client library (@foxglove/ws-protocol under Node,
messages decoded and encoded with @foxglove/rosmsg2-serialization): test/foxglove_ws/client.cjs."""
from __future__ import annotations

import base64
import json
import os
import queue
import shutil
import socket
import subprocess
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("foxglove")

from atom_previz.record.schema import full_definition  # noqa: E402

from ros_helpers import TWO_STRINGS_SCENE, domain_id, output, start_sim, stop  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
WS = ROOT / "test" / "foxglove_ws"  # package.json + package-lock.json pin every npm package
NS = "/atom_previz"
WRENCH = "geometry_msgs/msg/WrenchStamped"


def _modules() -> Path:
    """node_modules with @foxglove/ws-protocol, ws, @foxglove/rosmsg(2-serialization) (npm ci, cached)."""
    cache = Path(os.environ.get("ATOM_PREVIZ_NPM_CACHE_WS",
                                Path.home() / ".cache" / "atom_previz" / "foxglove-ws-npm"))
    mods = cache / "node_modules"
    lock = (WS / "package-lock.json").read_text()
    if (cache / "package-lock.json").is_file() and (cache / "package-lock.json").read_text() == lock \
            and (mods / "@foxglove" / "ws-protocol" / "package.json").is_file():
        return mods
    if shutil.which("node") is None or shutil.which("npm") is None:
        pytest.skip("Node.js/npm not installed: the Foxglove client tests need Node 20 and npm")
    cache.mkdir(parents=True, exist_ok=True)
    for name in ("package.json", "package-lock.json"):
        shutil.copy(WS / name, cache / name)
    p = subprocess.run(["npm", "ci", "--no-audit", "--no-fund", "--prefix", str(cache)],
                       capture_output=True, text=True, timeout=300)
    if p.returncode != 0:
        pytest.fail(f"npm ci failed: {p.stderr[-500:]}")
    return mods


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FoxgloveClient:
    """client.cjs as a subprocess: commands in on stdin, events out on stdout (JSON lines)."""

    def __init__(self, mods: Path, port: int):
        self.proc = subprocess.Popen(["node", str(WS / "client.cjs"), f"ws://127.0.0.1:{port}"], cwd=WS,
                                     env={**os.environ, "NODE_PATH": str(mods)}, text=True,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        self.events: queue.Queue = queue.Queue()
        self.seen: list[dict] = []
        self.errors: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            ev = json.loads(line)
            if ev["ev"] == "error":
                self.errors.append(ev["text"])
            self.events.put(ev)

    def send(self, **cmd):
        self.proc.stdin.write(json.dumps(cmd) + "\n")
        self.proc.stdin.flush()

    def wait(self, pred, timeout: float = 30.0, what: str = "an event", since: int | None = None) -> dict:
        """The first event matching pred: among those seen from index `since` on, else the next ones."""
        for ev in self.seen[since:] if since is not None else ():
            if pred(ev):
                return ev
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                ev = self.events.get(timeout=0.1)
            except queue.Empty:
                continue
            self.seen.append(ev)
            if pred(ev):
                return ev
        raise AssertionError(f"timed out waiting for {what}; errors {self.errors}; last {self.seen[-5:]}")

    def cloud(self, after: int = 0) -> dict:
        return self.wait(lambda e: e["ev"] == "message" and e["topic"] == f"{NS}/cloud" and e["n"] > after, 30,
                         "a cloud")

    def diagnostics(self, pred=lambda v: True) -> dict:
        return self.wait(lambda e: e["ev"] == "message" and e["topic"] == "/diagnostics" and pred(e["values"]), 30,
                         "diagnostics")["values"]

    def close(self):
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()


def start_foxglove_sim(path, domain: int):
    """A sim on the scene file with its Foxglove server on a free port, once the server is open: (proc, port)."""
    port = free_port()
    proc = start_sim([str(path), "--foxglove-port", str(port), "--command-timeout", "0", "--publish-rate", "30"],
                     domain)
    end = time.monotonic() + 240
    while proc.poll() is None and "Foxglove: open" not in output(proc)[1]:
        assert time.monotonic() < end, output(proc)
        time.sleep(0.1)
    assert proc.poll() is None, stop(proc)
    return proc, port


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    mods = _modules()
    path = tmp_path_factory.mktemp("scene") / "two_strings.yaml"
    path.write_text(TWO_STRINGS_SCENE)
    proc, port = start_foxglove_sim(path, domain_id(2))
    client = FoxgloveClient(mods, port)
    client.sim = proc
    client.port = port
    try:
        client.advertised = client.wait(lambda e: e["ev"] == "advertise", 30, "channels")["channels"]
        client.services = client.wait(lambda e: e["ev"] == "services", 30, "services")["services"]
        for topic in (f"{NS}/cloud", "/diagnostics"):
            client.send(op="subscribe", topic=topic)
        # the first steps may compile the kernels (a cold numba cache)
        client.wait(lambda e: e["ev"] == "message" and e["topic"] == f"{NS}/cloud", 240, "the first cloud")
        yield client
    finally:
        client.close()
        code, out, err = stop(proc)
    # after the module's tests, in whatever order they ran: SIGTERM stops the shared node cleanly
    assert code == 0 and "Traceback" not in err, err[-2000:]


def test_channels_and_schemas_are_advertised(live):
    ch = {c["topic"]: c for c in live.advertised}
    assert {f"{NS}/markers", f"{NS}/cloud", "/diagnostics", "/clock"} <= set(ch)
    for topic, type_name in ((f"{NS}/markers", "visualization_msgs/msg/MarkerArray"),
                             (f"{NS}/cloud", "sensor_msgs/msg/PointCloud2"),
                             (f"{NS}/poses", "geometry_msgs/msg/PoseArray"),
                             ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")):
        assert ch[topic]["encoding"] == "cdr" and ch[topic]["schemaEncoding"] == "ros2msg"
        assert ch[topic]["schemaName"] == type_name
        assert ch[topic]["schemaLength"] == len(full_definition(type_name))  # the full text, as in bags
    assert {s["name"] for s in live.services} == {f"{NS}/reset", f"{NS}/pause", f"{NS}/step"}
    info = [e for e in live.seen if e["ev"] == "serverInfo"][0]
    assert {"clientPublish", "parameters", "services", "time"} <= set(info["capabilities"])


def test_decoded_cloud_has_the_scene_atoms_and_server_time_is_sim_time(live):
    c = live.cloud()
    assert c["points"] == 8 and c["frame"] == "world"  # two_strings: 5 + 3 atoms
    t = live.wait(lambda e: e["ev"] == "time", 30, "server time")
    stamp = live.cloud(c["n"])["stamp"]
    # server time and the cloud's stamp are simulation time (seconds since the scene's start, not epoch)
    assert int(t["time"]) < 10**12 * 3600 and stamp["sec"] < 3600
    assert live.errors == []


def _centroids(live) -> dict:
    c = live.cloud(live.cloud()["n"])
    return {int(k): v for k, v in c["centroids"].items()}


def test_wrench_from_the_client_moves_only_the_named_component_and_reset_restores(live):
    live.send(op="advertise", topic=f"{NS}/wrench", encoding="cdr", schemaName=WRENCH,
              schema=full_definition(WRENCH))
    time.sleep(0.5)
    before = _centroids(live)
    live.send(op="publish", topic=f"{NS}/wrench",
              cdr={"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "b"},
                   "wrench": {"force": {"x": 0.0, "y": 0.0, "z": 20.0}, "torque": {"x": 0.0, "y": 0.0, "z": 0.0}}})
    deadline = time.monotonic() + 30
    while True:
        now = _centroids(live)
        if now[1][2] - before[1][2] > 0.5 or time.monotonic() > deadline:
            break
    assert now[1][2] - before[1][2] > 0.5, (before, now)  # b (component 1) rises
    assert max(abs(now[0][k] - before[0][k]) for k in range(3)) < 1e-3  # a stays
    # a zero wrench releases b; reset returns the start state
    live.send(op="publish", topic=f"{NS}/wrench",
              cdr={"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "b"},
                   "wrench": {"force": {"x": 0.0, "y": 0.0, "z": 0.0}, "torque": {"x": 0.0, "y": 0.0, "z": 0.0}}})
    live.send(op="call", service=f"{NS}/reset")
    r = live.wait(lambda e: e["ev"] in ("response", "callFailure"), 30, "the reset response")
    assert r["ev"] == "response" and r["body"]["success"] is True, r
    start = _centroids(live)
    assert abs(start[1][2] - before[1][2]) < 0.05 and abs(start[1][0] - 10.0) < 1e-3


def test_json_wrench_and_bad_client_messages_are_counted_and_the_node_stays_up(live):
    d0 = live.diagnostics()
    live.send(op="advertise", topic=f"{NS}/wrench", encoding="json", schemaName=WRENCH)
    live.send(op="advertise", topic="/no_such_topic", encoding="json", schemaName=WRENCH)
    live.send(op="advertise", topic=f"{NS}/actuators", encoding="json", schemaName="std_msgs/msg/String")
    time.sleep(0.5)
    live.send(op="publish", topic=f"{NS}/wrench", json={"header": {"frame_id": "a"},
                                                         "wrench": {"force": {"x": 1.0}}})  # accepted
    live.send(op="publish", topic=f"{NS}/wrench", json="{not json")  # undecodable
    live.send(op="publish", topic=f"{NS}/wrench", json='{"header": {"frame_id": "a"}, "wrench": {"force": {"x": NaN}}}')
    live.send(op="publish", topic=f"{NS}/wrench", raw=base64.b64encode(b"x" * 70000).decode())  # too large
    live.send(op="publish", topic="/no_such_topic", json={})
    live.send(op="publish", topic=f"{NS}/actuators", json={"data": "hi"})
    r0, f0, a0 = (int(d0[k]) for k in ("commands_rejected", "foxglove_rejected", "commands_accepted"))
    d = live.diagnostics(lambda v: int(v["commands_rejected"]) >= r0 + 1 and int(v["foxglove_rejected"]) >= f0 + 6)
    assert int(d["commands_accepted"]) >= a0 + 1
    assert int(d["commands_rejected"]) == r0 + 1  # the NaN: refused by the command path, as over DDS
    # two bad channels advertised, and messages on them, undecodable json, the oversized one
    assert int(d["foxglove_rejected"]) == f0 + 6
    assert live.sim.poll() is None
    c = live.cloud()
    assert live.cloud(c["n"])["points"] == 8
    err = output(live.sim)[1]
    assert "rejected: foxglove: /atom_previz/wrench: undecodable json" in err
    assert "rejected: /atom_previz/wrench: wrench.force.x is nan" in err
    assert "limit 65536" in err and "Traceback" not in err


def test_parameters_are_applied_and_a_bad_one_refused(live):
    live.send(op="getParameters", id="g1")
    p = live.wait(lambda e: e["ev"] == "parameters" and e["id"] == "g1", 30, "parameters")["parameters"]
    assert p["real_time_factor"] == 1.0 and p["foxglove_port"] == live.port and p["max_force"] == 100.0
    live.send(op="setParameters", id="s1", parameters=[{"name": "max_force", "value": 50.0, "type": "float64"}])
    p = live.wait(lambda e: e["ev"] == "parameters" and e["id"] == "s1", 30, "the set's answer")["parameters"]
    assert p["max_force"] == 50.0
    mark = len(live.seen)
    live.send(op="setParameters", id="s2", parameters=[{"name": "real_time_factor", "value": -3.0,
                                                         "type": "float64"}])
    p = live.wait(lambda e: e["ev"] == "parameters" and e["id"] == "s2", 30, "the refusal")["parameters"]
    assert p["real_time_factor"] == 1.0
    s = live.wait(lambda e: e["ev"] == "status", 30, "the reason", since=mark)
    assert "real_time_factor" in s["message"] and ">= 0" in s["message"]
    live.send(op="setParameters", id="s3", parameters=[{"name": "dt", "value": 0.5, "type": "float64"}])
    p = live.wait(lambda e: e["ev"] == "parameters" and e["id"] == "s3", 30, "read-only refusal")["parameters"]
    assert p["dt"] == 0.0
    live.send(op="setParameters", id="s4", parameters=[{"name": "max_force", "value": 100.0, "type": "float64"}])
    live.wait(lambda e: e["ev"] == "parameters" and e["id"] == "s4", 30, "the set's answer")


def test_pause_and_step_services(live):
    live.send(op="call", service=f"{NS}/pause", request={"data": True})
    r = live.wait(lambda e: e["ev"] in ("response", "callFailure"), 30, "pause")
    assert r["body"]["success"] is True and "paused" in r["body"]["message"]
    live.send(op="call", service=f"{NS}/step")
    r = live.wait(lambda e: e["ev"] in ("response", "callFailure"), 30, "step")
    assert r["body"]["success"] is True and "step" in r["body"]["message"]
    live.send(op="call", service=f"{NS}/pause", request={"data": False})
    r = live.wait(lambda e: e["ev"] in ("response", "callFailure"), 30, "resume")
    assert r["body"]["success"] is True and "running" in r["body"]["message"]


def test_a_port_in_use_is_one_warning_and_the_node_runs_on(tmp_path):
    path = tmp_path / "two.yaml"
    path.write_text(TWO_STRINGS_SCENE)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        proc = start_sim([str(path), "--foxglove-port", str(port)], domain_id(3))
        end = time.monotonic() + 240
        while proc.poll() is None and "atoms in" not in output(proc)[1] and time.monotonic() < end:
            time.sleep(0.1)
        time.sleep(1.0)
        assert proc.poll() is None
        code, out, err = stop(proc)
    assert code == 0 and "Traceback" not in err
    lines = [ln for ln in err.splitlines() if "foxglove" in ln.lower()]
    assert len(lines) == 1 and "cannot serve on 127.0.0.1" in lines[0] and "in use" in lines[0], err


def test_the_shipped_layout_is_the_scripts_and_names_the_node():
    import runpy

    text = (ROOT / "config" / "foxglove" / "atom_previz.json").read_text()
    assert text == runpy.run_path(str(ROOT / "scripts" / "foxglove_layout.py"))["text"]()
    flat = json.dumps(json.loads(text))
    for name in (f"{NS}/markers", f"{NS}/cloud", f"{NS}/wrench", f"{NS}/reset", f"{NS}/pause", f"{NS}/step",
                 "/clicked_point", "kinetic_energy", "real_time_factor", '"Parameters"', '"Publish"', '"Plot"',
                 f"{NS}/poses", "/joint_states.position[0]", f"{NS}/robot_model", "foxglove.Urdf"):
        assert name in flat, name
    setup = (ROOT / "setup.py").read_text()
    assert 'glob("config/foxglove/*.json")' in setup


def test_play_serves_a_bag_to_foxglove(tmp_path):
    import sys

    mods = _modules()
    path = tmp_path / "two.yaml"
    path.write_text(TWO_STRINGS_SCENE)
    bag = tmp_path / "bag"
    p = subprocess.run([sys.executable, "-m", "atom_previz", "run", str(path), "--steps", "300", "--record", str(bag)],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert p.returncode == 0, p.stderr
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "atom_previz", "play", str(bag), "--foxglove", "--loop",
                             "--foxglove-port", str(port)], cwd=ROOT, text=True, stderr=subprocess.PIPE,
                            stdout=subprocess.DEVNULL)
    client = None
    try:
        line = proc.stderr.readline()
        assert f"open ws://127.0.0.1:{port}" in line, line
        client = FoxgloveClient(mods, port)
        ch = {c["topic"]: c for c in client.wait(lambda e: e["ev"] == "advertise", 30, "channels")["channels"]}
        assert ch[f"{NS}/cloud"]["schemaName"] == "sensor_msgs/msg/PointCloud2"
        assert ch[f"{NS}/cloud"]["schemaLength"] == len(full_definition("sensor_msgs/msg/PointCloud2"))
        client.send(op="subscribe", topic=f"{NS}/cloud")
        c = client.cloud()
        assert c["points"] == 8
        t = client.wait(lambda e: e["ev"] == "time", 30, "server time")
        assert int(t["time"]) <= 3 * 10**9 + 10**7  # the bag's simulation time (300 steps of 0.01)
        assert client.errors == []
    finally:
        if client is not None:
            client.close()
        proc.terminate()
        proc.wait(timeout=30)
    assert proc.returncode == 0


# --- the server's own parts, in process: no node, no client, milliseconds ---------------------------------
def test_the_inbox_is_bounded_and_counts_what_it_drops():
    from atom_previz.ros.foxglove import Inbox

    box = Inbox(size=3)
    assert [box.put(i) for i in range(5)] == [True, True, True, False, False] and box.dropped == 2
    assert box.drain() == [0, 1, 2] and box.drain() == []
    assert box.put(9) and box.drain() == [9] and box.dropped == 2


def _in_process_server(get_params):
    from atom_previz.ros.foxglove import FoxgloveServer

    return FoxgloveServer("127.0.0.1", 0, name="test", inputs={}, services={}, get_params=get_params,
                          set_param=lambda name, value: "", reject=lambda kind, text: None)


def _answer(server, call):
    """Run call on a server thread while this thread serves the inbox, as the node's tick does."""
    done: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: done.put(call()), daemon=True).start()
    for _ in range(2000):
        server.serve()
        try:
            return done.get(timeout=0.005)
        except queue.Empty:
            continue
    raise AssertionError("no answer")


def test_get_parameters_answers_only_the_names_asked_for_or_all():
    server = _in_process_server(lambda: {"real_time_factor": 1.0, "paused": False, "scene": "s"})
    try:
        asked = _answer(server, lambda: server.on_get_parameters(None, ["paused", "nope"]))
        assert [p.name for p in asked] == ["paused"]
        assert sorted(p.name for p in _answer(server, lambda: server.on_get_parameters(None, []))) == [
            "paused", "real_time_factor", "scene"]
    finally:
        server.stop()


def test_a_full_server_inbox_drops_and_counts_client_requests():
    from atom_previz.ros.foxglove import INBOX_SIZE

    server = _in_process_server(lambda: {})
    try:
        for i in range(INBOX_SIZE + 7):  # the node's thread is busy: nothing serves the inbox meanwhile
            server.inbox.put(("reject", "test", str(i)))
        assert server.dropped() == 7
        with pytest.raises(RuntimeError, match="request queue full"):
            server.on_get_parameters(None, ["paused"])
        assert server.dropped() == 8
    finally:
        server.stop()


def test_a_robot_scene_sends_tf_joint_states_and_its_description_to_a_client(tmp_path):
    """A robot scene: Foxglove's own reader decodes /tf (encoded by the project, schema included), /joint_states
    and /robot_description as a 3D panel and a plot would take them."""
    mods = _modules()
    path = tmp_path / "pendulum.yaml"
    path.write_text("tau: 0.001\ngravity: [0, 0, -9.81]\ncomponents:\n  - name: pend\n    urdf: {file: "
                    "package://example-robot-data/robots/double_pendulum_description/urdf/double_pendulum_simple.urdf"
                    ", scale: 200, hold: false, initial: {joint1: 0.2}}\n")
    proc, port = start_foxglove_sim(path, domain_id(3))
    client = FoxgloveClient(mods, port)
    try:
        channels = client.wait(lambda e: e["ev"] == "advertise", 30, "channels")["channels"]
        topics = {c["topic"]: c["schemaName"] for c in channels}
        assert topics["/tf"] == "tf2_msgs/msg/TFMessage" and topics["/joint_states"] == "sensor_msgs/msg/JointState"
        for topic in ("/tf", "/joint_states", "/robot_description"):
            client.send(op="subscribe", topic=topic)
        tf = client.wait(lambda e: e["ev"] == "message" and e["topic"] == "/tf", 120, "/tf")
        assert {t["child"] for t in tf["transforms"]} == {"base_link", "link1", "link2", "link3"}
        assert {t["parent"] for t in tf["transforms"]} == {"world"}
        js = client.wait(lambda e: e["ev"] == "message" and e["topic"] == "/joint_states", 30, "/joint_states")
        assert js["names"] == ["joint1", "joint2"] and len(js["positions"]) == 2
        desc = client.wait(lambda e: e["ev"] == "message" and e["topic"] == "/robot_description", 30, "description")
        assert desc["text"].startswith('<robot name="2dof_planar"')  # (boxes only: no mesh URIs to make absolute)
        assert not [e for e in client.seen if e["ev"] == "error"], [e for e in client.seen if e["ev"] == "error"]
    finally:
        client.close()
        code, out, err = stop(proc)
    assert code == 0 and "Traceback" not in err, err[-2000:]


def test_a_client_fetches_the_robots_mesh_files_and_nothing_else(tmp_path):
    """The asset handler serves the mesh files /robot_description names (so the 3D panel can draw them), and
    refuses any other file."""
    import re

    mods = _modules()
    path = tmp_path / "ur5.yaml"
    path.write_text("components:\n  - name: arm\n    urdf: {file: package://example-robot-data/robots/ur_description/"
                    "urdf/ur5_robot.urdf, hold: false}\n")
    proc, port = start_foxglove_sim(path, domain_id(4))
    client = FoxgloveClient(mods, port)
    try:
        client.wait(lambda e: e["ev"] == "advertise", 30, "channels")
        client.send(op="subscribe", topic="/robot_description")
        desc = client.wait(lambda e: e["ev"] == "message" and e["topic"] == "/robot_description", 60, "description")
        uri = re.search(r'filename="(file://[^"]+\.stl)"', desc["text"]).group(1)
        client.send(op="fetchAsset", uri=uri, requestId=1)
        ok = client.wait(lambda e: e["ev"] == "asset" and e["requestId"] == 1, 30, "the mesh")
        assert ok["status"] == 0 and ok["length"] == Path(uri[len("file://"):]).stat().st_size > 0, ok
        client.send(op="fetchAsset", uri="file:///etc/passwd", requestId=2)
        no = client.wait(lambda e: e["ev"] == "asset" and e["requestId"] == 2, 30, "a refusal")
        assert no["status"] == 1 and no["length"] == 0, no
    finally:
        client.close()
        code, out, err = stop(proc)
    assert code == 0 and "Traceback" not in err, err[-2000:]
