"""World with fixed atoms (`fixed: true`) and planes: the mirror-image law, held atoms, serial against
parallel, what the lists hold, and the energy. No timing assertions (scripts/bench_fixed.py times them).
"""
from __future__ import annotations

import hashlib

import numba
import numpy as np
import pytest

from atom_previz.engine import World, build_model, neighbors
from engine_cases import TOL, brute_run, run_world

INTEGRATORS = ["symplectic_euler", "euler", "velocity_verlet", "rk4"]
NORMAL = np.array([0.3, -0.4, 1.0]) / np.linalg.norm([0.3, -0.4, 1.0])
POINT = np.array([0.5, 0.25, -0.75])


def _mirror(x, v):
    """The mirror image about the plane (POINT, NORMAL) of positions x and velocities v."""
    s = (x - POINT) @ NORMAL
    return x - 2.0 * s[:, None] * NORMAL, v - 2.0 * (v @ NORMAL)[:, None] * NORMAL


def _plane_and_mirror(damping=0.001):
    """An atom flying at a tilted plane, and the explicit scene of it with its mirror image instead."""
    x = np.array([[1.0, -0.5, 2.5]])
    v = np.array([[0.4, 0.2, -1.5]])
    x = x + ((POINT - x) @ NORMAL + 3.0)[:, None] * NORMAL  # 3 in front of the plane
    v = v - ((v @ NORMAL) + 1.5)[:, None] * NORMAL  # coming at it at 1.5
    xm, vm = _mirror(x, v)
    common = {"tau": 0.01, "dt": 0.01, "damping": damping}
    plane = build_model({**common, "atoms": {"positions": x.tolist(), "velocities": v.tolist()},
                         "planes": [{"name": "p", "point": POINT.tolist(), "normal": (3 * NORMAL).tolist()}]},
                        source="<plane>")
    pair = build_model({**common, "atoms": {"positions": np.concatenate([x, xm]).tolist(),
                                            "velocities": np.concatenate([v, vm]).tolist()},
                        "collisions": "all"}, source="<mirror>")
    return plane, pair


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_a_plane_bounce_equals_the_bounce_off_the_mirror_image(integrator):
    plane, pair = _plane_and_mirror()
    wp = World(plane, integrator=integrator)
    wm = World(pair, integrator=integrator)
    closest = np.inf
    for _ in range(60):  # 600 steps: in, bounce (s < 1), out
        wp.step(10)
        wm.step(10)
        closest = min(closest, float((wp.state.x[0] - POINT) @ NORMAL))
        assert np.abs(wp.state.x[0] - wm.state.x[0]).max() < TOL
        assert np.abs(wp.state.v[0] - wm.state.v[0]).max() < TOL
    assert closest < 0.95  # it did reach the plane (s < 1: in contact)
    assert float(wp.state.v[0] @ NORMAL) > 0.5  # and came back (damped)


def test_the_plane_law_is_the_contact_law_at_twice_the_distance():
    from atom_previz.engine import laws

    for s in (0.1, 0.5, 0.99, 1.0, 1.5):
        # the impulse of a fixed atom at distance 2 s, along -n: d = -2 s, d2 = 4 s^2
        assert laws.plane_impulse(s) == -2.0 * s * min(1.0 - 4.0 / (4.0 * s * s), 0.0)
    assert laws.plane_impulse(0.0) == 0.0 and laws.plane_impulse(-0.5) == 0.0  # behind it: no force
    assert laws.plane_potential(np.array([0.5]))[0] == 0.5 * laws.contact_potential(np.array([1.0]))[0]


