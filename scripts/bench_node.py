#!/usr/bin/env python3
"""Node figures: achieved real-time factor and message build times.

    python scripts/bench_node.py [--sizes 1000 10000 100000] [--seconds 6] [--no-node] [--ur5] [--foxglove]

Scenes: two bonded blocks (bonds within 2.5 on a 2.2 lattice) closing in on
each other, collisions between them; dt 0.01. For each size the `sim` node runs
as a separate process (real DDS, this process subscribes to ~/cloud,
~/markers, /clock and /diagnostics like RViz would) at publish_rate 30 Hz,
once at real_time_factor 1 and once at 0 (as fast as possible). The achieved
real-time factor is simulated time over wall time as heard on /clock here; "node says" and
"node cloud Hz" are the node's own /diagnostics (real_time_factor, cloud_rate_hz).
With --foxglove the node also serves Foxglove and the cloud and markers are subscribed by a Foxglove
client instead (Foxglove's own @foxglove/ws-protocol under Node, test/foxglove_ws/client.cjs, counting
what it receives); "cloud Hz" is then the frames per second that client received.
With --ur5 each scene is instead ur5_poke's held UR5 (its settings: tau = dt = 0.005, gravity 0.5, a floor)
beside a soft block of about that many atoms.
Timing figures depend on the machine's load: run it on a quiet machine.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))

from atom_previz.engine import World, build_model  # noqa: E402


def scene(n_atoms: int) -> dict:
    """Two blocks of n_atoms / 2 each, bonded to lattice neighbours, moving towards each other."""
    side = max(1, round((n_atoms / 2) ** (1 / 3)))
    nx = ny = nz = side
    dims = [nx, ny, nz]
    block = {"counts": dims, "spacing": 2.2}
    return {"name": f"bench_{2 * nx * ny * nz}", "description": "node benchmark: two bonded blocks colliding",
            "tau": 0.01, "dt": 0.01, "steps": 10**9, "components": [
                {"name": "left", "block": dict(block, start=[-2.2 * nx - 3.0, 0, 0]), "velocity": [1.0, 0, 0],
                 "bonds": {"within": 2.5}},
                {"name": "right", "block": dict(block, start=[3.0, 0, 0]), "velocity": [-1.0, 0, 0],
                 "bonds": {"within": 2.5}}],
            "collide": "all"}


UR5 = "package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"


def ur5_scene(n_atoms: int) -> dict:
    """ur5_poke's held UR5 on a floor, beside a soft block of about n_atoms atoms (bonds within 2.1)."""
    side = max(2, round(n_atoms ** (1 / 3)))
    return {"name": f"bench_ur5_{side ** 3}", "description": "node benchmark: a held UR5 beside a soft block",
            "tau": 0.005, "dt": 0.005, "steps": 10**9, "gravity": [0, 0, -0.5], "components": [
                {"name": "arm", "urdf": {"file": UR5, "scale": 40,
                                         "initial": {"shoulder_lift_joint": -1.2, "elbow_joint": 1.0}},
                 "damping": 0.05},
                {"name": "block", "block": {"counts": [side, side, side], "spacing": 2.0,
                                            "start": [30.0, -side, 1.0]}, "bonds": {"within": 2.1}, "damping": 0.05}],
            "collide": [["arm", "block"]], "planes": [{"name": "floor", "point": [0, 0, 0], "normal": [0, 0, 1]}]}


def time_it(fn, repeat: int) -> float:
    fn()
    best = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best.append(time.perf_counter() - t)
    return float(np.median(best))


