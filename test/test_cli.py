"""The command line: run (summary and --json), scenes, and one-line errors."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from atom_previz.engine import SimulationError, World, load_scene

ROOT = Path(__file__).resolve().parent.parent


def cli(*args, timeout=180):
    return subprocess.run([sys.executable, "-m", "atom_previz", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def test_run_json_prints_exactly_one_object_with_the_final_state():
    r = cli("run", "paper_4_4_nonaligned_rest", "--steps", "300", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)  # fails if there is anything else on stdout
    assert set(out) == {"time", "steps", "positions", "velocities", "slips"}
    assert out["slips"]["count"] == 0
    assert out["steps"] == 300 and abs(out["time"] - 3.0) < 1e-12
    assert np.array(out["positions"]).shape == (2, 3)
    np.testing.assert_allclose(out["velocities"], [[7.5361, 4.3098, 0], [2.4639, -4.3098, 0]], atol=2e-4)


def test_run_with_options_and_a_path(tmp_path):
    scene = ROOT / "config" / "scenes" / "paper_4_1_bond.yaml"
    r = cli("run", str(scene), "--steps", "40", "--dt", "0.005", "--integrator", "rk4", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["steps"] == 40 and abs(out["time"] - 0.2) < 1e-12


def test_run_summary_and_scenes_listing():
    r = cli("run", "paper_4_5_strings_rigid")
    assert r.returncode == 0 and "momentum" in r.stdout and "red" in r.stdout
    r = cli("scenes")
    assert r.returncode == 0 and len(r.stdout.strip().splitlines()) >= 15
    assert "paper_4_6_nonrigid_strings" in r.stdout


@pytest.mark.parametrize("args,expected", [
    (("run", "paper_4_1_bond", "--integrator", "leapfrog"), "invalid choice"),
    (("run", "paper_4_1_bond", "--steps", "ten"), "invalid int value"),
    (("run", "paper_4_1_bond", "--dt", "-1"), "--dt must be a positive"),
    (("run", "nope"), "no such scene"),
    (("run",), "required"),
    (("frobnicate",), "invalid choice"),
])
def test_bad_flags_give_one_line(args, expected):
    r = cli(*args)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    assert expected in r.stderr


def test_a_blow_up_stops_with_step_and_atoms_named_and_no_nan_escapes():
    m = load_scene("paper_4_1_bond")
    w = World(m, dt=0.2)  # twice symplectic Euler's stability limit for this bond (omega dt < 2, omega = 20)
    with pytest.raises(SimulationError) as e:
        w.step(100)
    assert e.value.step >= 1 and e.value.atoms
    assert "step" in str(e.value) and "atom" in str(e.value)
    assert np.isfinite(w.state.x).all() and np.isfinite(w.state.v).all()
    r = cli("run", "paper_4_1_bond", "--integrator", "euler", "--steps", "100000", "--json")
    assert r.returncode == 3 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and "blew up at step" in r.stderr
    assert "; before it, at step " in r.stderr and "slipped through each other" in r.stderr  # what led to it


def test_world_reset_restores_the_initial_state():
    m = load_scene("paper_4_3_headon_rest")
    w = World(m)
    w.step(300)
    w.reset()
    assert w.state.time == 0 and w.state.step == 0
    np.testing.assert_array_equal(w.state.x, m.x0)
    w.step(300)
    w2 = World(m)
    w2.step(300)
    np.testing.assert_array_equal(w.state.x, w2.state.x)
