"""Joint motors: internal forces on a robot's atoms that hold, move or push its joints (docs/robots.md).

Every step, each joint's effort tau (a torque about its axis) accelerates the atoms it carries (its child and
everything below it) as a rigid turn about the axis, tau / I (I their moment of inertia about it), as if the
axle already held them, and pushes the rest of the parent's side (inside the subtree the parent's own joint
turns) by a rigid field of the opposite total force and torque: linear and angular momentum are kept (the
fixed atoms of a fixed base take their share, as a bolted base does), and the efforts inside any subtree
cancel as a rigid chain's do. The effort is evaluated at the end of the step it acts over (Tan, Liu and
Turk's stable PD), so no gain makes it overshoot within a step, however light the parent.

Modes, per joint, measured on the atoms (engine/joints.JointReader):
    position   PID on q - q* with gravity compensation (the carried atoms' gravity torque about the axis)
    velocity   the same, its target q* moving at the commanded rate (the rate is the feed-forward)
    effort     the commanded effort, clipped to the joint's limit
    limp       no effort (a robot with `hold: false`, until commanded)
Gains come from the carried atoms' moment of inertia I about the axis and the bandwidth w (`motors:
bandwidth`): kp = 3 I w^2, ki = I w^3, kd = 3 I w (the triple pole (s + w)^3 of a rigid joint). A joint
beyond a URDF limit is pushed back by the same PD whatever its mode; a position target beyond it is clamped.
A mimic joint follows its leader's measured position in position mode. Units: torques in radii^2 / time^2 for
unit-mass atoms (the URDF's effort limits, in N m of real masses, are not used).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .joints import JointReader, moment_of_inertia

POSITION, VELOCITY, EFFORT, LIMP = "position", "velocity", "effort", "limp"
MODES = (POSITION, VELOCITY, EFFORT)
EFFORT_RANGE = 1.0  # the default effort limit: the PID's effort at this error (rad), plus the worst gravity torque


@dataclass
class Trajectory:
    """Joint targets in time (trajectory_msgs/JointTrajectory's content): `times` (K,) increasing, absolute
    simulation times; `positions` (K, J) per named joint; `velocities` (K, J) or None. Sampled piecewise
    cubic (Hermite) where velocities are given, else linearly; held at the last point after it."""

    names: tuple
    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray | None = None
    begin: float = 0.0  # when it arrived (the start of its first segment)

    def sample(self, t: float, start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(positions, velocities) at time t; before the first point, from `start` (the positions when the
        trajectory arrived, at times[0] - its first point's time from start) toward it."""
        times, q = self.times, self.positions
        qd = np.zeros_like(q) if self.velocities is None else self.velocities
        if t >= times[-1]:
            return q[-1].copy(), np.zeros(q.shape[1]) if self.velocities is None else qd[-1].copy()
        k = int(np.searchsorted(times, t, side="right"))
        if k == 0:
            t0, q0, v0 = self.begin, start, np.zeros(q.shape[1])
        else:
            t0, q0, v0 = times[k - 1], q[k - 1], qd[k - 1]
        t1, q1, v1 = times[k], q[k], qd[k]
        h = max(t1 - t0, 1e-12)
        s = min(max((t - t0) / h, 0.0), 1.0)
        if self.velocities is None:
            return q0 + s * (q1 - q0), (q1 - q0) / h
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
        return (h00 * q0 + h10 * h * v0 + h01 * q1 + h11 * h * v1,
                (d00 * q0 + d10 * h * v0 + d01 * q1 + d11 * h * v1) / h)


class CommandError(ValueError):
    """A joint command that cannot be taken: one line naming what is wrong."""


class Motors:
    """The motors of a model's joints (Model.joints); `forces` adds their efforts at a state to a force array.
    Scene order throughout, as World's public state."""

    def __init__(self, model):
        self.joints = tuple(model.joints)
        self.reader = JointReader.of(model)
        x0 = np.asarray(model.x0)
        self.gravity = np.asarray(model.gravity, dtype=np.float64)
        n = len(self.joints)
        self.carried, self.rest = [], []
        self.kp, self.ki, self.kd, self.limit, self.inertia = (np.zeros(n) for _ in range(5))
        g = float(np.linalg.norm(self.gravity))
        carries = {}  # a body (first atom, count) -> the atoms the joint above it carries
        for j in self.joints:
            carries[(int(j.child[0]), j.child.shape[0])] = j.child if j.carried is None else j.carried
        for i, j in enumerate(self.joints):
            carried = j.child if j.carried is None else j.carried
            # the reaction: on the parent's side inside the subtree the parent's own joint turns (the whole robot
            # below the root), so the efforts inside any subtree cancel as a rigid chain's do
            side = carries.get((int(j.parent[0]), j.parent.shape[0]), j.parent if j.robot is None else j.robot)
            skip = carried if j.axle is None else np.concatenate([carried, j.axle])
            self.carried.append(np.asarray(carried))
            self.rest.append(np.setdiff1d(side, skip))
            inertia = self.inertia[i] = moment_of_inertia(x0[carried], j.axis, j.point)
            w = j.bandwidth
            self.kp[i], self.ki[i], self.kd[i] = 3.0 * inertia * w * w, inertia * w**3, 3.0 * inertia * w
            d = x0[carried] - j.point
            lever = float(np.linalg.norm(d - np.outer(d @ j.axis, j.axis), axis=1).sum())
            self.limit[i] = j.max_effort if j.max_effort is not None else self.kp[i] * EFFORT_RANGE + g * lever
        self.index = {j.name: i for i, j in enumerate(self.joints)}
        self.leaders = [None if j.mimic is None or j.mimic[0] not in self.index else
                        (self.index[j.mimic[0]], float(j.mimic[1]), float(j.mimic[2])) for j in self.joints]
        self.lower = np.array([-math.inf if j.lower is None else j.lower for j in self.joints])
        self.upper = np.array([math.inf if j.upper is None else j.upper for j in self.joints])
        fixed = np.asarray(model.fixed)
        self.parent_fixed = [bool(fixed[j.parent].all()) for j in self.joints]
        self.has_limits = bool(np.isfinite(self.lower).any() or np.isfinite(self.upper).any())
        self.reset()

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.joints]

    def reset(self) -> None:
        """Back to the scene's start: held joints hold their start positions, limp ones are limp."""
        q0 = np.array([j.q0 for j in self.joints])
        self.mode = [POSITION if j.hold or self.leaders[i] is not None else LIMP for i, j in enumerate(self.joints)]
        self.target = q0.copy()  # position targets (position and velocity modes)
        self.rate = np.zeros(len(self.joints))  # velocity feed-forward (velocity mode, trajectories)
        self.command_effort = np.zeros(len(self.joints))
        self.integral = np.zeros(len(self.joints))
        self.effort = np.zeros(len(self.joints))  # the efforts of the last step (JointState's effort)
        self.trajectory = None
        self.trajectory_start = None
        self.reader.last = q0.copy()

    @property
    def active(self) -> bool:
        """True when some joint has a motor to run each step (a mode other than limp, or limits to keep)."""
        return self.has_limits or any(m != LIMP for m in self.mode)

    # --- commands ------------------------------------------------------------
    def _indices(self, names) -> list[int]:
        out = []
        for name in names:
            if name not in self.index:
                raise CommandError(f"unknown joint {name!r} (joints: {', '.join(self.index) or 'none'})")
            if self.leaders[self.index[name]] is not None:
                raise CommandError(f"joint {name!r} mimics {self.joints[self.index[name]].mimic[0]!r}: command "
                                   "its leader")
            out.append(self.index[name])
        if len(set(out)) != len(out):
            raise CommandError("a joint is named twice")
        return out

    def command(self, names, mode: str, values) -> list[str]:
        """Each named joint takes `mode` (position, velocity, effort) at `values` and keeps it; a trajectory
        running on any of them stops. Returns the names whose value was clamped (a position to the joint's
        limits, an effort to its effort limit). CommandError (nothing changes) for an unknown or mimic joint,
        lengths that differ, a non-finite value or an unknown mode."""
        if mode not in MODES:
            raise CommandError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
        names = list(names)
        values = np.asarray(values, dtype=np.float64).reshape(-1)
        if values.shape[0] != len(names):
            raise CommandError(f"{len(names)} joint name(s) but {values.shape[0]} {mode} value(s)")
        if not np.isfinite(values).all():
            raise CommandError(f"{mode} values must be finite, got {values.tolist()}")
        idx = self._indices(names)
        clamped = []
        if self.trajectory is not None and set(idx) & set(self.index[n] for n in self.trajectory.names):
            self.trajectory = None
        for i, value in zip(idx, values):
            if mode == EFFORT:
                v = min(max(value, -self.limit[i]), self.limit[i])
                self.command_effort[i] = v
            elif mode == POSITION:
                v = min(max(value, self.lower[i]), self.upper[i])
                if self.mode[i] not in (POSITION, VELOCITY):
                    self._start_hold(i)
                self.target[i], self.rate[i] = v, 0.0
            else:
                v = value
                if self.mode[i] not in (POSITION, VELOCITY):
                    self._start_hold(i)
                self.rate[i] = v
            if v != value:
                clamped.append(self.joints[i].name)
            self.mode[i] = mode
        return clamped

    def _start_hold(self, i: int) -> None:
        """A joint switching from limp or effort to a target starts from where it is, with no integral."""
        self.target[i] = self.reader.last[i]
        self.integral[i] = 0.0

    def follow(self, trajectory: Trajectory, now: float) -> None:
        """Run `trajectory` (its joints in position mode; CommandError for unknown or mimic joints); it replaces
        any running one."""
        idx = self._indices(trajectory.names)
        if not np.isfinite(trajectory.positions).all() or (
                trajectory.velocities is not None and not np.isfinite(trajectory.velocities).all()):
            raise CommandError("trajectory values must be finite")
        for i in idx:
            self.mode[i] = POSITION
        trajectory.begin = now
        self.trajectory = trajectory
        self.trajectory_start = self.reader.last[idx].copy()

    # --- the step -------------------------------------------------------------
    def forces(self, x: np.ndarray, v: np.ndarray, time: float, dt: float, out: np.ndarray) -> None:
        """Add every motor's couples at state (x, v) to `out` (N, 3), and advance the integrals by dt."""
        r = self.reader
        frames = r.frames(x)
        q = r.positions(x, frames)
        qd = r.velocities(x, v, frames)
        axes = r.axes(frames)
        points = [frames[p][0] @ j.point + frames[p][1] for j, (p, _) in zip(self.joints, r.sides)]
        if self.trajectory is not None:
            tr = self.trajectory
            tq, tv = tr.sample(time, self.trajectory_start)
            for k, name in enumerate(tr.names):
                i = self.index[name]
                self.target[i] = min(max(tq[k], self.lower[i]), self.upper[i])
                self.rate[i] = tv[k]
        for i in range(len(self.joints)):
            mode = self.mode[i]
            lead = self.leaders[i]
            if lead is not None:
                k, mult, offset = lead
                self.target[i], self.rate[i] = mult * q[k] + offset, mult * qd[k]
            child, rest, compliance = _drive(x, self.carried[i], self.rest[i], axes[i], points[i])
            if self.parent_fixed[i]:  # a fixed parent does not turn back
                compliance = 1.0 / max(self.inertia[i], 1e-300)
            tau = 0.0
            if mode in (POSITION, VELOCITY):
                if mode == VELOCITY:
                    self.target[i] = min(max(self.target[i] + self.rate[i] * dt, self.lower[i]), self.upper[i])
                e = q[i] - self.target[i]
                self.integral[i] += e * dt
                cap = self.limit[i] / self.ki[i] if self.ki[i] > 0 else 0.0  # no wind-up beyond the limit
                self.integral[i] = min(max(self.integral[i], -cap), cap)
                tau = (_stable_pd(self.kp[i], self.kd[i], e, qd[i] - self.rate[i], dt, compliance)
                       - self.ki[i] * self.integral[i] + self._gravity_torque(x, i, axes[i], points[i]))
            elif mode == EFFORT:
                tau = self.command_effort[i]
            if q[i] < self.lower[i] or q[i] > self.upper[i]:  # the stop: pushed back inside, any mode
                edge = self.lower[i] if q[i] < self.lower[i] else self.upper[i]
                tau += _stable_pd(self.kp[i], self.kd[i], q[i] - edge, qd[i], dt, compliance)
            tau = min(max(tau, -self.limit[i]), self.limit[i])
            self.effort[i] = tau
            if tau != 0.0:
                out[self.carried[i]] += tau * child
                out[self.rest[i]] += tau * rest

    def _gravity_torque(self, x: np.ndarray, i: int, axis: np.ndarray, point: np.ndarray) -> float:
        """The effort that balances gravity on the carried atoms about the joint's axis through `point`:
        -axis . sum (x_k - point) x g, unit masses."""
        c = self.carried[i]
        return -float(axis @ np.cross(x[c].sum(axis=0) - c.shape[0] * point, self.gravity))


