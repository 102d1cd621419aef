#!/usr/bin/env python3
"""Engine figures of issue 2: Section 4.6 steps/s and a 32,768-atom bonded chain's atom-steps/s.

    make bench-engine      (or: .venv/bin/python scripts/bench_engine.py [--repeat 5])

Prints the best of several repetitions after JIT warm-up. The paper's figure for
Section 4.6 (4000 steps on a 500 MHz PowerPC G3, 2003) is printed beside ours.
"""
import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from atom_previz.engine import World, build_model, load_scene  # noqa: E402


def serpentine_chain(side=32, spacing=2.0, seed=0, sigma=0.1):
    """side^3 atoms on a cubic lattice visited in boustrophedon order: one bonded chain, rest length 2,
    every non-bonded pair may collide (touching neighbours start exactly at distance 2)."""
    idx = []
    for k in range(side):
        js = range(side) if k % 2 == 0 else range(side - 1, -1, -1)
        for n, j in enumerate(js):
            is_ = range(side) if (j + k) % 2 == 0 else range(side - 1, -1, -1)
            idx.extend((i, j, k) for i in is_)
    x = np.array(idx, dtype=float) * spacing
    rng = np.random.default_rng(seed)
    v = rng.normal(0, sigma, x.shape)
    v -= v.mean(axis=0)
    return {"components": [{"name": "chain", "positions": x.tolist(), "bonds": {"nearest": 1},
                            "self_collision": "except_bonded"}], "steps": 100}, v


def best_time(world, steps, repeat):
    best = float("inf")
    for _ in range(repeat):
        world.reset()
        t = time.perf_counter()
        world.step(steps)
        best = min(best, time.perf_counter() - t)
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--chain-steps", type=int, default=100)
    a = ap.parse_args()
    m = load_scene("paper_4_6_nonrigid_strings")
    w = World(m)
    w.step(10)  # JIT warm-up (cache)
    t = best_time(w, 4000, a.repeat)
    print(f"section 4.6: 4000 steps in {t * 1e3:.1f} ms  ({4000 / t:,.0f} steps/s, "
          f"{4000 * m.n_atoms / t / 1e6:.2f} M atom-steps/s); paper (500 MHz G3): 3.2 s")
    scene, v = serpentine_chain()
    cm = build_model(scene)
    cm = cm.replace(v0=v)
    w = World(cm)
    w.step(2)
    t = best_time(w, a.chain_steps, max(1, a.repeat // 2))
    print(f"32,768-atom bonded chain ({cm.n_bonds} bonds, contacts except bonded): {a.chain_steps} steps in "
          f"{t:.2f} s  ({a.chain_steps * cm.n_atoms / t / 1e6:.2f} M atom-steps/s)")


if __name__ == "__main__":
    main()
