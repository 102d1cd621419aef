"""Verlet lists: the grid builds (serial upper rows, parallel gather), the all-pairs build of small
scenes, margins and the run loop's margin check, `skin: auto`; against brute force.
"""
from __future__ import annotations

import numpy as np
import pytest

from atom_previz.engine import World, build_model, load_scene, neighbors
from atom_previz.engine.data import CellGrid, VerletList
from engine_cases import SCENES, allowed_pairs, list_build, random_cloud, small_or_grid_world, two_strings


@pytest.mark.parametrize("integrator", ["symplectic_euler", "euler"])
@pytest.mark.parametrize("make", SCENES, ids=["cloud-nonlinear", "cloud-linear", "cloud-pairs", "strings"])
def test_serial_loop_skips_margin_checks_only_while_no_atom_can_have_left_its_margin(make, integrator):
    """The serial loop skips the per-atom margin check while dt * (largest speed) summed since the build
    stays below the smallest margin. After every multi-step call a valid list must be valid for the
    positions (every member within its margin), and the run must equal the one that always checks."""
    model = make()
    w = World(model, integrator=integrator)
    w.parallel = False
    for _ in range(20):
        w.step(7)
        if w.system.verlet.meta[neighbors.META_VALID]:
            d = w.state.x - w.system.verlet.x_ref[:, :3]
            assert ((d * d).sum(axis=1) <= w.system.verlet.x_ref[:, 3])[model.collidable].all()
    x_skip = w.state.x.copy()
    # the loop's margin check (a vectorised count over all atoms) counts what moved() counts over the members
    rng = np.random.default_rng(5)
    x_ref = w.system.verlet.x_ref
    for scale in (0.3, 1.0, 3.0):
        x = x_ref[:, :3] + rng.normal(0.0, scale * np.sqrt(np.minimum(x_ref[:, 3], 1.0))[:, None] / 1.7,
                                      size=w.state.x.shape)
        count = neighbors.beyond(x, x_ref)
        assert count == neighbors.moved(x, x_ref, w.system.rules.members)[2]
        assert 0 < count < len(x) or scale == 0.3
    w = World(model, integrator=integrator)
    w.parallel = False
    for _ in range(140):
        w.step(1)  # one step per call: the bound starts afresh from the exact displacements
    assert np.array_equal(w.state.x, x_skip)


def test_margin_check_never_counts_atoms_outside_every_rule():
    """Atoms that collide with nothing hold an infinite allowance: the run loop's check counts members only."""
    model = random_cloud(3, collisions=[[0, 1], [2, 3], [1, 5]])
    w = World(model)
    w.step(3)
    assert int(model.collidable.sum()) == 5
    x = w.state.x + 100.0  # every atom far from where the list was built
    x_ref = w.system.verlet.x_ref
    finite = np.isfinite(x_ref[:, 3])  # members with an allowed partner left out of the list
    assert 0 < finite.sum() and not finite[~model.collidable].any()
    assert neighbors.beyond(x, x_ref) == neighbors.moved(x, x_ref, w.system.rules.members)[2] == finite.sum()


@pytest.mark.parametrize("parallel", [False, True])
def test_auto_skin_follows_the_speed_and_changes_no_result(parallel):
    """`skin: auto` picks each build's skin from the largest displacement per step since the last build,
    within [AUTO_SKIN_MIN, AUTO_SKIN_MAX]: long while atoms fly, short once they have slowed down (the
    chain's damping); the trajectory is the fixed skin's, bit for bit; reset() starts from the scene's."""
    from atom_previz.bench.scenes import chain_model

    model = chain_model(4096, steps=600)
    runs = []
    for auto in (False, True):
        w = World(model.replace(skin_auto=auto))
        w.parallel = parallel
        skins = []
        for _ in range(60):
            w.step(10)
            skins.append(w.system.cells.grid[neighbors.GRID_CUTOFF] - 2.0)
        runs.append((w.state.x.copy(), w.state.v.copy(), skins, w))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
    assert np.allclose(runs[0][2], model.skin, rtol=0, atol=1e-12)  # fixed: the scene's skin throughout
    skins = runs[1][2]
    assert all(neighbors.AUTO_SKIN_MIN <= s <= neighbors.AUTO_SKIN_MAX for s in skins)
    assert max(skins[:10]) >= 0.4 and skins[-1] < 0.25  # sigma 1 at the start; ~e^-6 of it at the end
    w = runs[1][3]
    w.reset()
    assert w.system.cells.grid[neighbors.GRID_CUTOFF] == 2.0 + model.skin


