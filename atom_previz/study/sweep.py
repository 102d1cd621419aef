"""Sweeps over integrators and dt, the reference, the metrics, stability limits, orders.

    cfg = SweepConfig.quick()   # or SweepConfig.full()
    res = run_study(cfg, executor)

All runs go through an executor (executors.py), so the same sweep runs on a
local process pool or a Dask cluster.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from atom_previz.engine.integrators import NAMES as INTEGRATOR_NAMES  # the integrator table (integrators.METHODS)

from .runner import run, scene_model
from .scenes import K_MAX, QUICK_SCENES, STUDY_SCENES

# floor under which an error is the reference's or round-off, not the method's
ERROR_FLOOR = 1e-10
# above this (in units of an atom's radius) an error is no longer asymptotic
ERROR_CEILING = 0.1


@dataclass
class SweepConfig:
    scenes: tuple = QUICK_SCENES
    integrators: tuple = INTEGRATOR_NAMES
    quick: bool = True
    k_max: int = K_MAX
    ref_factor: int = 8  # reference dt = finest sweep dt / ref_factor
    bisections: int = 6  # refinements of each stability limit (factor 2**(1/2**n))
    long_steps: int = 100_000  # energy-drift runs
    map_speeds: tuple = ()  # approach speeds of the slip-through map
    tunnel_speeds: tuple = ()  # approach speeds of the tunnelling map
    map_k: tuple = ()
    map_integrators: tuple = INTEGRATOR_NAMES
    slip_rest: float = 0.2
    extra: dict = field(default_factory=dict)

    @classmethod
    def quick_config(cls, scenes=None):
        return cls(scenes=tuple(scenes or QUICK_SCENES), quick=True, ref_factor=4, bisections=3,
                   long_steps=20_000, map_speeds=tuple(2.0 ** np.arange(-1, 7, 2)),
                   tunnel_speeds=tuple(2.0 ** np.arange(2, 11, 2)), map_k=(-4, -2, 0, 2),
                   map_integrators=("symplectic_euler",))

    @classmethod
    def full_config(cls, scenes=None):
        return cls(scenes=tuple(scenes or STUDY_SCENES), quick=False, ref_factor=8, bisections=6,
                   long_steps=100_000, map_speeds=tuple(2.0 ** np.arange(-2, 7.01, 0.5)),
                   tunnel_speeds=tuple(2.0 ** np.arange(0, 10.01, 0.5)),
                   map_k=tuple(range(-7, 4)), map_integrators=INTEGRATOR_NAMES)


def scene_entry(name: str) -> dict:
    if name in STUDY_SCENES:
        return dict(STUDY_SCENES[name], name=name)
    # any other packaged scene or file: treated as non-smooth, a modest sweep
    return dict(scene=name, smooth=False, k_min=-5, quick=-3, name=name)


def scene_horizon(entry: dict, stability: bool = False) -> tuple[float, float]:
    """(T, tau): the trajectory horizon (entry `steps` or the scene's), or the scene's full run."""
    m = scene_model(entry["scene"])
    steps = m.steps if stability else entry.get("steps", m.steps)
    return steps * m.tau, m.tau


def sample_dt_for(T: float, tau: float, max_samples: int = 256) -> float:
    """tau * 2**m, the smallest such interval with at most max_samples samples over T."""
    m = 0
    while T / (tau * 2 ** m) > max_samples:
        m += 1
    return tau * 2 ** m


def dt_grid(tau: float, k_min: int, k_max: int) -> list[float]:
    return [tau * 2.0 ** k for k in range(k_min, k_max + 1)]


# --------------------------------------------------------------------------- reference
def reference_tasks(entry: dict, finest: float, factor: int) -> list[dict]:
    T, tau = scene_horizon(entry)
    sdt = sample_dt_for(T, tau)
    h = finest / factor
    base = dict(scene=entry["scene"], integrator="rk4", T=T, sample_dt=sdt, check_dt=max(tau, h),
                stop_on_fail=False)
    return [dict(base, dt=h, tag=("ref", entry["name"], 0)), dict(base, dt=2 * h, tag=("ref", entry["name"], 1))]


def reference_summary(fine: dict, coarse: dict) -> dict:
    """The reference (rk4 at h) and its error estimated against rk4 at 2h."""
    n = min(len(fine["t"]), len(coarse["t"]))
    est = float(np.max(np.linalg.norm(fine["x"][:n] - coarse["x"][:n], axis=2))) if n else math.nan
    return dict(dt=fine["dt"], dt2=coarse["dt"], t=fine["t"], x=fine["x"], e=fine["e"], p=fine["p"],
                v_final=fine["v_final"], e0=fine["e0"], status=fine["status"], err_est=est,
                sample_dt=float(fine["t"][1] - fine["t"][0]) if len(fine["t"]) > 1 else fine["T"])


# --------------------------------------------------------------------------- metrics
def metrics(res: dict, ref: dict) -> dict:
    """Trajectory, final-velocity, energy and momentum errors of one run against the reference."""
    out = dict(pos_err=math.nan, vel_err=math.nan, energy_err=math.nan, mom_err=math.nan)
    T = res["T"]
    cost = dict(evals_per_s=res["force_evals"] / T, wall_per_s=res["wall"] / max(res["sim_time"], 1e-300),
                steps=res["steps"])
    out.update(cost)
    if res["status"] != "ok" or ref["status"] != "ok":
        return out
    sdt = ref["sample_dt"]
    idx = np.rint(res["t"] / sdt).astype(np.int64)
    keep = idx < len(ref["t"])
    idx = idx[keep]
    xr = ref["x"][idx]
    dist = np.linalg.norm(res["x"][keep] - xr, axis=2)
    out["pos_err"] = float(np.max(dist))
    at_sample, at_atom = np.unravel_index(int(np.argmax(dist)), dist.shape)
    out["pos_err_t"], out["pos_err_atom"] = float(res["t"][keep][at_sample]), int(at_atom)  # where it is largest
    out["vel_err"] = float(np.max(np.linalg.norm(res["v_final"] - ref["v_final"], axis=1)))
    e0 = max(abs(ref.get("e_scale", ref["e0"])), 1e-300)  # the energy scale (runner.energy_scale): E0 without gravity
    out["energy_err"] = float(np.max(np.abs(res["e"][keep] - ref["e"][idx])) / e0)
    out["energy_drift"] = float(np.max(np.abs(res["e"] - res["e0"])) / e0)
    out["mom_err"] = float(np.max(np.linalg.norm(res["p"] - res["p0"], axis=1)))
    return out


def fit_order(dts, errs, floor: float) -> tuple[float, int]:
    """Slope of log(error) over log(dt) on the finest asymptotic points (3-4 of them).

    Points count when the run was stable and floor < error < ERROR_CEILING.
    Returns (order, number of points used); (nan, n) when fewer than 2.
    """
    pts = sorted((d, e) for d, e in zip(dts, errs) if np.isfinite(e) and floor < e < ERROR_CEILING)
    # consecutive from the finest end
    pts = pts[:4]
    if len(pts) < 2:
        return math.nan, len(pts)
    x = np.log([p[0] for p in pts])
    y = np.log([p[1] for p in pts])
    slope = float(np.polyfit(x, y, 1)[0])
    return slope, len(pts)


# --------------------------------------------------------------------------- stability
def stability_task(scene, integrator, lo, hi, T, tau, bisections, tag=None, overrides=None, watch=None,
                   sample_dt=None):
    """sample_dt: check the energy at the samples a sweep run takes (as it did), not at ENERGY_CHECKS points."""
    t = dict(kind="stability", scene=scene, integrator=integrator, lo=lo, hi=hi, T=T, check_dt=tau,
             bisections=bisections, tag=tag, overrides=overrides or {}, watch=watch or [])
    if sample_dt:
        t["sample_dt"] = sample_dt
    return t


def run_stability(task: dict) -> dict:
    """Bisect (in log dt) between a stable lo and an unstable hi; the largest stable dt found.

    If lo is None, halve from hi until stable (at most `max_halvings` times, default
    4: the limit is then reported as below hi / 16); if hi is None, double from lo
    until unstable (at most `max_doublings` times, default 3, and while the run keeps
    at least 4 steps); if none fails, the limit is reported as "none up to" that dt.
    """
    def probe(dt):
        r = run(dict(scene=task["scene"], integrator=task["integrator"], dt=dt, T=task["T"],
                     check_dt=task["check_dt"], overrides=task.get("overrides", {}), watch=task.get("watch", []),
                     sample_dt=task.get("sample_dt")))
        return r["status"] == "ok", r

    lo, hi = task["lo"], task["hi"]
    fail = None
    if lo is not None and task.get("verify", True):
        ok, r = probe(lo)  # the sweep may have used a shorter horizon
        if not ok:
            lo, hi, fail = None, lo, r
    if hi is None:
        for _ in range(task.get("max_doublings", 3)):
            if 2 * lo > task["T"] / 4:  # keep at least 4 steps in the run
                break
            ok, r = probe(2 * lo)
            if not ok:
                hi, fail = 2 * lo, r
                break
            lo = 2 * lo
        if hi is None:
            return dict(tag=task["tag"], stable_dt=lo, unstable_dt=None,
                        reason=f"none: no failure up to dt {lo:.3g}")
    if lo is None:
        for _ in range(task.get("max_halvings", 4)):
            ok, r = probe(hi / 2)
            if ok:
                lo = hi / 2
                break
            hi, fail = hi / 2, r
        else:
            return dict(tag=task["tag"], stable_dt=None, unstable_dt=hi, reason=fail["reason"] if fail else "")
    for _ in range(task["bisections"]):
        mid = math.sqrt(lo * hi)
        ok, r = probe(mid)
        if ok:
            lo = mid
        else:
            hi, fail = mid, r
    if fail is None:
        _, fail = probe(hi)
    return dict(tag=task["tag"], stable_dt=lo, unstable_dt=hi, reason=f"{fail['status']}: {fail['reason']}")


def grid_limits(dts, statuses):
    """(largest dt with every finer grid dt stable, next grid dt) from a sorted grid."""
    lo = hi = None
    for d, s in sorted(zip(dts, statuses)):
        if s == "ok":
            lo = d
        else:
            hi = d
            break
    return lo, hi


def dispatch(task):
    """Entry point for executors: one function for every kind of task."""
    from atom_previz.engine.jit import prepare_cache

    prepare_cache()  # a worker process is an entry point too (once per process)
    if task.get("kind") == "stability":
        return run_stability(task)
    return run(task)
