"""The whole study: sweeps + reference + stability + long runs + maps -> tables and charts.

    from atom_previz.study.study import run_study
    from atom_previz.study.sweep import SweepConfig
    from atom_previz.study.executors import make_executor
    results = run_study(SweepConfig.quick_config(), make_executor(), out="docs/study")
"""
from __future__ import annotations

import csv
import json
import math
import platform
import time
from pathlib import Path

import numpy as np

from atom_previz.engine.integrators import EVALS_PER_STEP, ORDER

from . import sweep as sw
from .runner import ENERGY_GROSS, ENERGY_SECULAR, n_steps, scene_model
from .scenes import approach_scene, bond_omega, linear_slip_speed

LONG_SCENE = "paper_4_1_bond"


def _cost(task) -> float:
    """Rough cost for scheduling the biggest runs first."""
    if task.get("kind") == "stability":
        return 1e9
    m = scene_model(task["scene"])
    return n_steps(task["T"], task["dt"]) * EVALS_PER_STEP[task["integrator"]] * (m.n_atoms + m.n_bonds + 10)


# --------------------------------------------------------------------------- task lists
def sweep_tasks(cfg: sw.SweepConfig):
    tasks, refs = [], []
    for name in cfg.scenes:
        entry = sw.scene_entry(name)
        T, tau = sw.scene_horizon(entry)
        sdt = sw.sample_dt_for(T, tau)
        k_min = entry["quick"] if cfg.quick else entry["k_min"]
        grid = sw.dt_grid(tau, k_min, cfg.k_max)
        for integ in cfg.integrators:
            for dt in grid:
                tasks.append(dict(scene=entry["scene"], integrator=integ, dt=dt, T=T, sample_dt=sdt,
                                  check_dt=tau, watch=entry.get("watch", []), tag=("sweep", name, integ, dt)))
        refs += sw.reference_tasks(entry, grid[0], cfg.ref_factor)
    return tasks, refs


def long_tasks(cfg: sw.SweepConfig):
    """Energy over 10^5 steps on the undamped bond: every integrator at the paper's dt,
    and explicit Euler also at a dt small enough to survive the run."""
    m = scene_model(LONG_SCENE)
    out = []
    n = cfg.long_steps
    for integ in cfg.integrators:
        out.append(dict(scene=LONG_SCENE, integrator=integ, dt=m.tau, T=n * m.tau, sample_dt=n * m.tau / 500,
                        check_dt=n * m.tau / 500, stop_on_fail=False, tag=("long", integ, m.tau)))
    small = m.tau / 100
    out.append(dict(scene=LONG_SCENE, integrator="euler", dt=small, T=n * small, sample_dt=n * small / 500,
                    check_dt=n * small / 500, stop_on_fail=False, tag=("long", "euler", small)))
    return out


def map_tasks(cfg: sw.SweepConfig):
    tau = 0.01
    out = []
    for integ in cfg.map_integrators:
        for k in cfg.map_k:
            dt = tau * 2.0 ** k
            for u in cfg.map_speeds:
                for law in ("nonlinear", "linear"):
                    r = cfg.slip_rest
                    T = max(1.0, 8 * r / u)
                    out.append(dict(scene=approach_scene(u, r, law), integrator=integ, dt=dt, T=T,
                                    check_dt=min(dt, tau / 4), watch=[[0, 1]], energy_checks=32,
                                    tag=("slip", integ, law, dt, u)))
            for u in cfg.tunnel_speeds:
                T = 2.0 / u + 1.0
                out.append(dict(scene=approach_scene(u, None), integrator=integ, dt=dt, T=T,
                                check_dt=min(dt, tau / 4), watch=[[0, 1]], energy_checks=32,
                                tag=("tunnel", integ, dt, u)))
    return out


def _strip(res: dict) -> dict:
    """Map runs need only the outcome."""
    return {k: res[k] for k in ("status", "reason", "steps", "force_evals", "wall", "fail_time")}


