"""advise: from a short sweep on one scene, the cheapest (integrator, dt) under an error tolerance.

Cost is force evaluations per simulated second (deterministic, unlike wall time
on a shared machine); error is the max position error over the scene's run
against an rk4 reference; a setting counts only if its run and every finer grid
dt of its integrator passed the study's failure criterion (runner.py: blow-up,
energy rise beyond 99 times the scene's energy scale, slip-through), so the
answer lies inside the stable range. stable_dt is that integrator's stability
limit on the scene, found with the very runs the sweep made (same horizon,
checks and energy samples), so it is never below the recommended dt.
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
    T = (steps if steps is not None else model.steps) * model.dt  # steps of the scene's dt, as run counts them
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
    # only the contiguous stable range of each integrator (every finer grid dt stable too)
    limit = {}
    for i in sw.INTEGRATOR_NAMES:
        mine = [r for r in rows if r["integrator"] == i]
        limit[i] = sw.grid_limits([r["dt"] for r in mine], [r["status"] for r in mine])
    ok = [r for r in rows if r["status"] == "ok" and math.isfinite(r["pos_err"]) and r["pos_err"] <= tol
          and limit[r["integrator"]][0] is not None and r["dt"] <= limit[r["integrator"]][0]]
    out = dict(integrator=None, dt=None, error=None, stable_dt=None, scene=model.name, tol=tol,
               evals_per_s=None, reference_dt=ref["dt"], reference_error=ref["err_est"], note="",
               best=None, apply=None)
    if tol < 10 * ref["err_est"]:
        out["note"] = f"tol is close to the reference's own error ({ref['err_est']:.2g})"
    if not ok:
        out["note"] = _why_none(rows, ref, tol, grid) + ("; " + out["note"] if out["note"] else "")
        best = min((r for r in rows if math.isfinite(r["pos_err"])), key=lambda r: r["pos_err"], default=None)
        if best:
            out["best"] = {k: best[k] for k in ("integrator", "dt", "pos_err", "pos_err_t", "pos_err_atom")}
        return out
    best = min(ok, key=lambda r: (r["evals_per_s"], -r["dt"]))
    integ = best["integrator"]
    lo, hi = limit[integ]
    st = next(iter(executor.map(sw.dispatch, [sw.stability_task(scene, integ, lo, hi, T, tau, 3, tag="stab",
                                                                watch=watch, sample_dt=sdt)],
                                label="stability limit")))[1]
    if st["stable_dt"] is None or st["stable_dt"] < best["dt"]:  # the same runs as the sweep's: cannot happen
        raise RuntimeError(f"advise: stability search found {st['stable_dt']} below the swept stable dt {best['dt']}")
    out.update(integrator=integ, dt=best["dt"], error=best["pos_err"], stable_dt=st["stable_dt"],
               stable_note=st.get("reason", ""), evals_per_s=best["evals_per_s"],
               apply=apply_text(scene, integ, best["dt"], steps))
    return out


def apply_text(scene, integrator: str, dt: float, steps=None) -> str:
    """How to use the answer: the run/sim flags, or the scene keys."""
    name = scene if isinstance(scene, str) else "SCENE"
    more = f" --steps {steps}" if steps is not None else ""
    return (f"python -m atom_previz run {name} --integrator {integrator} --dt {dt!r}{more} "
            f"(or write `integrator: {integrator}` and `dt: {dt!r}` in the scene file, which `sim` uses too)")


def _why_none(rows, ref, tol, grid) -> str:
    """Why no setting met tol: the reference failed, every run failed, or the smallest error is above tol."""
    if ref["status"] != "ok":
        return f"the rk4 reference itself failed ({ref['status']}): no error can be measured"
    finite = [r for r in rows if math.isfinite(r["pos_err"])]
    if not finite:
        failed = sorted({r["status"] for r in rows})
        return (f"every run in the sweep (dt {grid[0]:.3g} .. {grid[-1]:.3g}) failed the criterion "
                f"({', '.join(failed)}): try --steps to shorten the run or a scene change")
    b = min(finite, key=lambda r: r["pos_err"])
    if b["pos_err"] <= tol:
        return (f"{b['integrator']} dt {b['dt']:.3g} meets tol ({b['pos_err']:.3g}), but a finer dt of "
                f"{b['integrator']} failed the criterion, so it is not inside a stable range")
    return (f"the smallest error reached is {b['pos_err']:.3g} > tol {tol:g} ({b['integrator']} dt {b['dt']:.3g}, "
            f"at t = {b['pos_err_t']:.6g} on atom {b['pos_err_atom']}); the finest dt swept is {grid[0]:.3g}: "
            f"try a larger tol or a shorter run (--steps)")
