"""Joint commands -> a world's joint motors (engine/motors.py): the content of sensor_msgs/JointState on
~/joint_commands and of trajectory_msgs/JointTrajectory on ~/joint_trajectory, as plain values (no rclpy), so
the node, `verify`'s replay and in-process controllers take them one way. Every refusal is a CommandError of
one line naming the topic and field; nothing changes then."""
from __future__ import annotations

import numpy as np

from atom_previz.control.commands import CommandError
from atom_previz.engine.motors import CommandError as MotorError
from atom_previz.engine.motors import Trajectory

JOINT_COMMANDS = "~/joint_commands"
JOINT_TRAJECTORY = "~/joint_trajectory"


def set_joints(motors, names, position=(), velocity=(), effort=(), topic: str = JOINT_COMMANDS) -> list[str]:
    """Command the named joints with exactly one of position, velocity or effort (each joint keeps its last
    command). Returns the joints whose value was clamped (a position to its limits, an effort to its limit)."""
    if motors is None:
        raise CommandError(f"{topic}: the scene has no joints", topic, "name")
    given = [(mode, values) for mode, values in (("position", position), ("velocity", velocity), ("effort", effort))
             if len(values)]
    if len(given) != 1:
        which = ", ".join(m for m, _ in given) or "none"
        raise CommandError(f"{topic}: give exactly one of position, velocity, effort (got {which})", topic,
                           "position/velocity/effort")
    mode, values = given[0]
    try:
        return motors.command(list(names), mode, np.asarray(values, dtype=np.float64))
    except MotorError as e:
        raise CommandError(f"{topic}: {e}", topic, mode) from None


def follow(motors, names, times, positions, velocities, now: float, start: float = 0.0,
           topic: str = JOINT_TRAJECTORY) -> None:
    """Run a trajectory: points at `times` (seconds from its start, increasing) with `positions` (K, J) and
    optionally `velocities` (K, J; None or empty: linear in between), starting at simulation time `start`
    (0, or a time already past: now), as joint_trajectory_controller takes them."""
    if motors is None:
        raise CommandError(f"{topic}: the scene has no joints", topic, "joint_names")
    names = list(names)
    if not names:
        raise CommandError(f"{topic}: joint_names is empty", topic, "joint_names")
    times = np.asarray(times, dtype=np.float64).reshape(-1)
    if times.shape[0] == 0:
        raise CommandError(f"{topic}: no points", topic, "points")
    try:
        q = np.asarray(positions, dtype=np.float64).reshape(times.shape[0], len(names))
    except ValueError:
        raise CommandError(f"{topic}: every point needs {len(names)} positions, one per joint name", topic,
                           "points.positions") from None
    qd = None
    if velocities is not None and any(len(v) for v in velocities):
        try:
            qd = np.asarray(velocities, dtype=np.float64).reshape(times.shape[0], len(names))
        except ValueError:
            raise CommandError(f"{topic}: every point needs {len(names)} velocities or none", topic,
                               "points.velocities") from None
    if not np.isfinite(times).all() or (times < 0).any() or (np.diff(times) <= 0).any():
        raise CommandError(f"{topic}: time_from_start must be finite, at least 0 and increasing, got "
                           f"{times.tolist()}", topic, "points.time_from_start")
    begin = now if start <= now else start
    try:
        motors.follow(Trajectory(tuple(names), begin + times, q, qd), now)
    except MotorError as e:
        raise CommandError(f"{topic}: {e}", topic, "joint_names") from None
