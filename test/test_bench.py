"""The benchmark's generated scenes and their LAMMPS twins.
"""
from __future__ import annotations

import numpy as np

from atom_previz.engine import World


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
