"""World: trajectories against brute force, serial against parallel and blocks, reordering,
the state and errors it keeps. No timing assertions.
"""
from __future__ import annotations

import numba
import numpy as np
import pytest

from atom_previz.engine import SimulationError, World, build_model, load_scene, neighbors
from engine_cases import SCENES, TOL, brute_run, random_cloud, run_world, shuffled_block, touching_blocks, two_strings


@pytest.mark.parametrize("make", SCENES, ids=["cloud-nonlinear", "cloud-linear", "cloud-pairs", "strings"])
@pytest.mark.parametrize("parallel", [False, True], ids=["serial", "parallel"])
def test_trajectory_matches_brute_force(make, parallel, build):
    model = make()
    steps = 60
    w = World(model)
    assert (w.system.small is not None) == (build == "all-pairs")
    w.parallel = parallel
    w.step(steps)
    assert w.neighbor_builds > 1  # atoms crossed cells: the list was rebuilt during the run
    x, v = brute_run(model, steps)
    assert np.abs(w.state.x - x).max() < TOL
    assert np.abs(w.state.v - v).max() < TOL


@pytest.mark.parametrize("scene", ["chain", "touching-blocks"])
@pytest.mark.parametrize("integrator", ["symplectic_euler", "velocity_verlet"])
def test_grid_scenes_step_the_same_serially_and_in_blocks(scene, integrator):
    """Scenes above the all-pairs build's size: the serial build and step against the parallel build of
    upper rows and the block step (2 threads when numba has them, else the same blocks serially), with
    rebuilds, and pairs between blocks (near the boundary on the chain; ~n apart in index on the blocks)."""
    from atom_previz.bench.scenes import chain_model

    model = chain_model(2744, steps=200) if scene == "chain" else touching_blocks()
    assert model.n_atoms > neighbors.small_limit(True)
    ref = run_world(model, False, 1, steps=150, integrator=integrator)
    w = World(model, integrator=integrator)
    w.parallel = True
    w.step(150)
    assert w.neighbor_builds > 1 and w.system.blocks.bounds.shape[0] - 1 == numba.get_num_threads()
    gap = w.system.verlet.meta[neighbors.META_GAP]
    assert gap > (model.n_atoms // 2 if scene == "touching-blocks" else 0)
    assert np.array_equal(w.state.x, ref[0]) and np.array_equal(w.state.v, ref[1])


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
    assert w.system.verlet.pairs.shape[1] >= w.system.verlet.meta[neighbors.META_PAIRS] > 0
    assert np.array_equal(w.state.x, ref.state.x) and np.array_equal(w.state.v, ref.state.v)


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


def test_only_big_scattered_scenes_are_reordered():
    from atom_previz.bench.scenes import chain_model

    ordered, shuffled, _ = shuffled_block()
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
    _, shuffled, _ = shuffled_block()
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
    _, shuffled, _ = shuffled_block()
    runs = [run_world(shuffled, False, 1, steps=20), run_world(shuffled, True, 1, steps=20)]
    if numba.config.NUMBA_NUM_THREADS >= 2:
        runs.append(run_world(shuffled, True, 2, steps=20))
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
