"""Several Foxglove clients on one live `sim` at once (Foxglove's own client library under Node, as in
test_foxglove.py): two watch, one drives, one disconnects mid-stream, one stops reading; a click pokes."""
from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("foxglove")

from atom_previz.engine import load_scene  # noqa: E402
from atom_previz.record.schema import full_definition  # noqa: E402

from ros_helpers import domain_id, stop  # noqa: E402
from test_foxglove import NS, WRENCH, FoxgloveClient, _modules, start_foxglove_sim  # noqa: E402

# two 864-atom blocks far apart, bonded, no collisions: ~55 kB clouds and ~0.4 MB marker arrays at 30 Hz,
# enough to fill a stalled client's socket within a second or two
SCENE = """\
name: two_blocks
tau: 0.01
components:
  - {name: left, block: {counts: [6, 12, 12], start: [-20, 0, 0], spacing: 2.2}, bonds: {within: 2.5}}
  - {name: right, block: {counts: [6, 12, 12], start: [10, 0, 0], spacing: 2.2}, bonds: {within: 2.5}}
collide: none
"""
POINT = "geometry_msgs/msg/PointStamped"


def _client(mods, port, topics=(f"{NS}/cloud", "/diagnostics")) -> FoxgloveClient:
    c = FoxgloveClient(mods, port)
    c.wait(lambda e: e["ev"] == "advertise", 30, "channels")
    for t in topics:
        c.send(op="subscribe", topic=t)
    return c


def _fresh(c: FoxgloveClient, topic: str = f"{NS}/cloud") -> dict:
    """The next message on topic c receives from now on (the events it queued meanwhile are passed over)."""
    while not c.events.empty():
        c.seen.append(c.events.get_nowait())
    return c.wait(lambda e: e["ev"] == "message" and e["topic"] == topic, 30, f"a fresh {topic}")


def _stamp(cloud: dict) -> float:
    return cloud["stamp"]["sec"] + cloud["stamp"]["nanosec"] * 1e-9


def _call(c: FoxgloveClient, service: str, **request) -> dict:
    mark = len(c.seen)
    c.send(op="call", service=f"{NS}/{service}", **({"request": request} if request else {}))
    r = c.wait(lambda e: e["ev"] in ("response", "callFailure"), 30, service, since=mark)
    assert r["ev"] == "response" and r["body"]["success"] is True, r
    return r["body"]


@pytest.fixture(scope="module")
def crowd(tmp_path_factory):
    mods = _modules()
    path = tmp_path_factory.mktemp("scene") / "two_blocks.yaml"
    path.write_text(SCENE)
    proc, port = start_foxglove_sim(path, domain_id(1))
    clients = []
    try:
        a, b = _client(mods, port), _client(mods, port)
        clients += [a, b]
        a.wait(lambda e: e["ev"] == "message" and e["topic"] == f"{NS}/cloud", 240, "the first cloud")
        a.other, a.sim, a.port, a.mods, a.clients = b, proc, port, mods, clients
        a.model = load_scene(str(path))
        yield a
    finally:
        for c in clients:
            c.close()
        stop(proc)


def test_two_clients_receive_clouds_and_one_drives_what_the_other_sees(crowd):
    a, b = crowd, crowd.other
    assert a.cloud()["points"] == b.cloud()["points"] == 1728
    before = {int(k): v for k, v in _fresh(b)["centroids"].items()}
    a.send(op="advertise", topic=f"{NS}/wrench", encoding="cdr", schemaName=WRENCH, schema=full_definition(WRENCH))
    time.sleep(0.3)
    wrench = {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "right"},
              "wrench": {"force": {"x": 0.0, "y": 0.0, "z": 2000.0}, "torque": {"x": 0.0, "y": 0.0, "z": 0.0}}}
    a.send(op="publish", topic=f"{NS}/wrench", cdr=wrench)
    deadline = time.monotonic() + 30
    while True:  # b, which sent nothing, sees right rise (100 clamped over 864 atoms) and left stay
        now = {int(k): v for k, v in _fresh(b)["centroids"].items()}
        if now[1][2] - before[1][2] > 0.05 or time.monotonic() > deadline:
            break
    assert now[1][2] - before[1][2] > 0.05, (before, now)
    assert max(abs(now[0][k] - before[0][k]) for k in range(3)) < 1e-4
    wrench["wrench"]["force"]["z"] = 0.0
    a.send(op="publish", topic=f"{NS}/wrench", cdr=wrench)
    _call(a, "reset")


def test_a_click_pokes_the_nearest_component_by_the_documented_impulse_and_only_it(crowd):
    a, b = crowd, crowd.other
    _call(a, "reset")
    _call(a, "pause", data=True)  # nothing moves but the poke
    x0 = a.model.x0
    left = next(c for c in a.model.components if c.name == "left")
    i = left.start + int(np.argmin(x0[left.start:left.stop, 2]))  # a bottom atom of left
    click = x0[i] - np.array([0.0, 0.0, 1.0])  # 1 below it: that atom is nearest, the poke is +z
    v0 = _fresh(b)["velocities"]
    d0 = a.diagnostics()
    a.send(op="advertise", topic="/clicked_point", encoding="cdr", schemaName=POINT, schema=full_definition(POINT))
    time.sleep(0.3)
    a.send(op="publish", topic="/clicked_point",
           cdr={"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "world"},
                "point": {"x": float(click[0]), "y": float(click[1]), "z": float(click[2])}})
    d = a.diagnostics(lambda v: int(v["pokes"]) > int(d0["pokes"]))
    assert int(d["pokes"]) == int(d0["pokes"]) + 1
    v1 = _fresh(b)["velocities"]
    # every atom of left gained POKE_SPEED = 1 along +z (an impulse of 864); right did not change at all
    assert np.allclose(np.subtract(v1["0"], v0["0"]), [0.0, 0.0, 1.0], atol=1e-6), (v0, v1)
    assert v1["1"] == v0["1"]
    _call(a, "pause", data=False)
    _call(a, "reset")


