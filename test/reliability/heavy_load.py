"""Load, heavy: `make reliability` (not in `make test`). Timing figures: noisy on a shared machine.

* a flood of 10,000 commands/s for 10 s (test/reliability/flood.py, its own process) does not slow the
  simulation by more than 10 % of its real-time factor; the latest command wins (the final release is in
  effect right after the flood: no backlog), queues stay bounded (the node's RSS does not grow);
* a subscriber that stops reading (test/reliability/stall.py: reliable, KEEP_LAST 1000, never spun)
  does not grow the node's memory nor slow it.
Each prints one `FIGURES {json}` line (run with -s) that docs/reliability.md quotes.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

from ros_helpers import Client, domain_id, ros_env, start_sim, stop  # noqa: E402

HERE = Path(__file__).resolve().parent
FLOOD_ATOMS = int(os.environ.get("FLOOD_ATOMS", 1000))  # e.g. FLOOD_ATOMS=10000 make reliability


def blocks(n_atoms: int, actuated: bool = True) -> dict:
    """Two bonded blocks closing in (as scripts/bench_node.py), an actuator on the left one."""
    side = max(1, round((n_atoms / 2) ** (1 / 3)))
    block = {"counts": [side] * 3, "spacing": 2.2}
    left = {"name": "left", "block": dict(block, start=[-2.2 * side - 3.0, 0, 0]), "velocity": [0.5, 0, 0],
            "bonds": {"within": 2.5}}
    if actuated:
        left["actuators"] = {"body": "all"}
    return {"name": f"load_{2 * side ** 3}", "description": "reliability load: two bonded blocks", "tau": 0.01,
            "dt": 0.01, "steps": 10 ** 9, "collide": "all", "components": [
                left, {"name": "right", "block": dict(block, start=[3.0, 0, 0]), "velocity": [-0.5, 0, 0],
                       "bonds": {"within": 2.5}}]}


def rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return -1


def values(msg) -> dict:
    return {kv.key: kv.value for kv in msg.status[0].values}


class Sim:
    def __init__(self, tmp_path, n_atoms, offset, args=()):
        path = tmp_path / "scene.yaml"
        path.write_text(yaml.safe_dump(blocks(n_atoms)))
        self.domain = domain_id(offset)
        self.proc = start_sim([str(path), *args], self.domain)
        self.client = Client(self.domain)
        self.client.subscribe(Clock, "/clock")
        self.client.subscribe(DiagnosticArray, "/diagnostics")
        self.client.subscribe(PointCloud2, "/atom_previz/cloud", raw=True)  # like RViz: the node builds clouds
        self.client.spin_until(lambda: self.proc.poll() is not None or "/diagnostics" in self.client.last, 240,
                               "the sim")
        assert self.proc.poll() is None, stop(self.proc)

    def sim_time(self) -> float:
        c = self.client.fresh("/clock").clock
        return c.sec + c.nanosec * 1e-9

    def measure(self, seconds: float) -> dict:
        """Achieved RTF over `seconds` as heard on /clock here, the node's own RTF values, RSS at both ends."""
        rss0, w0, t0 = rss_kib(self.proc.pid), time.monotonic(), self.sim_time()
        rtfs, active = [], []
        n = self.client.count["/diagnostics"]
        while time.monotonic() - w0 < seconds:
            self.client.spin_for(0.1)
            if self.client.count["/diagnostics"] != n:
                n = self.client.count["/diagnostics"]
                d = values(self.client.last["/diagnostics"])
                rtfs.append(float(d["real_time_factor"]))
                active.append(int(d["commands_active"]))
        t1, w1 = self.sim_time(), time.monotonic()
        return {"rtf": round((t1 - t0) / (w1 - w0), 4), "node_rtf_min": min(rtfs) if rtfs else None,
                "max_active": max(active) if active else 0,
                "rss_kib": [rss0, rss_kib(self.proc.pid)]}

    def close(self):
        self.client.close()
        code, out, err = stop(self.proc)
        assert code == 0 and "Traceback" not in err, err
        return err


