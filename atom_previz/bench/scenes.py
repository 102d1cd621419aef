"""Benchmark scenes, generated, and their LAMMPS twins (same geometry, same initial velocities).

* chain: N atoms (default 32,768 = 32^3) on one bonded chain that snakes through a
  cubic lattice of spacing 2, so every atom touches its lattice neighbours;
  linear bonds (rest 2), repulsive contacts between all pairs not bonded,
  viscous damping. With tau = 0.5 the engine's forces equal LAMMPS'
  bond_style harmonic K 1 (F = 2K(r - r0)) and fix viscous 1.0 exactly; its
  contact law (Eq. 4) equals pair_style harmonic/cut K 2 to first order at contact.
* block: an nx*ny*nz lattice block (spacing 1.9: every neighbour overlaps, so
  there are contacts from the first step), collisions between all pairs, no
  bonds; the 10^6-atom memory and scaling scene.
"""
from __future__ import annotations

import math

import numpy as np

from atom_previz.engine import build_model

TAU = 0.5  # makes the engine's impulse-per-tick forces LAMMPS' harmonic forces with K = 1
DT = 0.01
DAMPING = 0.5  # m of Eq. 2; acceleration -m v / tau = -1.0 v = fix viscous 1.0
BOND_K = 1.0
CONTACT_K = 2.0  # harmonic/cut K matching Eq. 4 at contact: 2 (|d|^2-4)/|d| ~ 4 (2 - |d|) = 2 K (2 - |d|)
SPACING_CHAIN = 2.0
SPACING_BLOCK = 1.9


def snake_lattice(nx: int, ny: int, nz: int, spacing: float) -> np.ndarray:
    """Lattice points in boustrophedon order: consecutive points are lattice neighbours."""
    pts = np.empty((nx * ny * nz, 3))
    p = 0
    for k in range(nz):
        ys = range(ny) if k % 2 == 0 else range(ny - 1, -1, -1)
        for jj, j in enumerate(ys):
            flip = (k * ny + jj) % 2
            xs = np.arange(nx)[::-1] if flip else np.arange(nx)
            pts[p:p + nx, 0] = xs
            pts[p:p + nx, 1] = j
            pts[p:p + nx, 2] = k
            p += nx
    return pts * spacing


def _cube_dims(n: int) -> tuple[int, int, int]:
    a = round(n ** (1 / 3))
    if a ** 3 == n:
        return a, a, a
    nx = math.ceil(n ** (1 / 3))
    ny = nx
    nz = math.ceil(n / (nx * ny))
    return nx, ny, nz


def chain_model(n: int = 32768, seed: int = 6, sigma: float = 1.0, steps: int = 1000,
                spacing: float = SPACING_CHAIN):
    """The bonded chain benchmark (see module docstring); velocities Gaussian(sigma), zero net momentum.

    spacing < 2 packs the lattice closer (bond rest length = spacing): every lattice neighbour
    overlaps and the diagonal neighbours come within the cutoff, several times the contacts per atom.
    """
    nx, ny, nz = _cube_dims(n)
    x = snake_lattice(nx, ny, nz, spacing)[:n]
    rng = np.random.default_rng(seed)
    v = rng.normal(0.0, sigma, size=(n, 3))
    v -= v.mean(axis=0)
    dense = "" if spacing == SPACING_CHAIN else f"_spacing_{spacing:g}"
    model = build_model({"name": f"bench_chain_{n}{dense}", "description": f"{n}-atom bonded chain on a lattice",
                         "tau": TAU, "dt": DT, "steps": steps, "bond_law": "linear",
                         "atoms": {"positions": [[0.0, 0.0, 0.0]], "velocities": [[0.0, 0.0, 0.0]]},
                         "collisions": "all", "damping": DAMPING}, source="<bench chain>")
    # the explicit form validates per entry in Python; build the arrays directly (same fields)
    bonds = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1).astype(np.int64)
    rest = np.full(n - 1, float(spacing))
    return _with_atoms(model, x, v, bonds, rest, law=1)


