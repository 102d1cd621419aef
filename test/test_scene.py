"""Scene loading: the explicit and components forms, and one clear line for every mistake."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import reference
from atom_previz.engine import SceneError, World, build_model, load_scene, load_scene_text, packaged_scenes

ROOT = Path(__file__).resolve().parent.parent


def test_every_section_4_model_is_packaged():
    names = packaged_scenes()
    counts = {s: sum(1 for n in names if n.startswith(f"paper_4_{s}_")) for s in range(1, 7)}
    assert counts == {1: 2, 2: 3, 3: 2, 4: 3, 5: 4, 6: 1}
    for n in names:
        if n.startswith("paper_"):
            assert "Figure" in load_scene(n).description


def test_section_4_6_in_a_few_lines_equals_the_papers_formal_model():
    """The components form (17 lines) and the paper's formal model written out atom by atom agree."""
    comp = load_scene("paper_4_6_nonrigid_strings")
    i = np.arange(1, 71)
    left = np.stack([np.full(70, -6.0), 0.25 * i - 10.75, 0.25 * i - 10.75], axis=1)
    i = np.arange(71, 141)
    right = np.stack([np.full(70, 6.0), 0.25 * i - 28.25, 28.25 - 0.25 * i], axis=1)
    x = np.concatenate([left, right])
    v = np.concatenate([np.tile([3.0, 0, 0], (70, 1)), np.tile([-3.0, 0, 0], (70, 1))])
    r = float(np.sqrt(0.125))
    bonds = [[a, a + 1, r] for s in (0, 70) for a in range(s, s + 69)]
    pairs = [[a, b] for a in range(140) for b in range(a + 1, 140)
             if (a < 70) != (b < 70) or abs(a - b) >= 8]
    explicit = build_model({"atoms": {"positions": x.tolist(), "velocities": v.tolist()},
                            "bonds": bonds, "collisions": pairs, "steps": 4000})
    np.testing.assert_allclose(comp.x0, explicit.x0, atol=1e-12)
    np.testing.assert_allclose(comp.bond_rest, explicit.bond_rest, atol=1e-12)
    assert set(map(tuple, comp.bonds.tolist())) == set(map(tuple, explicit.bonds[:, :2].tolist()))
    assert set(reference.allowed_pairs(comp)) == {tuple(p) for p in pairs}
    a, b = World(comp), World(explicit)
    a.step(400)
    b.step(400)
    np.testing.assert_allclose(a.state.x, b.state.x, atol=1e-9)


def test_collisions_all_is_never_expanded_and_a_million_atoms_load_and_run():
    m = build_model({"components": [{"name": "block", "block": {"counts": [100, 100, 100], "start": [0, 0, 0],
                                                                "spacing": 1.9}, "self_collision": "all"}],
                     "steps": 1})
    assert m.n_atoms == 10 ** 6 and m.pairs.size == 0
    w = World(m)
    w.step(1)
    assert np.isfinite(w.state.x).all() and w.contacts() > 2 * 10 ** 6


def test_skin_is_a_number_or_auto():
    assert load_scene_text("atoms: {positions: [[0,0,0]]}\nskin: auto\n").skin_auto
    m = load_scene_text("atoms: {positions: [[0,0,0]]}\nskin: 0.7\n")
    assert m.skin == 0.7 and not m.skin_auto


