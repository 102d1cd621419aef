"""One run of the study: a scene, an integrator and a dt, watched while it runs.

A task is a plain dict (picklable, so an executor can ship it to a process or
a Dask worker); `run(task)` returns a plain dict. The engine is used only
through its public API (World.step, energy, momentum, force_evaluations).

While the run goes, every `check_dt` of simulated time (or every step when
dt is larger) the runner applies the study's failure criterion:

  blowup   the engine raised SimulationError (non-finite state, or an atom
           faster than the scene's max_speed);
  energy   (checked ENERGY_CHECKS times per run, at the trajectory samples)
           measured on the shifted energy E~(t) = E(t) - E0 + S, where S is the
           scene's energy scale (energy_scale: its internal energy at the start,
           plus what gravity gives a free fall over the run, never below a floor),
           so the criterion reads the same on any scene, with or without gravity
           and wherever its origin is: E~ grew beyond ENERGY_GROSS times S (the
           energy rose by more than 99 S), or the largest E~ over the last third
           of the run exceeds ENERGY_SECULAR times the largest over the first
           third (growth that does not stop: bounded oscillation is allowed).
           Without gravity and above the floor S = E0, so E~ = E;
  slip     an atom went through a plane or another atom between two checks
           (engine/slips.py, the criteria `run` and `sim` warn with): a bonded
           pair or a colliding pair closer than 2 whose separation turned by
           more than 90 degrees, a colliding pair whose straight path passed
           within one radius, a moving atom from in front of a plane to behind
           it, or a declared `watch` pair (head-on scenes) whose separation
           changed sign along its initial direction.

Time spent inside World.step is measured separately from the checks.
"""
from __future__ import annotations

import math
import time

import numpy as np

ENERGY_GROSS = 100.0
ENERGY_SECULAR = 2.0
ENERGY_CHECKS = 256
# the energy scale's floor per atom: a linear bond stretched by 1/100 of a radius, (0.01)^2 / (2 tau)
ENERGY_FLOOR_STRETCH = 0.01


def energy_scale(world, T: float) -> float:
    """S: kinetic + bond + contact energy at the start, plus N |g|^2 T^2 / 2 (the kinetic energy gravity
    gives N atoms falling freely for T), at least N ENERGY_FLOOR_STRETCH^2 / (2 tau). Without gravity
    and above the floor it is world.energy() itself, to the bit."""
    m = world.model
    terms = world.energy_terms()
    internal = world.energy() - terms["gravity"]  # E0 - 0.0 == E0 exactly without gravity
    g2 = float(m.gravity @ m.gravity)
    fall = 0.5 * m.n_atoms * g2 * T * T if g2 else 0.0
    floor = m.n_atoms * ENERGY_FLOOR_STRETCH ** 2 / (2.0 * m.tau)
    return max(internal + fall if fall else internal, floor)

_MODEL_CACHE: dict = {}


def scene_model(scene):
    """A Model from a packaged scene name, a path, or a scene dict (cached per process)."""
    from atom_previz.engine import build_model, load_scene

    if isinstance(scene, dict):
        key = repr(sorted(scene.items(), key=lambda kv: kv[0]))
        if key not in _MODEL_CACHE:
            _MODEL_CACHE[key] = build_model(scene, scene.get("name", "<study scene>"))
        return _MODEL_CACHE[key]
    if scene not in _MODEL_CACHE:
        _MODEL_CACHE[scene] = load_scene(scene)
    return _MODEL_CACHE[scene]


def _apply_overrides(model, ov: dict):
    """bond_law: nonlinear|linear for every bond; x0 / v0 arrays."""
    ch = {}
    if "bond_law" in ov:
        code = 0 if ov["bond_law"] == "nonlinear" else 1
        law = np.full(model.n_bonds, code, dtype=np.int8)
        law.setflags(write=False)
        ch["bond_law"] = law
    if "max_speed" in ov:
        ch["max_speed"] = float(ov["max_speed"])
    return model.replace(**ch) if ch else model


def n_steps(T: float, dt: float) -> int:
    return max(1, int(round(T / dt)))


