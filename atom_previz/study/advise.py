"""advise: from a short sweep on one scene, the cheapest (integrator, dt) under an error tolerance.

Cost is force evaluations per simulated second (deterministic, unlike wall time
on a shared machine); error is the max position error over the scene's run
against an rk4 reference; stable_dt is that integrator's stability limit on the
scene (the study's criterion), so dt / stable_dt says how close to failing it is.
"""
from __future__ import annotations

import math

import numpy as np

from . import sweep as sw
from .runner import scene_model

ADVISE_K = (-5, 3)  # dt = tau * 2**k


def _head_on(model) -> bool:
    """Two atoms moving along the line through their centres: their order must not flip."""
    if model.n_atoms != 2 or model.n_bonds:
        return False
    d = model.x0[1] - model.x0[0]
    u = model.v0[1] - model.v0[0]
    return bool(np.linalg.norm(np.cross(d, u)) <= 1e-9 * np.linalg.norm(d) * max(np.linalg.norm(u), 1e-300))


def advise(scene: str, tol: float, executor, steps: int | None = None, k_range=ADVISE_K, log=print) -> dict:
    model = scene_model(scene)  # raises SceneError for a bad scene
    tau = model.tau
    T = (steps if steps is not None else model.steps) * tau
    sdt = sw.sample_dt_for(T, tau)
    grid = sw.dt_grid(tau, *k_range)
    watch = [[0, 1]] if _head_on(model) else []
    tasks = [dict(scene=scene, integrator=i, dt=dt, T=T, sample_dt=sdt, check_dt=tau, watch=watch,
                  tag=("sweep", i, dt)) for i in sw.INTEGRATOR_NAMES for dt in grid]
    h = grid[0] / 8
    ref_base = dict(scene=scene, integrator="rk4", T=T, sample_dt=sdt, check_dt=tau, stop_on_fail=False)
    tasks += [dict(ref_base, dt=h, tag=("ref", 0)), dict(ref_base, dt=2 * h, tag=("ref", 1))]
    log(f"advise: {model.name}, {len(tasks)} runs over dt = {grid[0]:.3g} .. {grid[-1]:.3g}, T = {T:g}")
    res = {}
    for task, r in executor.map(sw.dispatch, tasks, label="advise sweep"):
        res[task["tag"]] = r
    ref = sw.reference_summary(res[("ref", 0)], res[("ref", 1)])
    rows = []
    for i in sw.INTEGRATOR_NAMES:
        for dt in grid:
            r = res[("sweep", i, dt)]
            row = dict(integrator=i, dt=dt, status=r["status"])
            row.update(sw.metrics(r, ref))
            rows.append(row)
    ok = [r for r in rows if r["status"] == "ok" and math.isfinite(r["pos_err"]) and r["pos_err"] <= tol]
    out = dict(integrator=None, dt=None, error=None, stable_dt=None, scene=model.name, tol=tol,
               evals_per_s=None, reference_dt=ref["dt"], reference_error=ref["err_est"], note="")
    if tol < 10 * ref["err_est"]:
        out["note"] = f"tol is close to the reference's own error ({ref['err_est']:.2g})"
    if not ok:
        best = min((r for r in rows if math.isfinite(r["pos_err"])), key=lambda r: r["pos_err"], default=None)
        if best:
            out["note"] = (f"best found: {best['integrator']} dt {best['dt']:.3g} with error {best['pos_err']:.3g}; "
                           "try a larger tol") + ("; " + out["note"] if out["note"] else "")
        return out
    best = min(ok, key=lambda r: (r["evals_per_s"], -r["dt"]))
    integ = best["integrator"]
    pts = [(r["dt"], r["status"]) for r in rows if r["integrator"] == integ]
    lo, hi = sw.grid_limits([p[0] for p in pts], [p[1] for p in pts])
    st = next(iter(executor.map(sw.dispatch, [sw.stability_task(scene, integ, lo, hi, T, tau, 3, tag="stab",
                                                                watch=watch)], label="stability limit")))[1]
    out.update(integrator=integ, dt=best["dt"], error=best["pos_err"], stable_dt=st["stable_dt"],
               evals_per_s=best["evals_per_s"])
    return out