def anchored_scene(n_side=4, skin=0.4, gravity=-2.0):
    """A fixed floor (bonded within itself) under a bonded ball and a string, the string's foot linked to
    the floor, a plane below the floor's edge and a plane wall; fixed atoms listed first and in the middle
    of the scene order."""
    return build_model({
        "tau": 0.01, "dt": 0.01, "gravity": [0, 0, gravity], "skin": skin,
        "components": [
            {"name": "floor", "block": {"counts": [n_side, n_side, 1], "start": [-3, -3, 0], "spacing": 2.0},
             "fixed": True, "bonds": {"within": 2.1}},
            {"name": "ball", "block": {"counts": [2, 2, 2], "start": [-0.7, -0.6, 3.5], "spacing": 1.9},
             "bonds": {"within": 2.8}, "velocity": [0.3, 0.1, -1.0], "damping": 0.05},
            {"name": "post", "block": {"counts": [2, 1, 1], "start": [5.0, 5.0, 0.0], "spacing": 2.0},
             "fixed": True},
            {"name": "rope", "string": {"count": 6, "start": [3, -3, 2.0], "step": [0.0, 1.9, 0.3]},
             "bonds": {"nearest": 1}, "velocity": [0.5, 0, 0]},
        ],
        "links": [["rope", 0, "floor", 3], ["rope", 5, "post", 0]],
        "planes": [{"name": "ground", "point": [0, 0, -4], "normal": [0, 0, 1]},
                   {"name": "wall", "point": [9, 0, 0], "normal": [-1, 0.2, 0]}],
    }, source="<anchored>")


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_fixed_atoms_never_move_and_bond_and_collide(integrator):
    model = anchored_scene()
    fixed = model.fixed
    w = World(model, integrator=integrator)
    x0 = model.x0[fixed].copy()
    ball = slice(model.component("ball").start, model.component("ball").stop)
    touched = 0
    rising = -np.inf
    for _ in range(40):
        w.step(10)
        assert np.array_equal(w.state.x[fixed], x0)  # bit for bit
        assert not w.state.v[fixed].any()
        p = w.neighbor_pairs()
        touched = max(touched, int((fixed[p[:, 0]] ^ fixed[p[:, 1]]).sum()))
        rising = max(rising, float(w.state.v[ball, 2].mean()))
    assert touched > 0  # moving atoms were listed against fixed ones
    # the ball falls at its terminal speed 0.4 (damping) and meets the floor at about step 350: it only rises
    # when the fixed floor pushes it back up (by step 400 with every integrator; explicit Euler, which gains
    # energy in the contact, tears the ball's bonds soon after)
    assert rising > 0 and w.state.x[ball, 2].min() > 1.0
    assert w.state.x[~fixed][:, 2].min() > -4.0  # nothing went through the ground


@pytest.mark.parametrize("build", ["all-pairs", "grid"], indirect=True)
def test_a_fixed_atom_is_an_atom_held_in_place(build):
    """Against the brute-force reference with the fixed atoms held (engine_cases.brute_run: reference.py's laws,
    fixed rows never updated, planes by the mirror image)."""
    model = anchored_scene()
    w = World(model)
    w.step(200)
    x, v = brute_run(model, 200)
    assert np.abs(w.state.x - x).max() < TOL
    assert np.abs(w.state.v - v).max() < TOL


@pytest.mark.parametrize("integrator", ["symplectic_euler", "euler"])
def test_a_fixed_atom_steps_as_an_old_scene_whose_atom_is_reset_each_step(integrator):
    """The old engine, stepping one step at a time and putting the atoms back (position and zero velocity)
    after each: bit for bit the same moving atoms (fixed atoms last in the scene, so the sums run in the
    same order)."""
    model = anchored_scene()
    order = np.concatenate([np.flatnonzero(~model.fixed), np.flatnonzero(model.fixed)])
    inv = np.empty_like(order)
    inv[order] = np.arange(order.size)
    last = model.replace(x0=model.x0[order], v0=model.v0[order], fixed=model.fixed[order],
                         group=model.group[order], group_index=model.group_index[order], damping=model.damping[order],
                         bonds=inv[model.bonds], pairs=inv[model.pairs], components=(), actuators=())
    keep = ~(last.fixed[last.bonds[:, 0]] & last.fixed[last.bonds[:, 1]])  # fixed-fixed bonds: no effect
    # the planes are not an old law: neither scene has them
    new = last.replace(plane_point=None, plane_normal=None, plane_names=())
    old = new.replace(fixed=None, bonds=last.bonds[keep], bond_rest=last.bond_rest[keep], bond_law=last.bond_law[keep])
    wn = World(new, integrator=integrator)
    wo = World(old, integrator=integrator)
    assert not wn.reordered
    held = last.fixed
    for _ in range(150):
        wn.step(1)
        wo.step(1)
        x, v = wo.state.x.copy(), wo.state.v.copy()
        x[held] = last.x0[held]
        v[held] = 0.0
        wo.set_state(x, v, wo.state.time, wo.state.step)
        assert np.array_equal(wn.state.x, wo.state.x) and np.array_equal(wn.state.v, wo.state.v)


