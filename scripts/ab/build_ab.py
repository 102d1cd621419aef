"""A/B of one serial Verlet-list build of the 32,768-atom chain (docs/performance.md).

Run from a tree's root, alternating trees: cd TREE && PYTHONPATH=. python scripts/ab/build_ab.py LABEL
"""
import sys
import time

import numba

from atom_previz.bench.scenes import chain_model
from atom_previz.engine import World, forces, neighbors

numba.set_num_threads(1)
w = World(chain_model(32768, steps=10))
w.parallel = False
w.step(50)
x = w.state.x.copy()
s = w._system
meta = w._meta
best = 1e9
for _ in range(15):
    t = time.perf_counter()
    for _ in range(5):
        meta[neighbors.META_VALID] = 0
        forces.ensure_list(x, s)
    best = min(best, (time.perf_counter() - t) / 5)
print(sys.argv[1], f"build {best / 32768 * 1e9:.1f} ns/atom")
