"""Scene arrays from .npz files next to the scene, and run -> save -> load -> continue."""
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from test_scene_loader import FIELDS, assert_same_model

from atom_previz.engine import SceneError, World, load_scene
from atom_previz.engine import scene as scene_mod
from atom_previz.engine.resources import packaged_scenes
from atom_previz.engine.scene_files import save_scene

ROOT = Path(__file__).resolve().parent.parent


def chain_files(tmp_path, n=50, **atoms):
    x = np.arange(n)[:, None] * np.array([1.5, 0.0, 0.0])
    arrays = {"positions": x, "velocities": np.zeros((n, 3))}
    arrays.update(atoms)
    np.savez(tmp_path / "atoms.npz", **{k: v for k, v in arrays.items() if v is not None})
    np.savez(tmp_path / "bonds.npz", i=np.arange(n - 1), k=np.arange(1, n), rest=np.full(n - 1, 1.5))
    scene = tmp_path / "chain.yaml"
    scene.write_text("atoms: {file: atoms.npz}\nbonds: {file: bonds.npz}\ncollisions: all\n")
    return scene


def test_npz_arrays_give_the_model_the_yaml_lists_give(tmp_path):
    scene = chain_files(tmp_path, velocities=np.full((50, 3), 0.25))
    m = load_scene(scene)
    x = (np.arange(50)[:, None] * np.array([1.5, 0.0, 0.0])).tolist()
    ref = scene_mod.build_model({"atoms": {"positions": x, "velocities": [[0.25] * 3] * 50},
                                 "bonds": [[i, i + 1, 1.5] for i in range(49)], "collisions": "all"}, str(scene))
    assert_same_model(m, ref)


def test_a_component_takes_its_positions_from_a_file(tmp_path):
    np.savez(tmp_path / "cloud.npz", positions=np.array([[0.0, 0, 0], [1.5, 0, 0], [3.0, 0, 0]], dtype=np.float32))
    (tmp_path / "s.yaml").write_text("components:\n  - {name: c, positions: {file: cloud.npz}, bonds: {nearest: 1}}\n")
    m = load_scene(tmp_path / "s.yaml")
    assert m.n_atoms == 3 and m.n_bonds == 2 and m.x0.dtype == np.float64


def _write(path, **arrays):
    np.savez(path, **arrays)


