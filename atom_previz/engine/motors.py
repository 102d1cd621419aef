"""Joint motors: internal forces on a robot's atoms that hold, move or push its joints (docs/robots.md).

Every step, each joint's effort tau (a torque about its axis, or a force along it) accelerates the atoms it
carries (its child and everything below it) as a rigid turn about the axis, tau / I (I their moment of
inertia about it), as if the axle already held them, so the links it carries turn as one and no load goes
through their own joints. The reaction: with a fixed base, the base takes it (as a bolted frame does; in
the links, which are far softer than a robot's, it bent them by radii: docs/robots.md); with a floating
base, the rest of the parent's side (inside the subtree the parent's own joint turns) gets the rigid field
of the opposite total force and torque, so linear and angular momentum are kept. The effort is evaluated at
the end of the step it acts over (Tan, Liu and Turk's stable PD), so no gain makes it overshoot within a
step, however light the parent.

Modes, per joint, measured on the atoms (engine/joints.JointReader):
    position   PID on q - q* with gravity compensation (the carried atoms' gravity torque about the axis)
    velocity   the same, its target q* moving at the commanded rate (the rate is the feed-forward)
    effort     the commanded effort, clipped to the joint's limit
    limp       no effort (a robot with `hold: false`, until commanded)
Gains come from the carried atoms' moment of inertia I about the axis and the bandwidth w (`motors:
bandwidth`): kp = 3 I w^2, ki = I w^3, kd = 3 I w (the triple pole (s + w)^3 of a rigid joint). A joint
beyond a URDF limit is pushed back by an end stop (the PD, STOP times stiffer, beyond the effort limit)
whatever its mode; a position target beyond it is clamped, and reached along a minimum-jerk path at the
joint's speed. A mimic joint follows its leader's measured position in position mode. Units: torques in
radii^2 / time^2 for unit-mass atoms (the URDF's effort limits, in N m of real masses, are not used).
"""
from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass

import numpy as np
from numba import njit

from .joints import ROTARY, JointReader, moment_of_inertia

POSITION, VELOCITY, EFFORT, LIMP = "position", "velocity", "effort", "limp"
MODES = (POSITION, VELOCITY, EFFORT)
CODE = {LIMP: 0, POSITION: 1, VELOCITY: 2, EFFORT: 3}  # MotorState.mode
KIND = {"revolute": 0, "continuous": 1, "prismatic": 2}  # MotorData.kind

MotorData = namedtuple("MotorData", "body_start body_atoms body_ref parent child kind carried_start carried_atoms "
                                    "rest_start rest_atoms axis point q0 kp ki kd limit lower upper parent_fixed "
                                    "inertia side_inertia leader mult offset speed unit gravity")
MotorData.__doc__ = """The motors' fixed data for the kernel (motor_forces). Bodies (the distinct atom sets joints
join) as CSR rows body_atoms[body_start[b]:body_start[b + 1]], their start positions body_ref (same rows);
per joint: parent and child body, kind (KIND), the carried atoms and the reaction's (none with a fixed base) as
CSR rows, the axis and a point
of it at the start (scene frame), q0, the gains kp ki kd, the effort limit, the limits lower upper (inf:
none), parent_fixed, the carried atoms' moment of inertia about the axis at the start, the leader joint of
a mimic joint (-1: none) with mult and offset, the speed a position command moves it at, scene units per
unit of position (1 for a turn, the robot's scale for a slide, whose positions are metres); gravity."""

MotorState = namedtuple("MotorState", "mode target rate command integral effort q qd start goal since length")
MotorState.__doc__ = """The motors' state (all written): per joint its mode (CODE), position target, rate (velocity
mode's command, or a trajectory's feed-forward), commanded effort, integral of the error, the effort of the
last step, the position and rate measured at its start (continuous joints unwrapped against q), and the move
a position command makes: from `start` to `goal`, begun at time `since`, taking `length` (0: none)."""
MINIMUM_JERK_PEAK = 1.875  # a minimum-jerk move's peak speed over its mean speed
STOP = 20.0  # a joint's end stop is this many times stiffer than its motor (damped sqrt(STOP) times more)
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