# --------------------------------------------------------------------------- study
def run_study(cfg: sw.SweepConfig, executor, out: str | Path | None = "docs/study", charts: bool = True,
              log=print) -> dict:
    t_start = time.perf_counter()
    tasks, refs = sweep_tasks(cfg)
    longs = long_tasks(cfg)
    maps = map_tasks(cfg)
    phase_a = sorted(tasks + refs + longs + maps, key=_cost, reverse=True)
    log(f"study: {len(cfg.scenes)} scenes x {len(cfg.integrators)} integrators, {len(tasks)} sweep runs, "
        f"{len(refs)} reference runs, {len(longs)} long runs, {len(maps)} map runs "
        f"on {executor.name} executor")
    sweep_res, ref_res, long_res, slip_res, tunnel_res = {}, {}, {}, {}, {}
    for task, res in executor.map(sw.dispatch, phase_a, label="runs"):
        tag = task["tag"]
        if tag[0] == "sweep":
            sweep_res[tag[1:]] = res
        elif tag[0] == "ref":
            ref_res[(tag[1], tag[2])] = res
        elif tag[0] == "long":
            long_res[tag[1:]] = res
        elif tag[0] == "slip":
            slip_res[tag[1:]] = _strip(res)
        else:
            tunnel_res[tag[1:]] = _strip(res)

    references = {name: sw.reference_summary(ref_res[(name, 0)], ref_res[(name, 1)]) for name in cfg.scenes}

    # metrics for every sweep point
    rows = []
    for (name, integ, dt), res in sorted(sweep_res.items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][2])):
        row = dict(scene=name, integrator=integ, dt=dt, status=res["status"], reason=res["reason"])
        row.update(sw.metrics(res, references[name]))
        rows.append(row)

    # stability: grid limits, then bisection in the workers
    stab_tasks = []
    for name in cfg.scenes:
        entry = sw.scene_entry(name)
        T, tau = sw.scene_horizon(entry, stability=True)
        for integ in cfg.integrators:
            pts = [(r["dt"], r["status"]) for r in rows if r["scene"] == name and r["integrator"] == integ]
            lo, hi = sw.grid_limits([p[0] for p in pts], [p[1] for p in pts])
            stab_tasks.append(sw.stability_task(entry["scene"], integ, lo, hi, T, tau, cfg.bisections,
                                                tag=(name, integ), watch=entry.get("watch", [])))
    stability = {}
    for task, res in executor.map(sw.dispatch, stab_tasks, label="stability limits"):
        stability[task["tag"]] = res

    # orders
    orders = {}
    for name in cfg.scenes:
        floor = max(sw.ERROR_FLOOR, 10 * references[name]["err_est"])
        for integ in cfg.integrators:
            pts = [r for r in rows if r["scene"] == name and r["integrator"] == integ]
            order, npts = sw.fit_order([r["dt"] for r in pts], [r["pos_err"] for r in pts], floor)
            orders[(name, integ)] = dict(order=order, points=npts, theory=ORDER[integ])

    results = dict(config=cfg, rows=rows, references=references, stability=stability, orders=orders,
                   long=long_res, slip=slip_res, tunnel=tunnel_res, elapsed=time.perf_counter() - t_start,
                   executor=executor.name)
    results["thresholds"] = map_thresholds(results)
    log(f"study: runs finished in {results['elapsed']:.1f} s")
    if out is not None:
        write_outputs(results, Path(out), charts=charts)
        log(f"study: wrote {out}")
    return results


# --------------------------------------------------------------------------- maps
def map_thresholds(results) -> dict:
    """Per (map, integrator[, law], dt): the smallest approach speed that failed, and how."""
    th = {}
    for (integ, law, dt, u), r in results["slip"].items():
        key = ("slip", integ, law, dt)
        if r["status"] != "ok" and (key not in th or u < th[key][0]):
            th[key] = (u, r["status"])
    for (integ, dt, u), r in results["tunnel"].items():
        key = ("tunnel", integ, dt)
        if r["status"] != "ok" and (key not in th or u < th[key][0]):
            th[key] = (u, r["status"])
    return th