def _stable_pd(kp: float, kd: float, e: float, rate: float, dt: float, compliance: float) -> float:
    """The PD effort -kp e - kd rate evaluated at the end of the step it acts over (implicitly: Tan, Liu and
    Turk's stable PD), where the rate answers the effort by effort * compliance * dt: stable at any gain."""
    return (-kp * (e + dt * rate) - kd * rate) / (1.0 + (kp * dt * dt + kd * dt) * compliance)


def _drive(x: np.ndarray, carried: np.ndarray, rest: np.ndarray, axis: np.ndarray,
           point: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The force fields, per unit effort, of a motor turning unit-mass atoms `carried` about the axis through
    `point` against `rest`: (on carried, on rest, compliance). The carried atoms get the accelerations of a
    rigid turn about the axis, axis x (x - point) / I (I their moment of inertia about it), so a carried
    rigid body starts to turn at effort / I as if its axle already held it; the rest gets the rigid field
    a + b x (x - centroid) of opposite total force and torque, so momentum and angular momentum are kept.
    compliance: how fast the joint's rate answers a unit effort (1 / I plus the rest's turn back)."""
    d = x[carried] - point
    perp = d - np.outer(d @ axis, axis)
    inertia = float((perp * perp).sum())
    if inertia <= 0.0:
        return np.zeros_like(d), np.zeros((rest.shape[0], 3)), 0.0
    on_carried = np.cross(axis, d) / inertia
    if rest.shape[0] == 0:
        return on_carried, np.zeros((0, 3)), 1.0 / inertia
    force = on_carried.sum(axis=0)
    torque = np.cross(x[carried], on_carried).sum(axis=0)
    centroid = x[rest].mean(axis=0)
    dr = x[rest] - centroid
    tensor = (dr * dr).sum() * np.eye(3) - dr.T @ dr
    b = np.linalg.lstsq(tensor, np.cross(centroid, force) - torque, rcond=1e-9)[0]  # rest on one line: no spin
    on_rest = np.cross(b, dr) - force / rest.shape[0]
    return on_carried, on_rest, 1.0 / inertia + max(0.0, -float(axis @ b))