def _csr(sets) -> tuple[np.ndarray, np.ndarray]:
    start = np.zeros(len(sets) + 1, dtype=np.int64)
    start[1:] = np.cumsum([len(a) for a in sets])
    atoms = np.concatenate([np.asarray(a, dtype=np.int64) for a in sets]) if sets else np.zeros(0, dtype=np.int64)
    return start, atoms


class Motors:
    """The motors of a model's joints (Model.joints); `forces` adds their efforts at a state to a force array
    (the kernel motor_forces). Scene order throughout, as World's public state."""

    def __init__(self, model):
        self.joints = tuple(model.joints)
        self.reader = JointReader.of(model)  # the bodies, shared with the kernel's data
        x0 = np.asarray(model.x0)
        n = len(self.joints)
        carries = {}  # a body (first atom, count) -> the atoms the joint above it carries
        for j in self.joints:
            carries[(int(j.child[0]), j.child.shape[0])] = j.child if j.carried is None else j.carried
        carried, rest = [], []
        kp, ki, kd, limit, inertia, side_inertia = (np.zeros(n) for _ in range(6))
        gravity = np.asarray(model.gravity, dtype=np.float64)
        g = float(np.linalg.norm(gravity))
        fixed = np.asarray(model.fixed)
        for i, j in enumerate(self.joints):
            c = np.asarray(j.child if j.carried is None else j.carried)
            # the reaction: on the parent's side inside the subtree the parent's own joint turns (the whole robot
            # below the root), so the efforts inside any subtree cancel as a rigid chain's do
            side = carries.get((int(j.parent[0]), j.parent.shape[0]), j.parent if j.robot is None else j.robot)
            skip = c if j.axle is None else np.concatenate([c, j.axle])
            side = np.setdiff1d(side, skip)
            carried.append(c)
            robot = j.parent if j.robot is None else j.robot
            if fixed[robot].any():  # a fixed base takes every motor's reaction, as a bolted frame would
                rest.append(np.zeros(0, dtype=np.int64))
            else:  # a floating robot: the parent's side takes it, momentum and angular momentum kept
                rest.append(side)
            d_side = x0[side] - j.point
            perp = d_side - np.outer(d_side @ j.axis, j.axis)
            side_inertia[i] = 0.0 if fixed[robot].any() or not side.shape[0] else (
                float((perp * perp).sum()) if j.type in ROTARY else side.shape[0] * j.unit)
            # the effort per unit acceleration of q: I about the axis, or a slide's mass times its unit
            inertia[i] = moment_of_inertia(x0[c], j.axis, j.point) if j.type in ROTARY else c.shape[0] * j.unit
            w = j.bandwidth
            kp[i], ki[i], kd[i] = 3.0 * inertia[i] * w * w, inertia[i] * w**3, 3.0 * inertia[i] * w
            d = x0[c] - j.point
            if j.type in ROTARY:
                lever = float(np.linalg.norm(d - np.outer(d @ j.axis, j.axis), axis=1).sum())
            else:
                lever = float(c.shape[0])
            limit[i] = j.max_effort if j.max_effort is not None else kp[i] * EFFORT_RANGE / j.unit + g * lever
        self.index = {j.name: i for i, j in enumerate(self.joints)}
        leader = np.array([-1 if j.mimic is None or j.mimic[0] not in self.index else self.index[j.mimic[0]]
                           for j in self.joints], dtype=np.int64)
        r = self.reader
        body_start, body_atoms = _csr(r.bodies)
        carried_start, carried_atoms = _csr(carried)
        rest_start, rest_atoms = _csr(rest)
        self.data = MotorData(
            body_start, body_atoms, x0[body_atoms].copy(),
            np.array([p for p, _ in r.sides], dtype=np.int64), np.array([c for _, c in r.sides], dtype=np.int64),
            np.array([KIND[j.type] for j in self.joints], dtype=np.int64), carried_start, carried_atoms,
            rest_start, rest_atoms, np.array([j.axis for j in self.joints], dtype=np.float64).reshape(n, 3),
            np.array([j.point for j in self.joints], dtype=np.float64).reshape(n, 3),
            np.array([j.q0 for j in self.joints], dtype=np.float64), kp, ki, kd, limit,
            np.array([-math.inf if j.lower is None else j.lower for j in self.joints], dtype=np.float64),
            np.array([math.inf if j.upper is None else j.upper for j in self.joints], dtype=np.float64),
            np.array([bool(fixed[j.parent].all()) for j in self.joints]), inertia, side_inertia, leader,
            np.array([1.0 if j.mimic is None else float(j.mimic[1]) for j in self.joints]),
            np.array([0.0 if j.mimic is None else float(j.mimic[2]) for j in self.joints]),
            np.array([j.max_velocity for j in self.joints], dtype=np.float64),
            np.array([j.unit for j in self.joints], dtype=np.float64), gravity)
        self.state = MotorState(np.zeros(n, dtype=np.int64), *(np.zeros(n) for _ in range(11)))
        self.has_limits = bool(np.isfinite(self.data.lower).any() or np.isfinite(self.data.upper).any())
        self.reset()

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def positions(self) -> np.ndarray:
        """Each joint's position measured at the start of the last step (or at the start)."""
        return self.state.q

    @property
    def velocities(self) -> np.ndarray:
        return self.state.qd

    @property
    def efforts(self) -> np.ndarray:
        """The efforts of the last step (scene units)."""
        return self.state.effort

    @property
    def targets(self) -> np.ndarray:
        return self.state.target

    def carried(self, i: int) -> np.ndarray:
        """The atoms joint i turns: its child and everything below it."""
        d = self.data
        return d.carried_atoms[d.carried_start[i]:d.carried_start[i + 1]]

    def reaction(self, i: int) -> np.ndarray:
        """The atoms joint i's reaction pushes: the rest of its parent's side."""
        d = self.data
        return d.rest_atoms[d.rest_start[i]:d.rest_start[i + 1]]

    @property
    def limits(self) -> np.ndarray:
        """Each joint's effort limit (scene units)."""
        return self.data.limit

    def modes(self) -> list[str]:
        names = {code: name for name, code in CODE.items()}
        return [names[int(c)] for c in self.state.mode]

    def reset(self) -> None:
        """Back to the scene's start: held joints hold their start positions, limp ones are limp."""
        st = self.state
        st.mode[:] = [CODE[POSITION] if j.hold or self.data.leader[i] >= 0 else CODE[LIMP]
                      for i, j in enumerate(self.joints)]
        st.target[:] = self.data.q0
        for a in (st.rate, st.command, st.integral, st.effort, st.qd):
            a[:] = 0.0
        st.q[:] = self.data.q0
        st.length[:] = 0.0
        self.trajectory = None
        self.trajectory_start = None
        self.time = 0.0

    @property
    def active(self) -> bool:
        """True when some joint has a motor to run each step (a mode other than limp, or limits to keep)."""
        return self.has_limits or bool((self.state.mode != CODE[LIMP]).any())

    # --- commands ------------------------------------------------------------
    def _indices(self, names) -> list[int]:
        out = []
        for name in names:
            if name not in self.index:
                raise CommandError(f"unknown joint {name!r} (joints: {', '.join(self.index) or 'none'})")
            if self.data.leader[self.index[name]] >= 0:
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
        st, d = self.state, self.data
        if self.trajectory is not None and set(idx) & {self.index[n] for n in self.trajectory.names}:
            self.trajectory = None
        clamped = []
        for i, value in zip(idx, values):
            if mode == EFFORT:
                v = min(max(value, -d.limit[i]), d.limit[i])
                st.command[i] = v
            else:
                if st.mode[i] not in (CODE[POSITION], CODE[VELOCITY]):  # from limp or effort: from where it is
                    st.target[i], st.integral[i] = st.q[i], 0.0
                if mode == POSITION:
                    v = min(max(value, d.lower[i]), d.upper[i])
                    # a smooth move from the target it has to the new one at the joint's speed limit
                    st.start[i], st.goal[i], st.since[i] = st.target[i], v, self.time
                    st.length[i] = MINIMUM_JERK_PEAK * abs(v - st.target[i]) / d.speed[i]
                    st.rate[i] = 0.0
                else:
                    v = value
                    st.rate[i], st.length[i] = v, 0.0
            if v != value:
                clamped.append(self.joints[i].name)
            st.mode[i] = CODE[mode]
        return clamped

    def limp(self, names=None) -> None:
        """The named joints (default all but mimic ones) stop pushing."""
        for i in (range(len(self.joints)) if names is None else self._indices(names)):
            if self.data.leader[i] < 0:
                self.state.mode[i] = CODE[LIMP]

    def follow(self, trajectory: Trajectory, now: float) -> None:
        """Run `trajectory` (its joints in position mode; CommandError for unknown or mimic joints); it replaces
        any running one."""
        idx = self._indices(trajectory.names)
        if not np.isfinite(trajectory.positions).all() or (
                trajectory.velocities is not None and not np.isfinite(trajectory.velocities).all()):
            raise CommandError("trajectory values must be finite")
        for i in idx:
            if self.state.mode[i] not in (CODE[POSITION], CODE[VELOCITY]):
                self.state.integral[i] = 0.0
            self.state.mode[i] = CODE[POSITION]
            self.state.length[i] = 0.0
        trajectory.begin = now
        self.trajectory = trajectory
        self.trajectory_start = self.state.q[idx].copy()

    # --- the step -------------------------------------------------------------
    def forces(self, x: np.ndarray, v: np.ndarray, time: float, dt: float, out: np.ndarray) -> None:
        """Add every motor's forces at state (x, v) to `out` (N, 3), and advance the integrals by dt."""
        if self.trajectory is not None:
            tr = self.trajectory
            tq, tv = tr.sample(time, self.trajectory_start)
            for k, name in enumerate(tr.names):
                i = self.index[name]
                self.state.target[i] = min(max(tq[k], self.data.lower[i]), self.data.upper[i])
                self.state.rate[i] = tv[k]
        self.time = time + dt  # when the next step starts: a command given before it starts its move then
        motor_forces(x, v, self.data, self.state, time, dt, out)