def bench_messages(sizes) -> None:
    from atom_previz.ros import messages as M

    print("message build time (median; CDR = the serialized bytes the node publishes)")
    print(f"{'atoms':>8} {'cloud CDR':>10} {'markers CDR':>12} {'cloud obj':>10} {'markers obj':>12}")
    for n in sizes:
        m = build_model(scene(n))
        w = World(m)
        st = w.state
        rep = 30 if m.n_atoms <= 20000 else 15
        c = time_it(lambda m=m, st=st: M.point_cloud_cdr(m, st, 1.0), rep)
        k = time_it(lambda m=m, st=st: M.marker_array_cdr(m, st, 1.0), rep)
        co = time_it(lambda m=m, st=st: M.point_cloud(m, st, 1.0), 5)
        ko = time_it(lambda m=m, st=st: M.marker_array(m, st, 1.0), 3)
        print(f"{m.n_atoms:>8} {c * 1e3:>8.2f}ms {k * 1e3:>10.2f}ms {co * 1e3:>8.1f}ms {ko * 1e3:>10.1f}ms")
    bench_poses(sizes)


def bench_poses(sizes, components: int = 10) -> None:
    """~/poses: centroid + Kabsch rotation of each of `components` blocks (engine/poses.py), every atom moved."""
    from types import SimpleNamespace

    from atom_previz.engine.poses import component_poses
    from atom_previz.ros import messages as M

    print(f"~/poses build time (median), {components} components")
    print(f"{'atoms':>8} {'poses':>10} {'PoseArray CDR':>14}")
    for n in sizes:
        side = max(1, round((n / components) ** (1 / 3)))
        m = build_model({"components": [{"name": f"c{i}", "block": {"counts": [side] * 3, "spacing": 2.0,
                                                                   "start": [3.0 * side * i, 0, 0]}}
                                        for i in range(components)], "collide": "none"})
        st = SimpleNamespace(x=m.x0 @ np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]).T + 1.0)
        rep = 30 if m.n_atoms <= 20000 else 15
        k = time_it(lambda m=m, st=st: component_poses(m, st.x), rep)
        c = time_it(lambda m=m, st=st: M.pose_array_cdr(m, st, 1.0), rep)
        print(f"{m.n_atoms:>8} {k * 1e3:>8.2f}ms {c * 1e3:>12.2f}ms")


