"""Fast kernels (issue 6): Verlet rows over the cell grid, serial and parallel, against brute force.

The reference here is the obvious one: every pair the scene's rules allow,
summed in numpy with no spatial structure. No timing assertions.
"""
from __future__ import annotations

import numba
import numpy as np
import pytest

from atom_previz.engine import SimulationError, World, build_model, load_scene, neighbors
from atom_previz.engine.model import RULE_EXCEPT_BONDED, RULE_NONE

TOL = 1e-12


# --------------------------------------------------------------------------- brute force
def allowed_pairs(model) -> np.ndarray:
    """All pairs i < k that the scene's collision rules allow (an N^2 loop in numpy)."""
    n = model.n_atoms
    i, k = np.triu_indices(n, 1)
    gi, gk = model.group[i], model.group[k]
    r = model.rule[gi, gk]
    ok = r != RULE_NONE
    same = gi == gk
    gap = np.abs(model.group_index[i] - model.group_index[k])
    ok &= ~(same & (gap < model.self_gap[gi]))
    bonded = set(map(tuple, np.sort(model.bonds, axis=1).tolist()))
    is_bonded = np.array([(a, b) in bonded for a, b in zip(i.tolist(), k.tolist())], dtype=bool)
    ok &= ~((r == RULE_EXCEPT_BONDED) & is_bonded)
    if model.pairs.size:
        declared = set(map(tuple, np.sort(model.pairs, axis=1).tolist()))
        ok |= np.array([(a, b) in declared for a, b in zip(i.tolist(), k.tolist())], dtype=bool)
    return np.stack([i[ok], k[ok]], axis=1)