@pytest.mark.parametrize("make", SCENES + [lambda: load_scene("paper_4_6_nonrigid_strings")],
                         ids=["cloud-nonlinear", "cloud-linear", "cloud-pairs", "strings", "paper-4.6"])
def test_all_pairs_build_lists_what_the_grid_lists_and_its_margins_are_safe(make):
    """Same rows as the grid build at states along a run; each margin at least the grid's and never more
    than half the gap (distance - 2) to the atom's nearest allowed partner left out of its row."""
    model = make()
    allowed = allowed_pairs(model)
    w = World(model)
    for _ in range(6):
        w.step(25)
        x = w.state.x.copy()
        small, m_small, ws = list_build(model, x, True)
        grid, m_grid, _ = list_build(model, x, False)
        assert np.array_equal(small, grid)
        assert (m_small >= m_grid).all()
        # brute force: nearest allowed partner beyond the cutoff, per atom
        d = np.linalg.norm(x[allowed[:, 1]] - x[allowed[:, 0]], axis=1)
        out = d > 2.0 + model.skin
        near = np.full(model.n_atoms, np.inf)
        np.minimum.at(near, allowed[out, 0], d[out])
        np.minimum.at(near, allowed[out, 1], d[out])
        members = model.collidable
        assert (np.sqrt(m_small[members]) <= (near[members] - 2.0) / 2.0).all()
        # and every allowed pair within the cutoff is listed
        within = {tuple(p) for p in allowed[~out].tolist()}
        assert within == {tuple(p) for p in small.tolist()}