# --------------------------------------------------------------------------- outputs
CSV_FIELDS = ("scene", "integrator", "dt", "status", "pos_err", "vel_err", "energy_err", "energy_drift", "mom_err",
              "evals_per_s", "wall_per_s", "steps", "reason")


def _fmt(v, spec=".3g"):
    if v is None:
        return "-"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        return format(v, spec)
    return str(v)


def write_outputs(results: dict, out: Path, charts: bool = True) -> None:
    out.mkdir(parents=True, exist_ok=True)
    rows = results["rows"]
    with open(out / "results.csv", "w", newline="") as f:
        wr = csv.DictWriter(f, fieldnames=CSV_FIELDS, extrasaction="ignore")
        wr.writeheader()
        for r in rows:
            wr.writerow({k: r.get(k, "") for k in CSV_FIELDS})
    with open(out / "summary.csv", "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(["scene", "integrator", "order_measured", "order_theory", "order_points", "stable_dt",
                     "unstable_dt", "failure", "ref_dt", "ref_err_est"])
        for name in results["config"].scenes:
            ref = results["references"][name]
            for integ in results["config"].integrators:
                o = results["orders"][(name, integ)]
                s = results["stability"][(name, integ)]
                wr.writerow([name, integ, _fmt(o["order"], ".3f"), o["theory"], o["points"],
                             _fmt(s["stable_dt"], ".5g"),
                             _fmt(s["unstable_dt"], ".5g"), s["reason"], _fmt(ref["dt"], ".4g"),
                             _fmt(ref["err_est"], ".2e")])
    (out / "results.md").write_text(markdown(results))
    if charts:
        from . import charts as ch

        ch.write_all(results, out)


