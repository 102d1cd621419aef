"""LAMMPS as the peer: run a bench scene's twin with the `lmp` of the optional bench extra.

Install with `make bench-deps` (requirements-bench.txt: lammps + mpich from PyPI).
The figure taken is LAMMPS' own "Loop time" (the run loop, setup excluded).
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from .scenes import lammps_input, write_lammps_data

LOOP = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")


def find_lmp() -> str | None:
    here = Path(sys.executable).parent / "lmp"
    if here.exists():
        return str(here)
    return shutil.which("lmp")


def available() -> bool:
    return find_lmp() is not None


def _env() -> dict:
    env = dict(os.environ)
    lib = str(Path(sys.prefix) / "lib")  # libmpi from the mpich wheel
    env["LD_LIBRARY_PATH"] = lib + (os.pathsep + env["LD_LIBRARY_PATH"] if env.get("LD_LIBRARY_PATH") else "")
    env["OMP_NUM_THREADS"] = "1"
    return env


class Twin:
    """A bench scene written once as a LAMMPS data file; run() as often as needed."""

    def __init__(self, model, workdir: str | None = None):
        self.dir = Path(workdir or tempfile.mkdtemp(prefix="atom_previz_bench_"))
        self.dir.mkdir(parents=True, exist_ok=True)
        self.data = self.dir / f"{model.name}.data"
        write_lammps_data(model, self.data)
        self.n = model.n_atoms
        self.bond_r0 = float(model.bond_rest[0]) if model.bond_rest.size else 2.0

    def run(self, steps: int, skin: float, procs: int = 1) -> dict:
        """One LAMMPS run; returns seconds, atom-steps/s and neighbour builds."""
        lmp = find_lmp()
        inp = self.dir / f"in.{self.data.stem}.{skin}"
        inp.write_text(lammps_input(self.data.name, steps, skin, self.bond_r0))
        cmd = [lmp, "-in", inp.name, "-log", "none", "-echo", "none"]
        if procs > 1:
            mpiexec = str(Path(lmp).parent / "mpiexec") if (Path(lmp).parent / "mpiexec").exists() else "mpiexec"
            cmd = [mpiexec, "-n", str(procs)] + cmd
        out = subprocess.run(cmd, cwd=self.dir, env=_env(), capture_output=True, text=True, timeout=1800)
        m = LOOP.search(out.stdout)
        if out.returncode != 0 or not m:
            tail = (out.stdout + out.stderr).strip().splitlines()[-3:]
            raise RuntimeError(f"LAMMPS failed ({' '.join(cmd)}): {' | '.join(tail)}")
        seconds, nprocs, nsteps, natoms = float(m.group(1)), int(m.group(2)), int(m.group(3)), int(m.group(4))
        builds = re.search(r"Neighbor list builds = (\d+)", out.stdout)
        return {"seconds": seconds, "procs": nprocs, "steps": nsteps, "atoms": natoms, "skin": skin,
                "atom_steps_per_s": natoms * nsteps / seconds if seconds > 0 else float("inf"),
                "neighbor_builds": int(builds.group(1)) if builds else None}