def run(task: dict) -> dict:
    """Run one task; see the module docstring. Keys of task:

    scene, integrator, dt, T (simulated time), sample_dt (trajectory samples,
    None = no trajectory), check_dt (criterion checks), overrides (dict),
    watch ([[i, k], ...] pairs whose order along their initial separation must
    not flip), stop_on_fail (default True), tag (returned as is).
    """
    from atom_previz.engine import SimulationError, World
    from atom_previz.engine.slips import first_slip, listed_pairs

    model = _apply_overrides(scene_model(task["scene"]), task.get("overrides", {}))
    dt = float(task["dt"])
    T = float(task["T"])
    w = World(model, integrator=task["integrator"], dt=dt)
    total = n_steps(T, dt)
    check_stride = max(1, int(round(task.get("check_dt", model.tau) / dt)))
    sample_dt = task.get("sample_dt")
    sample_stride = None
    if sample_dt:
        sample_stride = max(1, int(round(sample_dt / dt)))
        sample_stride = max(check_stride, (sample_stride // check_stride) * check_stride)
    # the energy criterion is checked at most ENERGY_CHECKS times per run (energy costs
    # far more than the slip test), always at the trajectory samples
    n_energy = task.get("energy_checks", ENERGY_CHECKS)
    energy_stride = sample_stride or max(check_stride, (n_steps(T / n_energy, dt) // check_stride) * check_stride)
    stop_on_fail = task.get("stop_on_fail", True)

    watch = np.asarray(task.get("watch", []), dtype=np.int64).reshape(-1, 2)
    x0 = w.state.x.copy()
    watch_dir = x0[watch[:, 1]] - x0[watch[:, 0]] if watch.size else None

    e0 = w.energy()
    p0 = w.momentum().copy()
    e_ref = energy_scale(w, T)
    shift = e_ref - e0  # 0.0 without gravity above the floor: then the criterion reads E itself
    third = T / 3.0
    emax_first = e0 + shift
    emax_last = -math.inf
    emax = e0
    status, reason, fail_time = "ok", "", None

    ts, xs, es, ps = [], [], [], []
    if sample_stride:
        ts.append(0.0)
        xs.append(x0.copy())
        es.append(e0)
        ps.append(p0.copy())

    wall = 0.0
    done = 0
    x_prev = x0.copy()
    prev_pairs = listed_pairs(w)
    while done < total:
        k = min(check_stride, total - done)
        t0 = time.perf_counter()
        try:
            w.step(k)
        except SimulationError as e:
            wall += time.perf_counter() - t0
            done = w.state.step
            status, reason, fail_time = "blowup", str(e).split(";")[0], e.step * dt
            break
        wall += time.perf_counter() - t0
        done += k
        x = w.state.x
        t = done * dt
        failed = ""
        e = None
        if done % energy_stride == 0 or done == total:
            e = w.energy()
            emax = max(emax, e)
            es_ = e + shift
            if t <= third + 1e-12:
                emax_first = max(emax_first, es_)
            if t >= 2 * third - 1e-12:
                emax_last = max(emax_last, es_)
            if not math.isfinite(e) or es_ > ENERGY_GROSS * e_ref:
                failed = f"energy grew {es_ / e_ref:.3g}x its scale (bound {ENERGY_GROSS:g}x)"
                status = "energy"
        if not failed:
            pairs = listed_pairs(w)
            slip = first_slip(w, x_prev, x, watch, watch_dir, pairs=pairs, prev_pairs=prev_pairs)
            prev_pairs = pairs
            if slip is not None:
                failed = slip.reason
                status = "slip"
        if failed and fail_time is None:
            reason, fail_time = failed, t
            if stop_on_fail:
                break
        x_prev[:] = x
        if sample_stride and done % sample_stride == 0:
            ts.append(t)
            xs.append(x.copy())
            es.append(e if e is not None else w.energy())
            ps.append(w.momentum().copy())

    if (status == "ok" and emax_last > ENERGY_SECULAR * max(emax_first, 1e-300)
            and emax_last > (e0 + shift) * (1 + 1e-9)):
        status = "energy"
        reason = (f"energy keeps growing: max over last third {emax_last / e_ref:.3g}x its scale, "
                  f"over first third {emax_first / e_ref:.3g}x")
        fail_time = T
    steps = w.state.step
    scene = task["scene"] if isinstance(task["scene"], str) else task["scene"].get("name")
    out = dict(tag=task.get("tag"), scene=scene,
               integrator=task["integrator"], dt=dt, T=T, status=status, reason=reason, fail_time=fail_time,
               steps=steps, force_evals=w.force_evaluations, wall=wall,
               sim_time=steps * dt, e0=e0, e_scale=e_ref, emax=emax, p0=p0, v_final=w.state.v.copy(),
               x_final=w.state.x.copy())
    if sample_stride:
        out.update(t=np.array(ts), x=np.array(xs), e=np.array(es), p=np.array(ps))
    return out
