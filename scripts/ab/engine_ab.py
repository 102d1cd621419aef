"""A/B of the engine's speed between two trees (docs/performance.md): one JSON line of best-of figures.

Run from each tree's root in turn:
    cd TREE && PYTHONPATH=. python scripts/ab/engine_ab.py LABEL [46 chain1 chain2 block1]
"""
import json
import sys
import time
import numba
from atom_previz.engine import World, load_scene
from atom_previz.bench.scenes import chain_model, block_model

try:  # a tree whose engine does its cache housekeeping on import has no prepare_cache
    from atom_previz.engine.jit import prepare_cache
except ImportError:
    pass
else:
    prepare_cache()

label = sys.argv[1]
what = sys.argv[2:] or ["46", "chain1", "chain2", "block1"]
out = {"tree": label}

def best(w, steps, reps=3):
    b = 1e9
    for _ in range(reps):
        w.reset()
        w.neighbor_pairs()
        t = time.perf_counter()
        w.step(steps)
        b = min(b, time.perf_counter() - t)
    return b

if "46" in what:
    numba.set_num_threads(1)
    w = World(load_scene("paper_4_6_nonrigid_strings"))
    w.step(10)
    out["4.6_ms"] = round(best(w, 4000, 5) * 1e3, 2)
for th, key in ((1, "chain1"), (2, "chain2")):
    if key in what:
        numba.set_num_threads(th)
        m = chain_model(32768, steps=1000)
        w = World(m)
        w.parallel = th > 1
        w.step(5)
        out[key + "_ns"] = round(best(w, 1000) / 32768 / 1000 * 1e9, 2)
if "block1" in what:
    numba.set_num_threads(1)
    w = World(block_model(1_000_000, steps=20))
    w.parallel = False
    w.step(2)
    out["block1_ns"] = round(best(w, 20, 2) / 1e6 / 20 * 1e9, 2)
print(json.dumps(out), flush=True)
