#!/usr/bin/env python3
"""Controller figures: in-process API throughput and success rate over perturbed seeds.

    make bench-control     (or: .venv/bin/python scripts/bench_control.py [--seeds 20])
"""
import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from atom_previz.control import MLP, PushTask  # noqa: E402
from atom_previz.engine.resources import packaged_file  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--weights", default=str(packaged_file("controllers/pusher_mlp.json")))
    a = ap.parse_args()
    net, meta = MLP.load(a.weights)
    task = PushTask()
    task.episode(net)  # warm-up
    t = time.perf_counter()
    results = [task.episode(net, seed=s) for s in range(a.seeds)]
    wall = time.perf_counter() - t
    steps = a.seeds * task.steps * task.env.substeps
    controls = a.seeds * task.steps
    ok = [r["success"] for r in results]
    zero = [task.episode(lambda f: np.zeros(2), seed=s)["success"] for s in range(a.seeds)]
    print(f"weights: {a.weights} ({meta.get('command')}, seed {meta.get('seed')}, "
          f"{meta.get('simulated_seconds')} simulated s, {meta.get('wall_seconds')} s wall to train)")
    print(f"success over {a.seeds} perturbed seeds: {np.mean(ok):.0%} "
          f"(mean final distance {np.mean([r['score'] for r in results]):.2f}); zero controller: {np.mean(zero):.0%}")
    print(f"in-process API: {steps / wall:,.0f} engine steps/s with the MLP in the loop "
          f"({controls / wall:,.0f} control steps/s, {steps * task.env.model.dt / wall:,.0f}x real time)")


if __name__ == "__main__":
    from atom_previz.engine.jit import prepare_cache

    prepare_cache()  # before any kernel runs, as every entry point does
    main()
