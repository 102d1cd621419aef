"""engine/slips.py: each pass-through criterion fires on the case it names, none fires on a packaged scene, and
`run` warns (stderr, --json) or, with --strict, fails with exit 3."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from atom_previz.engine import World, build_model, load_scene, packaged_scenes
from atom_previz.engine.slips import OVERLAP, SlipWatch, first_slip

ROOT = Path(__file__).resolve().parent.parent
FLOOR = [{"name": "floor", "point": [0, 0, 0], "normal": [0, 0, 1]}]


def watch_of(scene: dict, steps: int = 1) -> SlipWatch:
    w = World(build_model(scene, "s.yaml"))
    sw = SlipWatch(w)
    sw.advance(w.step, steps)
    return sw


def test_an_atom_stepping_through_a_plane_is_a_plane_slip():
    sw = watch_of({"atoms": {"positions": [[0, 0, 0.5]], "velocities": [[0, 0, -300]]}, "planes": FLOOR})
    assert sw.count == 1 and sw.first.kind == "plane" and sw.first.plane == "floor" and sw.first.atoms == (0,)
    assert sw.first.step == 1 and sw.first.reason == "atom 0 went through plane floor"


def test_a_fast_atom_that_only_skims_a_plane_is_not_a_slip():
    sw = watch_of({"atoms": {"positions": [[0, 0, 3]], "velocities": [[300, 0, -20]]}, "planes": FLOOR}, 5)
    assert sw.count == 0


def test_two_colliding_atoms_swapping_sides_in_one_step_is_a_collision_slip():
    sw = watch_of({"atoms": {"positions": [[0, 0, 0], [1.9, 0, 0]], "velocities": [[200, 0, 0], [-200, 0, 0]]},
                   "collisions": "all"})
    assert [s for s in (sw.first,)][0].kind == "collision" and sw.first.atoms == (0, 1)
    assert sw.first.step == 1


def test_a_collision_stepped_over_entirely_is_a_skipped_slip():
    sw = watch_of({"atoms": {"positions": [[0, 0, 0], [2.2, 0, 0]], "velocities": [[250, 0, 0], [-250, 0, 0]]},
                   "collisions": "all"})
    assert sw.first.kind == "skipped" and sw.first.atoms == (0, 1)


def test_bonded_atoms_passing_through_each_other_is_a_bond_slip():
    sw = watch_of({"atoms": {"positions": [[0, 0, 0], [1, 0, 0]], "velocities": [[150, 0, 0], [-150, 0, 0]]},
                   "bonds": [[0, 1, 1.0]], "collisions": "all"})
    assert sw.first.kind == "bond" and sw.first.atoms == (0, 1)


def test_atoms_starting_closer_than_the_threshold_and_behind_a_plane_are_reported_at_the_start():
    sw = watch_of({"atoms": {"positions": [[0, 0, 5], [0.3, 0, 5], [9, 0, -1]]}, "collisions": "all",
                   "planes": FLOOR}, 0)
    assert sw.count == 2
    assert sw.first.kind == "overlap" and sw.first.atoms == (0, 1) and sw.first.step == 0
    assert sw.first.distance == pytest.approx(0.3) and OVERLAP == 1.0
    assert sw.last.kind == "behind" and sw.last.atoms == (2,) and sw.last.plane == "floor"
    apart = watch_of({"atoms": {"positions": [[0, 0, 5], [1.0, 0, 5]]}, "collisions": "all"}, 0)
    assert apart.count == 0  # exactly 1.0 apart is not closer than 1.0


def test_a_fixed_atom_behind_a_plane_is_not_reported():
    assert watch_of({"atoms": {"positions": [[0, 0, -1]]}, "fixed": [0], "planes": FLOOR}, 3).count == 0


def test_describe_names_each_atoms_component_and_index_in_it():
    m = build_model({"components": [{"name": "a", "string": {"count": 2, "start": [0, 0, 0], "step": [3, 0, 0]}},
                                     {"name": "b", "string": {"count": 2, "start": [3.5, 0, 0], "step": [3, 0, 0]}}],
                     "collide": "all"}, "s.yaml")
    sw = SlipWatch(World(m))
    assert sw.first.kind == "overlap" and sw.first.atoms == (1, 2)
    assert sw.first.describe(m) == ("step 0 (t=0): atoms 1 (a #1) and 2 (b #0) may collide but start 0.5 apart "
                                    "(closer than 1)")


@pytest.mark.parametrize("name", sorted(packaged_scenes()))
def test_no_criterion_fires_on_a_packaged_scene(name):
    model = load_scene(name)
    w = World(model)
    sw = SlipWatch(w, allowance=60.0)  # every step checked, however slow the machine
    sw.advance(w.step, model.steps)
    assert sw.count == 0 and sw.checked == 1.0, sw.summary(model)


def test_sampled_windows_check_their_last_step_only_and_planes_throughout():
    """A bent string moving fast: over a long window its bonds turn by more than 90 degrees, which would be a
    false bond slip between two checks far apart; the watch compares only the window's last step."""
    model = load_scene("paper_4_6_nonrigid_strings")
    w = World(model)
    sw = SlipWatch(w, share=0.0, allowance=0.0)  # the window doubles after every check
    sw.advance(w.step, model.steps)
    assert sw.window > 64 * sw.base and sw.checked < 0.1 and sw.count == 0
    far = World(model)
    x_prev = far.state.x.copy()
    far.step(3400)
    assert first_slip(far, x_prev, far.state.x) is not None  # what comparing across the window would say


