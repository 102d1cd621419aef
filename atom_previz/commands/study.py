"""`study`: sweep integrators x dt over the paper's scenes; write charts and tables."""
from __future__ import annotations


def add_arguments(p) -> None:
    p.add_argument("--scenes", nargs="+", metavar="SCENE",
                   help="study scene names (default: all; --quick: a small set); see atom_previz.study.scenes")
    p.add_argument("--quick", action="store_true", help="a small sweep that finishes in under a minute")
    p.add_argument("--out", default="docs/study",
                   help="output folder for PNG charts, results.md/csv (default docs/study)")
    p.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    p.add_argument("--dask", metavar="ADDRESS", help="run on a Dask distributed scheduler, e.g. tcp://host:8786")
    p.add_argument("--serial", action="store_true", help="run everything in this process")
    p.add_argument("--no-charts", action="store_true", help="write tables only")


def main(args) -> int:
    from atom_previz.console import fail
    from atom_previz.engine import SceneError
    from atom_previz.study.executors import make_executor
    from atom_previz.study.study import run_study
    from atom_previz.study.sweep import SweepConfig

    if args.workers is not None and args.workers < 1:
        return fail(f"--workers must be >= 1, got {args.workers}")
    cfg = SweepConfig.quick_config(args.scenes) if args.quick else SweepConfig.full_config(args.scenes)
    try:
        from atom_previz.study.runner import scene_model
        from atom_previz.study.sweep import scene_entry

        for name in cfg.scenes:
            scene_model(scene_entry(name)["scene"])
    except SceneError as e:
        return fail(str(e))
    try:
        ex = make_executor(workers=args.workers, dask=args.dask, serial=args.serial)
    except (OSError, TimeoutError, ValueError) as e:
        return fail(f"cannot reach Dask scheduler {args.dask}: {e}")
    try:
        res = run_study(cfg, ex, out=args.out, charts=not args.no_charts)
    finally:
        ex.close()
    for name in cfg.scenes:
        parts = []
        for integ in cfg.integrators:
            o = res["orders"][(name, integ)]
            s = res["stability"][(name, integ)]["stable_dt"]
            parts.append(f"{integ} order {o['order']:.2f}/{o['theory']} dt<={s:.3g}" if s else
                         f"{integ} order {o['order']:.2f}/{o['theory']} unstable")
        print(f"{name:22s} " + "; ".join(parts))
    return 0
