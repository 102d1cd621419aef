"""Joints read from atoms and driven by internal forces: no joint equations, only what the atoms do.

A joint joins a parent and a child set of atoms. Its position is measured from the two sets' Kabsch frames
(engine/poses.kabsch) against their positions at the start: for a revolute or continuous joint, the twist of
the child's rotation relative to the parent's about the joint axis (swing-twist decomposition, so a wobble
off the axis does not count), unwrapped across half turns; for a prismatic joint, the child's displacement
along the axis in the parent's frame (in metres: over the joint's `unit`). Its rate comes from the atoms'
velocities: the rigid-body angular velocities fitted to each set (least squares), or the centroids' relative
velocity. On an exactly rigid motion both are exact to rounding.

The motors that push joints are engine/motors.py.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .poses import kabsch, quaternions

ROTARY = ("revolute", "continuous")


@dataclass(frozen=True)
class AtomJoint:
    """A joint between atom sets `parent` and `child` (index arrays) of one World: `axis` a unit vector and
    `point` a point of the axis, both in the scene frame at the start; `q0` the joint's position there."""

    name: str
    type: str  # revolute, continuous, prismatic
    parent: np.ndarray
    child: np.ndarray
    axis: np.ndarray
    point: np.ndarray
    q0: float = 0.0
    lower: float | None = None  # the URDF's limits (None: none)
    upper: float | None = None
    carried: np.ndarray | None = None  # the atoms the joint turns: the child and everything below it (None: child)
    axle: np.ndarray | None = None  # the joint's own axle atoms
    robot: np.ndarray | None = None  # every atom of its robot (the motor's reaction goes to those not carried)
    mimic: tuple | None = None  # (leader joint, multiplier, offset): follows the leader's position
    hold: bool = False  # its motor holds the start position until commanded (urdf `hold`)
    bandwidth: float = 5.0  # the motor's bandwidth, 1 / time (engine/motors.py)
    max_effort: float | None = None  # the motor's effort limit in scene units (None: from its atoms)
    max_velocity: float = 1.0  # the speed (rad or m per time) a position command moves it at
    unit: float = 1.0  # scene units per unit of its position: 1 for a turn (rad), the robot's scale for a slide (m)


class JointReader:
    """Measures joints from a World's positions and velocities (x and v of every atom, scene order);
    `x0` the positions the joints' q0 belong to (the model's start). Each body's Kabsch frame is computed
    once per reading, however many joints share it."""

    @classmethod
    def of(cls, model) -> "JointReader":
        """The reader of a model's joints (Model.joints), from its start."""
        return cls(model.joints, np.asarray(model.x0))

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.joints]

    def __init__(self, joints, x0: np.ndarray):
        self.joints = tuple(joints)
        index: dict = {}
        self.bodies: list[np.ndarray] = []  # the distinct atom sets joints join
        self.sides = []  # per joint: (its parent's, its child's) index in bodies
        for j in self.joints:
            side = []
            for atoms in (j.parent, j.child):
                key = (int(atoms[0]), atoms.shape[0])
                if key not in index:
                    index[key] = len(self.bodies)
                    self.bodies.append(np.asarray(atoms))
                side.append(index[key])
            self.sides.append(tuple(side))
        self.ref = [x0[b].copy() for b in self.bodies]
        self.last = np.array([j.q0 for j in self.joints], dtype=np.float64)  # for unwrapping continuous joints

    def frames(self, x: np.ndarray) -> list:
        """Every body's Kabsch frame (R, t) at positions x: x_i ~ R x0_i + t."""
        return [kabsch(ref, x[b]) for ref, b in zip(self.ref, self.bodies)]

    def positions(self, x: np.ndarray, frames: list | None = None) -> np.ndarray:
        """Each joint's position (radians or scene units), continuous joints unwrapped against the last call."""
        frames = self.frames(x) if frames is None else frames
        out = np.empty(len(self.joints))
        for n, (j, (p, c)) in enumerate(zip(self.joints, self.sides)):
            rp, tp = frames[p]
            if j.type in ROTARY:
                q = j.q0 + twist(rp.T @ frames[c][0], j.axis)
                if j.type == "continuous":  # the turn nearest the last reading
                    q += 2.0 * math.pi * round((self.last[n] - q) / (2.0 * math.pi))
            else:
                cc = x[j.child].mean(axis=0)
                q = j.q0 + float(j.axis @ (rp.T @ (cc - tp) - self.ref[c].mean(axis=0))) / j.unit
            out[n] = q
        self.last = out.copy()
        return out

    def velocities(self, x: np.ndarray, v: np.ndarray, frames: list | None = None) -> np.ndarray:
        """Each joint's rate: the child's angular velocity less the parent's about the axis (as it is now), or
        the child's centroid velocity along the axis relative to the parent's motion."""
        frames = self.frames(x) if frames is None else frames
        spins = [rigid_velocity(x[b], v[b]) for b in self.bodies]
        out = np.empty(len(self.joints))
        for n, (j, (p, c)) in enumerate(zip(self.joints, self.sides)):
            axis = frames[p][0] @ j.axis
            wp, vp, cp = spins[p]
            if j.type in ROTARY:
                out[n] = float(axis @ (spins[c][0] - wp))
            else:
                cc = x[j.child].mean(axis=0)
                vc = v[j.child].mean(axis=0)
                out[n] = float(axis @ (vc - vp - np.cross(wp, cc - cp))) / j.unit
        return out


def twist(r: np.ndarray, axis: np.ndarray) -> float:
    """The angle of rotation r about the unit `axis` (the twist of its swing-twist decomposition), in
    (-pi, pi]."""
    qx, qy, qz, qw = quaternions(r[None])[0]
    return 2.0 * math.atan2(float(axis @ np.array([qx, qy, qz])), qw)


def rigid_velocity(x: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(omega, centroid velocity, centroid) of the rigid motion that best fits velocities v at positions x
    (least squares: v_i - v_c ~ omega x (x_i - c)). Fewer than three atoms off one line leave the spin about
    that line undetermined: the smallest-norm omega."""
    c = x.mean(axis=0)
    vc = v.mean(axis=0)
    d = x - c
    u = v - vc
    inertia = (d * d).sum() * np.eye(3) - d.T @ d  # sum |d|^2 I - d d^T
    moment = np.cross(d, u).sum(axis=0)  # sum d x u = I omega for a rigid motion
    omega = np.linalg.lstsq(inertia, moment, rcond=1e-12)[0]
    return omega, vc, c


def moment_of_inertia(x: np.ndarray, axis: np.ndarray, point: np.ndarray) -> float:
    """Sum over unit-mass atoms of the squared distance to the line through `point` along unit `axis`."""
    d = x - point
    perp = d - np.outer(d @ axis, axis)
    return float((perp * perp).sum())


def link_frames(model, x: np.ndarray) -> dict:
    """Every robot link's frame (Model.frames) at positions x: its body's rigid motion from the start (the
    Kabsch rotation about the centroids, engine/poses.py) applied to the link's pose at the start."""
    from .poses import component_poses

    now = component_poses(model, x)
    if "start_poses" not in model._cache:  # the start never changes: computed once per model
        model._cache["start_poses"] = component_poses(model, np.asarray(model.x0))
    start = model._cache["start_poses"]
    out = {}
    for name, component, t0 in model.frames:
        c1, r = now.pose(component)
        c0, _ = start.pose(component)
        t = np.eye(4)
        t[:3, :3] = r
        t[:3, 3] = c1 - r @ c0
        out[name] = t @ t0
    return out
