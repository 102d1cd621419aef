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


@pytest.mark.parametrize("name", ["paper_4_1_bond", "paper_4_5_strings_rigid", "paper_4_6_nonrigid_strings",
                                  "pusher", "stiff_packing"])
def test_run_save_load_continue_equals_one_run_bit_for_bit(tmp_path, name):
    """Bit for bit: a World keeps the scene's atom order for these scenes (none is big and scattered)."""
    model = load_scene(name)
    whole = World(model)
    whole.step(300)
    first = World(model)
    first.step(120)
    save_scene(first.model, first.state.x, first.state.v, tmp_path / "saved.yaml")
    saved = load_scene(tmp_path / "saved.yaml")
    for f in FIELDS:
        if f not in ("x0", "v0"):
            a, b = getattr(saved, f), getattr(model, f)
            assert (a.tobytes() == b.tobytes() and a.dtype == b.dtype) if isinstance(a, np.ndarray) else a == b, f
    assert saved.components == model.components
    assert [(a.name, a.atoms.tolist()) for a in saved.actuators] == [(a.name, a.atoms.tolist())
                                                                      for a in model.actuators]
    assert saved.x0.tobytes() == first.state.x.tobytes() and saved.v0.tobytes() == first.state.v.tobytes()
    rest = World(saved)
    rest.step(180)
    assert rest.state.x.tobytes() == whole.state.x.tobytes()
    assert rest.state.v.tobytes() == whole.state.v.tobytes()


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
    bad = subprocess.run(run + ["paper_4_1_bond", "--steps", "1", "--save-scene", str(tmp_path / "no" / "x.yaml")],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "--save-scene needs a file path" in bad.stderr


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
