"""Force commands -> per-atom external forces. Pure numpy, no rclpy (testable without ROS).

Two kinds of command, both in the scene's units (the acceleration of a unit-mass
atom, i.e. atom radii per time unit squared):

* a wrench on a *target* (a component, or an actuator ``component/actuator``):
  the force F (world frame) is the total force on the target's n atoms, spread
  evenly (F / n each, so the centroid accelerates at F / n: engine.state.spread_force,
  the rule the in-process Control.set_actuators uses too); the torque T acts
  about the target's centroid and becomes per-atom forces f_i = w x r_i with
  I w = T (I = sum |r_i|^2 1 - r_i r_i^T, unit masses), which sum to zero
  force and give torque T. Components of T about an axis the target cannot turn
  about (a straight string's own axis, a single atom) are dropped (pseudo-inverse).
  It is recomputed from the current positions every control tick.
* actuator forces: one 3-vector per actuator declared in the scene, in scene
  order; each is the total force on that actuator's atoms, spread evenly.

Each command holds until replaced or until ``timeout`` seconds of simulation
time pass (timeout <= 0: hold forever). Force and torque magnitudes are
clamped to ``max_force`` (direction kept; <= 0: no clamp).
"""
from __future__ import annotations

import math

import numpy as np

from atom_previz.engine.state import spread_force

# Axes about which the target's inertia is below this fraction of its largest are dropped: a torque about a
# nearly straight string's own axis would otherwise need unbounded per-atom forces, max_force notwithstanding
# (docs/reliability.md).
TORQUE_RCOND = 1e-3


class CommandError(ValueError):
    """A rejected command; the message is one line naming topic and field (also in .topic, .field)."""

    def __init__(self, message: str, topic: str = "", field: str = ""):
        super().__init__(message)
        self.topic = topic
        self.field = field


class _Target:
    __slots__ = ("name", "atoms", "sl")

    def __init__(self, name, atoms=None, sl=None):
        self.name = name
        self.atoms = atoms  # int64 index array, or None when sl is a slice
        self.sl = sl

    def index(self):
        return self.sl if self.sl is not None else self.atoms

    @property
    def count(self) -> int:
        return (self.sl.stop - self.sl.start) if self.sl is not None else int(self.atoms.shape[0])


def _check_vec(topic: str, field: str, vec) -> np.ndarray:
    v = np.asarray(vec, dtype=np.float64)
    if not np.all(np.isfinite(v)):
        bad = int(np.flatnonzero(~np.isfinite(v))[0])
        raise CommandError(f"{topic}: {field}.{'xyz'[bad]} is {float(v[bad])!r}; every value must be finite",
                           topic, field)
    return v


def _clamp(v: np.ndarray, limit: float) -> tuple[np.ndarray, bool]:
    """Clamp |v| to limit, direction kept (scaled first, so 1e308 components do not overflow to 0)."""
    if limit <= 0:
        return v, False
    s = float(np.abs(v).max())
    if s == 0.0:
        return v, False
    u = v / s
    m = float(np.sqrt(u @ u))  # |v| = s * m, 1 <= m <= sqrt(3)
    if s > limit / m:
        return u * (limit / m), True
    return v, False


