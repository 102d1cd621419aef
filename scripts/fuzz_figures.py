#!/usr/bin/env python3
"""Counts for docs/reliability.md: bad inputs tried per kind and how each was handled.

    .venv/bin/python scripts/fuzz_figures.py [--commands 20000] [--scenes 2000]

Commands: seeded random payloads (test_reliability.random_payloads: NaN, inf, 1e308, unknown and empty
names, wrong lengths, 5000-value arrays) through the node's Commands; each accepted one is applied and
the world stepped: the state must stay finite. Scenes: the mutated-YAML strategy of test_scene_fuzz
(hypothesis' example(), so not shrinking; the test itself runs 400 with shrinking). Anything that is
not an accept or a one-line error is counted as a failure (and would be a bug).
"""
from __future__ import annotations

import argparse
import collections
import json
import random
import sys
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))

import numpy as np  # noqa: E402


def commands(n: int) -> dict:
    from test_reliability import SCENE, random_payloads

    from atom_previz.engine import SimulationError, World, load_scene_text
    from atom_previz.control.commands import CommandError, Commands

    model = load_scene_text(SCENE, "two_strings.yaml")
    world = World(model)
    c = Commands(model, timeout=0.5, max_force=100.0, wrench_topic="/atom_previz/wrench",
                 actuators_topic="/atom_previz/actuators")
    out = collections.Counter()
    finite = True
    for i, p in enumerate(random_payloads(random.Random(2026), n)):
        if i % 2000 == 0:  # episodes of 2000 payloads (40 s of simulation): an undamped scene pushed at
            world.reset()  # random for minutes gathers speed until max_speed stops it (physics, not a bug)
            c.clear()
        topic = "wrench" if p[0] == "wrench" else "actuators"
        try:
            clamped = (c.set_wrench(p[1], p[2], p[3], world.state.time) if p[0] == "wrench"
                       else c.set_actuators(p[1], world.state.time))
            out[f"{topic}: accepted, clamped to max_force" if clamped else f"{topic}: accepted"] += 1
        except CommandError as e:
            one_line = "\n" not in str(e) and str(e).startswith("/atom_previz/")
            reason = str(e).split(": ", 1)[1]
            kind = ("empty frame_id" if "is empty" in reason else "unknown frame_id" if "is not a component" in reason
                    else "non-finite value" if "must be finite" in reason else "wrong length" if "values, expected"
                    in reason else "other")
            out[f"{topic}: rejected ({kind}, field {e.field})" + ("" if one_line else " NOT ONE LINE")] += 1
        except Exception as e:  # noqa: BLE001 - a failure of the handler: counted
            out[f"{topic}: FAILURE {type(e).__name__}"] += 1
        c.apply(world.state.x, world.state.time, world.control.force)
        try:
            world.step(2)
        except SimulationError as e:
            out["state: SimulationError (fault path) " + ("max_speed" if "max_speed" in str(e) else "")] += 1
            world.reset()
        finite &= bool(np.isfinite(world.state.x).all() and np.isfinite(world.state.v).all())
    out["state finite after every payload"] = int(finite)
    return dict(sorted(out.items()))


def scenes(n: int) -> dict:
    from hypothesis.errors import NonInteractiveExampleWarning
    from test_scene_fuzz import mutated

    from atom_previz.engine import SceneError, load_scene_text

    out = collections.Counter()
    strategy = mutated()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NonInteractiveExampleWarning)
        for _ in range(n):
            name, text = strategy.example()
            try:
                load_scene_text(text, f"{name}.yaml")
                out["loaded (a valid variation)"] += 1
            except SceneError as e:
                msg = str(e)
                ok = "\n" not in msg and msg.startswith(f"{name}.yaml: ")
                out[("one-line error naming file and key" if ok else "error NOT ONE LINE")] += 1
                if "constructor for the tag" in msg:
                    out["  of which: a YAML tag refused (safe loader; nothing constructed)"] += 1
            except Exception as e:  # noqa: BLE001
                out[f"FAILURE {type(e).__name__}"] += 1
    return dict(sorted(out.items()))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--commands", type=int, default=20000)
    ap.add_argument("--scenes", type=int, default=2000)
    args = ap.parse_args()
    res = {"commands": commands(args.commands), "scenes": scenes(args.scenes)}
    print(json.dumps(res, indent=1))
    bad = [k for part in res.values() for k in part if "FAILURE" in k or "NOT ONE LINE" in k]
    return 1 if bad else 0


if __name__ == "__main__":
    from atom_previz.engine.jit import prepare_cache

    prepare_cache()  # before any kernel runs, as every entry point does
    sys.exit(main())