def test_a_burst_of_client_messages_is_each_handled_or_counted_as_dropped(crowd):
    """Accounting only: how many of the burst the inbox drops depends on when the node's ticks fall, so the
    bound itself is asserted in process (test_foxglove.py: the inbox tests)."""
    a = crowd
    d0 = _fresh(a, "/diagnostics")["values"]
    a.send(op="advertise", topic=f"{NS}/wrench", encoding="json", schemaName=WRENCH)
    time.sleep(0.3)
    n = 1000  # at once: more than the inbox (INBOX_SIZE = 256) may hold between two ticks of the node
    a.send(op="publish", topic=f"{NS}/wrench", json={"header": {"frame_id": "left"}}, repeat=n)  # zero: releases
    keys = ("commands_accepted", "commands_rejected", "foxglove_rejected", "foxglove_dropped")

    def total(v):
        return sum(int(v[k]) - int(d0[k]) for k in keys)

    d = a.diagnostics(lambda v: total(v) >= n)
    assert total(d) == n, {k: int(d[k]) - int(d0[k]) for k in keys}  # none lost without being counted
    assert int(d["commands_rejected"]) == int(d0["commands_rejected"])


def test_a_client_that_disconnects_mid_stream_does_not_stop_the_stepping(crowd):
    a = crowd
    c = _client(a.mods, a.port, (f"{NS}/cloud", f"{NS}/markers"))
    c.cloud()
    a.diagnostics(lambda v: int(v["foxglove_clients"]) == 3)
    c.proc.kill()  # mid-stream, no close handshake
    c.proc.wait()
    t0, w0 = _stamp(_fresh(a)), time.monotonic()
    d = a.diagnostics(lambda v: int(v["foxglove_clients"]) == 2)
    time.sleep(max(0.0, 1.5 - (time.monotonic() - w0)))
    t1, w1 = _stamp(_fresh(a)), time.monotonic()
    assert t1 - t0 >= 0.1, (t0, t1, w1 - w0)  # simulation time goes on (~1.5 at RTF 1; a loaded machine is slower)
    assert a.sim.poll() is None and int(d["foxglove_clients_behind"]) == 0


def test_a_client_that_stops_reading_is_counted_and_does_not_stall_the_simulation(crowd):
    a = crowd
    c = _client(a.mods, a.port, (f"{NS}/cloud", f"{NS}/markers"))
    a.clients.append(c)
    c.cloud()
    c.send(op="pause")
    c.wait(lambda e: e["ev"] == "paused", 10, "the pause")
    t0, w0 = _stamp(_fresh(a)), time.monotonic()
    # its socket fills, foxglove-sdk then drops its oldest messages (SEND_BACKLOG per client): counted as behind
    d = a.diagnostics(lambda v: int(v["foxglove_clients_behind"]) >= 1)
    assert int(d["foxglove_clients"]) == 3
    time.sleep(max(0.0, 2.0 - (time.monotonic() - w0)))
    t1, w1 = _stamp(_fresh(a)), time.monotonic()
    assert t1 - t0 >= 0.1, (t0, t1, w1 - w0)  # the others are served, the simulation keeps going (not a rate check)
    # reading again: foxglove-sdk dropped its oldest data messages (SEND_BACKLOG per client) and, once its control
    # queue (server time at 5 Hz, TIME_PERIOD) was full too, disconnected it; a shorter stall just catches up
    c.send(op="resume")
    ev = c.wait(lambda e: (e["ev"] == "status" and "backlog" in e["message"])
                or (e["ev"] == "message" and e["topic"] == f"{NS}/cloud" and _stamp(e) >= t1), 30, "catch-up or end")
    if ev["ev"] == "status":
        assert "Disconnected" in ev["message"]
        c.wait(lambda e: e["ev"] == "close", 30, "the close")
    a.diagnostics(lambda v: int(v["foxglove_clients_behind"]) == 0)
    assert a.sim.poll() is None and _stamp(_fresh(a)) > t1


def test_sigterm_stops_cleanly_with_a_client_that_stopped_reading(tmp_path):
    """foxglove-sdk's stop() waits for every connection to close: forever for a client that does not read
    (it hung here until the client was killed). The node cuts those connections after STOP_TIMEOUT. Its own
    node, so no other test depends on when it runs."""
    mods = _modules()
    path = tmp_path / "two_blocks.yaml"
    path.write_text(SCENE)
    proc, port = start_foxglove_sim(path, domain_id(170))
    clients = []
    try:
        watcher = _client(mods, port)
        clients.append(watcher)
        c = _client(mods, port, (f"{NS}/cloud", f"{NS}/markers"))
        clients.append(c)
        c.cloud()
        c.send(op="pause")
        watcher.diagnostics(lambda v: int(v["foxglove_clients_behind"]) >= 1)
        time.sleep(2.0)  # well stalled: its socket is full, nothing more (a close) can reach it
        t = time.monotonic()
        code, out, err = stop(proc, timeout=30)
        took = time.monotonic() - t
        assert code == 0 and "Traceback" not in err, (code, took, err[-2000:])
        assert "did not stop" not in err
    finally:
        for client in clients:
            client.close()
        if proc.poll() is None:
            stop(proc)
