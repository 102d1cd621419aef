"""`bench`: the engine and LAMMPS (if installed) on the same scenes, in one run, interleaved.

Figures: Section 4.6 (4000 steps, ms and steps/s); the 32,768-atom bonded chain
(atom-steps/s, engine on 1 and 2 threads against LAMMPS on 1 and 2 procs; LAMMPS at
skins 0.4, 0.6 and 1.0, the engine at the scene's skin 0.4 and at `skin: auto`, the
best of each reported), and the same chain packed closer (spacing 1.6,
1 core: how the ratio moves with the contacts per atom); the 10^6-atom lattice block (peak RSS per
atom, measured in a fresh process; atom-steps/s). With --chart, the cost per
atom-step against N (10^2..10^6) with the brute-force declared-pairs cost.
Every figure is the best of --reps repetitions: the machine may be shared.
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time

CHAIN_N = 32768
BLOCK_N = 1_000_000
BLOCK_WARM_N = 17576  # 26^3, above PARALLEL_MIN_ATOMS: the warm-up compiles what the big block runs
SWEEP = (100, 1000, 10648, 103823, 1_000_000)  # full lattice blocks: 5x5x4, 10^3, 22^3, 47^3, 100^3
SKINS = (0.4, 0.6, 1.0)  # LAMMPS' neighbour skins: they span its best on the chain (docs/performance.md)
OUR_SKINS = (0.4, "auto")  # the engine's: the scene's fixed skin and `skin: auto`
DENSE_SPACING = 1.6  # a second, contact-heavy chain: lattice neighbours overlap, diagonals within the cutoff


def add_arguments(p) -> None:
    p.add_argument("--json", action="store_true", help="print one JSON object with every figure")
    p.add_argument("--quick", action="store_true", help="fewer steps and repetitions, no 10^6-atom runs")
    p.add_argument("--reps", type=int, default=3, help="repetitions per figure (best is reported; default 3)")
    p.add_argument("--no-peer", action="store_true", help="skip LAMMPS even if it is installed")
    p.add_argument("--chart", metavar="PNG", help="also sweep N = 10^2..10^6 and write the cost chart here")


def _log(args, msg: str) -> None:
    if not args.json:
        print(msg, flush=True)
    else:
        print(msg, file=sys.stderr, flush=True)


def _time_engine(model, steps: int, threads: int, parallel: bool, reps: int, skin=None) -> dict:
    import numba

    from atom_previz.engine import World

    if skin is not None:
        model = model.replace(skin_auto=True) if skin == "auto" else model.replace(skin=float(skin), skin_auto=False)
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    w = World(model)
    w.parallel = parallel
    w.step(2)  # list sized, kernels loaded
    parallel = w._use_parallel()
    best = float("inf")
    for _ in range(reps):
        w.reset()
        w.neighbor_pairs()  # like LAMMPS' "Loop time": the list of the first step is setup
        b0 = w.neighbor_builds
        t = time.perf_counter()
        w.step(steps)
        best = min(best, time.perf_counter() - t)
    return {"seconds": best, "steps": steps, "threads": numba.get_num_threads(), "parallel": parallel,
            "atom_steps_per_s": model.n_atoms * steps / best, "neighbor_builds": w.neighbor_builds - b0,
            "skin": "auto" if model.skin_auto else model.skin}


def _best_peer(results: list[dict]) -> dict | None:
    return max(results, key=lambda r: r["atom_steps_per_s"]) if results else None


def bench_46(args, reps: int) -> dict:
    from atom_previz.engine import World, load_scene

    model = load_scene("paper_4_6_nonrigid_strings")
    w = World(model)
    w.step(model.steps)  # warm-up: JIT / cache load, list sized
    best = float("inf")
    for _ in range(max(reps, 5)):
        w.reset()
        t = time.perf_counter()
        w.step(model.steps)
        best = min(best, time.perf_counter() - t)
    return {"atoms": model.n_atoms, "steps": model.steps, "ms": best * 1e3, "steps_per_s": model.steps / best,
            "paper_ms": 3200.0}


def bench_chain(args, reps: int, peer: bool, spacing: float = 2.0, two_cores: bool = True) -> dict:
    from atom_previz.bench import peer as lmp
    from atom_previz.bench.scenes import chain_model

    steps = 200 if args.quick else 1000
    model = chain_model(CHAIN_N, steps=steps, spacing=spacing)
    twin = lmp.Twin(model) if peer else None
    ours1, ours2, peer1, peer2 = [], [], [], []
    k, q = len(OUR_SKINS), len(SKINS)
    for r in range(reps):  # interleaved: each repetition runs every contender once
        ours1 += [_time_engine(model, steps, 1, False, 1, skin) for skin in OUR_SKINS]
        if twin:
            peer1 += [twin.run(steps, s, 1) for s in SKINS]
        if two_cores:
            ours2 += [_time_engine(model, steps, 2, True, 1, skin) for skin in OUR_SKINS]
            if twin:
                peer2 += [twin.run(steps, s, 2) for s in SKINS]
        _log(args, f"  chain (spacing {spacing:g}) rep {r + 1}/{reps}: ours "
                   + ", ".join(f"{o['atom_steps_per_s'] / 1e6:.1f} M (1 thread, skin {o['skin']})" for o in ours1[-k:])
                   + "".join(f", {o['atom_steps_per_s'] / 1e6:.1f} M (2 threads, skin {o['skin']})"
                             for o in (ours2[-k:] if two_cores else []))
                   + ("; LAMMPS " + ", ".join(f"{p['atom_steps_per_s'] / 1e6:.1f} M (1 proc, skin {p['skin']})"
                                              for p in peer1[-q:]) if twin else "")
                   + (", " + ", ".join(f"{p['atom_steps_per_s'] / 1e6:.1f} M (2 procs, skin {p['skin']})"
                                       for p in peer2[-q:]) if twin and two_cores else ""))
    out = {"atoms": CHAIN_N, "steps": steps, "spacing": spacing, "ours_1": _best_peer(ours1),
           "ours_1_by_skin": {str(skin): _best_peer([o for o in ours1 if o["skin"] == skin]) for skin in OUR_SKINS}}
    if two_cores:
        out["ours_2"] = _best_peer(ours2)
    if twin:
        out["lammps_1_by_skin"] = {str(sk): _best_peer([p for p in peer1 if p["skin"] == sk]) for sk in SKINS}
        out["lammps_1"] = _best_peer(peer1)
        out["ratio_1"] = out["ours_1"]["atom_steps_per_s"] / out["lammps_1"]["atom_steps_per_s"]
        if two_cores:
            out["lammps_2"] = _best_peer(peer2)
            out["ratio_2"] = out["ours_2"]["atom_steps_per_s"] / out["lammps_2"]["atom_steps_per_s"]
    return out


def bench_memory(n: int, steps: int) -> dict:
    """Peak RSS of the scene in a fresh process, after a first process filled numba's cache for it (a
    process that compiles peaks above what the scene itself needs, which would hide the scene's peak)."""
    for size, k in ((BLOCK_WARM_N, 2), (n, steps)):
        out = subprocess.run([sys.executable, "-m", "atom_previz.bench.memory", str(size), str(k)],
                             capture_output=True, text=True, timeout=1800, env=dict(os.environ))
        if out.returncode != 0:
            raise RuntimeError(f"memory run failed: {out.stderr.strip().splitlines()[-1:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _steps_for(n: int, quick: bool) -> int:
    return int(max(20, min(2000, (1e6 if quick else 5e6) // n)))


def bench_sweep(args, reps: int, peer: bool, sizes) -> list[dict]:
    from atom_previz.bench import brute
    from atom_previz.bench import peer as lmp
    from atom_previz.bench.scenes import block_model

    rows = []
    for n in sizes:
        steps = _steps_for(n, args.quick)
        model = block_model(n, steps=steps)
        row = {"atoms": n, "steps": steps}
        row["ours_1"] = _time_engine(model, steps, 1, False, reps)
        row["ours_2"] = _time_engine(model, steps, 2, None, reps)  # the engine's own serial/parallel choice
        if peer:
            twin = lmp.Twin(model)
            row["lammps_1"] = _best_peer([twin.run(steps, s, 1) for s in SKINS for _ in range(reps)])
        if n <= 11000:
            row["brute_s_per_step"] = brute.seconds_per_step(model.x0.copy(), steps=2 if n > 5000 else 5)
        _log(args, f"  block {n:>8}: ours {1e9 / row['ours_1']['atom_steps_per_s']:.1f} ns/atom-step (1 thread), "
                   f"{1e9 / row['ours_2']['atom_steps_per_s']:.1f} (2 threads)"
                   + (f", LAMMPS {1e9 / row['lammps_1']['atom_steps_per_s']:.1f}" if peer else "")
                   + (f", brute force {row['brute_s_per_step'] / n * 1e9:.0f}" if "brute_s_per_step" in row else ""))
        rows.append(row)
    return rows


def write_chart(rows: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    n = np.array([r["atoms"] for r in rows], dtype=float)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.loglog(n, [1e9 / r["ours_1"]["atom_steps_per_s"] for r in rows], "o-", label="atom_previz, 1 thread")
    ax.loglog(n, [1e9 / r["ours_2"]["atom_steps_per_s"] for r in rows], "s-", label="atom_previz, 2 threads")
    if all("lammps_1" in r for r in rows):
        ax.loglog(n, [1e9 / r["lammps_1"]["atom_steps_per_s"] for r in rows], "^--", label="LAMMPS, 1 proc")
    bf = [(r["atoms"], r["brute_s_per_step"] / r["atoms"] * 1e9) for r in rows if "brute_s_per_step" in r]
    if bf:
        bn, bc = map(np.array, zip(*bf))
        ax.loglog(bn, bc, "x-", color="gray", label="brute force, all declared pairs (measured)")
        ext = n[n > bn.max()]
        if ext.size:  # quadratic: cost per atom-step grows like N
            ax.loglog(np.r_[bn[-1], ext], bc[-1] * np.r_[bn[-1], ext] / bn[-1], ":", color="gray",
                      label="brute force, extrapolated ~N")
    ax.set_xlabel("atoms N (lattice block with contacts)")
    ax.set_ylabel("cost per atom-step (ns)")
    ax.set_title("Cost per atom-step: flat = linear scaling (shared 2-core machine)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(args) -> int:
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # threads sleep, not spin, between steps (shared cores)
    from atom_previz.bench import peer as lmp
    from atom_previz.console import fail

    if args.reps < 1:
        return fail(f"--reps must be >= 1, got {args.reps}")
    reps = 1 if args.quick else args.reps
    peer = (not args.no_peer) and lmp.available()
    import datetime

    result = {"machine": {"cpus": os.cpu_count(), "processor": platform.processor() or platform.machine(),
                          "python": platform.python_version(), "note": "shared machine: best of reps",
                          "date": datetime.datetime.now(datetime.timezone.utc).date().isoformat()},
              "peer": "LAMMPS" if peer else None}
    if not peer and not args.no_peer:
        _log(args, "LAMMPS not installed (make bench-deps): engine figures only")
    import numba

    result["machine"]["numba_threads"] = numba.config.NUMBA_NUM_THREADS
    result["machine"]["threading_layer"] = None
    _log(args, "Section 4.6 (140 atoms, 4000 steps) ...")
    result["paper_4_6"] = bench_46(args, reps)
    try:
        result["machine"]["threading_layer"] = numba.threading_layer()
    except ValueError:
        pass
    _log(args, "32,768-atom bonded chain ...")
    result["chain"] = bench_chain(args, reps, peer)
    _log(args, f"the same chain packed closer (spacing {DENSE_SPACING:g}: several times the contacts per atom) ...")
    result["chain_dense"] = bench_chain(args, reps, peer, spacing=DENSE_SPACING, two_cores=False)
    if not args.quick:
        _log(args, "10^6-atom lattice block: peak memory (fresh process) ...")
        result["block_memory"] = bench_memory(BLOCK_N, 20)
    if args.chart:
        _log(args, "cost per atom-step against N ...")
        sizes = SWEEP if not args.quick else SWEEP[:3]
        result["sweep"] = bench_sweep(args, reps if not args.quick else 1, peer, sizes)
        write_chart(result["sweep"], args.chart)
    if args.json:
        json.dump(result, sys.stdout)
        sys.stdout.write("\n")
        return 0
    r = result["paper_4_6"]
    print(f"\nSection 4.6      {r['ms']:.1f} ms per {r['steps']} steps ({r['steps_per_s']:.0f} steps/s; "
          f"the paper: {r['paper_ms']:.0f} ms on a 500 MHz G3)")
    c = result["chain"]
    line = f"chain {c['atoms']}   ours {c['ours_1']['atom_steps_per_s'] / 1e6:.1f} M atom-steps/s (1 thread, skin " \
           f"{c['ours_1']['skin']}), {c['ours_2']['atom_steps_per_s'] / 1e6:.1f} M (2 threads, skin " \
           f"{c['ours_2']['skin']})"
    print(line)
    print("                 1 thread by skin: " + ", ".join(f"{k} {o['atom_steps_per_s'] / 1e6:.1f} M"
                                                            for k, o in c["ours_1_by_skin"].items()))
    if "lammps_1" in c:
        print(f"                 LAMMPS {c['lammps_1']['atom_steps_per_s'] / 1e6:.1f} M (1 proc, skin "
              f"{c['lammps_1']['skin']}), {c['lammps_2']['atom_steps_per_s'] / 1e6:.1f} M (2 procs, skin "
              f"{c['lammps_2']['skin']})")
        print("                 LAMMPS 1 proc by skin: " + ", ".join(f"{k} {o['atom_steps_per_s'] / 1e6:.1f} M"
                                                                 for k, o in c["lammps_1_by_skin"].items()))
        print(f"                 ratio ours/LAMMPS {c['ratio_1']:.2f} (1 core), {c['ratio_2']:.2f} (2 cores)")
    c = result["chain_dense"]
    print(f"chain, spacing {c['spacing']:g}  ours {c['ours_1']['atom_steps_per_s'] / 1e6:.1f} M atom-steps/s (1 thread)"
          + (f"; LAMMPS {c['lammps_1']['atom_steps_per_s'] / 1e6:.1f} M (1 proc, skin {c['lammps_1']['skin']}); "
             f"ratio {c['ratio_1']:.2f}" if "lammps_1" in c else ""))
    if "block_memory" in result:
        b = result["block_memory"]
        print(f"block 10^6       peak RSS {b['peak_rss'] / 1e6:.0f} MB = {b['bytes_per_atom_total']:.0f} B/atom "
              f"({b['bytes_per_atom_scene']:.0f} B/atom above the process before the scene); "
              f"{b['atoms'] * b['steps'] / b['run_s'] / 1e6:.1f} M atom-steps/s")
    if args.chart:
        print(f"chart            {args.chart}")
    print(f"machine          {result['machine']['cpus']} cpus, shared: each figure is the best of {reps}")
    return 0
