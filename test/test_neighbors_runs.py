"""The Verlet list along whole runs: every packaged scene's run equals a brute-force run at every step.

The brute-force side takes its collision pairs from the scene file's own rules, written out here
(collisions, collide, self_collision), not from the compiled model, so a bug in compiling the rules
cannot hit both sides; it steps with the reference impulses over every allowed pair (reference.py,
Appendix A's move()), plus the reference plane impulses where the scene has planes. Both sides run
symplectic Euler at dt = tau. A scene written with parts (use, pose, shape, planes) is first written out
as plain components by the loader's expansion (checked against the written-out form in test_parts.py).
"""
from itertools import combinations

import numpy as np
import pytest
import yaml

import reference
from atom_previz.engine import World, load_scene, packaged_scenes
from atom_previz.engine.motors import Motors

TOL = 1e-12  # max |x_list - x_brute| over all atoms, at every step up to the horizon
# steps compared: the scene's whole run, except where contacts make the two runs diverge chaotically
# from round-off (sums in another order): there the horizon stops before the first 1e-12 difference
# (measured: 4.6's strings differ by 5e-15 at step 1000, 1.5e-12 at 1460, 9e-9 at 2000, 2 at 4000);
# gripper_lift, run without its controller (the palm drops onto the ball), first exceeds 1e-12 at step 505;
# and the rope draped over the pole, whose two halves pull against each other over the top (7e-15 at step
# 500, 9e-13 at 800, 1.0e-12 at 806, 4e-11 at 1000); every other packaged scene stays within 1e-12 over its
# whole run
HORIZON = {"paper_4_6_nonrigid_strings": 1400, "gripper_lift": 480, "rope_over_pole": 750,
           "double_pendulum": 5000}  # chaotic: rounding grows past 1e-12 within 13,600 steps


def _count(c: dict) -> int:
    if "string" in c:
        return int(c["string"]["count"])
    if "block" in c:
        return int(np.prod(c["block"]["counts"]))
    return len(c["positions"])


def _positions(c: dict) -> np.ndarray:
    assert "shape" not in c and "mesh" not in c, "self_collision except_bonded on a shape: extend this test"
    if "string" in c:
        s = c["string"]
        return np.array(s["start"], float) + np.arange(s["count"])[:, None] * np.array(s["step"], float)
    if "block" in c:
        b = c["block"]
        nx, ny, nz = b["counts"]
        sp = np.broadcast_to(np.asarray(b["spacing"], float), (3,))
        ijk = np.array([(i, j, k) for k in range(nz) for j in range(ny) for i in range(nx)], float)
        return np.array(b["start"], float) + ijk * sp
    return np.array(c["positions"], float)


def _component_bonds(c: dict, start: int) -> set:
    """Bonded pairs of one component (only the forms the packaged scenes use with except_bonded)."""
    b = c.get("bonds", "none")
    if b == "none":
        return set()
    x, n = _positions(c), _count(c)
    if b == "rigid":
        return {(start + i, start + k) for i, k in combinations(range(n), 2)}
    if "nearest" in b:
        return {(start + i, start + k) for i in range(n) for k in range(i + 1, min(n, i + 1 + b["nearest"]))}
    if "within" in b:
        return {(start + i, start + k) for i, k in combinations(range(n), 2)
                if np.linalg.norm(x[i] - x[k]) <= b["within"]}
    raise AssertionError(f"bonds form {b!r}: extend this test")


def _plain(path) -> dict:
    """The scene's YAML; a scene with parts written out as plain components (leaf names, positions)."""
    from atom_previz.engine import parts
    from atom_previz.engine.sizes import MAX_ATOMS
    from atom_previz.engine.validate import Context

    data = yaml.safe_load(open(path))
    if not parts.uses_parts(data):
        return data
    return parts.expand(Context(str(path)), data, max_atoms=MAX_ATOMS).data


