"""Scenes and brute-force runs the engine tests share (world, neighbour lists, integrators, forces).

The brute force is the obvious one: every pair the scene's rules allow (reference.allowed_pairs),
summed by reference.impulses with no spatial structure.
"""
from __future__ import annotations

import numba
import numpy as np

import reference
from atom_previz.engine import World, build_model, neighbors

TOL = 1e-12


# --------------------------------------------------------------------------- brute force
def allowed_pairs(model) -> np.ndarray:
    """All pairs i < k that the scene's collision rules allow, as a (P, 2) array (reference.allowed_pairs)."""
    return np.array(reference.allowed_pairs(model), dtype=np.int64).reshape(-1, 2)


def brute_impulses(model, x: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """J_i = sum of Eq. 3 over i's bonds + sum of Eq. 4 over every allowed pair (reference.impulses)."""
    return reference.impulses(model, x, pairs)


def brute_run(model, steps: int):
    """symplectic_euler (Appendix A) with brute-force impulses; fixed atoms (model.fixed) held where they are
    at zero velocity, planes' impulses (reference.plane_impulses) added."""
    pairs = allowed_pairs(model)
    x, v = model.x0.copy(), model.v0.copy()
    s = model.dt / model.tau
    m = model.damping[:, None]
    held = model.fixed.any()
    for _ in range(steps):
        j = brute_impulses(model, x, pairs)
        if model.plane_point.shape[0]:
            j = j + reference.plane_impulses(model, x)
        vn = v + s * (j - m * v) + model.dt * model.gravity
        xn = x + model.dt * vn
        if held:
            xn[model.fixed] = x[model.fixed]
            vn[model.fixed] = 0.0
        x, v = xn, vn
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


def run_world(model, parallel, threads, steps=80, integrator=None):
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        w = World(model, integrator=integrator)
        w.parallel = parallel
        w.step(steps)
        return w.state.x.copy(), w.state.v.copy()
    finally:
        numba.set_num_threads(before)


def touching_blocks(side: int = 9):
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


def shuffled_block(n_side: int = 26, seed: int = 0):
    """A lattice block with contacts whose atoms are listed in random order (a scene from elsewhere)."""
    from atom_previz.bench.scenes import block_model

    model = block_model(n_side ** 3, steps=10)
    perm = np.random.default_rng(seed).permutation(model.n_atoms)
    return model, model.replace(x0=model.x0[perm].copy(), v0=model.v0[perm].copy()), perm


def small_or_grid_world(model, small: bool) -> World:
    """A World of a small scene with the all-pairs build (small) or with the grid build of big scenes."""
    limit = neighbors.SMALL_MEMBERS
    neighbors.SMALL_MEMBERS = limit if small else 0
    try:
        w = World(model)
    finally:
        neighbors.SMALL_MEMBERS = limit
    assert (w.system.small is not None) == small
    return w


def list_build(model, x, small: bool):
    """(rows, margins) of one list build at positions x, all-pairs (small) or grid."""
    w = small_or_grid_world(model, small)
    w.set_state(x, np.zeros_like(x))
    pairs = w.neighbor_pairs()  # builds the list for x (growing the rows if needed)
    return pairs, w.system.verlet.x_ref[:, 3].copy(), w