BAD_FILES = {
    "missing": (lambda d: None, "atoms.file: atoms.npz: no such file"),
    "directory": (lambda d: (d / "atoms.npz").mkdir(), "atoms.file: atoms.npz is a directory"),
    "truncated": (lambda d: (_write(d / "atoms.npz", positions=np.zeros((9, 3))),
                             (d / "atoms.npz").write_bytes((d / "atoms.npz").read_bytes()[:300])),
                  "atoms.file: atoms.npz: not a .npz archive"),
    "not zip": (lambda d: (d / "atoms.npz").write_text("positions: 1\n"), "not a .npz archive"),
    "pickle": (lambda d: np.savez(d / "atoms.npz", positions=np.array([{"a": 1}], dtype=object)),
               "positions holds Python objects (pickled); it must hold real numbers"),
    "shape": (lambda d: _write(d / "atoms.npz", positions=np.zeros((4, 2))),
              "positions has shape (4, 2); expected (N, 3)"),
    "dtype": (lambda d: _write(d / "atoms.npz", positions=np.array([["a", "b", "c"]])),
              "positions holds <U1; it must hold real numbers"),
    "complex": (lambda d: _write(d / "atoms.npz", positions=np.zeros((2, 3), dtype=complex)), "must hold real"),
    "nan": (lambda d: _write(d / "atoms.npz", positions=np.array([[0, 0, 0], [0, np.nan, 0.0]])),
            "atoms.npz: positions[1]: must be finite, got [0.0, nan, 0.0]"),
    "velocities rows": (lambda d: _write(d / "atoms.npz", positions=np.zeros((2, 3)), velocities=np.zeros((3, 3))),
                        "velocities has 3 rows but positions has 2"),
    "unknown array": (lambda d: _write(d / "atoms.npz", positions=np.zeros((2, 3)), mass=np.ones(2)),
                      "unexpected array(s) mass"),
    "no positions": (lambda d: _write(d / "atoms.npz", velocities=np.zeros((2, 3))), "needs array(s) positions"),
    "empty": (lambda d: _write(d / "atoms.npz", positions=np.zeros((0, 3))), "a scene needs at least one atom"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_atoms_file_is_one_line_naming_scene_key_and_problem(tmp_path, case):
    make, expected = BAD_FILES[case]
    make(tmp_path)
    scene = tmp_path / "s.yaml"
    scene.write_text("atoms: {file: atoms.npz}\n")
    with pytest.raises(SceneError) as e:
        load_scene(scene)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{scene}: atoms.file: ") and expected in msg, msg


@pytest.mark.parametrize("bonds,expected", [
    (dict(i=[0, 1], k=[1, 2], rest=[1.0, 1.0]), "i[1]: atom index 1 out of range (0..0)"),
    (dict(i=[0.0], k=[0.0], rest=[1.0]), "i holds float64; it must hold integers"),
    (dict(i=[0], k=[0], rest=[1.0]), "bond 0: an atom cannot bond to itself"),
    (dict(i=[0], k=[-1], rest=[1.0]), "k[0]: atom index -1 out of range"),
    (dict(i=[0], k=[1], rest=[-1.0]), "rest[0]: must be >= 0"),
    (dict(i=[0], k=[1], rest=[np.inf]), "rest[0]: must be finite"),
    (dict(i=[0], k=[1], rest=[1.0], law=[3]), "law[0]: must be 0 (nonlinear) or 1 (linear)"),
    (dict(i=[0], k=[1]), "needs array(s) rest"),
])
def test_bad_bonds_file(tmp_path, bonds, expected):
    n = 1 if "(0..0)" in expected else 2
    np.savez(tmp_path / "atoms.npz", positions=np.arange(3 * n, dtype=float).reshape(n, 3) * 2)
    np.savez(tmp_path / "b.npz", **{k: np.array(v) for k, v in bonds.items()})
    (tmp_path / "s.yaml").write_text("atoms: {file: atoms.npz}\nbonds: {file: b.npz}\n")
    with pytest.raises(SceneError, match=r"s.yaml: bonds.file: b.npz: ") as e:
        load_scene(tmp_path / "s.yaml")
    assert expected in str(e.value)


def test_huge_array_is_refused_from_its_header_before_any_memory(tmp_path):
    with zipfile.ZipFile(tmp_path / "atoms.npz", "w") as z, z.open("positions.npy", "w") as f:
        np.lib.format.write_array_header_1_0(f, {"descr": "<f8", "fortran_order": False,
                                                 "shape": (scene_mod.MAX_ATOMS + 1, 3)})  # 480 MB claimed, no data
    (tmp_path / "s.yaml").write_text("atoms: {file: atoms.npz}\n")
    with pytest.raises(SceneError, match=rf"positions has {scene_mod.MAX_ATOMS + 1} rows \(at most"):
        load_scene(tmp_path / "s.yaml")


def test_cli_bad_npz_exit_2_one_line(tmp_path):
    np.savez(tmp_path / "atoms.npz", positions=np.zeros((3, 4)))
    (tmp_path / "s.yaml").write_text("atoms: {file: atoms.npz}\n")
    r = subprocess.run([sys.executable, "-m", "atom_previz", "run", str(tmp_path / "s.yaml")], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert "s.yaml: atoms.file: atoms.npz: positions has shape (3, 4); expected (N, 3)" in r.stderr


MOTION_FIELDS = FIELDS + ("fixed", "plane_point", "plane_normal", "plane_names")


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray):
        return a.tobytes() == b.tobytes() and a.dtype == b.dtype and a.shape == b.shape
    return a == b


@pytest.mark.parametrize("name", sorted(packaged_scenes()))
def test_run_save_load_continue_equals_one_run_bit_for_bit(tmp_path, name):
    """Every packaged scene (fixed atoms, planes, actuators, several components): 120 steps, saved, loaded and run
    180 more equals 300 steps in one run, bit for bit, time and step count included. A World keeps the scene's
    atom order for these scenes (none is big and scattered), and 300 steps cross neighbour-list rebuilds."""
    model = load_scene(name)
    if model.joints:
        pytest.skip("a robot's joints and motors are not saved yet (`run --save-scene` refuses such scenes)")
    whole = World(model)
    whole.step(300)
    first = World(model)
    first.step(120)
    save_scene(first.model, first.state.x, first.state.v, tmp_path / "saved.yaml", time=first.state.time,
               step=first.state.step, force=first.control.force)
    saved = load_scene(tmp_path / "saved.yaml")
    for f in MOTION_FIELDS:
        if f not in ("x0", "v0", "name"):
            assert _same(getattr(saved, f), getattr(model, f)), f
    assert saved.components == model.components
    assert [(a.name, a.atoms.tolist()) for a in saved.actuators] == [(a.name, a.atoms.tolist())
                                                                      for a in model.actuators]
    assert saved.x0.tobytes() == first.state.x.tobytes() and saved.v0.tobytes() == first.state.v.tobytes()
    rest = World(saved)
    assert (rest.state.step, rest.state.time) == (120, first.state.time)
    rest.step(180)
    assert rest.state.x.tobytes() == whole.state.x.tobytes()
    assert rest.state.v.tobytes() == whole.state.v.tobytes()
    assert (rest.state.step, rest.state.time) == (whole.state.step, whole.state.time)
    rest.reset()  # back to where the saved scene starts, not to step 0
    assert (rest.state.step, rest.state.time) == (120, first.state.time)


@pytest.mark.parametrize("saved_at", [150, 163])  # on a control period (every 5 steps) and between two
def test_a_scene_saved_mid_way_through_a_controlled_run_continues_it_exactly(tmp_path, saved_at):
    """gripper_lift under its scripted controller: the saved scene holds the last command and where each actuator
    started, so the controller continued from it gives the run's targets and commands at the run's steps."""
    from atom_previz.control.scripted import Script, ScriptedRun

    model = load_scene("gripper_lift")
    script = Script.load("gripper_lift")
    whole = World(model)
    ScriptedRun(whole, script.controller(model)).step(400)
    first = World(model)
    ScriptedRun(first, script.controller(model)).step(saved_at)
    save_scene(first.model, first.state.x, first.state.v, tmp_path / "mid" / "s.yaml", time=first.state.time,
               step=first.state.step, force=first.control.force)
    saved = load_scene(tmp_path / "mid" / "s.yaml")
    rest = World(saved)
    assert rest.control.force.tobytes() == first.control.force.tobytes()
    ScriptedRun(rest, script.controller(saved)).step(400 - saved_at)
    assert rest.state.x.tobytes() == whole.state.x.tobytes()
    assert rest.state.v.tobytes() == whole.state.v.tobytes()
    assert np.abs(whole.state.x - first.state.x).max() > 1.0  # the fingers moved after the save


def test_explicit_form_says_fixed_atoms_time_step_forces_and_actuator_homes(tmp_path):
    (tmp_path / "s.yaml").write_text(
        "atoms: {positions: [[0, 0, 5], [3, 0, 5], [6, 0, 5]], forces: [[0, 0, 0], [1, 0, 0], [0, 0, 0]]}\n"
        "fixed: [2]\nstep: 40\ntime: 0.4\ngravity: [0, 0, -9.81]\n"
        "planes: [{name: floor, point: [0, 0, 0], normal: [0, 0, 1]}]\n"
        "actuators: {push: {atoms: [1], home: [2.0, 0, 5]}, pull: [0]}\n")
    m = load_scene(tmp_path / "s.yaml")
    assert m.fixed.tolist() == [False, False, True] and m.plane_names == ("floor",)
    assert (m.start_step, m.start_time) == (40, 0.4)
    assert m.actuator("push").home.tolist() == [2.0, 0, 5] and m.actuator("pull").home is None
    w = World(m)
    assert (w.state.step, w.state.time) == (40, 0.4) and w.control.force[1].tolist() == [1.0, 0, 0]
    w.step(10)
    assert w.state.step == 50 and w.state.time == pytest.approx(0.5, abs=1e-15)
    assert w.state.x[2].tolist() == [6, 0, 5] and w.state.x[0, 2] < 5  # fixed stays, the others fall


def test_cli_save_scene_then_run_it_continues(tmp_path):
    run = [sys.executable, "-m", "atom_previz", "run"]
    out = tmp_path / "cont.yaml"
    r = subprocess.run(run + ["paper_4_6_nonrigid_strings", "--steps", "200", "--save-scene", str(out)], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cont.atoms.npz", "cont.bonds.npz",
                                                          "cont.collisions.npz", "cont.yaml"]
    cont = subprocess.run(run + [str(out), "--steps", "100", "--json"], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    whole = subprocess.run(run + ["paper_4_6_nonrigid_strings", "--steps", "300", "--json"], cwd=ROOT,
                           capture_output=True, text=True, timeout=300)
    a, b = json.loads(cont.stdout), json.loads(whole.stdout)
    assert a["positions"] == b["positions"] and a["velocities"] == b["velocities"]
    made = subprocess.run(run + ["paper_4_1_bond", "--steps", "1", "--save-scene", str(tmp_path / "new" / "x.yaml")],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert made.returncode == 0 and (tmp_path / "new" / "x.yaml").is_file()  # the folder is made, as --record does
    (tmp_path / "afile").write_text("")
    bad = subprocess.run(run + ["paper_4_1_bond", "--steps", "1", "--save-scene", str(tmp_path / "afile" / "x.yaml")],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "afile is a file, not a folder" in bad.stderr


def test_a_reordered_world_continues_to_1e_12(tmp_path):
    """A big scattered scene is stepped in cell order computed from x0 (World.reordered); the saved scene's x0
    is the final state, so its cell order, and the order each atom's forces are summed in, differ: rounding only."""
    rng = np.random.default_rng(1)
    g = np.stack(np.meshgrid(*[np.arange(26)] * 3, indexing="ij"), -1).reshape(-1, 3) * 1.9
    g = g[rng.permutation(len(g))]
    v = rng.normal(0, 0.1, g.shape)
    model = scene_mod.build_model({"atoms": {"positions": g.tolist(), "velocities": v.tolist()}, "collisions": "all"})
    whole, first = World(model), World(model)
    assert whole.reordered
    whole.step(60)
    first.step(20)
    save_scene(first.model, first.state.x, first.state.v, tmp_path / "s.yaml")
    rest = World(load_scene(tmp_path / "s.yaml"))
    rest.step(40)
    np.testing.assert_allclose(rest.state.x, whole.state.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rest.state.v, whole.state.v, rtol=0, atol=1e-12)


def test_cli_a_controlled_run_saved_mid_way_continues_under_its_controller(tmp_path):
    run = [sys.executable, "-m", "atom_previz", "run"]
    ctl = ["--controller", "gripper_lift"]

    def final(*args):
        r = subprocess.run(run + [*args, "--json"], cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout)

    first = final("gripper_lift", *ctl, "--steps", "163", "--save-scene", str(tmp_path / "mid" / "s.yaml"))
    rest = final(str(tmp_path / "mid" / "s.yaml"), *ctl, "--steps", "237")
    whole = final("gripper_lift", *ctl, "--steps", "400")
    assert first["steps"] == 163 and rest["steps"] == whole["steps"] == 400 and rest["time"] == whole["time"]
    assert rest["positions"] == whole["positions"] and rest["velocities"] == whole["velocities"]
