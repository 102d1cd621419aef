"""State (what changes) and Control (what a controller sets), warp.sim style."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class State:
    """Positions and velocities, float64 (N, 3), at simulation time `time` after `step` steps; `efforts`: the
    robots' joint motors' efforts over the step that led here (None without joints)."""

    x: np.ndarray
    v: np.ndarray
    time: float = 0.0
    step: int = 0
    efforts: np.ndarray | None = None

    def copy(self) -> "State":
        return State(self.x.copy(), self.v.copy(), self.time, self.step,
                     None if self.efforts is None else self.efforts.copy())


def spread_force(out: np.ndarray, atoms, force) -> None:
    """Add a total force 3-vector to `out` spread evenly over `atoms` (an index array or a slice):
    F / n on each of the n atoms, so their centroid accelerates at F / n (unit masses)."""
    if isinstance(atoms, slice):
        out[atoms] += force / (atoms.stop - atoms.start)
    else:
        np.add.at(out, atoms, force / len(atoms))


class Control:
    """External forces on atoms, in the scene's units: the acceleration of a
    unit-mass atom (length / time^2). They add to gravity and hold until changed.
    """

    def __init__(self, n_atoms: int):
        self.force = np.zeros((n_atoms, 3))

    def clear(self) -> None:
        self.force[:] = 0.0

    def set_actuators(self, actuators, forces) -> None:
        """One total force 3-vector per actuator (scene order), spread evenly over its atoms.

        Atoms not in any actuator keep their force; an atom in several actuators gets the sum.
        """
        forces = np.asarray(forces, dtype=np.float64).reshape(len(actuators), 3)
        for a in actuators:
            self.force[a.atoms] = 0.0
        for a, f in zip(actuators, forces):
            spread_force(self.force, a.atoms, f)

    def set_atoms(self, atoms, force) -> None:
        """Set the same force (3-vector) on each of the given atoms."""
        self.force[np.asarray(atoms, dtype=np.int64)] = np.asarray(force, dtype=np.float64)