def test_components_generators_bonds_and_rules():
    m = build_model({"components": [
        {"name": "s", "string": {"count": 5, "start": [0, 0, 0], "step": [1, 0, 0]}, "bonds": {"nearest": 2},
         "self_collision": {"min_gap": 3}, "actuators": {"tip": [-1]}, "velocity": [1, 0, 0],
         "atom_velocities": {0: [0, 1, 0]}, "damping": 0.1},
        {"name": "b", "block": {"counts": [2, 2, 1], "start": [0, 5, 0], "spacing": 1.5},
         "bonds": {"within": 1.6, "law": "linear"}}],
        "collide": [["s", "b"]], "links": [["s", 0, "b", 0]]})
    assert m.n_atoms == 9
    assert [c.name for c in m.components] == ["s", "b"]
    assert m.actuator("s/tip").atoms.tolist() == [4]
    np.testing.assert_allclose(m.v0[0], [0, 1, 0])
    np.testing.assert_allclose(m.v0[1], [1, 0, 0])
    np.testing.assert_allclose(m.damping, [0.1] * 5 + [0] * 4)
    # nearest 2 along 5 atoms: 4 + 3 bonds; within 1.6 in a 2x2 square of side 1.5: 4 bonds; one link
    assert m.n_bonds == 7 + 4 + 1
    assert m.bond_law.tolist() == [0] * 7 + [1] * 4 + [0]
    np.testing.assert_allclose(m.bond_rest[-1], 5.0)
    pairs = set(reference.allowed_pairs(m))
    assert (0, 3) in pairs and (0, 2) not in pairs  # min_gap 3 within s
    assert (0, 5) not in pairs and (1, 5) in pairs  # linked pair is excluded across components
    assert (5, 6) not in pairs  # b has no self collision


BAD = [
    ("atoms: {positions: [[0,0,0]]}\nfoo: 1\n", "foo: unknown key"),
    ("atoms: {positions: [[0,0,0],[1,0,0]]}\nbonds: [[0, 2, 1.0]]\n", "bonds[0][1]: atom index 2 out of range"),
    ("atoms: {positions: [[0,0,0],[1,0,0]]}\nbonds: [[0, 1, -1.0]]\n", "bonds[0][2]: must be >= 0"),
    ("atoms: {positions: [[0,0,0],[0,0,0]]}\nbonds: [[0, 1, 1.0]]\n", "bonded but start at the same position"),
    ("atoms: {positions: [[0,0,0],[0,0,0]]}\ncollisions: all\n", "may collide but start at the same position"),
    ("atoms: {positions: [[0,0,0],[0,0,0]]}\ncollisions: [[0, 1]]\n", "may collide but start at the same position"),
    ("atoms: {positions: [[0,0,0]]}\ndt: -0.1\n", "dt: must be > 0"),
    ("atoms: {positions: [[0,0,0]]}\ndt: .nan\n", "dt: must be finite"),
    ("atoms: {positions: [[0,0,0]]}\ntau: fast\n", "tau: must be a number, got a string"),
    ("atoms: {positions: [[0,0,0]]}\nskin: fast\n", "skin: must be a number or auto, got 'fast'"),
    ("atoms: {positions: [[0,0,0]]}\nskin: 0\n", "skin: must be > 0"),
    ("atoms: {positions: [[0,0,0]]}\nintegrator: leapfrog\n", "integrator: must be one of"),
    ("atoms: {positions: [[0,0]]}\n", "atoms.positions[0]: must be a list of 3 numbers"),
    ("atoms: {positions: [[0,0,true]]}\n", "atoms.positions[0][2]: must be a number, got a boolean"),
    ("atoms: {positions: [[0,0,0]], velocities: []}\n", "atoms.velocities: must have one entry per atom"),
    ("atoms: {positions: [[0,0,0]]}\ndamping: 1.5\n", "damping: must be <= 1"),
    ("atoms: {positions: [[0,0,0]]}\nsteps: 2.5\n", "steps: must be an integer"),
    ("atoms: {positions: [[0,0,0]]}\ncollisions: some\n", "collisions: must be 'all' or a list"),
    ("atoms: !!python/object/apply:os.system ['echo hi']\n", "not valid YAML"),
    ("atoms: {positions: [[0,0,0]]}\natoms: {positions: [[0,0,0]]}\n", "duplicate key"),
    ("[1, 2]\n", "a scene must be a mapping"),
    ("tau: 0.01\n", "needs 'atoms'"),
    ("atoms: {positions: [[0,0,0]]}\ncomponents: []\n", "not both"),
    ("components:\n  - {name: a, string: {count: 3, start: [0,0,0], step: [1,0,0]},"
     " bonds: {nearest: 1, rigid: true}}\n",
     "components[0](a).bonds: needs exactly one of"),
    ("components:\n  - {name: a, string: {count: 3, start: [0,0,0]}}\n", "components[0](a).string.step: required"),
    ("components:\n  - {name: a, block: {counts: [2,2,2], start: [0,0,0], spacing: 1}, bonds: {nearest: 1}}\n",
     "only a 'string' or 'positions' has an order"),
    ("components:\n  - {name: a, string: {count: 3, start: [0,0,0], step: [1,0,0]}}\ncollide: [[a, b]]\n",
     "collide[0][1]: no component named 'b'"),
    ("components:\n  - {name: a, string: {count: 3, start: [0,0,0], step: [1,0,0]}}\n"
     "  - {name: a, string: {count: 3, start: [0,5,0], step: [1,0,0]}}\n", "unique"),
    ("components:\n  - {name: a, string: {count: 100000000, start: [0,0,0], step: [1,0,0]}}\n", "must be <= "),
    ("components:\n  - {name: a, string: {count: 3, start: [0,0,0], step: [0,0,0]}, bonds: {nearest: 1}}\n",
     "bonded but start at the same position"),
    ("atoms: {positions: [[0,0,0]]\n", "not valid YAML (line"),
]


