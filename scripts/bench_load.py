"""Scene loading and first-start figures; prints them and charts load cost per atom.

    python scripts/bench_load.py [--quick] [--max-atoms N] [--no-startup | --only-startup | --only-chain] [--no-sim]
                                 [--chart docs/load_scaling.png]

  * the 32,768-atom explicit chain (generated: positions, velocities, bonds, in YAML rows, as one
    json.dump line and in yaml.safe_dump's block style): file size, load time, and the wall time of
    `run chain.yaml --steps 10` with numba's cache warm;
  * load time per atom, 10^3 .. 10^6 atoms, of the same chain as YAML lists and as .npz files
    (run --save-scene's layout), next to the engine's step cost per atom on it;
  * cold and warm start of `run paper_4_6_nonrigid_strings --steps 10` and of `sim` to its first
    ~/cloud: cold = a copy of the package with no numba cache (this tree's cache is not touched),
    then that copy after `warmup` (what `make venv` leaves on a fresh clone), then warm.

Targets: the 32k chain loads < 1 s and runs 10 steps < 3 s warm; 10^6 atoms from
npz < 3 s; sim's first frame within 10 s on a fresh clone. Every figure depends on the machine's
load: the script prints `uptime` first and last.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))


def uptime() -> str:
    with open("/proc/loadavg") as f:
        return "load average " + ", ".join(f.read().split()[:3]) + f" on {os.cpu_count()} cores"


def write_yaml_chain(model, path: Path, form: str = "rows") -> None:
    """The chain in the explicit form (velocities to 6 decimals): rows written by libyaml's emitter, or as a
    program would write it: one json.dump line ("json"), yaml.safe_dump's default block style ("block")."""
    import json

    import numpy as np
    import yaml

    data = {"name": model.name, "description": model.description, "tau": model.tau, "dt": model.dt,
            "steps": model.steps, "bond_law": "linear", "damping": 0.5, "collisions": "all",
            "atoms": {"positions": model.x0.tolist(), "velocities": np.round(model.v0, 6).tolist()},
            "bonds": [[i, k, r] for (i, k), r in zip(model.bonds.tolist(), model.bond_rest.tolist())]}
    if form == "json":
        path.write_text(json.dumps(data))
    elif form == "block":
        path.write_text(yaml.safe_dump(data, sort_keys=False))
    else:
        path.write_text(yaml.dump(data, Dumper=yaml.CSafeDumper, default_flow_style=None, width=200,
                                  sort_keys=False))


def best_of(fn, repeat: int) -> float:
    """The best wall time of repeat calls; CPU["best"] is that call's CPU time (this process)."""
    times = []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        times.append((time.perf_counter() - t0, time.process_time() - c0))
    wall, CPU["best"] = min(times)
    return wall


CPU = {}  # the last run_wall's CPU seconds (user + sys): on a busy machine wall time also counts waiting


def run_wall(cmd: list[str], cwd: Path, env: dict | None = None) -> float:
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {r.stderr.strip()}")
    CPU["last"] = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    return wall


def timed(cmd: list[str], cwd: Path, env: dict | None = None) -> str:
    wall = run_wall(cmd, cwd, env)
    return f"{wall:6.1f} s wall, {CPU['last']:5.1f} s CPU"


def chain_figures(work: Path) -> None:
    from atom_previz.bench.scenes import chain_model
    from atom_previz.engine import load_scene

    path = work / "chain_32768.yaml"
    write_yaml_chain(chain_model(32768), path)
    load = best_of(lambda: load_scene(path), 3)
    load_cpu = CPU["best"]
    run = [sys.executable, "-m", "atom_previz", "run", str(path), "--steps", "10"]
    run_wall(run, ROOT)  # compiles what this scene needs if the cache lacks it
    walls = sorted((run_wall(run, ROOT), CPU["last"]) for _ in range(3))
    print(f"32,768-atom explicit chain, YAML {path.stat().st_size / 1e6:.2f} MB: load {load:.3f} s "
          f"({load_cpu:.3f} s CPU; target < 1 s); "
          f"`run --steps 10` {walls[0][0]:.2f} s wall ({walls[0][1]:.2f} s CPU), warm (target < 3 s)")
    for form, what in (("json", "one json.dump line"), ("block", "yaml.safe_dump's block style")):
        gen = work / f"chain_32768_{form}.yaml"
        write_yaml_chain(chain_model(32768), gen, form)
        load = best_of(lambda gen=gen: load_scene(gen), 3)
        run = [sys.executable, "-m", "atom_previz", "run", str(gen), "--steps", "10"]
        walls = sorted((run_wall(run, ROOT), CPU["last"]) for _ in range(3))
        print(f"  the same as {what}, {gen.stat().st_size / 1e6:.2f} MB: load {load:.3f} s; `run --steps 10` "
              f"{walls[0][0]:.2f} s wall ({walls[0][1]:.2f} s CPU), warm (target < 2 s)")


