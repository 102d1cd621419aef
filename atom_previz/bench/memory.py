"""Peak memory of one scene, in a fresh process: python -m atom_previz.bench.memory N [STEPS]

Prints one JSON object: peak RSS before the scene (imports, JIT-compiled kernels
loaded and run once on a tiny block), peak RSS after building the Model and the
World and running STEPS steps, and both per atom.
"""
from __future__ import annotations

import json
import resource
import sys
import time


def peak_rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: KiB


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    n = int(argv[0]) if argv else 1_000_000
    steps = int(argv[1]) if len(argv) > 1 else 20
    from atom_previz.bench.scenes import block_model
    from atom_previz.engine import World

    from atom_previz.engine.world import uses_parallel

    w = World(block_model(1000, steps=1))  # load / compile the kernels the big run uses (serial or parallel)
    w.parallel = uses_parallel(n)
    w.step(2)
    del w
    before = peak_rss_bytes()
    t0 = time.perf_counter()
    model = block_model(n, steps=steps)
    t_model = time.perf_counter() - t0
    world = World(model)
    t1 = time.perf_counter()
    world.step(steps)
    t_run = time.perf_counter() - t1
    after = peak_rss_bytes()
    print(json.dumps({"atoms": model.n_atoms, "steps": steps, "peak_rss_before": before, "peak_rss": after,
                      "bytes_per_atom_total": after / model.n_atoms,
                      "bytes_per_atom_scene": (after - before) / model.n_atoms,
                      "build_s": t_model, "run_s": t_run, "neighbor_builds": world.neighbor_builds,
                      "contacts": world.contacts()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
