"""Each force kernel against its obvious reference; Newton's third law; neighbour lists vs brute force."""
import numpy as np
import pytest

import reference
from atom_previz.engine import World, build_model, forces, load_scene, neighbors, packaged_scenes
from atom_previz.engine.data import Kick
from engine_cases import SCENES, TOL, allowed_pairs, brute_impulses


def random_scene(seed, n=60, box=8.0, law="nonlinear", n_bonds=80, collisions="all"):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-box / 2, box / 2, (n, 3))
    bonds = []
    while len(bonds) < n_bonds:
        i, k = rng.integers(0, n, 2)
        if i != k:
            bonds.append([int(i), int(k), float(rng.uniform(0.2, 3.0))])
    return build_model({"atoms": {"positions": x.tolist(), "velocities": rng.normal(0, 2, (n, 3)).tolist()},
                        "bonds": bonds, "bond_law": law, "collisions": collisions})


@pytest.mark.parametrize("law", ["nonlinear", "linear"])
def test_bond_kernel_equals_reference(law):
    """Bonds alone (no collisions): the engine's impulses (laws.bond_coefficient in every kernel) = Eq. 3."""
    m = random_scene(1, law=law, collisions=[])
    w = World(m)
    out = w.impulses(m.x0)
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
    """At states sampled along the whole run, Verlet-list impulses = brute force to 1e-12 (planes included);
    a fixed atom takes no impulse (it is not integrated), so its row is zero."""
    m = load_scene(name)
    w = World(m)
    pairs = reference.allowed_pairs(m)
    samples = 8
    per = max(1, m.steps // samples)
    for _ in range(samples):
        w.step(per)
        ref = reference.impulses(m, w.state.x, pairs) + reference.plane_impulses(m, w.state.x)
        ref[m.fixed] = 0.0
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


@pytest.mark.parametrize("make", SCENES[:2] + SCENES[3:], ids=["cloud-nonlinear", "cloud-linear", "strings"])
def test_impulses_match_brute_force_along_a_run(make):
    """Per evaluation, at many states, including right before and after rebuilds."""
    model = make()
    pairs = allowed_pairs(model)
    w = World(model)
    for _ in range(30):
        w.step(3)
        w.ensure_neighbors()
        sy = w.system
        j = np.zeros_like(w.state.x)
        forces.impulses(w.state.x, sy.bonds, sy.verlet.nbr, sy.verlet.nbr_n, j)
        jp = np.zeros_like(j)
        forces.impulses_parallel(w.state.x, sy.bonds, sy.verlet.nbr, sy.verlet.nbr_n, jp)
        ref = brute_impulses(model, w.state.x, pairs)
        assert np.abs(j - ref).max() < TOL * max(1.0, np.abs(ref).max())
        assert np.array_equal(j, jp)
        jq = np.full_like(j, np.nan)  # each pair once (serial velocity_verlet, rk4): the same bits
        forces.pair_sums(w.state.x, sy.bond_pairs, sy.verlet.pairs, sy.verlet.meta[neighbors.META_PAIRS], jq)
        assert np.array_equal(j, jq) and np.array_equal(np.signbit(j), np.signbit(jq))
        # the list holds every allowed pair in contact
        listed = set(map(tuple, w.neighbor_pairs().tolist()))
        d = np.linalg.norm(w.state.x[pairs[:, 1]] - w.state.x[pairs[:, 0]], axis=1)
        assert all(tuple(p) in listed for p in pairs[d < 2.0].tolist())


@pytest.mark.parametrize("make", SCENES, ids=["cloud-nonlinear", "cloud-linear", "cloud-pairs", "strings"])
@pytest.mark.parametrize("euler", [False, True], ids=["symplectic_euler", "euler"])
def test_serial_pair_step_equals_the_gather_bit_for_bit(make, euler):
    """The serial step computes each pair once, in flat loops over the bonds and the contact pairs,
    and scatters the opposite impulse; the parallel step does the same in blocks of atoms; the gather
    computes each pair from both sides. Same new state to the last bit (signs of zero included), at many
    states, any number of blocks, and the same as the integrator's formulas written in numpy on the
    gather's sums."""
    model = make()
    w = World(model)
    rng = np.random.default_rng(3)
    ext = rng.normal(0.0, 1.0, size=w.state.x.shape)
    gravity = np.array([0.0, -9.81, 0.5])
    s, dt = 0.7, 0.01
    for _ in range(12):
        w.step(5)
        w.ensure_neighbors()
        sy = w.system
        x, v = w.state.x, w.state.v
        assert sy.blocks is None and sy.verlet.meta[neighbors.META_PAIRS] == len(w.neighbor_pairs())
        j = np.zeros_like(x)
        forces.impulses(x, sy.bonds, sy.verlet.nbr, sy.verlet.nbr_n, j)
        # pushed atoms; and no push at all (ext all +0.0: the kick does not read it), gravity with a -0.0
        for e, g, push in ((ext, gravity, True), (np.zeros_like(ext), np.array([-0.0, -9.81, 0.0]), False)):
            vr = v + s * (j - w.damping[:, None] * v) + dt * (g + e)  # numpy: each operation rounded once
            xr = x + dt * (v if euler else vr)
            q = (vr * vr).sum(axis=1)
            qhi, qlo = np.quantile(q, 0.9), np.quantile(q, 0.5)  # thresholds some new speeds exceed
            counts = (0, (q > qhi).sum(), (q > qlo).sum())
            vh, xh = np.full_like(x, np.nan), np.full_like(x, np.nan)  # the serial step must overwrite everything
            nh = forces.step_pairs(x, sy.bond_pairs, sy.verlet.pairs, sy.verlet.meta[neighbors.META_PAIRS], vh,
                                   Kick(v, w.damping, g, e, s, dt, 1e6, xh, euler, push, qhi, qlo))
            n = len(x)
            vg, xg = np.full_like(x, np.nan), np.full_like(x, np.nan)  # the parallel gather, then the kick
            forces.impulses_parallel(x, sy.bonds, sy.verlet.nbr, sy.verlet.nbr_n, vg)
            ng = forces.kick_range(x, vg, Kick(v, w.damping, g, e, s, dt, 1e6, xg, euler, push, qhi, qlo), 0, n)
            assert nh == ng == counts and forces.max_speed2(vh) == q.max()
            outs = [(vh, vr), (xh, xr), (vg, vr), (xg, xr)]
            # the parallel step: blocks of atoms, each adding the pairs from earlier blocks first; any number
            # of blocks (empty ones too) gives the same sums
            for blocks, kernel in ((1, forces.block_step), (2, forces.block_step_parallel), (3, forces.block_step),
                                   (7, forces.block_step_parallel), (n + 2, forces.block_step)):
                bounds = (np.arange(blocks + 1) * n) // blocks
                vb, xb = np.full_like(x, np.nan), np.full_like(x, np.nan)
                nb = kernel(x, sy.bond_pairs, sy.verlet.pairs, sy.verlet.meta[neighbors.META_PAIRS],
                            sy.verlet.meta[neighbors.META_GAP], bounds, vb,
                            Kick(v, w.damping, g, e, s, dt, 1e6, xb, euler, push, qhi, qlo))
                assert nb == counts
                outs += [(vb, vr), (xb, xr)]
            for a, b in outs:
                assert np.array_equal(a, b) and np.array_equal(np.signbit(a), np.signbit(b))
        vh[0, 1] = np.nan
        assert forces.kick_range(x, vh, Kick(v, w.damping, g, e, s, dt, 1e6, xh, euler, False, np.inf, np.inf), 0,
                                 len(x))[0] == 1
