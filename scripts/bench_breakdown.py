#!/usr/bin/env python3
"""Where the time goes (docs/performance.md, "Where the time goes"): make bench-breakdown

    python scripts/bench_breakdown.py [--startup] [--no-peer]

Prints, on one thread unless said otherwise:
  * the 32,768-atom chain: the whole run, one list build, and the serial step
    split by taking parts away (no contacts: no contact pairs; no bonds: an
    empty bond table), next to LAMMPS' own timing breakdown of its twin;
  * Section 4.6: the whole run (and with the grid build instead of the all-pairs
    one), then the step and a build at 8 states along the run, and the run at
    other skins;
  * small scenes: the all-pairs build against the grid build, on the states of
    a run where the lists were built (where SMALL_MEMBERS and SMALL_MEMBERS_PLAIN come from);
  * a 10^5-atom block listed in random order, in scene order and reordered
    (World(reorder=...)), with the cost of the copies per step() call;
  * serial against parallel (2 threads) around PARALLEL_MIN_ATOMS;
  * the node benchmark's 100k-atom scene stepped by the engine alone;
  * with --startup: seconds from launching `sim` to its first ~/cloud heard over
    DDS, cold (numba's cache emptied first: every kernel compiles) and warm.
Every figure is the best of a few repetitions; the machine may be shared.
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before numba starts its threads (shared cores)
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))
sys.path.insert(0, str(ROOT / "scripts"))

import numba  # noqa: E402
from numba import njit  # noqa: E402

from atom_previz.engine import World, forces, load_scene, neighbors  # noqa: E402
from atom_previz.engine.data import BondPairs, Kick  # noqa: E402
from atom_previz.engine.world import PARALLEL_MIN_ATOMS  # noqa: E402


def best(fn, reps: int = 3, prep=None) -> float:
    """Best wall time of fn() over reps; prep() runs before each, untimed."""
    out = float("inf")
    for _ in range(reps):
        if prep is not None:
            prep()
        t = time.perf_counter()
        fn()
        out = min(out, time.perf_counter() - t)
    return out


@njit
def _kicks(n, x, s, bonds, n_pairs, vo, v, damping, gravity, ext, xo, check):
    """n serial steps at x as the run takes them (no control forces), with the margin pass when check."""
    t = 0
    for _ in range(n):
        a, b, _ = forces.step_pairs(x, bonds, s.verlet.pairs, n_pairs, vo,
                                    Kick(v, damping, gravity, ext, 0.02, 0.01, 1e10, xo, False, False, 1e10, 1e9))
        t += a + b
        if check:
            t += neighbors.beyond(xo, s.verlet.x_ref)
    return t


@njit
def _builds(n, x, s):
    for _ in range(n):
        s.verlet.meta[neighbors.META_VALID] = 0
        forces.ensure_list(x, s)


def kernel_seconds(w: World, reps: int, bonds: bool = True, contacts: bool = True, check: bool = False) -> float:
    """One serial step (forces.step_pairs) at the world's state, optionally without its bonds or its contacts,
    or with the margin pass the run adds on steps where its bound says an atom may have left its margin."""
    s = w._system
    x = w.state.x
    if bonds:
        b = s.bond_pairs
    else:  # an empty bond table
        b = BondPairs(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0, dtype=np.int8),
                      0)
    n_pairs = s.verlet.meta[neighbors.META_PAIRS] if contacts else 0
    args = (x, s, b, n_pairs, w._vb.copy(), w.state.v, w._damping, w._gravity, w.control.force, w._xb.copy(),
            check)
    _kicks(2, *args)
    return best(lambda: _kicks(reps, *args)) / reps


def build_seconds(w: World, reps: int) -> float:
    x = w.state.x.copy()
    _builds(1, x, w._system)
    t = best(lambda: _builds(reps, x, w._system)) / reps
    w._meta[neighbors.META_VALID] = 0  # the list was built for the copy: let the next step rebuild for the state
    return t


def lammps_breakdown(model, steps: int, skin: float) -> dict | None:
    from atom_previz.bench import peer as lmp
    from atom_previz.bench.scenes import lammps_input

    if not lmp.available():
        return None
    twin = lmp.Twin(model)
    inp = twin.dir / "in.breakdown"
    inp.write_text(lammps_input(twin.data.name, steps, skin, twin.bond_r0))
    out = subprocess.run([lmp.find_lmp(), "-in", inp.name, "-log", "none", "-echo", "none"], cwd=twin.dir,
                         env=lmp._env(), capture_output=True, text=True, timeout=1800).stdout
    rows = {m.group(1): float(m.group(2)) for m in re.finditer(r"^(\w+)\s+\|\s+[0-9.e+-]+\s+\|\s+([0-9.e+-]+)", out,
                                                                re.M)}
    loop = re.search(r"Loop time of ([0-9.eE+-]+)", out)
    rows["total"] = float(loop.group(1)) if loop else float("nan")
    return rows


def chain(peer: bool) -> None:
    from atom_previz.bench.scenes import chain_model

    numba.set_num_threads(1)
    n, steps = 32768, 1000
    model = chain_model(n, steps=steps)
    w = World(model)
    w.parallel = False
    w.step(2)

    def prep():  # like LAMMPS' "Loop time": the first step's list is setup
        w.reset()
        w.neighbor_pairs()
        prep.b0 = w.neighbor_builds

    whole = best(lambda: w.step(steps), prep=prep)
    builds = w.neighbor_builds - prep.b0
    w.reset()
    w.step(300)  # a state inside the run
    k_all = kernel_seconds(w, 300)
    k_nc = kernel_seconds(w, 300, contacts=False)
    k_nb = kernel_seconds(w, 300, bonds=False)
    k_none = kernel_seconds(w, 300, bonds=False, contacts=False)
    k_check = kernel_seconds(w, 300, check=True)
    b = build_seconds(w, 20)
    per = lambda sec: sec / n * 1e9  # noqa: E731
    print(f"32,768-atom chain, 1 thread: {n * steps / whole / 1e6:.1f} M atom-steps/s, "
          f"{per(whole / steps):.1f} ns/atom-step, {builds} builds in {steps} steps")
    wa = World(model.replace(skin_auto=True))
    wa.parallel = False
    wa.step(2)

    def prep_auto():
        wa.reset()
        wa.neighbor_pairs()
        prep_auto.b0 = wa.neighbor_builds

    auto = best(lambda: wa.step(steps), prep=prep_auto)
    print(f"  with skin: auto: {n * steps / auto / 1e6:.1f} M atom-steps/s, {per(auto / steps):.1f} ns/atom-step, "
          f"{wa.neighbor_builds - prep_auto.b0} builds")
    print(f"  serial step {per(k_all):.1f} ns/atom: contacts {per(k_all - k_nc):.1f}, bonds {per(k_all - k_nb):.1f}, "
          f"integration + zeroing {per(k_none):.1f}; the margin pass, on steps that take it, "
          f"{per(k_check - k_all):.1f}")
    print(f"  list build {per(b):.0f} ns/atom per build = {per(b) * builds / steps:.1f} ns/atom-step")
    if peer:
        for skin in (0.4, 0.6):
            r = lammps_breakdown(model, steps, skin)
            if not r:
                print("  LAMMPS not installed (make bench-deps)")
                break
            parts = ", ".join(f"{k} {v / steps / n * 1e9:.1f}" for k, v in r.items() if k != "total")
            print(f"  LAMMPS (skin {skin:g}): {r['total'] / steps / n * 1e9:.1f} ns/atom-step: {parts}")


def section_4_6() -> None:
    model = load_scene("paper_4_6_nonrigid_strings")
    w = World(model)
    t = whole_runs(w, model.steps, 7)
    print(f"\nSection 4.6: {t * 1e3:.1f} ms per {model.steps} steps, "
          f"{w.neighbor_builds // 8} builds per run (skin {model.skin:g})")
    g = grid_only(World(model))
    t = whole_runs(g, model.steps, 7)
    print(f"  with the grid build instead of the all-pairs one: {t * 1e3:.1f} ms, "
          f"{g.neighbor_builds // 8} builds per run")
    w.reset()
    ks, bs = [], []
    for _ in range(8):
        w.step(model.steps // 8)
        ks.append(kernel_seconds(w, 2000))
        bs.append(build_seconds(w, 500))
    print(f"  serial step {min(ks) * 1e6:.1f}-{max(ks) * 1e6:.1f} us (mean {np.mean(ks) * 1e6:.1f}) at 8 states "
          f"along the run; a build {min(bs) * 1e6:.0f}-{max(bs) * 1e6:.0f} us (mean {np.mean(bs) * 1e6:.1f})")
    w.reset()
    w._x_ref[:, 3] = np.inf  # no rebuild at all: the step with the first list (empty: strings apart)
    w.neighbor_pairs()
    w._x_ref[:, 3] = np.inf
    print(f"  serial step with an empty list (bonds and integration only): {kernel_seconds(w, 2000) * 1e6:.1f} us")
    for skin in (0.5, 0.8, 1.2, 1.6, 2.5):
        ws = World(model.replace(skin=skin))
        t = whole_runs(ws, model.steps, 5)
        print(f"  skin {skin:g}: {t * 1e3:.1f} ms, {ws.neighbor_builds // 6} builds")


def whole_runs(w: World, steps: int, reps: int) -> float:
    """Best time of reps runs of steps from the initial state (after one untimed run)."""
    w.step(steps)

    def run():
        w.reset()
        w.step(steps)

    return best(run, reps)


def grid_only(w: World) -> World:
    """The world with its small-scene all-pairs build switched off (the grid build, as for big scenes)."""
    w._allow = np.zeros((0, 0))
    w._pack(w._parallel)
    return w


@njit
def _build_all(snaps, s):
    for j in range(snaps.shape[0]):
        s.verlet.meta[neighbors.META_VALID] = 0
        forces.build_list(snaps[j], s)


def small_builds() -> None:
    from atom_previz.bench.scenes import block_model, chain_model

    print("\nsmall scenes, one list build on the states of a run where it was built (ns/atom):")
    for label, model in (("Section 4.6", load_scene("paper_4_6_nonrigid_strings")),
                         *((f"chain {n}", chain_model(n)) for n in (128, 256, 384, 512, 768)),
                         *((f"block {n}", block_model(n, sigma=0.5)) for n in (216, 343, 512, 729))):
        w = World(model)
        snaps = []
        b = w.neighbor_builds
        for _ in range(min(model.steps, 4000)):
            x0 = w.state.x.copy()
            w.step(1)
            if w.neighbor_builds != b:
                snaps.append(x0)
                b = w.neighbor_builds
        snaps = np.array(snaps)
        m = model.n_atoms
        limit = (neighbors.SMALL_MEMBERS, neighbors.SMALL_MEMBERS_PLAIN)
        neighbors.SMALL_MEMBERS = neighbors.SMALL_MEMBERS_PLAIN = 1 << 30  # all pairs above the limits too
        try:
            small = World(model, reorder=False)
        finally:
            neighbors.SMALL_MEMBERS, neighbors.SMALL_MEMBERS_PLAIN = limit
        row = []
        for ww in (small, grid_only(World(model, reorder=False))):
            _build_all(snaps[:1], ww._system)
            row.append(best(lambda snaps=snaps, ww=ww: _build_all(snaps, ww._system), 5) / len(snaps) / m * 1e9)
        used = "all pairs" if World(model, reorder=False)._allow.size else "grid"
        print(f"  {label:12s} {m:4d} atoms, {len(snaps):4d} states: all pairs {row[0]:4.0f}, grid {row[1]:4.0f} "
              f"(the engine uses: {used})")


def reorder() -> None:
    from atom_previz.bench.scenes import block_model

    numba.set_num_threads(1)
    n = 103823
    m = block_model(n, steps=100)
    perm = np.random.default_rng(0).permutation(n)
    shuffled = m.replace(x0=m.x0[perm].copy(), v0=m.v0[perm].copy())
    print(f"\n{n}-atom block, 1 thread, 50 steps per step() call:")
    for name, model, ro in (("lattice order", m, None), ("random order, kept", shuffled, False),
                            ("random order, reordered", shuffled, None)):
        w = World(model, reorder=ro)
        w.parallel = False
        w.step(2)

        def prep(w=w):
            w.reset()
            w.neighbor_pairs()

        t50 = best(lambda w=w: w.step(50), prep=prep)
        per1 = [best(lambda w=w: [w.step(1) for _ in range(20)], 2) / 20, best(lambda w=w: w.step(10), 2) / 10]
        print(f"  {name:24s} {t50 / 50 / n * 1e9:.1f} ns/atom-step (reordered={w.reordered}); "
              f"step(1) {per1[0] * 1e3:.2f} ms, step(10) {per1[1] * 1e3:.2f} ms per step")


def crossover() -> None:
    from atom_previz.bench.scenes import block_model, chain_model

    print("\nserial (1 thread) against parallel (2 threads), around PARALLEL_MIN_ATOMS "
          f"({PARALLEL_MIN_ATOMS}), OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')}:")
    for kind, n in (("block", 10648), ("block", 17576), ("block", 103823), ("chain", 17576), ("chain", 32768)):
        row = []
        for par, th in ((False, 1), (True, 2)):
            numba.set_num_threads(min(th, numba.config.NUMBA_NUM_THREADS))
            if kind == "block":
                w = World(block_model(n, steps=100))
                steps = max(20, int(3e6 // n))
            else:
                w = World(chain_model(n, steps=1000).replace(skin_auto=True))
                steps = 1000
            w.parallel = par
            w.step(2)

            def prep(w=w):
                w.reset()
                w.neighbor_pairs()

            row.append(best(lambda w=w, steps=steps: w.step(steps), prep=prep) / steps / n * 1e9)
        print(f"  {kind} {n:>7} atoms: serial {row[0]:.1f}, parallel {row[1]:.1f} ns/atom-step")


def node_scene() -> None:
    from atom_previz.engine import build_model
    from bench_node import scene

    m = build_model(scene(100000))
    numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
    w = World(m)
    w.step(5)
    t = best(lambda: w.step(100)) / 100
    print(f"\nnode benchmark scene, {m.n_atoms} atoms, engine alone ({numba.get_num_threads()} threads): "
          f"{t * 1e3:.2f} ms per step")


def startup() -> None:
    from sensor_msgs.msg import PointCloud2

    from ros_helpers import Client, start_sim, stop

    domain = 120 + os.getpid() % 50
    print("\nsim on the default scene, launch to the first ~/cloud over DDS:")
    subprocess.run(["make", "-s", "clean-cache"], cwd=ROOT, check=True)
    client = Client(domain, "startup")
    try:
        client.subscribe(PointCloud2, "/atom_previz/cloud", raw=True)
        for label in ("cold", "warm (after a cold start)", "warm", "warm"):
            n0 = client.count.get("/atom_previz/cloud", 0)
            t0 = time.monotonic()
            proc = start_sim([], domain)
            client.spin_until(lambda n0=n0, proc=proc: client.count.get("/atom_previz/cloud", 0) > n0
                              or proc.poll() is not None, 300,
                              "the first cloud")
            print(f"  {label}: {time.monotonic() - t0:.2f} s")
            client.spin_for(3.0 if label == "cold" else 0.5)  # let the rest of the kernels compile and be cached
            stop(proc)
    finally:
        client.close()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--startup", action="store_true", help="also time sim's cold and warm start (empties the cache)")
    p.add_argument("--no-peer", action="store_true", help="skip LAMMPS' breakdown")
    a = p.parse_args()
    print(f"machine: {os.cpu_count()} cpu(s), load average {os.getloadavg()[0]:.2f}")
    chain(not a.no_peer)
    section_4_6()
    small_builds()
    reorder()
    crossover()
    node_scene()
    if a.startup:
        startup()
    return 0


if __name__ == "__main__":
    from atom_previz.engine.jit import prepare_cache

    prepare_cache()  # before any kernel runs, as every entry point does
    sys.exit(main())