def _digest(x, v):
    return hashlib.sha1(x.tobytes() + v.tobytes()).hexdigest()


def floor_scene(side=20, moving=6):
    """A fixed floor of side^2 touching atoms (collide all) under a block of moving^3 atoms, above a plane:
    a grid-built scene (above the all-pairs size)."""
    return build_model({
        "tau": 0.01, "dt": 0.01, "gravity": [0, 0, -3],
        "components": [
            {"name": "box", "block": {"counts": [moving] * 3, "start": [-5, -5, 1.9], "spacing": 2.05},
             "bonds": {"within": 2.1}, "velocity": [0.4, -0.2, 0], "damping": 0.02},
            {"name": "floor", "block": {"counts": [side, side, 1], "start": [-side, -side, 0], "spacing": 2.0},
             "fixed": True},
        ],
        "planes": [{"name": "edge", "point": [14, 0, 0], "normal": [-1, 0, 0]}],
    }, source="<floor>")


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_serial_and_parallel_give_the_same_bits(integrator):
    model = floor_scene()
    assert (~model.fixed).sum() > neighbors.small_limit(True)
    ref = run_world(model, False, 1, steps=120, integrator=integrator)
    got = run_world(model, True, max(2, numba.config.NUMBA_NUM_THREADS), steps=120, integrator=integrator)
    assert _digest(*ref) == _digest(*got)
    assert np.array_equal(ref[0][model.fixed], model.x0[model.fixed])


def test_no_fixed_fixed_pair_is_ever_listed_and_fixed_fixed_bonds_are_dropped():
    model = anchored_scene()
    assert (model.fixed[model.bonds[:, 0]] & model.fixed[model.bonds[:, 1]]).any()  # the floor's own bonds
    w = World(model)
    assert w.system.bond_pairs.i.size + w.system.fixed.bonds.i.size == int(
        (~(model.fixed[model.bonds[:, 0]] & model.fixed[model.bonds[:, 1]])).sum())
    for _ in range(20):
        w.step(10)
        p = w.neighbor_pairs()
        assert not (model.fixed[p[:, 0]] & model.fixed[p[:, 1]]).any()
        assert (p[:, 0] < p[:, 1]).all() and np.array_equal(p, np.unique(p, axis=0))
    big = World(floor_scene())  # touching fixed atoms, the grid build
    big.step(30)
    p = big.neighbor_pairs()
    assert len(p) and not (big.model.fixed[p[:, 0]] & big.model.fixed[p[:, 1]]).any()
    assert big.system.rules.members.size == (~big.model.fixed).sum()  # the grid build bins the moving atoms only


def test_set_state_moves_fixed_atoms_and_keeps_them_there():
    model = anchored_scene()
    w = World(model)
    w.step(20)
    x = w.state.x.copy()
    x[model.fixed] += [0.0, 0.0, -0.5]
    v = w.state.v.copy()
    v[model.fixed] = 1.0  # a fixed atom's velocity is zero, whatever is set
    w.set_state(x, v)
    assert not w.state.v[model.fixed].any()
    w.step(50)
    assert np.array_equal(w.state.x[model.fixed], x[model.fixed])
    p = w.neighbor_pairs()
    assert not (model.fixed[p[:, 0]] & model.fixed[p[:, 1]]).any()