def _run(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "atom_previz", "run", *args], capture_output=True, text=True,
                          timeout=300, cwd=cwd)


TABLE_SCENE = """\
description: a soft cube dropped on a fixed table over a floor, with gravity for 1 radius = 5 mm
gravity: [0, 0, -1962]
max_speed: 100000
steps: 60
planes: [{name: floor, point: [0, 0, 0], normal: [0, 0, 1]}]
components:
  - {name: table, fixed: true, block: {counts: [6, 6, 1], start: [0, 0, 10], spacing: 2}}
  - {name: cube, block: {counts: [2, 2, 2], start: [4, 4, 14], spacing: 2}, bonds: {within: 3}}
"""


def test_run_warns_when_atoms_fall_through_a_table_and_the_floor(tmp_path):
    (tmp_path / "table.yaml").write_text(TABLE_SCENE)
    r = _run(str(tmp_path / "table.yaml"), "--json")
    assert r.returncode == 0, r.stderr
    slips = json.loads(r.stdout)["slips"]
    assert slips["count"] >= 2 and max(slips["first"]["atoms"]) >= 36  # a cube atom (table atoms are 0..35)
    assert {slips["first"]["kind"], slips["last"]["kind"]} <= {"collision", "skipped", "plane"}
    assert slips["last"]["kind"] == "plane" and slips["last"]["plane"] == "floor"
    warning = [line for line in r.stderr.splitlines() if "warning" in line]
    assert len(warning) == 1 and "table.yaml: step " in warning[0] and "(cube #" in warning[0], r.stderr
    strict = _run(str(tmp_path / "table.yaml"), "--strict")
    assert strict.returncode == 3 and strict.stderr.count("\n") == 1 and "(--strict)" in strict.stderr
    assert slips["first"]["text"] in strict.stderr


def test_run_on_a_clean_scene_reports_no_slip(tmp_path):
    r = _run("drop_and_settle", "--steps", "200", "--json", "--strict")
    assert r.returncode == 0 and json.loads(r.stdout)["slips"] == {"count": 0, "first": None, "last": None,
                                                                  "checked": 1.0}
    text = _run("drop_and_settle", "--steps", "50")
    assert "slips       0 (no atom passed through" in text.stdout and "warning" not in text.stderr


def test_run_strict_refuses_a_start_overlap_before_stepping(tmp_path):
    (tmp_path / "o.yaml").write_text("atoms: {positions: [[0, 0, 0], [0.3, 0, 0]]}\ncollisions: all\n")
    r = _run(str(tmp_path / "o.yaml"), "--strict")
    assert r.returncode == 3 and r.stderr.count("\n") == 1
    assert "o.yaml: step 0 (t=0): atoms 0 (atoms #0) and 1 (atoms #1) may collide but start 0.3 apart" in r.stderr
    warned = _run(str(tmp_path / "o.yaml"), "--steps", "5")
    assert warned.returncode == 0 and "warning" in warned.stderr and "start 0.3 apart" in warned.stderr
