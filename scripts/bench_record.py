#!/usr/bin/env python3
"""Recording overhead: headless steps/s with and without recording, bytes per simulated second.

    python scripts/bench_record.py [--steps4 4000] [--steps10k 300] [--rate 30] [--compression none]

Scenes: the paper's Section 4.6 scene (140 atoms) and a 10k-atom scene (two bonded blocks of
22 x 22 x 11 atoms colliding head-on, built in memory). Each run starts from the scene's
initial state after a warm-up (numba compiled, caches loaded); the bag goes to a temporary
directory. No figure is asserted anywhere: this prints them.
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SCENE_10K = """
description: "benchmark: two bonded blocks of 22 x 22 x 11 atoms colliding head-on (10648 atoms)"
tau: 0.01
steps: 300
components:
  - name: left
    block: {counts: [11, 22, 22], start: [-23.0, -21.0, -21.0], spacing: 2.0}
    velocity: [2, 0, 0]
    bonds: {within: 2.9}
  - name: right
    block: {counts: [11, 22, 22], start: [2.0, -21.0, -21.0], spacing: 2.0}
    velocity: [-2, 0, 0]
    bonds: {within: 2.9}
collide: all
"""


def run(model, steps, directory=None, rate=30.0, compression="none"):
    from atom_previz.engine import World
    from atom_previz.ros.recording import WorldRecorder

    world = World(model)
    if directory is None:
        t0 = time.perf_counter()
        world.step(steps)
        return time.perf_counter() - t0, None
    rec = WorldRecorder(world, directory, rate=rate, compression=compression)
    t0 = time.perf_counter()
    rec.record_state()
    while world.state.step < steps:
        world.step(min(steps - world.state.step, rec.steps_until_due()))
        if rec.due():
            rec.record_state()
    meta = rec.close()
    wall = time.perf_counter() - t0
    size = sum(f.stat().st_size for f in Path(directory).iterdir())
    return wall, (meta, size, world.state.time, rec.states)


def bench(name, model, steps, rate, compression, repeats):
    tmp = tempfile.mkdtemp(prefix="bench_record_")
    try:
        run(model, min(steps, 20))  # warm-up: compile, caches
        run(model, min(steps, 20), os.path.join(tmp, "warm"), rate, compression)
        plain = min(run(model, steps)[0] for _ in range(repeats))
        best = None
        for i in range(repeats):
            d = os.path.join(tmp, f"bag{i}")
            wall, extra = run(model, steps, d, rate, compression)
            if best is None or wall < best[0]:
                best = (wall, extra)
            shutil.rmtree(d)
        wall, (meta, size, sim_time, states) = best
        sps0, sps1 = steps / plain, steps / wall
        print(f"{name:28s} {model.n_atoms:6d} atoms  {steps:5d} steps  "
              f"no recording {sps0:9.0f} steps/s   recording {sps1:9.0f} steps/s "
              f"({100 * (plain / wall):5.1f}% of the speed; +{1e3 * (wall - plain) / max(1, states):.2f} ms per state)")
        print(f"{'':28s} {states} states at {rate:g} Hz, {meta['message_count']} messages, {size / 1e6:.2f} MB "
              f"for {sim_time:g} s simulated = {size / sim_time / 1e6:.3f} MB per simulated second "
              f"({size / max(1, states) / 1e3:.1f} kB per state, compression {compression})")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps4", type=int, default=4000, help="steps of the 4.6 scene (default: its 4000)")
    ap.add_argument("--steps10k", type=int, default=300, help="steps of the 10k-atom scene (default 300)")
    ap.add_argument("--rate", type=float, default=30.0, help="record rate, Hz of simulation time (default 30)")
    ap.add_argument("--compression", choices=("none", "zstd", "lz4"), default="none")
    ap.add_argument("--repeats", type=int, default=2, help="best of N (default 2)")
    a = ap.parse_args()

    from atom_previz.engine import load_scene, load_scene_text

    print(f"recording overhead, rate {a.rate:g} Hz of simulation time, compression {a.compression}, "
          f"best of {a.repeats} (cpu count {os.cpu_count()})")
    bench("paper_4_6_nonrigid_strings", load_scene("paper_4_6_nonrigid_strings"), a.steps4, a.rate,
          a.compression, a.repeats)
    bench("blocks_10k", load_scene_text(SCENE_10K, "blocks_10k.yaml"), a.steps10k, a.rate, a.compression,
          a.repeats)
    return 0


if __name__ == "__main__":
    from atom_previz.engine.jit import prepare_cache

    prepare_cache()  # before any kernel runs, as every entry point does
    raise SystemExit(main())