def markdown(results: dict) -> str:
    cfg = results["config"]
    rows = results["rows"]
    L = []
    L.append("# Speed against accuracy: results\n")
    L.append(f"Generated by `python -m atom_previz study{' --quick' if cfg.quick else ''}` "
             f"({results['executor']} executor, {results['elapsed']:.0f} s on {platform.machine()}, "
             f"{len(results['rows'])} sweep runs). Full grid: `results.csv`; "
             "per scene and integrator: `summary.csv`.\n")
    L.append("**Timing is noisy**: this machine has 2 cores shared with other jobs, so wall time per "
             "simulated second is indicative only. The cost axis of the charts is force evaluations per "
             "simulated second (deterministic); wall time is in the CSV beside it.\n")
    L.append("## Method\n")
    L.append("- ODE: a = (J(x) - m v)/tau + g with J the paper's impulse per tick (Eq. 2-4); dt independent of "
             "tau = 0.01. Each scene runs for its own horizon (scene `steps` x tau), except the chaotic "
             "non-rigid strings (Section 4.6): rk4 at dt and dt/2 part by 0.01 at t = 8 s and by ~6 at t = 40 s, "
             "so their trajectory errors cover the first 8 s (first collision, entanglement); stability runs "
             "always cover the scene's whole run.")
    L.append("- dt sweep: tau x 2^k from far below the paper's 0.01 up to 32 tau (well past every failure).")
    L.append(f"- Reference: rk4 at the finest sweep dt / {cfg.ref_factor}; its own error is estimated as the max "
             "position difference from rk4 at twice that dt (an upper bound: rk4 at 2h). Errors below "
             f"max({sw.ERROR_FLOOR:g}, 10 x that estimate) are not used for orders.")
    L.append("- Errors: max position error over the run (at common sample times, up to 256 per run), final "
             "velocity error, energy error |E(t) - E_ref(t)| / S (S = E0 without gravity), momentum error |P(t) - P0|.")
    L.append(f"- Stability criterion (slip checked every tau, or every step above tau; energy at 256 points per "
             "run): **blowup** = non-finite state or an "
             f"atom faster than max_speed (the engine's SimulationError); **energy** = E - E0 + S above "
             f"{ENERGY_GROSS:g} x S, or its max in the last third of the run above {ENERGY_SECULAR:g} x that of the "
             "first third (unbounded growth), where E is kinetic + bond + contact + gravitational energy and S the "
             "scene's energy scale (its kinetic + bond + contact energy at the start, plus N |g|^2 T^2 / 2 under "
             f"gravity; {_scale_note(cfg)}); **slip** = a bonded pair, or a colliding pair closer than 2, "
             "whose separation turns "
             "by more than 90 degrees between checks (atoms went through each other), or for head-on scenes a sign "
             "change of the separation along its start direction, or a colliding pair never seen in contact whose "
             "straight path between two checks passes within 1 (a skipped collision), or an atom that goes from "
             "in front of a plane to on or behind it between checks (planes are one-sided). Pairs with fixed atoms "
             "count like any other. The largest stable dt is "
             "the largest grid dt "
             f"with every finer one stable, refined by {cfg.bisections} log-bisections.\n")

    L.append("## Reading the results\n")
    L.append("- Orders are fitted on the finest (up to 4) stable points whose error lies between the floor above "
             f"and {sw.ERROR_CEILING:g}; '-' means fewer than 2 such points (explicit Euler on bonded scenes "
             "never gets below 0.1 in the sweep).")
    L.append("- The engine's symplectic Euler (Appendix A: v += j, then c += tick v) produces exactly the positions "
             "of velocity Verlet started from velocity v0 + dt a(x0)/2 (without damping): it differs only in "
             "the start. When the scene starts with zero acceleration (strings at rest length, collisions before "
             "contact) its positions are second order and identical to velocity Verlet's; when it starts "
             "stretched (the bonds of Section 4.1) it is first order.")
    L.append("- Contact makes the force's derivative jump at distance 2 (Eq. 4). The error then depends on where "
             "the contact begins and ends inside a step, so error against dt is erratic and the fitted slopes of "
             "collision scenes (about 1 to 2.5) are envelopes of order about 2, for every method including rk4.")
    L.append("- The criterion detects breakage, not inaccuracy: a collision at a dt so large that it multiplies "
             f"the energy by less than {ENERGY_GROSS:g} once (e.g. the non-aligned collision with an atom at rest at "
             "dt >= 0.08, position error >= 8) is not flagged; the error columns show it. "
             "Map thresholds are grid values (speeds 2^(k/2)).\n")
    L.append("## Per scene: measured order and stability limit\n")
    L.append("| scene | integrator | order (theory) | largest stable dt | fails by | reference dt (err est) |")
    L.append("| --- | --- | --- | --- | --- | --- |")
    for name in cfg.scenes:
        ref = results["references"][name]
        for integ in cfg.integrators:
            o = results["orders"][(name, integ)]
            s = results["stability"][(name, integ)]
            order = f"{o['order']:.2f} ({o['theory']})" if math.isfinite(o["order"]) else f"- ({o['theory']})"
            L.append(f"| {name} | {integ} | {order} | {_fmt(s['stable_dt'], '.4g')} | {s['reason'].split(':')[0]} | "
                     f"{ref['dt']:.3g} ({ref['err_est']:.1e}) |")
    L.append("")
    om = bond_omega()
    if "bond_small_amplitude" in cfg.scenes:
        s = results["stability"][("bond_small_amplitude", "symplectic_euler")]
        if s["stable_dt"]:
            L.append(f"Linear theory for one nonlinear bond at rest length: omega = 2/sqrt(tau) = {om:.3g}, "
                     f"symplectic Euler stable for omega dt < 2, dt < {2 / om:.4g}; the study finds "
                     f"{s['stable_dt']:.4g} on the 1%-stretched bond (omega dt = {om * s['stable_dt']:.3f}).\n")

    L.append("## Cheapest setting per error tolerance (max position error over the run)\n")
    tols = (1e-1, 1e-2, 1e-3, 1e-4)
    L.append("| scene | " + " | ".join(f"tol {t:g}" for t in tols) + " |")
    L.append("| --- |" + " --- |" * len(tols))
    for name in cfg.scenes:
        cells = []
        for tol in tols:
            best = cheapest([r for r in rows if r["scene"] == name], tol)
            cells.append(f"{best['integrator']} dt={best['dt']:.3g} ({best['evals_per_s']:.3g} ev/s)" if best else "-")
        L.append(f"| {name} | " + " | ".join(cells) + " |")
    L.append("")

    L.append("## Energy over 10^5 steps on the undamped bond (Fig. 2)\n")
    L.append("| integrator | dt | steps run | status | max abs(E - E0)/E0 | over first 10% | over last 10% |")
    L.append("| --- | --- | --- | --- | --- | --- | --- |")
    for (integ, dt), r in sorted(results["long"].items()):
        de = np.abs(r["e"] - r["e0"]) / r["e0"]
        n = len(de)
        a, b = de[: max(1, n // 10)].max(), de[-max(1, n // 10):].max()
        L.append(f"| {integ} | {dt:g} | {r['steps']} | {r['status']} | {de.max():.3g} | {a:.3g} | {b:.3g} |")
    L.append("")

    th = results["thresholds"]
    if results["slip"]:
        L.append(f"## Slip-through map: a bond of rest length {cfg.slip_rest:g} (Section 3.2, Fig. 1)\n")
        L.append(f"Two bonded atoms start at rest length and approach head-on at relative speed u. Smallest u "
                 f"that failed (slip, blowup or energy) per dt; '-' = none up to u = {max(cfg.map_speeds):.3g}. "
                 f"Continuous-time theory for the linear bond: slip above u = r sqrt(2/tau) = "
                 f"{linear_slip_speed(cfg.slip_rest):.3g}; the nonlinear bond's barrier is infinite.\n")
        dts = sorted({k[2] for k in results["slip"]})
        L.append("| integrator | law | " + " | ".join(f"dt {d:.3g}" for d in dts) + " |")
        L.append("| --- | --- |" + " --- |" * len(dts))
        for integ in cfg.map_integrators:
            for law in ("nonlinear", "linear"):
                cells = []
                for d in dts:
                    v = th.get(("slip", integ, law, d))
                    cells.append(f"{v[0]:.3g} {v[1]}" if v else "-")
                L.append(f"| {integ} | {law} | " + " | ".join(cells) + " |")
        L.append("")
    if results["tunnel"]:
        L.append("## Collision tunnelling threshold (head-on, Eq. 4)\n")
        L.append("An atom at speed u hits an atom at rest head-on (Fig. 8 setting, start 4 apart). Smallest u that "
                 f"failed per dt ('-' = none up to {max(cfg.tunnel_speeds):.3g}); 'slip' means it passed through.\n")
        dts = sorted({k[1] for k in results["tunnel"]})
        L.append("| integrator | " + " | ".join(f"dt {d:.3g}" for d in dts) + " |")
        L.append("| --- |" + " --- |" * len(dts))
        for integ in cfg.map_integrators:
            cells = []
            for d in dts:
                v = th.get(("tunnel", integ, d))
                cells.append(f"{v[0]:.3g} {v[1]}" if v else "-")
            L.append(f"| {integ} | " + " | ".join(cells) + " |")
        L.append("")
    return "\n".join(L) + "\n"


def _scale_note(cfg) -> str:
    """Which study scenes have S = E0 (those without gravity, above the floor)."""
    heavy = [name for name in cfg.scenes if scene_model(sw.scene_entry(name)["scene"]).gravity.any()]
    if not heavy:
        return "S = E0 on every scene here"
    return f"S = E0 on every scene here but {', '.join(heavy)} (under gravity)"


def cheapest(rows, tol):
    ok = [r for r in rows if r["status"] == "ok" and np.isfinite(r["pos_err"]) and r["pos_err"] <= tol]
    return min(ok, key=lambda r: (r["evals_per_s"], -r["dt"])) if ok else None


def results_json(results) -> str:
    """A compact machine-readable summary (orders, limits) for tools."""
    d = {f"{k[0]}/{k[1]}": dict(order=v["order"], theory=v["theory"],
                                stable_dt=results["stability"][k]["stable_dt"]) for k, v in results["orders"].items()}
    return json.dumps(d, indent=1, default=float)