def brute_pairs(path) -> list:
    """Every pair (i < k) the scene file lets collide, by its rules read from the YAML."""
    data = _plain(path)
    if "components" not in data:  # explicit form: `collisions` is `all` (unbonded pairs) or a pair list
        n = len(data["atoms"]["positions"])
        col = data.get("collisions", [])
        if col == "all":
            bonded = {tuple(sorted((int(i), int(k)))) for i, k, *_ in data.get("bonds", [])}
            return [p for p in combinations(range(n), 2) if p not in bonded]
        return sorted({tuple(sorted((int(i), int(k)))) for i, k in col})
    comps = data["components"]
    counts = [_count(c) for c in comps]  # parts written out: shapes and meshes are positions now
    starts = np.cumsum([0] + counts)
    names = [c["name"] for c in comps]
    linked = {tuple(sorted((int(starts[names.index(a)]) + i % counts[names.index(a)],
                            int(starts[names.index(b)]) + k % counts[names.index(b)])))
              for a, i, b, k, *_ in data.get("links", [])}  # links are bonds: listed pairs collide except them
    pairs = set()
    for a, c in enumerate(comps):  # within a component: self_collision
        s0, n = int(starts[a]), counts[a]
        rule = c.get("self_collision", "none")
        if rule == "none":
            continue
        gap, except_bonded = 1, False
        if rule == "except_bonded":
            except_bonded = True
        elif isinstance(rule, dict):
            gap, except_bonded = rule.get("min_gap", 1), rule.get("except_bonded", False)
        else:
            assert rule == "all", rule
        bonded = _component_bonds(c, s0) if except_bonded else set()
        pairs |= {(s0 + i, s0 + k) for i, k in combinations(range(n), 2) if k - i >= gap} - bonded
    collide = data.get("collide", "all")  # between components: collide
    between = (list(combinations(range(len(comps)), 2)) if collide == "all" else [] if collide == "none"
               else [tuple(sorted(([c["name"] for c in comps].index(a), [c["name"] for c in comps].index(b))))
                     for a, b in collide])
    for a, b in between:
        pairs |= {(i, k) for i in range(starts[a], starts[a + 1]) for k in range(starts[b], starts[b + 1])} - linked
    return sorted(pairs)


def brute_step(m, x, v, pairs: np.ndarray, ext=None):
    """reference.paper_step over every allowed pair, given only those in contact: the others' Eq. 4 impulse
    is exactly zero, and adding zeros changes no sum (this keeps the 4.6 strings' 8,800 pairs cheap). `ext`:
    external forces (a robot's motors), as the World's control forces."""
    d = x[pairs[:, 1]] - x[pairs[:, 0]]
    touching = pairs[np.einsum("ij,ij->i", d, d) < 4.0]
    if not len(m.plane_names) and ext is None:
        return reference.paper_step(m, x, v, touching)
    j = reference.impulses(m, x, touching) - m.damping[:, None] * v
    if len(m.plane_names):
        j = j + reference.plane_impulses(m, x)
    v = v + j + m.tau * (m.gravity if ext is None else m.gravity + ext)  # paper_step with planes and forces
    v[m.fixed] = 0.0  # fixed atoms stay
    return x + m.tau * v, v


def _compare(name, steps):
    m = load_scene(name).replace(dt=load_scene(name).tau, integrator="symplectic_euler")
    pairs = np.array(brute_pairs(packaged_scenes()[name]), dtype=np.int64).reshape(-1, 2)
    w = World(m)
    motors = Motors(m) if m.joints else None  # a robot's motors on the brute-force run's own state
    x, v = m.x0.copy(), m.v0.copy()
    worst = 0.0
    for s in range(1, steps + 1):
        ext = None
        if motors is not None and motors.active:
            ext = np.zeros_like(x)
            motors.forces(x, v, (s - 1) * m.dt, m.dt, ext)
        x, v = brute_step(m, x, v, pairs, ext)
        w.step(1)
        d = float(np.max(np.abs(w.state.x - x)))
        worst = max(worst, d)
        assert d <= TOL, f"{name}: step {s}: the Verlet-list run is {d:.3g} from the brute-force one"
    return worst, w


@pytest.mark.parametrize("name", sorted(packaged_scenes()))
def test_verlet_list_run_equals_brute_force_run_at_every_step(name):
    m = load_scene(name)
    steps = min(HORIZON.get(name, m.steps), m.steps)
    _, w = _compare(name, steps)
    if name == "paper_4_6_nonrigid_strings":
        assert w.neighbor_builds > 10  # the list was rebuilt along the way: the margins were used
        assert w.contacts() > 0


def test_brute_step_is_the_reference_step():
    m = load_scene("paper_4_6_nonrigid_strings")
    pairs = np.array(brute_pairs(packaged_scenes()["paper_4_6_nonrigid_strings"]), dtype=np.int64)
    w = World(m)
    w.step(1200)  # strings in contact
    x, v = w.state.x.copy(), w.state.v.copy()
    assert len(pairs) > 8000
    for a, b in zip(brute_step(m, x, v, pairs), reference.paper_step(m, x, v, [tuple(p) for p in pairs])):
        np.testing.assert_array_equal(a, b)


def test_the_brute_pairs_are_the_compiled_ones_on_every_scene():
    """The rules written out above give the compiled model's allowed pairs (so both are right or both wrong
    in the same way is ruled out by the trajectory test, which uses these)."""
    for name, path in sorted(packaged_scenes().items()):
        assert brute_pairs(path) == reference.allowed_pairs(load_scene(name)), name