@pytest.mark.parametrize("text,expected", BAD)
def test_bad_scene_gives_one_clear_line(text, expected):
    with pytest.raises(SceneError) as e:
        load_scene_text(text, "bad.yaml")
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith("bad.yaml: ")
    assert expected in msg, msg


def test_cli_reports_a_bad_scene_in_one_line_without_traceback(tmp_path):
    f = tmp_path / "typo.yaml"
    f.write_text("atoms: {positions: [[0,0,0],[1,0,0]]}\nbonds: [[0, 1]]\n")
    r = subprocess.run([sys.executable, "-m", "atom_previz", "run", str(f)], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert "typo.yaml: bonds[0]: must be [i, k, r]" in r.stderr


def test_unknown_scene_name_lists_the_packaged_ones():
    with pytest.raises(SceneError, match="paper_4_6_nonrigid_strings"):
        load_scene("no_such_scene")


def test_astronomical_coordinates_are_refused_and_the_grid_survives_them():
    with pytest.raises(SceneError, match=r"atoms.positions\[1\]: atom 1 starts at .* within \+-1e\+09"):
        load_scene_text("atoms: {positions: [[0,0,0], [1e308, 0, 0]]}\ncollisions: all\n", "far.yaml")
    # the cell grid itself copes with any spread (a state set directly, not through a scene)
    m = build_model({"atoms": {"positions": [[0, 0, 0], [3, 0, 0]]}, "collisions": "all"})
    w = World(m)
    w.set_state(np.array([[-1e300, 0, 0], [1e300, 0, 0]]), np.zeros((2, 3)))
    assert w.contacts() == 0
    w.set_state(np.array([[-1e308, 0, 0], [1e308, 5, 0]]), np.zeros((2, 3)))
    assert w.contacts() == 0


@pytest.mark.parametrize("text", ["atoms: {positions: [[0, 0, 0]]}\nplane: []\n",
                                  "components:\n  - {name: a, block: {counts: [1, 1, 1], start: [0, 0, 0], "
                                  "spacing: 2}}\nplane: []\n"])
def test_an_unknown_top_level_key_lists_planes_among_the_allowed(text):
    with pytest.raises(SceneError, match=r"s.yaml: plane: unknown key \(allowed here: .*\bplanes\b"):
        load_scene_text(text, "s.yaml")


def test_coincident_atoms_are_named_by_component_and_index_in_it():
    scene = ("components:\n  - {name: table, block: {counts: [3, 1, 1], start: [0, 0, 0], spacing: 2}}\n"
             "  - {name: ball, positions: [[9, 9, 9], [4, 0, 0]]}\n")
    with pytest.raises(SceneError, match=r"atoms 2 \(table #2\) and 4 \(ball #1\) may collide but start at the same"):
        load_scene_text(scene, "s.yaml")
    bonded = "atoms: {positions: [[0, 0, 0], [0, 0, 0]]}\nbonds: [[0, 1, 1.0]]\n"
    with pytest.raises(SceneError, match=r"atoms 0 \(atoms #0\) and 1 \(atoms #1\) are bonded but start at the same"):
        load_scene_text(bonded, "s.yaml")