@pytest.mark.parametrize("record", [False, True], ids=["plain", "recording"])
def test_a_10k_per_second_command_flood_keeps_the_real_time_factor(tmp_path, record):
    bag = tmp_path / "bag"
    sim = Sim(tmp_path, FLOOD_ATOMS, 160 + 2 * record, ["--record", str(bag)] if record else [])
    flood = None
    try:
        sim.client.spin_for(3.0)
        base = sim.measure(8.0)
        d0 = values(sim.client.last["/diagnostics"])
        flood = subprocess.Popen([sys.executable, str(HERE / "flood.py"), "--domain", str(sim.domain), "--rate",
                                  "10000", "--seconds", "10"], env=ros_env(sim.domain), stdout=subprocess.PIPE,
                                 text=True)
        assert json.loads(flood.stdout.readline())["ready"]
        during = sim.measure(9.5)  # the flood's 10 s (minus the edges)
        result = json.loads(flood.stdout.readline())
        # the final release must be in effect at once: the latest command wins, nothing queued behind it
        t_rel = time.monotonic()
        v = sim.client.spin_until(lambda: (lambda d: int(d["commands_active"]) == 0 and d)(
            values(sim.client.fresh("/diagnostics"))), 10, "the release in effect")
        release_s = time.monotonic() - t_rel  # resolution: /diagnostics comes once a second
        received = int(v["commands_accepted"]) + int(v["commands_rejected"]) - (
            int(d0["commands_accepted"]) + int(d0["commands_rejected"]))
        after = sim.measure(3.0)
        figures = {"atoms": FLOOD_ATOMS, "recording": record, "flood": result, "rtf_before": base["rtf"],
                   "rtf_during": during["rtf"],
                   "node_rtf_min_during": during["node_rtf_min"], "rtf_after": after["rtf"],
                   "commands_handled": received, "handled_fraction": round(received / result["sent"], 3),
                   "release_seen_within_s": round(release_s, 2), "max_active_during": during["max_active"],
                   "rss_kib_before": base["rss_kib"][0],
                   "rss_kib_end_of_flood": during["rss_kib"][1], "rss_kib_after": after["rss_kib"][1]}
        print("FIGURES", json.dumps(figures))
        assert result["rate"] > 9000  # the flooder kept up
        assert during["max_active"] > 0 and release_s < 2.5, figures  # commands were held; the release won
        assert during["rtf"] >= 0.9 * 1.0 and during["rtf"] >= 0.9 * base["rtf"], figures
        assert 0 < received <= result["sent"] + 3
        assert after["rss_kib"][1] - base["rss_kib"][0] < 16 * 1024, figures  # bounded queues
    finally:
        if flood is not None and flood.poll() is None:
            flood.kill()
        sim.close()
    if record:  # every command the node took is in the bag, and replaying them gives the recorded states
        from atom_previz.record.replay import replay_bag

        rep = replay_bag(bag)
        print("FIGURES", json.dumps({"replay_commands": rep.commands, "states_compared": rep.states_compared,
                                     "states_equal": rep.states_equal, "max_abs_diff": rep.max_abs_diff}))
        assert rep.commands >= received and rep.exact, rep


def test_a_subscriber_that_stops_reading_does_not_grow_the_node(tmp_path):
    sim = Sim(tmp_path, 4000, 164)
    stalled = None
    try:
        sim.client.spin_for(3.0)
        base = sim.measure(5.0)
        stalled = subprocess.Popen([sys.executable, str(HERE / "stall.py"), str(sim.domain), "120"],
                                   env=ros_env(sim.domain), stdout=subprocess.PIPE, text=True)
        assert stalled.stdout.readline().strip() == "stalled"
        sim.client.spin_for(5.0)  # matched; its history fills
        first = sim.measure(10.0)
        second = sim.measure(20.0)
        figures = {"atoms": 4000, "cloud_bytes": 4000 * 32, "rtf_before": base["rtf"], "rtf_stalled": second["rtf"],
                   "rss_kib_before": base["rss_kib"][0], "rss_kib_stalled_10s": first["rss_kib"][1],
                   "rss_kib_stalled_30s": second["rss_kib"][1]}
        print("FIGURES", json.dumps(figures))
        assert second["rss_kib"][1] - first["rss_kib"][0] < 8 * 1024, figures  # flat while stalled
        assert second["rtf"] >= 0.9, figures
    finally:
        if stalled is not None:
            stalled.kill()
            stalled.wait()
        sim.close()
