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


def test_the_readmes_figures_table_is_the_one_docs_bench_json_gives():
    """make bench writes docs/bench.json and the README's table from it: the two cannot drift apart."""
    import json
    from pathlib import Path

    from atom_previz.bench.table import BEGIN, END, rewrite, table

    root = Path(__file__).resolve().parent.parent
    bench = json.loads((root / "docs" / "bench.json").read_text())
    readme = (root / "README.md").read_text()
    assert readme.split(BEGIN + "\n", 1)[1].split(END, 1)[0] == table(bench)
    assert rewrite(readme, bench) == readme
    assert "| Section 4.6 (140 atoms, 4000 steps) | " in table(bench) and bench["machine"]["date"] in table(bench)


def test_the_figures_table_of_a_run_without_the_peer():
    from atom_previz.bench.table import table

    rate = {"atom_steps_per_s": 4e7}
    text = table({"machine": {"cpus": 2, "date": "2026-12-21"}, "peer": None,
                  "paper_4_6": {"atoms": 140, "steps": 4000, "ms": 14.0},
                  "chain": {"atoms": 32768, "ours_1": rate, "ours_1_by_skin": {"0.4": rate}}})
    assert "| 32,768-atom bonded chain, 1 core | 40.0 M atom-steps/s (40.0 M at skin 0.4) | – |" in text
    assert "the peer" in text and "2026-12-21" in text