class FoxgloveCounter:
    """test/foxglove_ws/client.cjs subscribed to cloud and markers, counting frames (npm ci as the tests do)."""

    def __init__(self, port: int):
        import json
        import subprocess
        import threading

        from test_foxglove import WS, _modules

        self.proc = subprocess.Popen(["node", str(WS / "client.cjs"), f"ws://127.0.0.1:{port}"], cwd=WS,
                                     env={**os.environ, "NODE_PATH": str(_modules())}, text=True,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        self.counts = {}
        self.topics = set()
        self._json = json

        def read():
            for line in self.proc.stdout:
                ev = json.loads(line)
                if ev["ev"] == "advertise":
                    self.topics |= {c["topic"] for c in ev["channels"]}
                elif ev["ev"] == "counts":
                    self.counts = ev["counts"]

        threading.Thread(target=read, daemon=True).start()

    def send(self, **cmd):
        self.proc.stdin.write(self._json.dumps(cmd) + "\n")
        self.proc.stdin.flush()

    def cloud_count(self) -> int:
        old = self.counts
        self.send(op="counts")
        end = time.monotonic() + 5
        while self.counts is old and time.monotonic() < end:
            time.sleep(0.01)
        return int(self.counts.get("/atom_previz/cloud", 0))

    def close(self):
        self.proc.kill()
        self.proc.wait()


def bench_node(sizes, seconds: float, foxglove: bool = False, targets=(1.0, 0.0), make=scene) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import PointCloud2
    from visualization_msgs.msg import MarkerArray

    from atom_previz.ros.messages import to_seconds
    from ros_helpers import Client, output, start_sim, stop
    from test_foxglove import free_port

    print(f"\nnode: dt {make(8)['dt']:g}, publish_rate 30 Hz, {seconds:g} s measured after warm-up; "
          "RTF = sim time / wall time"
          + ("; cloud and markers to a Foxglove client (cloud Hz: frames it received)" if foxglove else ""))
    print(f"{'atoms':>8} {'bonds':>7} {'target':>6} {'achieved RTF':>12} {'node says':>9} {'cloud Hz':>8} "
          f"{'node cloud Hz':>13} {'step ms':>8} {'publish ms':>10}")
    domain = 150 + os.getpid() % 50
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            data = make(n)
            path = Path(tmp) / f"{data['name']}.yaml"
            path.write_text(yaml.safe_dump(data))
            m = build_model(data)
            for target in targets:
                port = free_port() if foxglove else 0
                proc = start_sim([str(path), "--real-time-factor", str(target), "--publish-rate", "30",
                                  "--foxglove-port", str(port)], domain)
                client = Client(domain, "bench")
                fox = None
                try:
                    if foxglove:
                        end = time.monotonic() + 180
                        while (proc.poll() is None and "Foxglove: open" not in output(proc)[1]
                               and time.monotonic() < end):
                            time.sleep(0.1)
                        fox = FoxgloveCounter(port)
                        end = time.monotonic() + 30
                        while "/atom_previz/cloud" not in fox.topics and time.monotonic() < end:
                            time.sleep(0.05)
                        for topic in ("/atom_previz/cloud", "/atom_previz/markers"):
                            fox.send(op="subscribe", topic=topic, quiet=True)
                    else:
                        client.subscribe(PointCloud2, "/atom_previz/cloud", raw=True)
                        client.subscribe(MarkerArray, "/atom_previz/markers", raw=True)
                    client.count.setdefault("/atom_previz/cloud", 0)
                    client.subscribe(Clock, "/clock")
                    client.subscribe(DiagnosticArray, "/diagnostics")
                    def warm(proc=proc, client=client):
                        return proc.poll() is not None or client.count["/diagnostics"] >= 2

                    client.spin_until(warm, 180, "the node to warm up")
                    if proc.poll() is not None:
                        print(f"{m.n_atoms:>8} node failed: {stop(proc)[2].strip()[-300:]}")
                        continue
                    t0, w0 = to_seconds(client.last["/clock"].clock), time.monotonic()
                    c0 = fox.cloud_count() if fox is not None else client.count["/atom_previz/cloud"]
                    client.spin_for(seconds)
                    t1, w1 = to_seconds(client.last["/clock"].clock), time.monotonic()
                    c1 = fox.cloud_count() if fox is not None else client.count["/atom_previz/cloud"]
                    d = {kv.key: kv.value for kv in client.fresh("/diagnostics").status[0].values}
                    rtf = (t1 - t0) / (w1 - w0)
                    said = float(d["real_time_factor"])
                    print(f"{m.n_atoms:>8} {m.n_bonds:>7} {target:>6g} {rtf:>12.3f} {said:>9.3f} "
                          f"{(c1 - c0) / (w1 - w0):>8.1f} {float(d['cloud_rate_hz']):>13.1f} "
                          f"{float(d['step_time_ms']):>8.2f} "
                          f"{float(d['publish_time_ms']):>10.2f}", flush=True)
                finally:
                    if fox is not None:
                        fox.close()
                    client.close()
                    stop(proc)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 100000])
    p.add_argument("--seconds", type=float, default=6.0)
    p.add_argument("--no-node", action="store_true", help="only the message build times")
    p.add_argument("--foxglove", action="store_true", help="cloud and markers to a Foxglove client (needs Node)")
    p.add_argument("--targets", type=float, nargs="+", default=[1.0, 0.0], help="real_time_factor values")
    p.add_argument("--ur5", action="store_true", help="a held UR5 beside a soft block of each size instead")
    a = p.parse_args()
    print(f"machine: {os.cpu_count()} cpu(s), load average {os.getloadavg()[0]:.2f} (shared machines are noisy)")
    if not a.ur5:
        bench_messages([n for n in a.sizes if n >= 10000] or a.sizes)
    if not a.no_node:
        bench_node(a.sizes, a.seconds, a.foxglove, a.targets, ur5_scene if a.ur5 else scene)
    return 0


if __name__ == "__main__":
    from atom_previz.engine.jit import prepare_cache

    prepare_cache()  # before any kernel runs, as every entry point does
    sys.exit(main())