class Commands:
    """The held force commands of one scene, and the per-atom force field they make."""

    def __init__(self, model, timeout: float = 0.5, max_force: float = 0.0,
                 wrench_topic: str = "~/wrench", actuators_topic: str = "~/actuators"):
        self.model = model
        self.WRENCH = wrench_topic
        self.ACTUATORS = actuators_topic
        self.timeout = float(timeout)
        self.max_force = float(max_force)
        self.targets: dict[str, _Target] = {}
        for c in model.components:
            self.targets[c.name] = _Target(c.name, sl=slice(c.start, c.stop))
        for a in model.actuators:
            self.targets.setdefault(a.name, _Target(a.name, atoms=np.asarray(a.atoms, dtype=np.int64)))
        self.actuators = [_Target(a.name, atoms=np.asarray(a.atoms, dtype=np.int64)) for a in model.actuators]
        self.wrenches: dict[str, tuple[np.ndarray, np.ndarray, float]] = {}  # name -> (F, T, issued at)
        self.actuator_forces: tuple[np.ndarray, float] | None = None  # ((A, 3), issued at)
        self._dirty = True
        self._active = False

    # --- commands ------------------------------------------------------------------
    def set_wrench(self, frame_id: str, force, torque, now: float) -> bool:
        """Hold a wrench on a component or actuator. Returns True if it was clamped.

        Raises CommandError naming the field on a bad command (nothing changes then)."""
        t = self.WRENCH
        if not frame_id:
            raise CommandError(f"{t}: header.frame_id is empty; name a component or actuator "
                               f"({self._names()})", t, "header.frame_id")
        target = self.targets.get(frame_id)
        if target is None:
            raise CommandError(f"{t}: header.frame_id {frame_id!r} is not a component or actuator of the scene "
                               f"({self._names()})", t, "header.frame_id")
        f = _check_vec(t, "wrench.force", force)
        tq = _check_vec(t, "wrench.torque", torque)
        f, c1 = _clamp(f, self.max_force)
        tq, c2 = _clamp(tq, self.max_force)
        if not f.any() and not tq.any():
            self.wrenches.pop(frame_id, None)  # a zero wrench releases the target
        else:
            self.wrenches[frame_id] = (f, tq, float(now))
        self._dirty = True
        return c1 or c2

    def set_actuators(self, values, now: float) -> bool:
        """Hold one force 3-vector per actuator (scene order). Returns True if any was clamped."""
        t = self.ACTUATORS
        a = len(self.actuators)
        v = np.asarray(values, dtype=np.float64).reshape(-1)
        if a == 0:
            raise CommandError(f"{t}: the scene declares no actuators; use ~/wrench with header.frame_id "
                               f"naming a component ({self._names()})", t, "data")
        if v.shape[0] != 3 * a:
            names = ", ".join(x.name for x in self.actuators)
            raise CommandError(f"{t}: data has {v.shape[0]} values, expected {3 * a} "
                               f"(one [fx, fy, fz] per actuator, in order: {names})", t, "data.size")
        if not np.all(np.isfinite(v)):
            bad = int(np.flatnonzero(~np.isfinite(v))[0])
            raise CommandError(f"{t}: data[{bad}] ({self.actuators[bad // 3].name} {'xyz'[bad % 3]}) is "
                               f"{float(v[bad])!r}; every value must be finite", t, "data")
        forces = v.reshape(a, 3).copy()
        clamped = False
        if self.max_force > 0:
            for i in range(a):  # a few actuators: per-row scaled clamp, as for a wrench
                forces[i], c = _clamp(forces[i], self.max_force)
                clamped |= c
        self.actuator_forces = None if not forces.any() else (forces, float(now))
        self._dirty = True
        return clamped

    def clear(self) -> None:
        self.wrenches.clear()
        self.actuator_forces = None
        self._dirty = True

    def _names(self) -> str:
        names = list(self.targets)
        return ", ".join(names[:12]) + (", ..." if len(names) > 12 else "")

    # --- expiry and the force field --------------------------------------------------
    def _expire(self, now: float) -> None:
        if self.timeout <= 0:
            return
        limit = now - self.timeout + 1e-12
        for name in [k for k, (_, _, t0) in self.wrenches.items() if t0 < limit]:
            del self.wrenches[name]
            self._dirty = True
        if self.actuator_forces is not None and self.actuator_forces[1] < limit:
            self.actuator_forces = None
            self._dirty = True

    def next_expiry(self) -> float:
        """Simulation time when the next held command expires (inf if none / no timeout)."""
        if self.timeout <= 0:
            return math.inf
        times = [t0 for _, _, t0 in self.wrenches.values()]
        if self.actuator_forces is not None:
            times.append(self.actuator_forces[1])
        return (min(times) + self.timeout) if times else math.inf

    @property
    def active(self) -> int:
        return len(self.wrenches) + (self.actuator_forces is not None)

    def apply(self, x: np.ndarray, now: float, out: np.ndarray) -> bool:
        """Write the per-atom force field at simulation time `now` into `out` ((N, 3)).

        Only rewrites when something changed (or a torque needs the current positions).
        Returns True if `out` was rewritten."""
        self._expire(now)
        torque = any(tq.any() for _, tq, _ in self.wrenches.values())
        if not (self._dirty or torque):
            return False
        was_active = self._active
        self._dirty = False
        self._active = self.active > 0
        if not self._active and not was_active:
            return False
        out[:] = 0.0
        for name, (f, tq, _) in self.wrenches.items():
            target = self.targets[name]
            idx = target.index()
            if f.any():
                spread_force(out, idx, f)
            if tq.any():
                r = x[idx] - x[idx].mean(axis=0)
                inertia = np.eye(3) * np.einsum("ij,ij->", r, r) - r.T @ r
                w = np.linalg.pinv(inertia, rcond=TORQUE_RCOND, hermitian=True) @ tq
                fi = np.cross(w, r)
                if target.sl is not None:
                    out[idx] += fi
                else:
                    np.add.at(out, idx, fi)
        if self.actuator_forces is not None:
            forces = self.actuator_forces[0]
            for act, f in zip(self.actuators, forces):
                if f.any():
                    spread_force(out, act.atoms, f)
        return True
