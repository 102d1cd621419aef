#!/usr/bin/env python3
"""Where the `sim` node's time goes: the node in this process, its tick's parts timed, a Foxglove client
(test/foxglove_ws/client.cjs, as in bench_node.py --foxglove) subscribed to cloud and markers.

    .venv/bin/python scripts/profile_node.py [--atoms 100000] [--seconds 12] [--rtf 1] [--no-foxglove]

Prints the achieved real-time factor (steps over wall time), the batch sizes and the stepping thread's
busy share, then each part of the tick in ms per wall second, calls per second and ms per call. The scene
is bench_node.py's (two bonded blocks colliding, dt 0.01, publish_rate 30 Hz). Run it on a quiet machine.
"""
from __future__ import annotations

import argparse
import collections
import os
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))
sys.path.insert(0, str(ROOT / "scripts"))

PARTS = (("stepper", "join"), ("outbox", "state_frame"), ("outbox", "send"), ("outbox", "clock"),
         ("node", "publish_diagnostics"), ("stepper", "plan"), ("stepper", "settle"))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--atoms", type=int, default=100000)
    p.add_argument("--seconds", type=float, default=12.0)
    p.add_argument("--rtf", type=float, default=1.0, help="real_time_factor (0 = as fast as possible)")
    p.add_argument("--no-foxglove", action="store_true", help="no Foxglove server or client")
    a = p.parse_args()

    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from atom_previz.ros import node as N
    from bench_node import FoxgloveCounter, scene
    from test_foxglove import free_port

    print(f"machine: {os.cpu_count()} cpu(s), load average {os.getloadavg()[0]:.2f}")
    path = Path(tempfile.mkdtemp()) / "scene.yaml"
    path.write_text(yaml.safe_dump(scene(a.atoms)))
    os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))
    rclpy.init(args=["profile_node"])
    port = 0 if a.no_foxglove else free_port()
    node = N.make_node({"scene": str(path), "publish_rate": 30.0, "real_time_factor": a.rtf, "foxglove_port": port})
    spent, calls = collections.defaultdict(float), collections.Counter()
    with node.stepper.world() as world:  # read between batches below
        pass

    def timed(obj, name, key):
        f = getattr(obj, name)

        def g(*args, **kw):
            t = time.perf_counter()
            try:
                return f(*args, **kw)
            finally:
                spent[key] += time.perf_counter() - t
                calls[key] += 1
        setattr(obj, name, g)

    parts = {"node": node, "stepper": node.stepper, "outbox": node.outbox}
    for owner, name in PARTS:
        timed(parts[owner], name, f"{owner}.{name}")
    if node.foxglove is not None:
        timed(node.foxglove, "serve", "foxglove.serve")
    batches, gaps, last = [], [], []
    on_batch = node.stepper.on_batch

    def batch(w):  # once per tick that joined a batch
        now = time.monotonic()
        if last:
            gaps.append(now - last[0])
        last[:] = [now]
        batches.append(node.stepper.last_batch)
        return on_batch(w)
    node.stepper.on_batch = batch
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    fox = None
    try:
        if node.foxglove is not None:
            fox = FoxgloveCounter(port)
            end = time.monotonic() + 30
            while "/atom_previz/cloud" not in fox.topics and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.05)
            for topic in ("/atom_previz/cloud", "/atom_previz/markers"):
                fox.send(op="subscribe", topic=topic, quiet=True)
        end = time.monotonic() + 3  # warm: the list sized, the client subscribed
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.1)
        node.stepper.join()
        spent.clear()
        calls.clear()
        batches.clear()
        gaps.clear()
        s0, c0 = world.state.step, (fox.cloud_count() if fox else 0)
        drops0 = node.stepper.drops
        w0, cpu0 = time.monotonic(), time.process_time()
        while time.monotonic() < w0 + a.seconds:
            ex.spin_once(timeout_sec=0.1)
        wall, cpu = time.monotonic() - w0, time.process_time() - cpu0
        frames = ((fox.cloud_count() if fox else 0) - c0) / wall
        with node.stepper.world():
            steps = world.state.step - s0
        threads = node.threads
        print(f"{node.model.n_atoms} atoms, {threads} stepping thread(s), {wall:.1f} s: real-time factor "
              f"{steps * world.dt / wall:.3f} (target {a.rtf:g}), {steps / wall:.1f} steps/s, process CPU "
              f"{cpu / wall:.2f} cores" + (f", Foxglove client received {frames:.1f} clouds/s" if fox else "")
              + f"; backlog dropped {node.stepper.drops - drops0} time(s)")
        sizes = collections.Counter(k for k, _ in batches)
        busy = sum(e for _, e in batches)
        print(f"batches: {dict(sorted(sizes.items()))} (steps: count); {busy / max(1, sum(sizes.elements())) * 1e3:.2f}"
              f" ms a step; stepping thread busy {busy / wall:.0%} of the wall time; longest batch "
              f"{max((e for _, e in batches), default=0) * 1e3:.1f} ms, longest gap between two joined ticks "
              f"{max(gaps, default=0) * 1e3:.1f} ms")
        print(f"{'part of the tick':>22} {'ms/s':>7} {'calls/s':>8} {'ms/call':>8}")
        for key in sorted(spent, key=lambda k: -spent[k]):
            print(f"{key:>22} {spent[key] / wall * 1e3:7.1f} {calls[key] / wall:8.1f} "
                  f"{spent[key] / max(calls[key], 1) * 1e3:8.3f}")
    finally:
        if fox is not None:
            fox.close()
        ex.shutdown(timeout_sec=0)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    from atom_previz.engine.jit import prepare_cache

    prepare_cache()  # before any kernel runs, as every entry point does
    sys.exit(main())