def brute_impulses(model, x: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """J_i = sum of Eq. 3 over i's bonds + sum of Eq. 4 over every allowed pair."""
    j = np.zeros_like(x)
    b = model.bonds
    if b.size:
        d = x[b[:, 1]] - x[b[:, 0]]
        d2 = (d * d).sum(axis=1)
        r = model.bond_rest
        c = np.where(model.bond_law == 0, 1.0 - r * r / d2, 1.0 - r / np.sqrt(d2))
        f = c[:, None] * d
        np.add.at(j, b[:, 0], f)
        np.add.at(j, b[:, 1], -f)
    if pairs.size:
        d = x[pairs[:, 1]] - x[pairs[:, 0]]
        d2 = (d * d).sum(axis=1)
        c = np.minimum(1.0 - 4.0 / d2, 0.0)
        f = c[:, None] * d
        np.add.at(j, pairs[:, 0], f)
        np.add.at(j, pairs[:, 1], -f)
    return j


def brute_run(model, steps: int):
    """symplectic_euler (Appendix A) with brute-force impulses."""
    pairs = allowed_pairs(model)
    x, v = model.x0.copy(), model.v0.copy()
    s = model.dt / model.tau
    m = model.damping[:, None]
    for _ in range(steps):
        j = brute_impulses(model, x, pairs)
        v = v + s * (j - m * v) + model.dt * model.gravity
        x = x + model.dt * v
    return x, v


# --------------------------------------------------------------------------- random scenes
def random_cloud(seed: int, n: int = 120, box: float = 9.0, speed: float = 2.0, collisions="all"):
    """Atoms in a box, some bonded, moving fast enough to cross cells and force list rebuilds."""
    rng = np.random.default_rng(seed)
    # a jittered lattice keeps atoms apart (no coincident pairs) yet dense enough to collide
    side = int(np.ceil(n ** (1 / 3)))
    g = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)[:n]
    x = g * (box / side) + rng.uniform(-0.3, 0.3, size=(n, 3))
    v = rng.normal(0.0, speed, size=(n, 3))
    near = [(a, b) for a in range(n) for b in range(a + 1, n) if np.linalg.norm(x[a] - x[b]) < 1.9]
    pick = rng.choice(len(near), size=min(len(near), n // 3), replace=False)
    bonds = [[int(near[p][0]), int(near[p][1]), float(rng.uniform(1.0, 2.5))] for p in pick]
    if collisions == "pairs":
        cand = [(a, b) for a in range(n) for b in range(a + 1, n) if np.linalg.norm(x[a] - x[b]) < 4.0]
        sel = rng.choice(len(cand), size=len(cand) // 2, replace=False)
        collisions = [[int(cand[p][0]), int(cand[p][1])] for p in sel]
    return build_model({"tau": 0.01, "dt": 0.01, "atoms": {"positions": x.tolist(), "velocities": v.tolist()},
                        "bonds": bonds, "collisions": collisions, "damping": 0.02,
                        "bond_law": "nonlinear" if seed % 2 else "linear",
                        "skin": float(rng.choice([0.2, 0.4, 1.0]))}, source=f"<random {seed}>")


def two_strings(seed: int):
    """Components form: strings with an index-gap self rule and an except-bonded block, colliding."""
    rng = np.random.default_rng(seed)
    return build_model({
        "tau": 0.01,
        "components": [
            {"name": "a", "string": {"count": 40, "start": [-4, -5, -5], "step": [0, 0.25, 0.25]},
             "velocity": [3, 0, 0], "bonds": {"nearest": 1}, "self_collision": {"min_gap": 8}},
            {"name": "b", "string": {"count": 40, "start": [4, -5, 5], "step": [0, 0.25, -0.25]},
             "velocity": [-3, 0, 0], "bonds": {"nearest": 2}, "self_collision": {"min_gap": 5}},
            {"name": "c", "block": {"counts": [3, 3, 3], "start": [-1, 3, -1], "spacing": 1.5},
             "velocity": [0, -float(rng.uniform(2, 4)), 0], "bonds": {"within": 1.6},
             "self_collision": "except_bonded"},
        ],
        "collide": [["a", "b"], ["b", "c"], ["a", "c"]],
    }, source=f"<strings {seed}>")


SCENES = [lambda: random_cloud(1), lambda: random_cloud(2), lambda: random_cloud(3, collisions="pairs"),
          lambda: two_strings(4)]


# --------------------------------------------------------------------------- tests
@pytest.fixture(params=["all-pairs", "grid"])
def build(request, monkeypatch):
    """Small scenes build their lists over all pairs; "grid" makes them use the cell grid of big scenes."""
    if request.param == "grid":
        monkeypatch.setattr(neighbors, "SMALL_MEMBERS", 0)
    return request.param


@pytest.mark.parametrize("make", SCENES, ids=["cloud-nonlinear", "cloud-linear", "cloud-pairs", "strings"])
@pytest.mark.parametrize("parallel", [False, True], ids=["serial", "parallel"])
def test_trajectory_matches_brute_force(make, parallel, build):
    model = make()
    steps = 60
    w = World(model)
    assert (w._allow.size > 0) == (build == "all-pairs")
    w.parallel = parallel
    w.step(steps)
    assert w.neighbor_builds > 1  # atoms crossed cells: the list was rebuilt during the run
    x, v = brute_run(model, steps)
    assert np.abs(w.state.x - x).max() < TOL
    assert np.abs(w.state.v - v).max() < TOL


@pytest.mark.parametrize("make", SCENES[:2] + SCENES[3:], ids=["cloud-nonlinear", "cloud-linear", "strings"])
def test_impulses_match_brute_force_along_a_run(make):
    """Per evaluation, at many states, including right before and after rebuilds."""
    model = make()
    pairs = allowed_pairs(model)
    w = World(model)
    from atom_previz.engine import forces

    for _ in range(30):
        w.step(3)
        w._ensure_neighbors()
        sy = w._system
        j = np.zeros_like(w.state.x)
        forces.impulses(w.state.x, sy[0], sy[1], sy[2], sy[3], sy[14], sy[15], j)
        jp = np.zeros_like(j)
        forces.impulses_parallel(w.state.x, sy[0], sy[1], sy[2], sy[3], sy[14], sy[15], jp)
        ref = brute_impulses(model, w.state.x, pairs)
        assert np.abs(j - ref).max() < TOL * max(1.0, np.abs(ref).max())
        assert np.array_equal(j, jp)
        jq = np.full_like(j, np.nan)  # each pair once (serial velocity_verlet, rk4): the same bits
        forces.pair_sums(w.state.x, sy[22], sy[23], sy[24], sy[25], sy[21], sy[16][neighbors.META_PAIRS], jq)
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
    from atom_previz.engine import forces

    model = make()
    w = World(model)
    rng = np.random.default_rng(3)
    ext = rng.normal(0.0, 1.0, size=w.state.x.shape)
    gravity = np.array([0.0, -9.81, 0.5])
    s, dt = 0.7, 0.01
    for _ in range(12):
        w.step(5)
        w._ensure_neighbors()
        sy = w._system
        x, v = w.state.x, w.state.v
        assert not sy[20] and sy[16][neighbors.META_PAIRS] == len(w.neighbor_pairs())
        j = np.zeros_like(x)
        forces.impulses(x, sy[0], sy[1], sy[2], sy[3], sy[14], sy[15], j)
        # pushed atoms; and no push at all (ext all +0.0: the kick does not read it), gravity with a -0.0
        for e, g, push in ((ext, gravity, True), (np.zeros_like(ext), np.array([-0.0, -9.81, 0.0]), False)):
            vr = v + s * (j - w._damping[:, None] * v) + dt * (g + e)  # numpy: each operation rounded once
            xr = x + dt * (v if euler else vr)
            q = (vr * vr).sum(axis=1)
            qhi, qlo = np.quantile(q, 0.9), np.quantile(q, 0.5)  # thresholds some new speeds exceed
            counts = (0, (q > qhi).sum(), (q > qlo).sum())
            args = (euler, v, w._damping, g, e, s, dt, 1e6)
            vh, xh = np.full_like(x, np.nan), np.full_like(x, np.nan)  # the serial step must overwrite everything
            nh = forces.step_pairs(x, sy[22], sy[23], sy[24], sy[25], sy[21], sy[16][neighbors.META_PAIRS], vh,
                                   *args, xh, push, qhi, qlo)
            n = len(x)
            vg, xg = np.full_like(x, np.nan), np.full_like(x, np.nan)  # the parallel gather, then the kick
            forces.impulses_parallel(x, sy[0], sy[1], sy[2], sy[3], sy[14], sy[15], vg)
            ng = forces.kick_range(x, vg, v, w._damping, g, e, s, dt, 1e6, xg, euler, push, qhi, qlo, 0, n)
            assert nh == ng == counts and forces.max_speed2(vh) == q.max()
            outs = [(vh, vr), (xh, xr), (vg, vr), (xg, xr)]
            # the parallel step: blocks of atoms, each adding the pairs from earlier blocks first; any number
            # of blocks (empty ones too) gives the same sums
            for blocks, kernel in ((1, forces.block_step), (2, forces.block_step_parallel), (3, forces.block_step),
                                   (7, forces.block_step_parallel), (n + 2, forces.block_step)):
                bounds = (np.arange(blocks + 1) * n) // blocks
                vb, xb = np.full_like(x, np.nan), np.full_like(x, np.nan)
                nb = kernel(x, sy[22], sy[23], sy[24], sy[25], sy[31], sy[21], sy[16][neighbors.META_PAIRS],
                            sy[16][neighbors.META_GAP], bounds, vb, True, v, w._damping, g, e, s, dt, 1e6, xb, euler,
                            push, qhi, qlo)
                assert nb == counts
                outs += [(vb, vr), (xb, xr)]
            for a, b in outs:
                assert np.array_equal(a, b) and np.array_equal(np.signbit(a), np.signbit(b))
        vh[0, 1] = np.nan
        assert forces.kick_range(x, vh, v, w._damping, g, e, s, dt, 1e6, xh, euler, False, np.inf, np.inf, 0,
                                 len(x))[0] == 1


def _run(model, parallel, threads, steps=80, integrator=None):
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        w = World(model, integrator=integrator)
        w.parallel = parallel
        w.step(steps)
        return w.state.x.copy(), w.state.v.copy()
    finally:
        numba.set_num_threads(before)


def _touching_blocks(side: int = 9):
    """Two lattice blocks (spacing 1.9: every neighbour in contact) where the second block's last atoms
    touch the first block's first: contact pairs between atoms ~n apart in index (the block step's
    largest index gap), beside the pairs within each block."""
    from atom_previz.bench.scenes import _with_atoms

    g = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), axis=-1).reshape(-1, 3) * 1.9
    b = g.copy()
    b[:, 0] -= side * 1.9 - 0.1
    x = np.concatenate([g, b])
    v = np.random.default_rng(2).normal(0.0, 0.5, size=x.shape)
    base = build_model({"tau": 0.5, "dt": 0.01, "atoms": {"positions": [[0.0, 0.0, 0.0]],
                        "velocities": [[0.0, 0.0, 0.0]]}, "collisions": "all", "damping": 0.1}, source="<blocks>")
    return _with_atoms(base, x, v, np.zeros((0, 2), dtype=np.int64), np.zeros(0), law=1)


@pytest.mark.parametrize("scene", ["chain", "touching-blocks"])
@pytest.mark.parametrize("integrator", ["symplectic_euler", "velocity_verlet"])
def test_grid_scenes_step_the_same_serially_and_in_blocks(scene, integrator):
    """Scenes above the all-pairs build's size: the serial build and step against the parallel build of
    upper rows and the block step (2 threads when numba has them, else the same blocks serially), with
    rebuilds, and pairs between blocks (near the boundary on the chain; ~n apart in index on the blocks)."""
    from atom_previz.bench.scenes import chain_model

    model = chain_model(2744, steps=200) if scene == "chain" else _touching_blocks()
    assert model.n_atoms > neighbors.small_limit(True)
    ref = _run(model, False, 1, steps=150, integrator=integrator)
    w = World(model, integrator=integrator)
    w.parallel = True
    w.step(150)
    assert w.neighbor_builds > 1 and w._system[30].shape[0] - 1 == numba.get_num_threads()
    gap = w._meta[neighbors.META_GAP]
    assert gap > (model.n_atoms // 2 if scene == "touching-blocks" else 0)
    assert np.array_equal(w.state.x, ref[0]) and np.array_equal(w.state.v, ref[1])


@pytest.mark.parametrize("integrator", ["symplectic_euler", "euler", "velocity_verlet", "rk4"])
def test_bit_identical_across_runs_threads_and_kernels(integrator, build):
    model = two_strings(5)
    ref = _run(model, False, 1, integrator=integrator)
    runs = [_run(model, False, 1, integrator=integrator),
            _run(model, True, 1, integrator=integrator)]
    if numba.config.NUMBA_NUM_THREADS >= 2:
        runs.append(_run(model, True, 2, integrator=integrator))
        runs.append(_run(model, True, 2, integrator=integrator))
    for x, v in runs:
        assert np.array_equal(x, ref[0]) and np.array_equal(v, ref[1])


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
        if w._meta[neighbors.META_VALID]:
            d = w.state.x - w._x_ref[:, :3]
            assert ((d * d).sum(axis=1) <= w._x_ref[:, 3])[model.collidable].all()
    x_skip = w.state.x.copy()
    # the loop's margin check (a vectorised count over all atoms) counts what moved() counts over the members
    rng = np.random.default_rng(5)
    for scale in (0.3, 1.0, 3.0):
        x = w._x_ref[:, :3] + rng.normal(0.0, scale * np.sqrt(np.minimum(w._x_ref[:, 3], 1.0))[:, None] / 1.7,
                                         size=w.state.x.shape)
        count = neighbors.beyond(x, w._x_ref)
        assert count == neighbors.moved(x, w._x_ref, w._members)[2]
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
    finite = np.isfinite(w._x_ref[:, 3])  # members with an allowed partner left out of the list
    assert 0 < finite.sum() and not finite[~model.collidable].any()
    assert neighbors.beyond(x, w._x_ref) == neighbors.moved(x, w._x_ref, w._members)[2] == finite.sum()


def test_results_do_not_depend_on_skin():
    """Rows are sorted, so every sum runs in one order whatever the list's skin or build moments."""
    base = two_strings(6)
    runs = []
    for skin in (0.1, 0.4, 1.5):
        w = World(base.replace(skin=skin))
        w.step(150)
        runs.append((w.state.x.copy(), w.neighbor_builds))
    assert runs[0][1] > runs[2][1]
    for x, _ in runs[1:]:
        assert np.array_equal(x, runs[0][0])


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
            skins.append(w._grid[neighbors.GRID_CUTOFF] - 2.0)
        runs.append((w.state.x.copy(), w.state.v.copy(), skins, w))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
    assert np.allclose(runs[0][2], model.skin, rtol=0, atol=1e-12)  # fixed: the scene's skin throughout
    skins = runs[1][2]
    assert all(neighbors.AUTO_SKIN_MIN <= s <= neighbors.AUTO_SKIN_MAX for s in skins)
    assert max(skins[:10]) >= 0.4 and skins[-1] < 0.25  # sigma 1 at the start; ~e^-6 of it at the end
    w = runs[1][3]
    w.reset()
    assert w._grid[neighbors.GRID_CUTOFF] == 2.0 + model.skin


def test_set_state_directly_is_seen_by_the_list():
    """Writing state.x without set_state still leaves a valid list (checked on entry to step)."""
    model = random_cloud(7)
    w = World(model)
    w.step(5)
    w.state.x[:] = model.x0[::-1]  # a whole new configuration, written in place
    w.state.v[:] = 0.0
    w.step(1)
    x1 = w.state.x.copy()
    w2 = World(model)
    w2.set_state(model.x0[::-1], np.zeros_like(model.v0))
    w2.step(1)
    assert np.array_equal(x1, w2.state.x)


@pytest.mark.parametrize("parallel", [False, True])
def test_blow_up_keeps_last_good_state(parallel):
    """The in-place loop writes the state only after every atom's step checked out."""
    model = build_model({"tau": 0.01, "max_speed": 50.0,
                         "atoms": {"positions": [[0, 0, 0], [0.05, 0, 0], [10, 0, 0]],
                                   "velocities": [[0, 0, 0], [0, 0, 0], [1, 0, 0]]},
                         "collisions": "all"})
    w = World(model)
    w.parallel = parallel
    with pytest.raises(SimulationError) as e:
        w.step(10)
    assert e.value.step == 1 and 0 in e.value.atoms
    assert np.array_equal(w.state.x, model.x0) and np.array_equal(w.state.v, model.v0)
    w.state.x[2, 0] = np.inf  # a non-finite state set by hand is refused on entry
    w.state.x[0, 0] = -5.0
    with pytest.raises(SimulationError) as e:
        w.step(1)
    assert 2 in e.value.atoms


@pytest.mark.parametrize("integrator", ["symplectic_euler", "velocity_verlet"])
@pytest.mark.parametrize("parallel", [False, True])
def test_atoms_that_coincide_mid_run_are_a_simulation_error(parallel, integrator):
    """Eq. 3 and 4 divide by |d|^2: two colliding (or bonded) atoms set onto one point make the step fail
    with the run's SimulationError naming them, in serial and parallel kernels alike (the serial kernel
    once raised a bare ZeroDivisionError), and the state stays as it was."""
    model = build_model({"tau": 0.01, "integrator": integrator,
                         "atoms": {"positions": [[0, 0, 0], [3, 0, 0], [6, 0, 0], [9, 0, 0]]},
                         "bonds": [[2, 3, 3.0]], "collisions": "all"})
    for a, b in ((0, 1), (2, 3)):
        w = World(model)
        w.parallel = parallel
        x = model.x0.copy()
        x[b] = x[a]
        w.set_state(x, np.zeros_like(x))
        with pytest.raises(SimulationError) as e:
            w.step(1)
        assert {a, b} <= set(e.value.atoms)
        assert np.array_equal(w.state.x, x)


def test_bench_chain_and_lammps_data(tmp_path):
    """The generator's chain is one bonded path through a lattice; its LAMMPS twin has the same atoms."""
    from atom_previz.bench.scenes import chain_model, lammps_input, write_lammps_data

    model = chain_model(n=512, steps=10)
    x = model.x0
    steps = np.linalg.norm(np.diff(x, axis=0), axis=1)
    assert np.allclose(steps, 2.0) and model.n_bonds == 511
    path = tmp_path / "chain.data"
    write_lammps_data(model, path)
    text = path.read_text()
    assert "512 atoms" in text and "511 bonds" in text
    atoms = text.split("Atoms # bond\n\n")[1].split("\n\nVelocities")[0].splitlines()
    xs = np.array([[float(t) for t in line.split()[3:6]] for line in atoms])
    assert np.array_equal(xs, x)
    assert "pair_style      harmonic/cut" in lammps_input("chain.data", 10, 0.4)
    w = World(model)
    w.step(10)
    assert np.isfinite(w.state.x).all()
    # the packed variant: the bonds' rest length follows the spacing, in the engine and in LAMMPS' input
    dense = chain_model(n=512, steps=10, spacing=1.6)
    assert np.allclose(np.linalg.norm(np.diff(dense.x0, axis=0), axis=1), 1.6)
    assert np.all(dense.bond_rest == 1.6)
    assert "bond_coeff      1 1.0 1.6\n" in lammps_input("chain.data", 10, 0.4, 1.6)
    assert "bond_coeff      1 1.0 2.0\n" in lammps_input("chain.data", 10, 0.4)


# --------------------------------------------------------------------------- locality reorder
def _shuffled_block(n_side: int = 26, seed: int = 0):
    """A lattice block with contacts whose atoms are listed in random order (a scene from elsewhere)."""
    from atom_previz.bench.scenes import block_model

    model = block_model(n_side ** 3, steps=10)
    perm = np.random.default_rng(seed).permutation(model.n_atoms)
    return model, model.replace(x0=model.x0[perm].copy(), v0=model.v0[perm].copy()), perm


def test_only_big_scattered_scenes_are_reordered():
    from atom_previz.bench.scenes import chain_model
    from atom_previz.engine import load_scene

    ordered, shuffled, _ = _shuffled_block()
    assert ordered.n_atoms >= 16384
    assert World(shuffled).reordered
    assert not World(ordered).reordered  # generated blocks, strings and chains are local already
    assert not World(chain_model(32768, steps=1)).reordered
    assert not World(load_scene("paper_4_6_nonrigid_strings")).reordered  # small
    assert not World(shuffled, reorder=False).reordered
    assert World(ordered.replace(x0=ordered.x0[::-1].copy()), reorder=True).reordered


def test_a_reordered_world_is_the_same_simulation_in_scene_order():
    """Public state, impulses, pairs and contacts stay in scene order; the trajectory equals the
    scene-order run to rounding (each atom's sum runs over its partners in another order)."""
    _, shuffled, _ = _shuffled_block()
    a = World(shuffled, reorder=False)
    b = World(shuffled)
    assert b.reordered and not a.reordered
    ext = np.zeros_like(shuffled.x0)
    ext[:50] = np.random.default_rng(1).normal(0.0, 3.0, size=(50, 3))  # control forces are in scene order
    for w in (a, b):
        w.control.force[:] = ext
        w.step(25)
    assert np.abs(a.state.x - b.state.x).max() < TOL
    assert np.abs(a.state.v - b.state.v).max() < TOL
    assert np.abs(a.impulses() - b.impulses()).max() < TOL
    assert a.contacts() == b.contacts() > 1000
    pb = b.neighbor_pairs()
    assert np.all(pb[:, 0] < pb[:, 1]) and np.all(np.diff(pb[:, 0]) >= 0)
    d = np.linalg.norm(b.state.x[pb[:, 1]] - b.state.x[pb[:, 0]], axis=1)
    assert d.max() < 2.0 + shuffled.skin + 2 * shuffled.skin  # real neighbours, in scene indices
    # the state written directly (no set_state) is what the next step starts from
    b.state.x[:] = shuffled.x0
    b.state.v[:] = shuffled.v0
    b.step(25)
    fresh = World(shuffled)
    fresh.control.force[:] = ext
    fresh.step(25)
    assert np.array_equal(b.state.x, fresh.state.x) and np.array_equal(b.state.v, fresh.state.v)


def test_a_reordered_world_is_bit_identical_across_threads_and_names_scene_atoms_in_errors():
    _, shuffled, _ = _shuffled_block()
    runs = [_run(shuffled, False, 1, steps=20), _run(shuffled, True, 1, steps=20)]
    if numba.config.NUMBA_NUM_THREADS >= 2:
        runs.append(_run(shuffled, True, 2, steps=20))
    for x, v in runs[1:]:
        assert np.array_equal(x, runs[0][0]) and np.array_equal(v, runs[0][1])
    w = World(shuffled.replace(max_speed=50.0))
    w.step(2)
    before = w.state.x.copy()
    w.control.force[12345] = [1e7, 0.0, 0.0]
    with pytest.raises(SimulationError) as e:
        w.step(1)
    assert e.value.atoms == [12345]
    assert np.array_equal(w.state.x, before)  # the last good state, in scene order


# --------------------------------------------------------------------------- small scenes: all-pairs build
def _world(model, small: bool) -> World:
    """A World of a small scene with the all-pairs build (small) or with the grid build of big scenes."""
    limit = neighbors.SMALL_MEMBERS
    neighbors.SMALL_MEMBERS = limit if small else 0
    try:
        w = World(model)
    finally:
        neighbors.SMALL_MEMBERS = limit
    assert (w._allow.size > 0) == small
    return w


def _lists(model, x, small: bool):
    """(rows, margins) of one list build at positions x, all-pairs (small) or grid."""
    w = _world(model, small)
    w.set_state(x, np.zeros_like(x))
    pairs = w.neighbor_pairs()  # builds the list for x (growing the rows if needed)
    return pairs, w._x_ref[:, 3].copy(), w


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
        small, m_small, ws = _lists(model, x, True)
        grid, m_grid, _ = _lists(model, x, False)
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
            w = _world(model, small)
            w.step(steps)
            runs.append((w.state.x.copy(), w.state.v.copy(), w.neighbor_builds))
        assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
        assert runs[0][2] > 1
    w = World(cluster)  # the cluster's rows outgrew the initial width of 8 through the all-pairs build
    w.step(1)
    assert w._nbr.shape[1] > 8 and w._allow.size > 0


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
    grid, m_grid, _ = _lists(model, x, False)
    small, m_small, _ = _lists(model, x, True)
    assert np.array_equal(grid, small)
    # the ruled margins stay exact up to the cell block: equal to the all-pairs ones wherever the nearest
    # allowed partner left out lies within the block (most atoms here)
    assert (m_small >= m_grid).all() and np.mean(m_small == m_grid) > 0.5


def test_switching_between_serial_and_parallel_mid_run_changes_nothing():
    """The serial step reads contact pairs that only serial builds write: a switch rebuilds the list."""
    model = two_strings(8)
    ref = World(model)
    ref.parallel = False
    ref.step(90)
    w = World(model)
    for parallel in (False, True, False):
        w.parallel = parallel
        w.step(30)
    assert w._pairs.shape[1] >= w._meta[neighbors.META_PAIRS] > 0
    assert np.array_equal(w.state.x, ref.state.x) and np.array_equal(w.state.v, ref.state.v)


def _parallel_rows(w: World, x: np.ndarray, upper: bool = False):
    """neighbors.build_parallel's rows for x (full rows, or their upper halves: what parallel worlds build),
    with the world's scene arrays."""
    from atom_previz.engine import forces

    s = w._system
    n = x.shape[0]
    width = 2 * w._nbr.shape[1] + 8
    while True:
        nbr, nbr_n = np.zeros((n, width), dtype=np.int32), np.zeros(n, dtype=np.int32)
        meta, x_ref, grid = np.zeros(neighbors.META_SIZE, dtype=np.int64), w._x_ref.copy(), w._grid.copy()
        if neighbors.build_parallel(x, s[4], grid[neighbors.GRID_CUTOFF], s[7], s[8], s[9], s[10], s[0], s[1],
                                    s[11], s[12], x_ref, nbr, nbr_n, meta, s[17].copy(), s[18].copy(), grid, upper):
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
    sr, sn, sm, sc, smeta = v._nbr.copy(), v._nbr_n.copy(), v._x_ref[:, 3].copy(), v.contacts(), v._meta.copy()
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


def test_pushes_reach_the_serial_step_and_match_the_gather():
    """The serial step reads the control force only when some entry is not +0.0; pushed or not, it
    gives the parallel gather's bits (gravity with a -0.0 component too)."""
    base = random_cloud(4)
    model = base.replace(gravity=np.array([-0.0, -1.0, 0.0]))
    runs = {}
    for parallel in (False, True):
        w = World(model)
        w.parallel = parallel
        w.step(20)
        w.control.force[3] = [5.0, 0.0, -2.0]
        w.step(20)
        w.control.force[:] = 0.0
        w.step(20)
        runs[parallel] = (w.state.x.copy(), w.state.v.copy())
    unpushed = World(model)
    unpushed.step(60)
    assert np.array_equal(runs[False][0], runs[True][0]) and np.array_equal(runs[False][1], runs[True][1])
    assert np.array_equal(np.signbit(runs[False][1]), np.signbit(runs[True][1]))
    assert not np.array_equal(runs[False][0], unpushed.state.x)
