"""`warmup [SCENE ...]`: compile and cache (on disk) the numba kernels a run or `sim` needs: a quick first start.

A scene compiles only the kernels it uses (small or big, serial or parallel, with or without fixed
atoms and planes; see docs/architecture.md). With no scene: what `make sim` and the common runs
use, in two processes (numba compiles on one core): the default scene with the in-place and the
step-wise loops and the packaged robotics scenes' path (fixed atoms and planes), and a big scene's
grid build, serial, parallel and in cell order. With scenes: what each of them uses, by stepping
it once.
"""
from __future__ import annotations

import subprocess
import sys
import time

PARTS = {None: "the default scene and big scenes, serial and parallel", "default": "the default scene",
         "big": "big scenes, serial and parallel"}


def add_arguments(p) -> None:
    p.add_argument("scenes", nargs="*", metavar="SCENE",
                   help="warm only what these scenes use (default: make sim's scene and big scenes)")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing")
    p.add_argument("--part", choices=("default", "big"), default=None,
                   help="without scenes: only the default scene's kernels, or only the big scenes' (default: both, "
                        "one per process)")


def _exercise(world) -> None:
    """Steps as run and the node take them (checked for pass-throughs) and what they read afterwards (energy,
    momentum, contacts, impulses)."""
    from atom_previz.engine.slips import SlipWatch

    SlipWatch(world).advance(world.step, 2)
    world.energy()
    world.momentum()
    world.contacts()
    world.impulses()
    world.neighbor_pairs()


def _default_scene(World, load_scene) -> None:
    model = load_scene("paper_4_6_nonrigid_strings")  # make sim's scene: the all-pairs build, serial
    for integrator in ("symplectic_euler", "velocity_verlet"):  # run_inplace (euler too), run_steps
        _exercise(World(model, integrator=integrator))
    _exercise(World(load_scene("gripper_lift")))  # the robotics scenes: fixed atoms and planes, serial


def _big_scenes(World) -> None:
    from atom_previz.bench.scenes import chain_model

    big = chain_model(2000, steps=2)  # the grid build of big scenes
    for parallel in (False, True):
        world = World(big)
        world.parallel = parallel
        _exercise(world)
    _exercise(World(big, reorder=True))  # the cell-order copy in and out of big scattered scenes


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
        other = None
        if args.part is None:  # the big scenes' part in a second process, on the other core
            other = subprocess.Popen([sys.executable, "-m", "atom_previz", "warmup", "--part", "big", "--quiet"])
        if args.part in (None, "default"):
            _default_scene(World, load_scene)
        if args.part == "big":
            _big_scenes(World)
        if other is not None and other.wait() != 0:
            return fail(f"warmup: the big scenes' part failed (exit {other.returncode})")
        what = PARTS[args.part]
    if not args.quiet:
        print(f"warmup: kernels for {what} compiled and cached in {time.perf_counter() - t0:.1f} s")
    return 0
