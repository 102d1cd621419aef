"""Fuzzing scene files: any mutation of a packaged scene loads, or fails with one line naming file and key."""
import copy
import math
import os
import re

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from atom_previz.engine import SceneError, load_scene_text, packaged_scenes

SCENES = {name: path.read_text() for name, path in sorted(packaged_scenes().items())}
# a scene's mesh and part files resolve relative to its own folder: load each text as its file
SOURCES = {name: str(path) for name, path in packaged_scenes().items()}

WEIRD = st.sampled_from([None, True, False, "", "all", "none", "rigid", "nan", -1, 0, 1, 2.5, -0.5, 1e308, -1e308,
                         float("nan"), float("inf"), float("-inf"), 10 ** 9, 10 ** 12, 2 ** 63, [], [[]], [1, 2],
                         [[0, 0, 0]], [[0, 0, 0], [0, 0, 0]], {}, {"a": 1}, {"nearest": 0}, {"min_gap": -3},
                         [[0, 1, 2.0]], [[0, 0]], [[0, 1]], [["a", "b"]], [0, 0, 0], [1, "x", 3]])
KEYS = st.sampled_from(["tau", "dt", "integrator", "steps", "atoms", "bonds", "collisions", "damping", "gravity",
                        "components", "collide", "links", "positions", "velocities", "string", "block", "count",
                        "start", "step", "counts", "spacing", "velocity", "self_collision", "actuators", "name",
                        "bogus", "max_speed", "skin", "rest", "law", "within", "nearest", "rigid", "min_gap"])


def paths(node, prefix=()):
    """Every (container, key) location in a parsed scene."""
    out = []
    if isinstance(node, dict):
        for k, v in node.items():
            out.append((node, k))
            out += paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node[:6]):
            out.append((node, i))
            out += paths(v, prefix + (i,))
    return out


@st.composite
def mutated(draw):
    name = draw(st.sampled_from(sorted(SCENES)))
    data = yaml.safe_load(SCENES[name])
    for _ in range(draw(st.integers(1, 4))):
        places = paths(data)
        kind = draw(st.sampled_from(["replace", "delete", "add", "coincide"]))
        if not places or kind == "add":
            target = draw(st.sampled_from([c for c, _ in places if isinstance(c, dict)] or [data]))
            target[draw(KEYS)] = copy.deepcopy(draw(WEIRD))
            continue
        container, key = draw(st.sampled_from(places))
        if kind == "replace":
            container[key] = copy.deepcopy(draw(WEIRD))
        elif kind == "delete":
            del container[key]
        elif isinstance(container, list) and len(container) > 1 and isinstance(container[0], list):
            container[1] = container[0]  # two coincident atoms (or a duplicated entry)
    text = yaml.safe_dump(data, default_flow_style=None)
    if draw(st.booleans()):
        text = draw(st.sampled_from(["", "!!python/object/apply:os.system ['true']\n", "%TAG ! x\n",
                                     "atoms: &a [*a]\n", "{", "- - -\n", "tau: !!binary AAAA\n"])) + text
    return name, text


# CI replays a fixed set of examples (derandomize); elsewhere every run explores new ones.
# ATOM_PREVIZ_FUZZ_EXAMPLES raises the count for a longer hunt.
@settings(max_examples=int(os.environ.get("ATOM_PREVIZ_FUZZ_EXAMPLES", 400)), deadline=None,
          derandomize=os.environ.get("CI") == "true", suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_mutated_scenes_load_or_fail_in_one_line(case):
    name, text = case
    try:
        model = load_scene_text(text, SOURCES[name])
    except SceneError as e:
        msg = str(e)
        assert "\n" not in msg and msg.startswith(f"{SOURCES[name]}: "), msg
        assert re.match(rf"{re.escape(SOURCES[name])}: \S", msg)
        return
    # what loads is a valid model: finite, consistent arrays
    assert model.n_atoms > 0 and model.x0.shape == (model.n_atoms, 3)
    assert all(math.isfinite(v) for v in (model.tau, model.dt)) and model.dt > 0
    assert (model.bonds < model.n_atoms).all() and (model.bonds >= 0).all()