def block_model(n: int = 1_000_000, seed: int = 7, sigma: float = 0.1, steps: int = 100):
    """The lattice block with contacts (no bonds): n atoms, as cubic as n allows."""
    nx, ny, nz = _cube_dims(n)
    model = build_model({"name": f"bench_block_{n}", "description": f"{n}-atom lattice block with contacts",
                         "tau": TAU, "dt": DT, "steps": steps,
                         "components": [{"name": "block", "block": {"counts": [nx, ny, nz], "start": [0, 0, 0],
                                                                     "spacing": SPACING_BLOCK},
                                         "self_collision": "all", "damping": DAMPING}]},
                        source="<bench block>")
    if model.n_atoms != n:  # trim a non-cubic count
        raise ValueError(f"block of {n} atoms: pick a count that factors as nx*ny*nz (got {model.n_atoms})")
    rng = np.random.default_rng(seed)
    v = rng.normal(0.0, sigma, size=(n, 3))
    v -= v.mean(axis=0)
    v.setflags(write=False)
    return model.replace(v0=v)


def _with_atoms(model, x, v, bonds, rest, law):
    n = x.shape[0]
    fields = dict(x0=x, v0=v, bonds=bonds, bond_rest=rest, bond_law=np.full(bonds.shape[0], law, dtype=np.int8),
                  damping=np.full(n, DAMPING), group=np.zeros(n, dtype=np.int32),
                  group_index=np.arange(n, dtype=np.int64))
    for a in fields.values():
        a.setflags(write=False)
    from atom_previz.engine.model import Component

    return model.replace(components=(Component("atoms", 0, n),), **fields)


def block_counts(n: int) -> int:
    """The nearest count to n that the block generator makes exactly (a full nx*ny*nz box)."""
    nx, ny, nz = _cube_dims(n)
    return nx * ny * nz


# --------------------------------------------------------------------------- LAMMPS
def write_lammps_data(model, path) -> None:
    """The model as a LAMMPS data file (atom_style bond): same positions, velocities, bonds."""
    x, v, b = model.x0, model.v0, model.bonds
    n = x.shape[0]
    pad = 10.0
    lo = x.min(axis=0) - pad
    hi = x.max(axis=0) + pad
    with open(path, "w") as f:
        f.write(f"{model.name}: generated by atom_previz.bench.scenes\n\n")
        f.write(f"{n} atoms\n{b.shape[0]} bonds\n1 atom types\n1 bond types\n\n")
        for d, ax in enumerate("xyz"):
            f.write(f"{lo[d]:.17g} {hi[d]:.17g} {ax}lo {ax}hi\n")
        f.write("\nMasses\n\n1 1.0\n\nAtoms # bond\n\n")
        ids = np.arange(1, n + 1)
        np.savetxt(f, np.column_stack([ids, np.ones(n), np.ones(n), x]), fmt=["%d", "%d", "%d", "%.17g", "%.17g",
                                                                            "%.17g"])
        f.write("\nVelocities\n\n")
        np.savetxt(f, np.column_stack([ids, v]), fmt=["%d", "%.17g", "%.17g", "%.17g"])
        if b.shape[0]:
            f.write("\nBonds\n\n")
            np.savetxt(f, np.column_stack([np.arange(1, b.shape[0] + 1), np.ones(b.shape[0]), b + 1]), fmt="%d")


def lammps_input(data_file: str, steps: int, skin: float, bond_r0: float = SPACING_CHAIN) -> str:
    """The peer's input for a bench scene: harmonic bonds (rest bond_r0) and contacts, nve + viscous."""
    return f"""# atom_previz bench twin of {data_file}
units           lj
atom_style      bond
boundary        s s s
read_data       {data_file}
special_bonds   lj 0.0 1.0 1.0
bond_style      harmonic
bond_coeff      1 {BOND_K} {float(bond_r0)!r}
pair_style      harmonic/cut
pair_coeff      * * {CONTACT_K} 2.0
neighbor        {skin} bin
neigh_modify    delay 0 every 1 check yes
fix             1 all nve
fix             2 all viscous 1.0
timestep        {DT}
thermo          {max(steps, 1)}
run             {steps}
"""