# --------------------------------------------------------------------------- the kernel
@njit(cache=True)
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@njit(cache=True)
def _mv(m, v):
    """m @ v for a 3x3 m, written out (no BLAS call for three dot products)."""
    return np.array([m[0, 0] * v[0] + m[0, 1] * v[1] + m[0, 2] * v[2], m[1, 0] * v[0] + m[1, 1] * v[1] + m[1, 2] * v[2],
                     m[2, 0] * v[0] + m[2, 1] * v[1] + m[2, 2] * v[2]])


@njit(cache=True)
def _tmm(a, b):
    """a^T @ b for 3x3 matrices."""
    out = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = a[0, i] * b[0, j] + a[1, i] * b[1, j] + a[2, i] * b[2, j]
    return out


@njit(cache=True)
def _tensor(d):
    """The inertia tensor of unit masses at offsets d (n, 3): sum |d|^2 E - d d^T."""
    t = np.zeros((3, 3))
    for k in range(d.shape[0]):
        s = d[k, 0] ** 2 + d[k, 1] ** 2 + d[k, 2] ** 2
        for a in range(3):
            t[a, a] += s
            for b in range(3):
                t[a, b] -= d[k, a] * d[k, b]
    return t


@njit(cache=True)
def _eigen(a):
    """Eigenvalues and eigenvectors (columns) of a small symmetric matrix, by cyclic Jacobi rotations: for
    these 3x3 and 4x4 matrices, inline and without a LAPACK call per body per step."""
    n = a.shape[0]
    a = a.copy()
    vec = np.eye(n)
    for _ in range(50):
        off = 0.0
        scale = 0.0
        for i in range(n):
            for j in range(n):
                if i != j:
                    off += a[i, j] * a[i, j]
                scale += a[i, j] * a[i, j]
        if off <= 1e-30 * scale or off == 0.0:
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                if a[p, q] == 0.0:
                    continue
                theta = (a[q, q] - a[p, p]) / (2.0 * a[p, q])
                t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(n):  # a <- J^T a J, columns then rows
                    akp, akq = a[k, p], a[k, q]
                    a[k, p], a[k, q] = c * akp - s * akq, s * akp + c * akq
                for k in range(n):
                    apk, aqk = a[p, k], a[q, k]
                    a[p, k], a[q, k] = c * apk - s * aqk, s * apk + c * aqk
                for k in range(n):
                    vkp, vkq = vec[k, p], vec[k, q]
                    vec[k, p], vec[k, q] = c * vkp - s * vkq, s * vkp + c * vkq
    w = np.zeros(n)
    for i in range(n):
        w[i] = a[i, i]
    return w, vec


