"""The packaged robotics scene drop_and_settle: a box, a ball and a meshed pebble dropped onto a floor plane.

One run of the scene (module fixture, sampled every SAMPLE steps) feeds every assertion: they hit the
floor and each other, nothing sinks into the floor, the damped energy never rises, and all come to rest.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from atom_previz.engine import World, load_scene, packaged_scenes
from atom_previz.engine.quantities import ENERGY_TERMS

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = 10  # steps between samples
BODIES = ("box", "ball", "pebble")


@pytest.fixture(scope="module")
def run():
    m = load_scene("drop_and_settle")
    w = World(m)
    comp = np.repeat(np.arange(len(m.components)), [c.stop - c.start for c in m.components])
    n = np.asarray(m.plane_normal[0])
    p = np.asarray(m.plane_point[0])
    out = dict(model=m, energy=[], terms=[], height=[], centroid_vz=[], touching=set())
    for k in range(m.steps // SAMPLE + 1):
        if k:
            w.step(SAMPLE)
        x, v = w.state.x, w.state.v
        terms = w.energy_terms()
        out["terms"].append(terms)
        out["energy"].append(w.energy())
        out["height"].append((x - p) @ n)  # each atom centre's signed distance from the floor
        out["centroid_vz"].append([v[comp == c, 2].mean() for c in range(len(m.components))])
        d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(axis=2)
        a, b = np.nonzero((d2 < 4.0) & (comp[:, None] < comp[None, :]))
        out["touching"] |= {(m.components[comp[i]].name, m.components[comp[j]].name) for i, j in zip(a, b)}
    out.update(height=np.array(out["height"]), energy=np.array(out["energy"]),
               centroid_vz=np.array(out["centroid_vz"]), v_final=w.state.v.copy(), steps=w.state.step)
    return out


def test_the_scene_is_packaged_with_a_floor_and_a_mesh_part():
    m = load_scene("drop_and_settle")
    assert "drop_and_settle" in packaged_scenes()
    assert [c.name for c in m.components] == list(BODIES)
    assert list(m.plane_names) == ["floor"] and not m.fixed.any() and m.gravity[2] < 0
    assert m.damping.min() > 0  # every atom damped: the energy must fall
    assert m.n_atoms < 200


def test_scenes_lists_the_robotics_scenes(capsys):
    from atom_previz import cli

    assert cli.main(["scenes"]) == 0
    lines = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()}
    assert "84 atoms" in lines["drop_and_settle"] and "251 atoms" in lines["rope_over_pole"]


def test_the_mesh_resolves_beside_the_scene_when_installed(tmp_path):
    """setup.py installs config/meshes/*.stl to share/atom_previz/config/meshes, beside config/scenes, so the
    scene's `../meshes/pebble.stl` resolves in the installed layout as in the source tree."""
    setup = (ROOT / "setup.py").read_text()
    assert 'glob("config/meshes/*.stl")' in setup and 'glob("config/scenes/*.yaml")' in setup
    share = tmp_path / "share" / "atom_previz" / "config"
    (share / "scenes").mkdir(parents=True)
    (share / "meshes").mkdir()
    shutil.copy(ROOT / "config" / "scenes" / "drop_and_settle.yaml", share / "scenes")
    shutil.copy(ROOT / "config" / "meshes" / "pebble.stl", share / "meshes")
    installed = load_scene(str(share / "scenes" / "drop_and_settle.yaml"))
    source = load_scene(str(ROOT / "config" / "scenes" / "drop_and_settle.yaml"))
    assert installed.x0.tobytes() == source.x0.tobytes() and installed.bonds.tobytes() == source.bonds.tobytes()


def test_they_hit_the_floor_bounce_and_hit_each_other(run):
    m, h = run["model"], run["height"]
    for body in m.components:
        assert h[:, body.start:body.stop].min() < 1.0, body.name  # its atoms reached the floor (s < 1)
    # each body's mean vertical velocity turns upward after its first floor contact: a bounce
    for c, body in enumerate(m.components):
        first = int(np.argmax(h[:, body.start:body.stop].min(axis=1) < 1.0))
        assert run["centroid_vz"][first:, c].max() > 0.1, body.name
    assert {("box", "ball"), ("box", "pebble")} <= run["touching"], run["touching"]


def test_no_atom_sinks_into_the_floor(run):
    """The issue's bound: no atom centre ever deeper than 0.2 below the plane (it would have passed through:
    a plane is one-sided). Measured on this scene, the centres stay 0.53 in front of it at the samples (0.45
    checking every step: the atoms' balls, radius 1, reach 0.55 into the floor on impact, 0.24 at rest), so
    also assert 0.4: the floor is firm, not merely not passed."""
    lowest = run["height"].min()
    assert lowest > -0.2
    assert lowest > 0.4, lowest


def test_the_damped_energy_never_rises(run):
    """E = kinetic + bond + contact + gravity + plane (World.energy_terms) falls from sample to sample.

    Tolerance: round-off of the two sums. Each term is a sum over at most N atoms (or pairs), so each E
    carries an error below N * eps * sum of |terms|; twice that bounds a rise made of round-off alone
    (1.2e-9 here, with N = 386 bonds; the smallest real fall between samples is 3.5e-4, at the end)."""
    m, e = run["model"], run["energy"]
    assert set(run["terms"][0]) == set(ENERGY_TERMS)
    assert max(t["plane"] for t in run["terms"]) > 0 and run["terms"][0]["gravity"] != 0
    scale = max(sum(abs(v) for v in t.values()) for t in run["terms"])
    n = max(m.n_atoms, m.n_bonds)
    tol = 2 * n * np.finfo(float).eps * scale
    rise = np.diff(e)
    assert rise.max() <= tol, (rise.max(), tol, int(np.argmax(rise)) * SAMPLE)
    assert e[-1] < e[0] - 0.5 * (e[0] - e.min())  # and it did fall: the drop's energy went into damping


def test_they_come_to_rest(run):
    speed = np.linalg.norm(run["v_final"], axis=1)
    assert run["steps"] == run["model"].steps
    assert speed.max() < 0.05, speed.max()