@pytest.mark.parametrize("integrator", ["velocity_verlet", "rk4"])
def test_energy_is_conserved_against_planes_and_fixed_atoms(integrator):
    """No damping, no gravity, a small step: kinetic plus bond, contact and plane potential stays put through
    bounces off a plane and a fixed atom (the plane's potential is half the pair's at 2 s: with the
    whole pair's the sum would jump at each bounce)."""
    m = build_model({
        "tau": 0.01, "dt": 0.002,
        "components": [
            {"name": "pair", "positions": [[0, 0, 2], [1.5, 0, 2.2]], "velocity": [1.5, 0.2, -1.0],
             "bonds": {"nearest": 1}},
            {"name": "post", "positions": [[4.5, 0.6, 1.2]], "fixed": True},
        ],
        "planes": [{"name": "floor", "point": [0, 0, 0], "normal": [0, 0, 1]},
                   {"name": "wall", "point": [6, 0, 0], "normal": [-1, 0, 0]}],
    }, source="<box>")
    w = World(m, integrator=integrator)
    e0 = w.energy()
    e = []
    low = np.inf
    near = np.inf
    for _ in range(300):
        w.step(10)
        e.append(w.energy())
        x = w.state.x
        low = min(low, x[:2, 2].min(), (6.0 - x[:2, 0]).min())
        near = min(near, np.linalg.norm(x[:2] - x[2], axis=1).min())
    assert low < 1.0 and near < 2.0  # the floor plane and the fixed atom were hit (in contact)
    assert np.abs(np.array(e) - e0).max() < 1e-3 * abs(e0)


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_an_atom_behind_a_plane_within_its_reach_feels_nothing(integrator):
    """A plane is one-sided: an atom 0.5 behind it (where the contact would push, were it in front) drifts
    straight on, while its mirror twin 0.5 in front is pushed away."""
    m = build_model({"atoms": {"positions": [[0, 0, -0.5], [10, 0, 0.5]], "velocities": [[0.1, 0, 0], [0.1, 0, 0]]},
                     "planes": [{"name": "floor", "point": [0, 0, 0], "normal": [0, 0, 1]}]}, "s.yaml")
    w = World(m, integrator=integrator)
    w.step(50)
    assert w.state.x[0].tolist() == pytest.approx([0.05, 0, -0.5], abs=1e-12) and w.state.v[0, 2] == 0.0
    assert w.state.x[1, 2] > 1.0 and w.state.v[1, 2] > 0


def wall_scene(speed=3.0, skin=2.0):
    """Atoms thrown at a fixed wall from 25 radii away, 12 apart: their lists are rebuilt on the way, and the
    nearest partner each list leaves out is a wall atom, whose distance alone says when the list must be
    rebuilt before they touch (a long skin makes the fixed grid's cells, and so its other bound, coarse)."""
    return build_model({
        "tau": 0.01, "skin": skin,
        "components": [
            {"name": "wall", "block": {"counts": [1, 14, 14], "start": [0, -13, -13], "spacing": 2.0},
             "fixed": True},
            {"name": "row", "block": {"counts": [1, 2, 2], "start": [25, -5.3, -6.1], "spacing": 12.0},
             "velocity": [-speed, 0.01, 0.02]},
        ]}, source="<wall>")


@pytest.mark.parametrize("build", ["all-pairs", "grid"], indirect=True)
def test_atoms_thrown_at_a_fixed_wall_bounce_across_list_rebuilds_as_the_reference(build):
    model = wall_scene()
    w = World(model)
    w.step(1500)
    assert w.neighbor_builds > 5  # the moving atoms' lists were rebuilt on the way in and out
    x, v = brute_run(model, 1500)
    assert np.abs(w.state.x - x).max() < TOL and np.abs(w.state.v - v).max() < TOL
    row = slice(model.component("row").start, None)
    assert (w.state.v[row, 0] > 0).all() and w.state.x[row, 0].min() > 1.5  # bounced back off the wall