@njit(cache=True)
def _solve(t, b):
    """Least squares t w = b for a symmetric t (the smallest-norm w where t is singular, as lstsq)."""
    lam, vec = _eigen(t)
    top = np.abs(lam).max()
    w = np.zeros(3)
    for k in range(3):
        if abs(lam[k]) > 1e-12 * top:
            c = (vec[0, k] * b[0] + vec[1, k] * b[1] + vec[2, k] * b[2]) / lam[k]
            for a in range(3):
                w[a] += c * vec[a, k]
    return w


@njit(cache=True)
def _rotation(h):
    """The proper rotation R maximising trace(R^T ... ) that best maps offsets p onto q, from h = sum p q^T: Horn's
    quaternion (the top eigenvector of his 4x4 matrix), the same rotation as Kabsch's with the reflection fix
    (engine/poses.kabsch) wherever that is unique."""
    sxx, sxy, sxz = h[0, 0], h[0, 1], h[0, 2]
    syx, syy, syz = h[1, 0], h[1, 1], h[1, 2]
    szx, szy, szz = h[2, 0], h[2, 1], h[2, 2]
    n = np.array([[sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
                  [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
                  [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
                  [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz]])
    lam, vec = _eigen(n)
    k = int(np.argmax(lam))
    w, x, y, z = vec[0, k], vec[1, k], vec[2, k], vec[3, k]
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


@njit(cache=True)
def _body_frames(x, v, d):
    """Every body's Kabsch rotation (B, 3, 3), centroid, start centroid, angular velocity (the rigid motion
    fitted to its atoms' velocities, as joints.rigid_velocity) and centroid velocity."""
    nb = d.body_start.shape[0] - 1
    rot = np.zeros((nb, 3, 3))
    cen = np.zeros((nb, 3))
    cen0 = np.zeros((nb, 3))
    omega = np.zeros((nb, 3))
    vel = np.zeros((nb, 3))
    for b in range(nb):
        s, e = d.body_start[b], d.body_start[b + 1]
        n = e - s
        for k in range(s, e):
            a = d.body_atoms[k]
            for c in range(3):
                cen[b, c] += x[a, c] / n
                cen0[b, c] += d.body_ref[k, c] / n
                vel[b, c] += v[a, c] / n
        h = np.zeros((3, 3))
        off = np.zeros((n, 3))
        mom = np.zeros(3)
        for k in range(s, e):
            a = d.body_atoms[k]
            p = d.body_ref[k] - cen0[b]
            q = x[a] - cen[b]
            off[k - s] = q
            for i in range(3):
                for j in range(3):
                    h[i, j] += p[i] * q[j]
            mom += _cross(q, v[a] - vel[b])
        rot[b] = _rotation(h)
        omega[b] = _solve(_tensor(off), mom)
    return rot, cen, cen0, omega, vel


@njit(cache=True)
def _twist(r, axis):
    """The angle of rotation r about unit `axis` (swing-twist), as joints.twist (Shepperd's quaternion)."""
    t = np.array([1 + r[0, 0] - r[1, 1] - r[2, 2], 1 - r[0, 0] + r[1, 1] - r[2, 2],
                  1 - r[0, 0] - r[1, 1] + r[2, 2], 1 + r[0, 0] + r[1, 1] + r[2, 2]])
    k = int(np.argmax(t))
    s = math.sqrt(max(t[k], 0.0)) * 2.0
    zy, xz, yx = r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]
    yz, zx, xy = r[2, 1] + r[1, 2], r[0, 2] + r[2, 0], r[1, 0] + r[0, 1]
    if k == 0:
        q = np.array([s / 4, xy / s, zx / s, zy / s])
    elif k == 1:
        q = np.array([xy / s, s / 4, yz / s, xz / s])
    elif k == 2:
        q = np.array([zx / s, yz / s, s / 4, yx / s])
    else:
        q = np.array([zy / s, xz / s, yx / s, s / 4])
    q /= math.sqrt((q * q).sum())
    if q[3] < 0:
        q = -q
    return 2.0 * math.atan2(axis[0] * q[0] + axis[1] * q[1] + axis[2] * q[2], q[3])


@njit(cache=True)
def _stable_pd(kp, kd, e, rate, dt, compliance):
    """The PD effort -kp e - kd rate evaluated at the end of the step it acts over (implicitly: Tan, Liu and
    Turk's stable PD), where the rate answers the effort by effort * compliance * dt: stable at any gain."""
    return (-kp * (e + dt * rate) - kd * rate) / (1.0 + (kp * dt * dt + kd * dt) * compliance)


@njit(cache=True)
def motor_forces(x, v, d, st, time, dt, out):
    """Every joint's motor at state (x, v): measure q and q' from the bodies' Kabsch frames and fitted spins
    (as engine/joints.JointReader), run each joint's mode (MotorState), add its forces to `out` (the rigid
    fields of engine/motors' docstring) and advance the integrals by dt."""
    rot, cen, cen0, omega, vel = _body_frames(x, v, d)
    nj = d.parent.shape[0]
    axes = np.zeros((nj, 3))
    points = np.zeros((nj, 3))
    for i in range(nj):
        p, c = d.parent[i], d.child[i]
        r = rot[p]
        origin = cen[p] - _mv(r, cen0[p])  # x ~ r x0 + origin on the parent
        axes[i] = _mv(r, d.axis[i])
        points[i] = _mv(r, d.point[i]) + origin
        if d.kind[i] == 2:
            rel = _mv(r.T.copy(), cen[c] - origin) - cen0[c]
            q = d.q0[i] + (d.axis[i] * rel).sum() / d.unit[i]
            qd = (axes[i] * (vel[c] - vel[p] - _cross(omega[p], cen[c] - cen[p]))).sum() / d.unit[i]
        else:
            q = d.q0[i] + _twist(_tmm(r, rot[c]), d.axis[i])
            if d.kind[i] == 1:  # continuous: the turn nearest the last reading
                q += 2.0 * math.pi * np.round((st.q[i] - q) / (2.0 * math.pi))
            qd = (axes[i] * (omega[c] - omega[p])).sum()
        st.q[i] = q
        st.qd[i] = qd
    for i in range(nj):
        if d.leader[i] >= 0:  # a mimic joint follows its leader's measured position
            st.target[i] = d.mult[i] * st.q[d.leader[i]] + d.offset[i]
            st.rate[i] = d.mult[i] * st.qd[d.leader[i]]
        cs, ce = d.carried_start[i], d.carried_start[i + 1]
        rs, re = d.rest_start[i], d.rest_start[i + 1]
        axis, point = axes[i], points[i]
        # the carried atoms' field per unit effort: a rigid turn about the axis (or a push along it)
        nc = ce - cs
        on_carried = np.zeros((nc, 3))
        inertia = 0.0
        for k in range(cs, ce):
            a = d.carried_atoms[k]
            if d.kind[i] == 2:
                on_carried[k - cs] = axis
            else:
                dd = x[a] - point
                perp = dd - (dd * axis).sum() * axis
                inertia += (perp * perp).sum()
                on_carried[k - cs] = _cross(axis, dd)
        if d.kind[i] == 2:
            inertia = float(nc)
        if inertia > 0.0:
            on_carried /= inertia
        force = np.zeros(3)
        torque = np.zeros(3)
        for k in range(cs, ce):
            force += on_carried[k - cs]
            torque += _cross(x[d.carried_atoms[k]], on_carried[k - cs])
        nr = re - rs
        on_rest = np.zeros((nr, 3))
        back = 0.0
        if nr > 0 and inertia > 0.0:
            cr = np.zeros(3)
            for k in range(rs, re):
                cr += x[d.rest_atoms[k]] / nr
            dr = np.zeros((nr, 3))
            for k in range(rs, re):
                dr[k - rs] = x[d.rest_atoms[k]] - cr
            b = _solve(_tensor(dr), _cross(cr, force) - torque)
            for k in range(nr):
                on_rest[k] = _cross(b, dr[k]) - force / nr
        if d.side_inertia[i] > 0.0:  # the parent's side turns (or slides) back: it answers 1 / its inertia
            back = 1.0 / d.side_inertia[i] * d.unit[i]
        compliance = ((1.0 / inertia if inertia > 0.0 else 0.0) + (0.0 if d.parent_fixed[i] else back)) / d.unit[i]
        mode = st.mode[i]
        q, qd = st.q[i], st.qd[i]
        tau = 0.0
        if mode == 1 and st.length[i] > 0.0:  # a move under way: the minimum-jerk path s(u) = 10u^3 - 15u^4 + 6u^5
            u = min(max((time - st.since[i]) / st.length[i], 0.0), 1.0)
            span = st.goal[i] - st.start[i]
            st.target[i] = st.start[i] + span * u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)
            st.rate[i] = span * 30.0 * u * u * (1.0 - u) * (1.0 - u) / st.length[i]
            if u >= 1.0:
                st.length[i] = 0.0
        if mode == 1 or mode == 2:
            if mode == 2:
                st.target[i] = min(max(st.target[i] + st.rate[i] * dt, d.lower[i]), d.upper[i])
            e = q - st.target[i]
            st.integral[i] += e * dt
            cap = d.limit[i] / d.ki[i] if d.ki[i] > 0 else 0.0  # no wind-up beyond the limit
            st.integral[i] = min(max(st.integral[i], -cap), cap)
            # gravity on the carried atoms, balanced: about the axis (or along it)
            gsum = 0.0
            for k in range(cs, ce):
                a = d.carried_atoms[k]
                if d.kind[i] == 2:
                    gsum -= (axis * d.gravity).sum()
                else:
                    gsum -= (axis * _cross(x[a] - point, d.gravity)).sum()
            tau = (_stable_pd(d.kp[i], d.kd[i], e, qd - st.rate[i], dt, compliance) - d.ki[i] * st.integral[i]
                   + gsum)
        elif mode == 3:
            tau = st.command[i]
        tau = min(max(tau, -d.limit[i]), d.limit[i])
        if q < d.lower[i] or q > d.upper[i]:  # the end stop, stiffer than the motor and not bound by its limit
            edge = d.lower[i] if q < d.lower[i] else d.upper[i]
            tau += _stable_pd(STOP * d.kp[i], math.sqrt(STOP) * d.kd[i], q - edge, qd, dt, compliance)
        st.effort[i] = tau
        if tau != 0.0:
            for k in range(cs, ce):
                out[d.carried_atoms[k]] += tau * on_carried[k - cs]
            for k in range(rs, re):
                out[d.rest_atoms[k]] += tau * on_rest[k - rs]