def test_all_pairs_build_grows_rows_and_keeps_the_simulation_bit_for_bit():
    """A packed cluster (rows far wider than 8) and Section 4.6: the all-pairs build and the grid build
    give the same simulation, bit for bit (rows are sorted sets; partners out of reach add exact zeros)."""
    rng = np.random.default_rng(3)
    g = np.stack(np.meshgrid(*[np.arange(4)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)[:61]
    x = g * 0.9 + rng.uniform(-0.05, 0.05, size=g.shape)  # 61 atoms: m not a multiple of 8
    cluster = build_model({"tau": 0.01, "atoms": {"positions": x.tolist(),
                                                  "velocities": rng.normal(0, 1, x.shape).tolist()},
                           "collisions": "all", "damping": 0.05}, source="<cluster>")
    for model, steps in ((cluster, 300), (load_scene("paper_4_6_nonrigid_strings"), 4000)):
        runs = []
        for small in (True, False):
            w = small_or_grid_world(model, small)
            w.step(steps)
            runs.append((w.state.x.copy(), w.state.v.copy(), w.neighbor_builds))
        assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
        assert runs[0][2] > 1
    w = World(cluster)  # the cluster's rows outgrew the initial width of 8 through the all-pairs build
    w.step(1)
    assert w.system.verlet.nbr.shape[1] > 8 and w.system.small is not None


def test_only_small_scenes_build_over_all_pairs():
    from atom_previz.bench.scenes import chain_model

    plain = neighbors.small_limit(True)  # the chain: every pair may collide (plain_rules)
    assert plain < neighbors.small_limit(False) == neighbors.SMALL_MEMBERS
    assert World(chain_model(plain))._allow.shape == (plain,) * 2
    assert World(chain_model(plain + 1))._allow.size == 0
    ruled = load_scene("paper_4_6_nonrigid_strings")  # strings that do not collide with themselves
    assert not neighbors.plain_rules(ruled.rule, ruled.self_gap, ruled.pairs.size > 0)
    assert World(ruled)._allow.size > 0  # all pairs up to SMALL_MEMBERS members
    big = build_model({"components": [  # ruled too, above the plain limit and within the ruled one
        {"name": "s", "string": {"count": plain + 8, "start": [0, 0, 0], "step": [2.5, 0, 0]},
         "self_collision": {"min_gap": 3}}]})
    assert World(big)._allow.shape == (plain + 8,) * 2


def test_plain_rules_only_where_every_pair_may_collide():
    """The grid builds skip the rules for the margins (any candidate beyond the cutoff counts) only in
    scenes where the group rules let every pair collide; elsewhere a non-colliding neighbour must not
    shrink a margin (bodies that do not collide with themselves would rebuild for nothing)."""
    from atom_previz.bench.scenes import block_model, chain_model

    def plain(model):
        return neighbors.plain_rules(model.rule, model.self_gap, model.pairs.size > 0)

    assert plain(chain_model(1000)) and plain(block_model(1000))
    assert not plain(two_strings(4))  # groups that do not collide, self gaps
    assert not plain(random_cloud(3, collisions="pairs"))  # declared pairs
    model = two_strings(4)
    w = World(model)
    w.step(40)
    x = w.state.x.copy()
    grid, m_grid, _ = list_build(model, x, False)
    small, m_small, _ = list_build(model, x, True)
    assert np.array_equal(grid, small)
    # the ruled margins stay exact up to the cell block: equal to the all-pairs ones wherever the nearest
    # allowed partner left out lies within the block (most atoms here)
    assert (m_small >= m_grid).all() and np.mean(m_small == m_grid) > 0.5


def _parallel_rows(w: World, x: np.ndarray, upper: bool = False):
    """neighbors.build_parallel's rows for x (full rows, or their upper halves: what parallel worlds build),
    with the world's scene arrays."""
    from atom_previz.engine import forces

    s = w.system
    n = x.shape[0]
    width = 2 * w.system.verlet.nbr.shape[1] + 8
    while True:
        nbr, nbr_n = np.zeros((n, width), dtype=np.int32), np.zeros(n, dtype=np.int32)
        meta, x_ref, grid = np.zeros(neighbors.META_SIZE, dtype=np.int64), s.verlet.x_ref.copy(), s.cells.grid.copy()
        verlet = VerletList(s.verlet.skin, x_ref, nbr, nbr_n, s.verlet.pairs.copy(), meta)
        cells = CellGrid(s.cells.cell_start.copy(), s.cells.cell_atoms.copy(), grid)
        if neighbors.build_parallel(x, s.rules, s.bonds, grid[neighbors.GRID_CUTOFF], verlet, cells, upper):
            return nbr, nbr_n, x_ref[:, 3], neighbors.rows_to_pairs(nbr, nbr_n), \
                forces.count_contacts(x, nbr, nbr_n), meta
        width = int(meta[neighbors.META_NEED]) + 4


@pytest.mark.parametrize("make", [lambda: random_cloud(5, n=700, box=20.0), lambda: two_strings(9)],
                         ids=["cloud-700", "strings"])
def test_serial_grid_build_writes_the_upper_half_of_the_parallel_rows(make, monkeypatch):
    """The serial grid build writes each pair into the lower atom's row only (all the steps read); its rows
    are exactly the gather build's (build_parallel) with the partners below each atom left out, its margins
    the same, and the pairs any reader sees are the same."""
    monkeypatch.setattr(neighbors, "SMALL_MEMBERS", 0)
    model = make()
    w = World(model)
    w.step(30)
    x = w.state.x.copy()
    v = World(model)
    v.set_state(x, np.zeros_like(x))
    sp = v.neighbor_pairs()
    vl = v.system.verlet
    sr, sn, sm, sc, smeta = vl.nbr.copy(), vl.nbr_n.copy(), vl.x_ref[:, 3].copy(), v.contacts(), vl.meta.copy()
    pr, pn, pm, pp, pc, pmeta = _parallel_rows(v, x)
    assert smeta[neighbors.META_HALF] == 1 and pmeta[neighbors.META_HALF] == 0
    for i in range(model.n_atoms):
        full = pr[i, :pn[i]]
        assert np.array_equal(sr[i, :sn[i]], full[full > i])
    members = model.collidable
    assert np.array_equal(sm[members], pm[members]) and np.array_equal(sp, pp) and sc == pc
    assert smeta[neighbors.META_PAIRS] == len(sp) > 0
    ur, un, um, up, uc, umeta = _parallel_rows(v, x, upper=True)  # the parallel worlds' build
    assert umeta[neighbors.META_HALF] == 1 and np.array_equal(un, sn) and np.array_equal(um[members], sm[members])
    assert all(np.array_equal(ur[i, :un[i]], sr[i, :sn[i]]) for i in range(model.n_atoms))
    assert np.array_equal(up, sp) and uc == sc
