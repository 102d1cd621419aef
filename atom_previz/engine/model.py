"""Model: what never changes during a run (warp.sim style), built by scene.py.

All arrays are read-only numpy arrays. Indices are 0-based atom indices in
scene order.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .integrators import NAMES as INTEGRATORS  # the integrator table's names (integrators.METHODS)
from .laws import RULE_ALL, RULE_EXCEPT_BONDED, RULE_NONE  # noqa: F401  (Model.rule's codes, re-exported)

BOND_LAWS = ("nonlinear", "linear")  # Model.bond_law's codes: laws.LAW_NONLINEAR, laws.LAW_LINEAR


@dataclass(frozen=True)
class Component:
    """A named group of consecutive atoms: atoms [start, stop) in scene order."""

    name: str
    start: int
    stop: int

    @property
    def count(self) -> int:
        return self.stop - self.start


@dataclass(frozen=True)
class Actuator:
    """A named atom set that controllers push on (a force 3-vector per actuator)."""

    name: str
    atoms: np.ndarray  # int64 global atom indices
    home: np.ndarray | None = None  # (3,) what controller offsets are measured from; None: start centroid


@dataclass(frozen=True)
class Model:
    """The immutable part of a scene: atoms' initial state, bonds, collision rules."""

    tau: float
    dt: float
    integrator: str
    steps: int
    x0: np.ndarray  # (N, 3) float64 initial positions
    v0: np.ndarray  # (N, 3) float64 initial velocities
    bonds: np.ndarray  # (B, 2) int64, i < k not required
    bond_rest: np.ndarray  # (B,) float64 rest length r of Eq. 3
    bond_law: np.ndarray  # (B,) int8: 0 nonlinear (Eq. 3), 1 linear
    damping: np.ndarray  # (N,) float64, m of Eq. 2 per atom
    gravity: np.ndarray  # (3,) float64 acceleration
    group: np.ndarray  # (N,) int32 component index of each atom
    group_index: np.ndarray  # (N,) int64 atom index within its component
    rule: np.ndarray  # (G, G) int8 collision rule between components
    self_gap: np.ndarray  # (G,) int64: within a component, pairs collide only if index gap >= self_gap
    pairs: np.ndarray  # (P, 2) int64 explicitly declared collision pairs
    components: tuple = ()
    actuators: tuple = ()
    max_speed: float = 1.0e3
    skin: float = 0.4  # Verlet skin; with skin_auto, the skin of the first list build
    skin_auto: bool = False  # `skin: auto`: each build picks the skin from the atoms' speed (neighbors.auto_skin)
    name: str = ""
    source: str = ""
    description: str = ""
    fixed: np.ndarray | None = None  # (N,) bool: atoms that never move (`fixed: true`); None -> all False
    plane_point: np.ndarray | None = None  # (P, 3) float64 a point of each plane; None -> no planes
    plane_normal: np.ndarray | None = None  # (P, 3) float64 unit normal, pointing to the side atoms live on
    plane_names: tuple = ()
    start_step: int = 0  # the state x0, v0 is after this many steps (a saved scene continues its run's count)
    start_time: float = 0.0  # ... at this simulation time
    force0: np.ndarray | None = None  # (N, 3) external forces held at the start (a saved run's last command)
    warnings: tuple = ()  # one line each ("FILE: key: what"): what loads but is likely not what was meant
    joints: tuple = ()  # joints.AtomJoint of the robots (`urdf:` components), in tree order per robot
    descriptions: tuple = ()  # (robot component name, URDF text with absolute mesh URIs) per `urdf:` component
    models: tuple = ()  # (robot component name, the same URDF in scene units: urdf.scaled) per `urdf:` component
    frames: tuple = ()  # (link frame name, its body's component name, 4x4 pose at the start) of the robots' links
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        n = self.x0.shape[0]
        if self.fixed is not None and self.fixed.shape[0] != n:
            if self.fixed.any():
                raise ValueError(f"fixed has {self.fixed.shape[0]} entries for {n} atoms")
            object.__setattr__(self, "fixed", None)  # a model without fixed atoms whose atoms were replaced
        if self.fixed is None:
            fixed = np.zeros(n, dtype=bool)
            fixed.setflags(write=False)
            object.__setattr__(self, "fixed", fixed)
        for key in ("plane_point", "plane_normal"):
            if getattr(self, key) is None:
                empty = np.zeros((0, 3))
                empty.setflags(write=False)
                object.__setattr__(self, key, empty)

    @property
    def n_atoms(self) -> int:
        return int(self.x0.shape[0])

    @property
    def n_bonds(self) -> int:
        return int(self.bonds.shape[0])

    def replace(self, **changes) -> "Model":
        """A copy with some fields changed (e.g. dt, integrator for a sweep)."""
        if "integrator" in changes and changes["integrator"] not in INTEGRATORS:
            raise ValueError(f"unknown integrator {changes['integrator']!r}; choose one of {', '.join(INTEGRATORS)}")
        if "dt" in changes and not (np.isfinite(changes["dt"]) and changes["dt"] > 0):
            raise ValueError(f"dt must be a positive finite number, got {changes['dt']!r}")
        return dataclasses.replace(self, _cache={}, **changes)

    def component(self, name: str) -> Component:
        for c in self.components:
            if c.name == name:
                return c
        raise KeyError(name)

    def atom_name(self, i: int) -> str:
        """'COMPONENT #k': atom i's component and its index within it (what a user wrote)."""
        return f"{self.components[int(self.group[i])].name} #{int(self.group_index[i])}"

    def planes_list(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """(name, point (3,), unit normal (3,)) of each plane."""
        return list(zip(self.plane_names, self.plane_point, self.plane_normal))

    def fixed_components(self) -> list[int]:
        """The indices of the components whose atoms are all fixed."""
        return [i for i, c in enumerate(self.components) if bool(self.fixed[c.start:c.stop].all())]

    def actuator(self, name: str) -> Actuator:
        for a in self.actuators:
            if a.name == name:
                return a
        raise KeyError(name)

    @property
    def collidable(self) -> np.ndarray:
        """Atoms that take part in at least one collision rule or declared pair."""
        if "collidable" not in self._cache:
            g = self.rule.shape[0]
            active = np.zeros(g, dtype=bool)
            for a in range(g):
                for b in range(g):
                    if self.rule[a, b] != RULE_NONE:
                        active[a] = active[b] = True
            mask = active[self.group]
            if self.pairs.size:
                mask = mask.copy()
                mask[self.pairs.ravel()] = True
            mask.setflags(write=False)
            self._cache["collidable"] = mask
        return self._cache["collidable"]


def csr_rows(n: int, rows: np.ndarray, cols: np.ndarray, *values: np.ndarray):
    """Sort (row, col) entries into CSR rows sorted by col; values follow their entry."""
    order = np.lexsort((cols, rows))
    rows = rows[order]
    start = np.zeros(n + 1, dtype=np.int64)
    np.add.at(start, rows + 1, 1)
    np.cumsum(start, out=start)
    return (start, np.ascontiguousarray(cols[order], dtype=np.int64),
            *(np.ascontiguousarray(val[order]) for val in values))