def scaling(work: Path, sizes: list[int], chart: str | None) -> None:
    from atom_previz.bench.scenes import chain_model
    from atom_previz.engine import World, load_scene
    from atom_previz.engine.scene_files import save_scene

    rows = []
    print("\nload time per atom, the chain as YAML lists and as .npz files; step cost per atom on it:")
    print(f"  {'atoms':>9} {'YAML MB':>8} {'YAML s':>8} {'us/atom':>8} {'npz s':>7} {'us/atom':>8} "
          f"{'step ns/atom':>13}")
    for n in sizes:
        model = chain_model(n, steps=10)
        yml, npz = work / f"chain_{n}.yaml", work / f"chain_{n}_npz.yaml"
        write_yaml_chain(model, yml)
        save_scene(model, model.x0, model.v0, npz)
        repeat = 3 if n <= 100_000 else 1
        t_yaml = best_of(lambda yml=yml: load_scene(yml), repeat)
        c_yaml = CPU["best"]
        t_npz = best_of(lambda npz=npz: load_scene(npz), repeat)
        c_npz = CPU["best"]
        w = World(load_scene(npz))
        w.step(2)
        steps = max(5, min(200, int(2e7 // n)))
        t_step = best_of(lambda w=w, steps=steps: w.step(steps), 2) / steps
        rows.append((n, t_yaml / n, t_npz / n, t_step / n, c_yaml / n, c_npz / n))
        print(f"  {n:>9} {yml.stat().st_size / 1e6:>8.1f} {t_yaml:>8.3f} {t_yaml / n * 1e6:>8.2f} {t_npz:>7.3f} "
              f"{t_npz / n * 1e6:>8.3f} {t_step / n * 1e9:>13.1f}   CPU: YAML {c_yaml:.3f} s, npz {c_npz:.3f} s")
        yml.unlink()
    if chart:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        n = [r[0] for r in rows]
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        ax.loglog(n, [r[1] * 1e6 for r in rows], "o-", label="load, YAML lists (wall)")
        ax.loglog(n, [r[2] * 1e6 for r in rows], "s-", label="load, .npz files (wall)")
        ax.loglog(n, [r[4] * 1e6 for r in rows], "o:", color="C0", alpha=0.6, label="load, YAML lists (CPU)")
        ax.loglog(n, [r[5] * 1e6 for r in rows], "s:", color="C1", alpha=0.6, label="load, .npz files (CPU)")
        ax.loglog(n, [r[3] * 1e6 for r in rows], "^--", label="one step (engine)")
        ax.set_xlabel("atoms (bonded chain with velocities)")
        ax.set_ylabel("microseconds per atom")
        ax.set_title(f"Scene load cost per atom against step cost ({uptime()})", fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(chart, dpi=110)
        print(f"  chart: {chart}")


def package_copy(work: Path) -> Path:
    """This tree's package and config in a temporary folder, without numba's cache (a fresh clone's state)."""
    copy = work / "fresh"
    shutil.copytree(ROOT / "atom_previz", copy / "atom_previz",
                    ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    shutil.copytree(ROOT / "config", copy / "config")
    return copy


def startup(work: Path, sim: bool) -> None:
    copy = package_copy(work)
    env = dict(os.environ, PYTHONPATH=str(copy))
    run = [sys.executable, "-m", "atom_previz", "run", "paper_4_6_nonrigid_strings", "--steps", "10"]
    print("\nfirst start, `run paper_4_6_nonrigid_strings --steps 10` (a package copy with no numba cache):")
    print(f"  cold (nothing compiled):      {timed(run, copy, env)}")
    shutil.rmtree(copy)
    copy = package_copy(work)
    print(f"  `warmup` (make venv runs it): {timed([sys.executable, '-m', 'atom_previz', 'warmup', '-q'], copy, env)}")
    print(f"  after warmup:                 {timed(run, copy, env)}")
    print(f"  warm:                         {timed(run, copy, env)}")
    if sim:
        sim_startup(work, copy)


def sim_startup(work: Path, warm_copy: Path) -> None:
    from ros_helpers import Client, ros_env, start_sim, stop
    from sensor_msgs.msg import PointCloud2

    domain = 170 + os.getpid() % 40
    client = Client(domain, "bench_load")
    print("\n`sim` (default scene) to its first ~/cloud heard over DDS:")
    try:
        client.subscribe(PointCloud2, "/atom_previz/cloud", raw=True)
        cold = package_copy(work / "cold")
        for label, copy in (("cold (nothing compiled)", cold), ("after warmup (fresh clone + make venv)", warm_copy),
                            ("warm", warm_copy)):
            n0 = client.count.get("/atom_previz/cloud", 0)
            t0 = time.monotonic()
            proc = start_sim([], domain, env=ros_env(domain, {"PYTHONPATH": str(copy)}), cwd=copy)
            client.spin_until(lambda n0=n0, proc=proc: client.count.get("/atom_previz/cloud", 0) > n0
                              or proc.poll() is not None, 600, "the first cloud")
            print(f"  {label}: {time.monotonic() - t0:.1f} s (target within 10 s on a fresh clone)")
            client.spin_for(0.5)
            stop(proc)
            client.spin_for(2.0)  # the stopped node's last clouds arrive before the next one starts
    finally:
        client.close()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="sizes up to 10^5 atoms only")
    p.add_argument("--max-atoms", type=int, default=1_000_000)
    p.add_argument("--no-startup", action="store_true", help="skip the cold / warm start figures")
    p.add_argument("--no-sim", action="store_true", help="skip sim's start (needs rclpy)")
    p.add_argument("--only-startup", action="store_true", help="only the cold / warm start figures")
    p.add_argument("--only-chain", action="store_true", help="only the 32k chain's figures (YAML, JSON, block)")
    p.add_argument("--chart", default="docs/load_scaling.png")
    a = p.parse_args()
    print(f"machine: {uptime()}")
    sizes = [s for s in (1000, 10_000, 100_000, 1_000_000) if s <= (100_000 if a.quick else a.max_atoms)]
    with tempfile.TemporaryDirectory(prefix="bench_load_") as tmp:
        work = Path(tmp)
        if not a.only_startup:
            chain_figures(work)
            if not a.only_chain:
                scaling(work, sizes, a.chart)
        if not a.no_startup and not a.only_chain:
            startup(work, not a.no_sim)
    print(f"\nmachine: {uptime()}")
    return 0


if __name__ == "__main__":
    from atom_previz.engine.jit import prepare_cache

    prepare_cache()  # before any kernel runs, as every entry point does
    sys.exit(main())
