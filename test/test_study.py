"""Speed against accuracy: the quick study, convergence orders, energy behaviour,
the stability limit against linear theory, slip-through detection, and the Dask path.

Timing is printed by the study, never asserted here.
"""
from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from atom_previz import cli
from atom_previz.engine.integrators import ORDER
from atom_previz.study import runner
from atom_previz.study.executors import DaskExecutor, SerialExecutor
from atom_previz.study.scenes import approach_scene
from atom_previz.study.sweep import dispatch

TAU = 0.01
SMOOTH = ("bond_damped", "bond_small_amplitude", "bond")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """`study --quick` through the CLI, as a user runs it; returns its output folder."""
    out = tmp_path_factory.mktemp("study")
    assert cli.main(["study", "--quick", "--out", str(out)]) == 0
    return out


def _summary(out):
    with open(out / "summary.csv") as f:
        return {(r["scene"], r["integrator"]): r for r in csv.DictReader(f)}


def test_quick_study_writes_charts_and_tables(quick):
    for name in ("results.md", "results.csv", "summary.csv", "pareto.png", "convergence.png", "energy_drift.png",
                 "stability.png", "slip_map.png", "tunnel_map.png"):
        assert (quick / name).stat().st_size > 0, name
    md = (quick / "results.md").read_text()
    assert "Reference: rk4" in md and "Stability criterion" in md and "noisy" in md
    with open(quick / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert {r["integrator"] for r in rows} == {"euler", "symplectic_euler", "velocity_verlet", "rk4"}
    ok = [r for r in rows if r["status"] == "ok"]
    # cost is measured in the same run as the error, and momentum is conserved (Newton's third law)
    assert all(float(r["evals_per_s"]) > 0 and r["wall_per_s"] != "" for r in ok)
    assert max(float(r["mom_err"]) for r in ok) < 1e-9


def test_convergence_orders_on_smooth_scenes(quick):
    """Measured orders on scenes without contact are within 0.3 of the classical ones.

    Explicit Euler on the undamped paper bond (stretched 4 -> 2) leaves the asymptotic
    range only below dt ~ 1e-5 (the full study reaches it), so there the quick sweep
    has no asymptotic points and the bond counts for the other three methods.
    """
    s = _summary(quick)
    checked = 0
    for scene in SMOOTH:
        for integ, theory in ORDER.items():
            row = s[(scene, integ)]
            if scene == "bond" and integ == "euler":
                continue
            order = float(row["order_measured"])
            assert abs(order - theory) <= 0.3, (scene, integ, order, theory)
            checked += 1
    assert checked == 11


def test_symplectic_euler_stability_limit_matches_linear_theory(quick):
    """One nonlinear bond near its rest length: coefficient (d^2 - r^2)/d has slope 2 at d = r,
    the impulse is per tick tau, so each atom's acceleration is 2 (d - r)/tau and the
    separation obeys d'' = -4 (d - r)/tau (reduced mass 1/2): omega = 2/sqrt(tau).
    Symplectic Euler is stable for omega dt < 2."""
    omega = math.sqrt(4.0 / TAU)
    theory = 2.0 / omega
    found = float(_summary(quick)[("bond_small_amplitude", "symplectic_euler")]["stable_dt"])
    assert abs(found / theory - 1.0) < 0.10, (found, theory)


def _energy_series(integrator, dt, steps):
    r = runner.run(dict(scene="paper_4_1_bond", integrator=integrator, dt=dt, T=steps * dt,
                        sample_dt=steps * dt / 200, check_dt=steps * dt / 200, stop_on_fail=False))
    assert r["steps"] == steps and r["status"] in ("ok", "energy"), r["reason"]
    return (r["e"] - r["e0"]) / r["e0"]


def test_euler_gains_energy_symplectic_methods_stay_bounded_over_1e5_steps():
    n = 100_000
    for integ in ("symplectic_euler", "velocity_verlet"):
        de = np.abs(_energy_series(integ, TAU, n))
        first, last = de[1:21].max(), de[-20:].max()
        assert de.max() < 0.25, (integ, de.max())
        assert last < 1.1 * first + 1e-12, (integ, first, last)  # bounded: no secular growth
    # explicit Euler (Eq. 1 as printed) at the paper's dt blows up long before 1e5 steps; at
    # tau/100 it survives, and its energy grows steadily
    de = _energy_series("euler", TAU / 100, n)
    assert de[-1] > 0.05
    quarters = [de[i * 50:(i + 1) * 50].max() for i in range(4)]
    assert quarters == sorted(quarters), quarters


def _approach(u, rest, law, dt=1e-4):
    return runner.run(dict(scene=approach_scene(u, rest, law), integrator="symplectic_euler", dt=dt,
                           T=max(1.0, 8 * rest / u), check_dt=TAU / 4, watch=[[0, 1]]))


def test_linear_bond_lets_atoms_slip_through_nonlinear_does_not():
    """Section 3.2: bond at rest length 0.2, atoms approaching head-on at relative speed u.
    A linear bond's barrier at d = 0 is r^2/(2 tau): slip above u = r sqrt(2/tau)."""
    r = 0.2
    uc = r * math.sqrt(2.0 / TAU)
    assert _approach(0.8 * uc, r, "linear")["status"] == "ok"
    slipped = _approach(1.2 * uc, r, "linear")
    assert slipped["status"] == "slip", slipped["reason"]
    assert _approach(1.2 * uc, r, "nonlinear")["status"] == "ok"


def test_dask_executor_matches_serial_and_drives_advise(capsys):
    distributed = pytest.importorskip("distributed")
    tasks = [dict(scene="paper_4_3_headon_rest", integrator=i, dt=dt, T=3.0, sample_dt=0.04, check_dt=TAU, tag=(i, dt))
             for i in ("symplectic_euler", "rk4") for dt in (0.005, 0.02)]
    serial = {t["tag"]: r for t, r in SerialExecutor(progress=False).map(dispatch, tasks)}
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp",
                                  dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://")
        ex = DaskExecutor(address, progress=False)
        try:
            remote = {t["tag"]: r for t, r in ex.map(dispatch, tasks)}
        finally:
            ex.close()
        assert remote.keys() == serial.keys()
        for k in serial:
            np.testing.assert_array_equal(remote[k]["x"], serial[k]["x"])
            assert remote[k]["force_evals"] == serial[k]["force_evals"]
        capsys.readouterr()
        assert cli.main(["advise", "paper_4_3_headon_rest", "--tol", "0.01", "--json", "--dask", address]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert {"integrator", "dt", "error", "stable_dt"} <= rec.keys()
    assert rec["error"] <= 0.01 and rec["stable_dt"] >= rec["dt"]


def test_advise_reports_unreachable_tolerance_and_bad_scene(capsys):
    assert cli.main(["advise", "no_such_scene", "--tol", "0.1", "--serial"]) == 2
    assert "no such scene" in capsys.readouterr().err
    assert cli.main(["advise", "paper_4_1_bond", "--tol", "-1"]) == 2


FALL = "gravity: [0, 0, -1]\nsteps: 200\natoms:\n  positions: [[0, 0, 0], [5, 0, 0]]\n"
CHAIN = ("gravity: [0, 0, -1]\nsteps: 200\ncomponents:\n  - name: chain\n"
         "    string: {count: 6, start: [0, 0, 0], step: [2, 0, 0]}\n    bonds: {nearest: 1}\n"
         "    atom_velocities: {-1: [0, 0, 1.5]}\n")
BOX = ("steps: 200\ncomponents:\n  - name: box\n    block: {counts: [3, 3, 3], start: [0, 0, 0], spacing: 2}\n"
       "    bonds: {within: 3}\n")


def _advise(capsys, path, tol, *more):
    capsys.readouterr()
    code = cli.main(["advise", str(path), "--tol", str(tol), "--serial", "--json", *more])
    return code, json.loads(capsys.readouterr().out)


def test_advise_free_fall_finds_velocity_verlet_exact(tmp_path, capsys):
    (tmp_path / "fall.yaml").write_text(FALL)
    code, rec = _advise(capsys, tmp_path / "fall.yaml", 1e-6)
    # constant acceleration: velocity Verlet is exact at any dt, so the coarsest swept dt wins
    assert code == 0 and rec["integrator"] == "velocity_verlet" and rec["dt"] == 0.08, rec
    assert rec["error"] < 1e-9 and rec["stable_dt"] >= rec["dt"]
    assert "--integrator velocity_verlet --dt 0.08" in rec["apply"] and "dt: 0.08" in rec["apply"]
    capsys.readouterr()
    assert cli.main(["advise", str(tmp_path / "fall.yaml"), "--tol", "1e-6", "--serial"]) == 0
    out = capsys.readouterr().out
    assert "use integrator velocity_verlet with dt 0.08" in out and "apply: python -m atom_previz run " in out


@pytest.mark.parametrize("scene", [CHAIN, BOX], ids=["swinging_chain_under_gravity", "resting_box"])
def test_advise_answers_within_its_own_stability_limit(tmp_path, capsys, scene):
    """The advice, checked outside advise: its integrator and dt run the scene stably (the study's criterion) and
    stay within tol of an rk4 run at a sixteenth of the scene's tau, at every tau of the run."""
    from atom_previz.engine import World, load_scene
    from atom_previz.study.sweep import dispatch

    (tmp_path / "s.yaml").write_text(scene)
    model = load_scene(tmp_path / "s.yaml")
    T = model.steps * model.dt
    ref = World(model, integrator="rk4", dt=model.tau / 16)
    ref_x = []
    for _ in range(model.steps):
        ref.step(16)
        ref_x.append(ref.state.x.copy())
    for tol in (0.01, 1.0):
        code, rec = _advise(capsys, tmp_path / "s.yaml", tol)
        assert code == 0 and rec["integrator"], rec
        r = dispatch(dict(scene=str(tmp_path / "s.yaml"), integrator=rec["integrator"], dt=rec["dt"], T=T,
                          check_dt=model.tau))
        assert r["status"] == "ok", r["reason"]
        w = World(model, integrator=rec["integrator"], dt=rec["dt"])
        per_tau = model.tau / rec["dt"]
        errors = []
        for k in range(1, model.steps + 1):
            w.step(int(round(k * per_tau)) - w.state.step)
            if abs(w.state.time - k * model.tau) < 1e-9:  # compare where both have a state
                errors.append(float(np.abs(w.state.x - ref_x[k - 1]).max()))
        assert errors and max(errors) <= tol, (rec, max(errors))


def test_advise_says_why_nothing_meets_the_tolerance(capsys):
    code, rec = _advise(capsys, "paper_4_1_bond", 1e-15, "--steps", "100")
    assert code == 1 and rec["integrator"] is None
    b = rec["best"]
    assert b["pos_err"] > 1e-15 and b["integrator"] in ("rk4", "velocity_verlet")
    assert f"the smallest error reached is {b['pos_err']:.3g} > tol 1e-15" in rec["note"]
    assert f"at t = {b['pos_err_t']:.6g} on atom {b['pos_err_atom']}" in rec["note"]


def test_committed_study_velocity_verlet_never_less_accurate_than_symplectic_euler():
    """The README's reading of docs/study/results.csv (the full study's output): at every dt where both ran
    stably, velocity Verlet's max position error is at most symplectic Euler's (to 0.01% for round-off)."""
    from pathlib import Path

    rows = list(csv.DictReader(open(Path(__file__).resolve().parent.parent / "docs" / "study" / "results.csv")))
    by = {(r["scene"], r["integrator"], r["dt"]): r for r in rows}
    pairs = [(r, by[(r["scene"], "symplectic_euler", r["dt"])]) for r in rows
             if r["integrator"] == "velocity_verlet" and (r["scene"], "symplectic_euler", r["dt"]) in by]
    pairs = [(vv, se) for vv, se in pairs if vv["status"] == se["status"] == "ok" and vv["pos_err"] and se["pos_err"]]
    assert len(pairs) > 100
    worse = [(vv["scene"], vv["dt"]) for vv, se in pairs if float(vv["pos_err"]) > 1.0001 * float(se["pos_err"])]
    assert not worse, worse


def test_advise_covers_planes_and_fixed_atoms(tmp_path, capsys):
    """The study's drape_on_floor scene (a rope on a fixed rod, its ends on a floor plane): advise answers
    inside its stability limit, and the scene is the full study's."""
    import yaml

    from atom_previz.study.scenes import STUDY_SCENES, drape_scene
    from atom_previz.study.sweep import scene_entry

    assert scene_entry("drape_on_floor")["scene"] == drape_scene() and "drape_on_floor" in STUDY_SCENES
    m = runner.scene_model(drape_scene())
    assert m.fixed.any() and m.plane_point.shape[0] == 1
    (tmp_path / "drape.yaml").write_text(yaml.safe_dump(drape_scene()))
    code, rec = _advise(capsys, tmp_path / "drape.yaml", 0.1, "--steps", "200")  # through the floor contact
    assert code == 0 and rec["integrator"], rec
    assert rec["error"] <= 0.1 and rec["dt"] <= rec["stable_dt"], rec


def test_an_atom_through_a_plane_is_a_slip():
    """A plane is one-sided: an atom that steps from in front of it to behind it is lost, and the study's
    criterion says so; at a small dt the same atom bounces."""
    scene = {"name": "through_plane", "tau": TAU, "steps": 100,
             "atoms": {"positions": [[0.0, 0.0, 3.0]], "velocities": [[0.0, 0.0, -5.0]]},
             "planes": [{"name": "floor", "point": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0]}]}
    coarse = runner.run(dict(scene=scene, integrator="symplectic_euler", dt=1.0, T=1.0, check_dt=TAU))
    assert coarse["status"] == "slip" and coarse["reason"] == "atom 0 went through plane floor", coarse["reason"]
    fine = runner.run(dict(scene=scene, integrator="symplectic_euler", dt=TAU / 10, T=1.0, check_dt=TAU))
    assert fine["status"] == "ok" and fine["x_final"][0, 2] > 1.0, (fine["reason"], fine["x_final"])


def test_advise_steps_count_steps_of_the_scenes_dt_as_run_does(tmp_path):
    """A scene with dt = tau / 4: advise --steps 400 covers what `run --steps 400` does, 1 time unit."""
    from atom_previz.study.advise import advise

    (tmp_path / "s.yaml").write_text("tau: 0.01\ndt: 0.0025\nsteps: 400\natoms: {positions: [[0, 0, 0], [2.5, 0, 0]],"
                                     " velocities: [[1, 0, 0], [0, 0, 0]]}\ncollisions: all\n")

    class Seen(Exception):
        pass

    class Executor:  # stops advise at its sweep: what it asked for is all this test reads
        def map(self, fn, tasks, label=""):
            raise Seen([t["T"] for t in tasks])

    for steps in (None, 400):
        with pytest.raises(Seen) as e:
            advise(str(tmp_path / "s.yaml"), 0.01, Executor(), steps=steps, log=lambda *a: None)
        assert e.value.args[0] == pytest.approx([1.0] * len(e.value.args[0]))


def test_grid_limits_stop_at_the_first_failure_even_when_a_coarser_dt_is_stable_again():
    from atom_previz.study.sweep import grid_limits

    dts = [0.04, 0.01, 0.02, 0.08]  # any order: sorted first
    assert grid_limits(dts, ["slip", "ok", "ok", "ok"]) == (0.02, 0.04)  # a gap: the 0.08 run is not trusted
    assert grid_limits(dts, ["ok", "ok", "ok", "ok"]) == (0.08, None)
    assert grid_limits(dts, ["ok", "blowup", "ok", "ok"]) == (None, 0.01)
