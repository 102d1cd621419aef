"""Each force kernel against its obvious reference; Newton's third law; neighbour lists vs brute force."""
import numpy as np
import pytest

import reference
from atom_previz.engine import World, build_model, load_scene, packaged_scenes
from atom_previz.engine import forces


def random_scene(seed, n=60, box=8.0, law="nonlinear", n_bonds=80):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-box / 2, box / 2, (n, 3))
    bonds = []
    while len(bonds) < n_bonds:
        i, k = rng.integers(0, n, 2)
        if i != k:
            bonds.append([int(i), int(k), float(rng.uniform(0.2, 3.0))])
    return build_model({"atoms": {"positions": x.tolist(), "velocities": rng.normal(0, 2, (n, 3)).tolist()},
                        "bonds": bonds, "bond_law": law, "collisions": "all"})


@pytest.mark.parametrize("law", ["nonlinear", "linear"])
def test_bond_kernel_equals_reference(law):
    m = random_scene(1, law=law)
    w = World(m)
    out = np.zeros_like(m.x0)
    forces.add_bond_impulses(m.x0, w._bond_start, w._bond_other, w._bond_rest, w._bond_law, out)
    ref = np.zeros_like(m.x0)
    for (i, k), r in zip(m.bonds, m.bond_rest):
        f = reference.fb(m.x0[i], m.x0[k], r, linear=(law == "linear"))
        ref[i] += f
        ref[k] -= f
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-12)


def test_bond_law_values_match_paper_formulas():
    ci, ck = np.zeros(3), np.array([0.0, 4.0, 0.0])
    # Section 4.1 first tick: distance 4, rest 2: (c_k - c_i)(1 - 4/16) = (0, 3, 0)
    np.testing.assert_allclose(reference.fb(ci, ck, 2.0), [0, 3, 0])
    np.testing.assert_allclose(reference.fb(ci, ck, 2.0, linear=True), [0, 2, 0])
    # collision: nothing at or beyond distance 2, a push apart below it
    assert np.all(reference.fc(ci, np.array([0, 2.0, 0])) == 0)
    assert reference.fc(ci, np.array([0, 1.0, 0]))[1] < 0


@pytest.mark.parametrize("seed", [2, 3, 4])
def test_total_impulse_equals_brute_force_and_newton_third_law(seed):
    m = random_scene(seed)
    w = World(m)
    j = w.impulses()
    ref = reference.impulses(m, m.x0)
    np.testing.assert_allclose(j, ref, rtol=0, atol=1e-12)
    # Newton's third law: internal impulses sum to zero
    assert np.abs(j.sum(axis=0)).max() < 1e-10


def test_pair_forces_are_exactly_antisymmetric():
    rng = np.random.default_rng(5)
    for _ in range(100):
        a, b = rng.normal(0, 1, 3), rng.normal(0, 1, 3)
        assert np.array_equal(reference.fb(a, b, 0.7), -reference.fb(b, a, 0.7))
        assert np.array_equal(reference.fc(a, b), -reference.fc(b, a))


@pytest.mark.parametrize("name", sorted(packaged_scenes()))
def test_neighbour_list_equals_brute_force_along_each_packaged_scene(name):
    """At states sampled along the whole run, Verlet-list impulses = brute force to 1e-12."""
    m = load_scene(name)
    w = World(m)
    pairs = reference.allowed_pairs(m)
    samples = 8
    per = max(1, m.steps // samples)
    for _ in range(samples):
        w.step(per)
        ref = reference.impulses(m, w.state.x, pairs)
        np.testing.assert_allclose(w.impulses(), ref, rtol=0, atol=1e-12, err_msg=f"{name} at step {w.state.step}")


def test_neighbour_list_trajectory_equals_brute_force_trajectory():
    """A short run of the 4.6 scene through the Verlet list equals a brute-force run to 1e-12."""
    m = load_scene("paper_4_6_nonrigid_strings")
    w = World(m)
    pairs = reference.allowed_pairs(m)
    x, v = m.x0.copy(), m.v0.copy()
    for _ in range(250):  # through first contact (~step 170)
        x, v = reference.paper_step(m, x, v, pairs)
    w.step(250)
    assert w.contacts() > 0 or w.neighbor_builds > 1
    np.testing.assert_allclose(w.state.x, x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(w.state.v, v, rtol=0, atol=1e-12)


def test_rebuilds_and_cell_crossings_keep_equality():
    """Fast atoms in a small box cross many cells; every step must match brute force."""
    rng = np.random.default_rng(7)
    n = 40
    x = rng.uniform(-6, 6, (n, 3))
    m = build_model({"atoms": {"positions": x.tolist(), "velocities": rng.normal(0, 8, (n, 3)).tolist()},
                     "collisions": "all", "skin": 0.3})
    w = World(m)
    pairs = reference.allowed_pairs(m)
    for _ in range(60):
        w.step(5)
        np.testing.assert_allclose(w.impulses(), reference.impulses(m, w.state.x, pairs), rtol=0, atol=1e-12)
    assert w.neighbor_builds > 5
