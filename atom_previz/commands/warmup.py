"""`warmup [SCENE ...]`: compile and cache (on disk) the numba kernels a run or `sim` needs: a quick first start.

With no scene: every kernel family a run can take (fused and step-wise integrators, serial and
parallel paths, a World stepping in cell order) on a small packaged scene. With scenes: only
what each of them uses (its integrator, its serial or parallel path), by stepping it once.
"""
from __future__ import annotations

import time


def add_arguments(p) -> None:
    p.add_argument("scenes", nargs="*", metavar="SCENE",
                   help="warm only what these scenes use (default: all integrators, serial and parallel)")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing")


def _exercise(world) -> None:
    """One step and what run and the node read afterwards (energy, momentum, contacts, impulses)."""
    world.step(2)
    world.energy()
    world.momentum()
    world.contacts()
    world.impulses()
    world.neighbor_pairs()


def main(args) -> int:
    from atom_previz.console import fail
    from atom_previz.engine import SceneError, World, load_scene

    t0 = time.perf_counter()
    if args.scenes:
        for spec in args.scenes:
            try:
                model = load_scene(spec)
            except SceneError as e:
                return fail(str(e))
            _exercise(World(model))
        what = ", ".join(args.scenes)
    else:
        model = load_scene("paper_4_6_nonrigid_strings")
        for integrator in ("symplectic_euler", "velocity_verlet"):  # run_inplace (euler too), run_steps (rk4 too)
            for parallel in (False, True):
                world = World(model, integrator=integrator)
                world.parallel = parallel
                _exercise(world)
        _exercise(World(model, reorder=True))  # the cell-order copy in and out of big scattered scenes
        what = "all integrators, serial and parallel"
    if not args.quiet:
        print(f"warmup: kernels for {what} compiled and cached in {time.perf_counter() - t0:.1f} s")
    return 0
