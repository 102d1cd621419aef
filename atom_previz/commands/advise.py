"""`advise SCENE --tol E`: the cheapest integrator and dt whose trajectory error stays under E."""
from __future__ import annotations


def add_arguments(p) -> None:
    p.add_argument("scene", metavar="SCENE", help="a scene file or a packaged scene's name")
    p.add_argument("--tol", type=float, required=True, metavar="E",
                   help="max position error over the scene's run (length units; an atom's radius is 1)")
    p.add_argument("--json", action="store_true",
                   help='print {"integrator", "dt", "error", "stable_dt", ...} as one JSON object')
    p.add_argument("--steps", type=int, help="run length in steps of the scene's dt, as `run --steps` counts "
                                             "them (default: the scene's `steps`)")
    p.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    p.add_argument("--dask", metavar="ADDRESS", help="run on a Dask distributed scheduler")
    p.add_argument("--serial", action="store_true", help="run everything in this process")


def main(args) -> int:
    import json
    import math

    from atom_previz.console import fail
    from atom_previz.engine import SceneError
    from atom_previz.study.advise import advise
    from atom_previz.study.executors import make_executor

    if not (math.isfinite(args.tol) and args.tol > 0):
        return fail(f"--tol must be a positive number, got {args.tol}")
    if args.steps is not None and args.steps < 1:
        return fail(f"--steps must be >= 1, got {args.steps}")
    ex = make_executor(workers=args.workers, dask=args.dask, serial=args.serial, progress=not args.json)
    try:
        rec = advise(args.scene, args.tol, ex, steps=args.steps, log=(lambda *a: None) if args.json else print)
    except SceneError as e:
        return fail(str(e))
    finally:
        ex.close()
    if args.json:
        print(json.dumps(rec))
        return 0 if rec["integrator"] else 1
    if not rec["integrator"]:
        print(f"no setting in the sweep meets tol {args.tol:g}: {rec['note']}")
        return 1
    print(f"use integrator {rec['integrator']} with dt {rec['dt']:g}: max position error {rec['error']:.3g} "
          f"(tol {args.tol:g}), {rec['evals_per_s']:.4g} force evaluations per simulated second")
    print(f"stability limit of {rec['integrator']} on this scene: dt <= {rec['stable_dt']:.4g} "
          f"(the recommended dt is {rec['dt'] / rec['stable_dt']:.3g} of it; {rec['stable_note']})")
    print(f"reference: rk4 dt {rec['reference_dt']:.3g}, its error about {rec['reference_error']:.2g}")
    if rec["note"]:
        print(f"note: {rec['note']}")
    print(f"apply: {rec['apply']}")
    return 0
