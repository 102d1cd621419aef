"""Sizes before building (engine/sizes.py, neighbors.estimate_pairs_within) and the warnings a scene loads with."""
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from atom_previz.engine import SceneError, build_model, load_scene, packaged_scenes
from atom_previz.engine import neighbors
from atom_previz.engine import scene as scene_mod
from atom_previz.engine.parts import fill_shape
from atom_previz.engine.sizes import BYTES_PER_BOND, memory_budget

ROOT = Path(__file__).resolve().parent.parent


def cube(spacing, within=2.9, size=8):
    return {"components": [{"name": "cube", "shape": {"box": {"size": [size] * 3}, "spacing": spacing},
                            "bonds": {"within": within}}]}


@pytest.mark.parametrize("spacing", [0.5, 1.0, 2.0])
def test_the_bond_estimate_is_within_ten_percent_of_the_count(spacing):
    x = fill_shape("box", {"size": np.array([8.0, 8, 8])}, spacing, 10 ** 7)
    exact = neighbors.pairs_within(x, 2.9).shape[0]
    assert neighbors.estimate_pairs_within(x, 2.9) == pytest.approx(exact, rel=0.1)


def test_within_bonds_over_the_memory_budget_are_refused_naming_what_would_fit(monkeypatch):
    monkeypatch.setenv("ATOM_PREVIZ_MEMORY", "1M")
    room = memory_budget() // BYTES_PER_BOND
    assert memory_budget() == 1 << 20 and scene_mod.MAX_BONDS > room
    with pytest.raises(SceneError) as e:
        build_model(cube(0.5), "s.yaml")  # about 1.3e6 bonds: refused from the estimate, before any is listed
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("s.yaml: components[0](cube).bonds.within: gives about 1.")
    assert f"at most {room} fit in the memory budget 1.05 MB (ATOM_PREVIZ_MEMORY sets it)" in msg
    assert re.search(r"\(2\d\d MB\)", msg)  # what the bonds would take
    within, factor = (float(v) for v in re.search(r"within ([\d.]+), or a spacing ([\d.]+) times", msg).groups())
    for fits in (cube(0.5, within=within), cube(0.5 * factor)):  # either suggestion loads under the budget
        assert build_model(fits, "s.yaml").n_bonds <= room
    with pytest.raises(SceneError, match=r"gives 23219 bonds .*at most"):  # near the room: counted exactly
        monkeypatch.setenv("ATOM_PREVIZ_MEMORY", str(23000 * BYTES_PER_BOND))
        build_model(cube(1.0), "s.yaml")


def test_rigid_bonds_over_the_room_are_refused(monkeypatch):
    monkeypatch.setenv("ATOM_PREVIZ_MEMORY", str(1000 * BYTES_PER_BOND))
    with pytest.raises(SceneError, match=r"bonds.rigid: gives 2016 bonds .* use 'within' for large parts"):
        build_model({"components": [{"name": "c", "block": {"counts": [4, 4, 4], "start": [0, 0, 0],
                                                            "spacing": 1.5}, "bonds": "rigid"}]}, "s.yaml")


@pytest.mark.parametrize("value", ["lots", "0", "-5G", "150%"])
def test_a_bad_memory_budget_is_one_line(monkeypatch, value):
    monkeypatch.setenv("ATOM_PREVIZ_MEMORY", value)
    with pytest.raises(SceneError, match=r"^ATOM_PREVIZ_MEMORY=.*: must be an amount of memory"):
        build_model(cube(2.0), "s.yaml")


def test_a_shape_over_the_atom_limit_names_its_memory_and_a_spacing_that_fits(monkeypatch):
    monkeypatch.setattr(scene_mod, "MAX_ATOMS", 1000)
    with pytest.raises(SceneError) as e:
        build_model(cube(0.5), "s.yaml")  # 4913 atoms
    msg = str(e.value)
    assert "holds 4913 atoms: the scene would have more than 1000 (1.47 MB to step); a spacing of" in msg
    spacing = float(re.search(r"a spacing of ([\d.]+) would fit", msg).group(1))
    assert build_model(cube(spacing), "s.yaml").n_atoms <= 1000


WARNED = {
    "a one-atom sphere": ({"name": "b", "shape": {"sphere": {"radius": 3}, "spacing": 50}},
                          "components[0](b).shape: spacing 50 gives 1 atom(s), fewer than 2 layers along x, y, z"),
    "a line for a cylinder": ({"name": "b", "shape": {"cylinder": {"radius": 0.5, "length": 10}}},
                              "fewer than 2 layers along x, y"),
    "degrees for radians": ({"name": "b", "block": {"counts": [2, 2, 2], "start": [0, 0, 0], "spacing": 2},
                             "pose": {"rpy": [0, 90, -400]}},
                            "components[0](b).pose.rpy: 90, -400 is more than 2 pi in size: radians?"),
}


@pytest.mark.parametrize("case", sorted(WARNED))
def test_what_loads_but_is_likely_not_meant_warns(case):
    comp, expected = WARNED[case]
    m = build_model({"components": [comp]}, "s.yaml")
    assert len(m.warnings) == 1 and m.warnings[0].startswith("s.yaml: ") and expected in m.warnings[0], m.warnings
    hint = re.search(r"a spacing of at most ([\d.]+) resolves it", m.warnings[0])
    if hint:  # the spacing it names does
        comp = dict(comp, shape=dict(comp["shape"], spacing=float(hint.group(1))))
        assert build_model({"components": [comp]}, "s.yaml").warnings == ()


@pytest.mark.parametrize("comp", [
    {"name": "plate", "shape": {"box": {"size": [6, 6, 0]}}},  # one layer meant: a side of 0
    {"name": "bar", "shape": {"box": {"size": [0.5, 4, 10]}}},  # one thin side is a plate
    {"name": "turned", "shape": {"sphere": {"radius": 3}}, "pose": {"rpy": [3.14159, -6.28, 1.5]}},
])
def test_what_is_meant_does_not_warn(comp):
    assert build_model({"components": [comp]}, "s.yaml").warnings == ()


def test_no_packaged_scene_loads_with_a_warning():
    """Nothing of a packaged scene's own; what it notes of a third-party URDF it takes as it is (a limit read as
    none, a thin link filled finer: engine/robots.py) is no warning of the scene's."""
    def own(name):
        return [w for w in load_scene(name).warnings if ").urdf: " not in w]

    assert {n: own(n) for n in packaged_scenes() if own(n)} == {}


def test_run_prints_the_warnings_on_stderr(tmp_path):
    (tmp_path / "s.yaml").write_text("components:\n  - {name: b, shape: {sphere: {radius: 3}, spacing: 50}}\n")
    r = subprocess.run([sys.executable, "-m", "atom_previz", "run", str(tmp_path / "s.yaml"), "--steps", "2"],
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0
    assert r.stderr.startswith(f"atom_previz: warning: {tmp_path / 's.yaml'}: components[0](b).shape: spacing 50")
