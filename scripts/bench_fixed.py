"""A floor of ~10^5 fixed atoms under 10^3 moving atoms (target: >= 20x faster per step) against the same
scene with the floor's atoms moving, and a plane's cost per step, from the same run.

    PYTHONPATH=. .venv/bin/python scripts/bench_fixed.py [--floor 317] [--box 10] [--steps 200]

Both floors lie on a plane (the moving one rests on it under gravity); the box falls onto the floor and
collides with it. Times are the best of --reps runs of --steps steps each, after a warm-up run.
"""
import argparse
import time

import numba

from atom_previz.engine import World, build_model


def scene(floor: int, box: int, fixed: bool, planes: bool = True):
    return build_model({
        "tau": 0.01, "dt": 0.01, "gravity": [0, 0, -1],
        "components": [
            {"name": "box", "block": {"counts": [box, box, box], "start": [-box, -box, 1.9], "spacing": 2.02},
             "bonds": {"within": 2.1}, "damping": 0.05},
            {"name": "floor", "block": {"counts": [floor, floor, 1], "start": [-floor, -floor, 0], "spacing": 2.0},
             **({"fixed": True} if fixed else {})},
        ],
        "planes": [{"name": "ground", "point": [0, 0, -1.0], "normal": [0, 0, 1]}] if planes else [],
    }, source=f"<floor {floor}^2, fixed={fixed}>")


def per_step(model, steps: int, reps: int) -> tuple[float, World]:
    w = World(model)
    w.step(steps)  # compile, first list builds
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        w.step(steps)
        best = min(best, time.perf_counter() - t0)
    return best / steps, w


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--floor", type=int, default=317, help="floor side in atoms (317^2 = 100489)")
    ap.add_argument("--box", type=int, default=10, help="moving box side in atoms (10^3)")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--reps", type=int, default=3)
    args = ap.parse_args()
    fixed = scene(args.floor, args.box, True)
    t_fixed, wf = per_step(fixed, args.steps, args.reps)
    t_moving, wm = per_step(scene(args.floor, args.box, False), args.steps, args.reps)
    t_bare, _ = per_step(scene(args.floor, args.box, True, planes=False), args.steps, args.reps)
    n = fixed.n_atoms
    print(f"threads {numba.get_num_threads()}; {n} atoms: {int(fixed.fixed.sum())} in the floor, "
          f"{n - int(fixed.fixed.sum())} moving; {args.steps} steps, best of {args.reps}")
    print(f"floor fixed  : {t_fixed * 1e6:9.1f} us/step  ({wf.neighbor_builds} list builds, {wf.contacts()} contacts)")
    print(f"floor moving : {t_moving * 1e6:9.1f} us/step  ({wm.neighbor_builds} list builds, {wm.contacts()} contacts)")
    print(f"speed-up     : {t_moving / t_fixed:9.1f} x  (target >= 20)")
    print(f"the plane    : {(t_fixed - t_bare) * 1e6:9.1f} us/step  (fixed floor with it against without it; "
          f"{(t_fixed - t_bare) / (n - int(fixed.fixed.sum())) * 1e9:.1f} ns per moving atom)")


if __name__ == "__main__":
    from atom_previz.engine.jit import prepare_cache

    prepare_cache()  # before any kernel runs, as every entry point does
    main()
