#!/usr/bin/env python3
"""Stop `sim` with SIGTERM (or SIGINT) --runs times while busy processes load every core; print the pass count.

Each run is what test/test_node.py's SIGTERM test does, with the `sim` fixture's traffic, shortened: the
two-string scene with the `sim` fixture's flags, a DDS subscriber on markers, cloud, /clock and
/diagnostics, valid and rejected wrenches, then the signal after a random 0.2-2 s. A run passes when the
node exits 0 within --timeout s, with no traceback and the rejection warned about. --foxglove adds the
Foxglove server with one client reading and one that stopped reading (foxglove-sdk's stop waited for the
latter forever); --record adds a bag, which must read back complete.

    .venv/bin/python scripts/sigterm_under_load.py                     # 20 runs, load = one busy process per core
    .venv/bin/python scripts/sigterm_under_load.py --runs 20 --foxglove --record --signal SIGINT
"""
from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))


BUSY = "import time\nend = time.time() + 900\nwhile time.time() < end:\n    sum(range(100000))\n"  # one core


def one_run(i: int, args, dom: int, tmp: Path, client, mods) -> dict:
    from geometry_msgs.msg import WrenchStamped

    from ros_helpers import TWO_STRINGS_SCENE, output, start_sim, stop

    scene = tmp / "two_strings.yaml"
    scene.write_text(TWO_STRINGS_SCENE)
    flags = [str(scene), "--command-timeout", "0.5", "--ros-args", "-p", "publish_rate:=20"]
    fox = []
    if args.foxglove:
        from test_foxglove import FoxgloveClient, free_port

        port = free_port()
        flags = ["--foxglove-port", str(port), "--publish-rate", "60"] + flags
    bag = tmp / f"bag{i}"
    if args.record:
        flags = ["--record", str(bag)] + flags
    proc = start_sim(flags, dom)
    n0 = client.count.get("/atom_previz/cloud", 0)
    up = "Foxglove: open" if args.foxglove else "atoms in"  # this node's own line (another on the domain may publish)
    try:
        client.spin_until(lambda: proc.poll() is not None or (up in output(proc)[1] and client.count.get(
            "/atom_previz/cloud", 0) > n0 + 3), 240, "the node's clouds")
    except AssertionError:
        pass
    if proc.poll() is not None or up not in output(proc)[1]:
        stop(proc)
        return {"run": i, "ok": False, "why": "did not start", "err": output(proc)[1][-500:]}
    if args.foxglove:
        try:
            for stalled in (False, True):
                c = FoxgloveClient(mods, port)
                fox.append(c)
                c.wait(lambda e: e["ev"] == "advertise", 30, "channels")
                for t in ("/atom_previz/cloud", "/atom_previz/markers", "/diagnostics"):
                    c.send(op="subscribe", topic=t)
                c.cloud()
                if stalled:
                    c.send(op="pause")
        except AssertionError:
            for c in fox:
                c.close()
            stop(proc)
            raise
    m = WrenchStamped()
    m.header.frame_id = "b"
    m.wrench.force.z = 1.0
    client.wrench.publish(m)
    m.wrench.force.x = float("nan")
    client.wrench.publish(m)
    client.spin_for(random.Random(i).uniform(0.2, 2.0))
    t = time.monotonic()
    code, out, err = stop(proc, timeout=args.timeout, sig=getattr(signal, args.signal))
    took = time.monotonic() - t
    for c in fox:
        c.close()
    why = []
    if code != 0:
        why.append(f"exit {code}")
    if "Traceback" in err or "Traceback" in out:
        why.append("traceback")
    if "rejected: /atom_previz/wrench: wrench.force.x is nan" not in err:
        why.append("rejection not warned")
    if args.record and code == 0:
        from atom_previz.record.reader import Bag

        try:
            if Bag(bag).summary.statistics.message_count <= 0:
                why.append("empty bag")
        except Exception as e:  # noqa: BLE001 - any failure to read the bag is this run's failure
            why.append(f"bag: {e}")
    return {"run": i, "ok": not why, "stop_s": round(took, 2), "why": ", ".join(why),
            "err": err[-800:] if why else ""}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--load", type=int, default=os.cpu_count() or 2, help="busy processes (default: one per core)")
    ap.add_argument("--signal", choices=("SIGTERM", "SIGINT"), default="SIGTERM")
    ap.add_argument("--timeout", type=float, default=60.0, help="s to wait for the node to exit (test: 60)")
    ap.add_argument("--foxglove", action="store_true", help="Foxglove server, a reading and a stalled client")
    ap.add_argument("--record", action="store_true", help="record a bag and read it back")
    args = ap.parse_args()

    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import PointCloud2
    from visualization_msgs.msg import MarkerArray
    from rosgraph_msgs.msg import Clock
    from diagnostic_msgs.msg import DiagnosticArray

    from ros_helpers import Client, domain_id

    mods = None
    if args.foxglove:
        mods = Path(os.environ.get("ATOM_PREVIZ_NPM_CACHE_WS", Path.home() / ".cache" / "atom_previz" /
                                   "foxglove-ws-npm")) / "node_modules"
        if not (mods / "@foxglove" / "ws-protocol").is_dir():
            print("run test/test_foxglove.py once first (it installs the Node client)", file=sys.stderr)
            return 2
    dom = domain_id(5)
    client = Client(dom, "sigterm_under_load")
    client.subscribe(MarkerArray, "/atom_previz/markers")
    client.subscribe(PointCloud2, "/atom_previz/cloud")
    client.subscribe(Clock, "/clock")
    client.subscribe(DiagnosticArray, "/diagnostics")
    client.wrench = client.node.create_publisher(WrenchStamped, "/atom_previz/wrench", 10)
    results = []
    t0 = time.monotonic()
    try:
        with tempfile.TemporaryDirectory() as d:
            for i in range(args.runs):
                load = [subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(args.load)]
                try:
                    r = one_run(i, args, dom, Path(d), client, mods)
                except AssertionError as e:  # a client could not connect: not a stop, the run is not counted
                    r = {"run": i, "ok": None, "why": f"setup: {str(e)[:300]}"}
                finally:
                    for p in load:
                        p.kill()
                        p.wait()
                results.append(r)
                print(json.dumps(r), flush=True)
    finally:
        client.close()
    skipped = sum(r["ok"] is None for r in results)
    results = [r for r in results if r["ok"] is not None]
    passed = sum(r["ok"] for r in results)
    stops = sorted(r.get("stop_s", 0.0) for r in results) or [0.0]
    if skipped:
        print(f"{skipped} run(s) not counted: the setup failed before the signal")
    print(f"{passed}/{len(results)} passed ({args.signal}, load {args.load} busy processes on {os.cpu_count()} cores"
          f"{', foxglove' if args.foxglove else ''}{', record' if args.record else ''}); stop took "
          f"{stops[0]:.2f}-{stops[-1]:.2f} s, median {stops[len(stops) // 2]:.2f} s; "
          f"{time.monotonic() - t0:.0f} s in all")
    return 0 if passed == len(results) else 1


if __name__ == "__main__":
    from atom_previz.engine.jit import prepare_cache

    prepare_cache()  # before any kernel runs, as every entry point does
    sys.exit(main())
