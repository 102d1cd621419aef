"""`run SCENE`: run a scene headless; print a summary, or the final state with --json."""
from __future__ import annotations

import json
import sys
import time


def add_arguments(p) -> None:
    from atom_previz.engine.model import INTEGRATORS

    p.add_argument("scene", metavar="SCENE", help="a scene file or a packaged scene's name (see `scenes`)")
    p.add_argument("--steps", type=int, help="number of steps (default: the scene's `steps`)")
    p.add_argument("--dt", type=float, help="integration step (default: the scene's `dt`, = tau)")
    p.add_argument("--integrator", choices=INTEGRATORS, help="default: the scene's `integrator`")
    p.add_argument("--json", action="store_true",
                   help='print one JSON object {"time", "steps", "positions", "velocities"}')


def main(args) -> int:
    import numpy as np

    from atom_previz.cli import fail
    from atom_previz.engine import SceneError, SimulationError, World, load_scene

    if args.steps is not None and args.steps < 0:
        return fail(f"--steps must be >= 0, got {args.steps}")
    if args.dt is not None and not (np.isfinite(args.dt) and args.dt > 0):
        return fail(f"--dt must be a positive finite number, got {args.dt}")
    try:
        model = load_scene(args.scene)
    except SceneError as e:
        return fail(str(e))
    world = World(model, integrator=args.integrator, dt=args.dt)
    steps = model.steps if args.steps is None else args.steps
    e0 = world.energy()
    p0 = world.momentum()
    t0 = time.perf_counter()
    try:
        world.step(steps)
    except SimulationError as e:
        return fail(f"{model.source}: {e}", 3)
    wall = time.perf_counter() - t0
    st = world.state
    if args.json:
        json.dump({"time": st.time, "steps": st.step, "positions": st.x.tolist(), "velocities": st.v.tolist()},
                  sys.stdout)
        sys.stdout.write("\n")
        return 0
    e1 = world.energy()
    p1 = world.momentum()
    print(f"scene       {model.name}: {model.description}")
    print(f"atoms       {model.n_atoms} in {len(model.components)} component(s), {model.n_bonds} bonds")
    print(f"integrator  {world.integrator}, dt {world.dt:g} (tau {model.tau:g})")
    print(f"ran         {st.step} steps to t = {st.time:.6g} in {wall * 1e3:.1f} ms "
          f"({st.step / wall if wall > 0 else float('inf'):.0f} steps/s)")
    print(f"energy      {e0:.6g} -> {e1:.6g} (kinetic {world.kinetic_energy():.6g})")
    print(f"momentum    {np.round(p0, 6).tolist()} -> {np.round(p1, 6).tolist()}")
    print(f"contacts    {world.contacts()} now; {world.neighbor_builds} neighbour-list builds, "
          f"{world.force_evaluations} force evaluations")
    for c in model.components:
        v = st.v[c.start:c.stop].mean(axis=0)
        x = st.x[c.start:c.stop].mean(axis=0)
        print(f"  {c.name:12s} centroid {np.round(x, 4).tolist()}  mean velocity {np.round(v, 4).tolist()}")
    return 0
