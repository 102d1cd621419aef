"""What the sim node takes: force commands (~/wrench, ~/actuators) and Foxglove's clicked point, from DDS or a
Foxglove client alike. Each handler reaches the world through the stepper's guarded entry; every refusal
goes through the node's Stats (ros/stats.py), so /diagnostics' last_rejection names it."""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PointStamped, WrenchStamped
from std_msgs.msg import Float64MultiArray

from atom_previz.control import joints
from atom_previz.control.commands import CommandError
from atom_previz.topics import TOPIC

CLICKED_POINT = TOPIC["clicked_point"].name  # Foxglove's 3D panel publishes clicked points here
POKE_SPEED = 1.0  # velocity change (atom radii per time unit) a click gives the nearest component


class Inputs:
    """The handlers (topic key -> callback(msg)) of `commands` (control/commands.Commands) on `stepper`'s world;
    `p` the node's live parameters, `recording` the bag, `log` the node's logger."""

    def __init__(self, stepper, commands, stats, recording, p: dict, log, topics: dict):
        self.stepper, self.commands, self.stats, self.recording, self.p, self.log = (
            stepper, commands, stats, recording, p, log)
        self.topics = topics  # key -> full topic name (for the warnings)
        self.handlers = {"wrench": self.on_wrench, "actuators": self.on_actuators,
                         "clicked_point": self.on_clicked_point, "joint_commands": self.on_joint_commands,
                         "joint_trajectory": self.on_joint_trajectory}

    def apply(self, w) -> None:
        """The commands in force now into the world's external forces (before and after every batch)."""
        self.commands.apply(w.state.x, w.state.time, w.control.force)

    def _refused(self, e: CommandError) -> None:
        self.stats.reject(str(e), f"{e.topic} {e.field}")

    def _accepted(self, w, clamped: bool, key: str, field: str) -> None:
        self.stats.accept(clamped=clamped)
        if clamped:
            topic = self.topics[key]
            self.stats.warn(topic + "/clamp", f"{topic}: {field} clamped to max_force = {self.p['max_force']:g}")
        self.apply(w)

    def on_wrench(self, msg: WrenchStamped) -> None:
        with self.stepper.world() as w:
            self.recording.command("wrench", msg)  # every command received, accepted or not
            f, t = msg.wrench.force, msg.wrench.torque
            try:
                clamped = self.commands.set_wrench(msg.header.frame_id, (f.x, f.y, f.z), (t.x, t.y, t.z),
                                                   w.state.time)
            except CommandError as e:
                self._refused(e)
                return
            self._accepted(w, clamped, "wrench", "wrench.force/wrench.torque")

    def on_actuators(self, msg: Float64MultiArray) -> None:
        with self.stepper.world() as w:
            self.recording.command("actuators", msg)
            try:
                clamped = self.commands.set_actuators(np.asarray(msg.data, dtype=np.float64), w.state.time)
            except CommandError as e:
                self._refused(e)
                return
            self._accepted(w, clamped, "actuators", "data")

    def on_joint_commands(self, msg) -> None:
        """sensor_msgs/JointState: name plus exactly one of position, velocity, effort; each joint keeps it."""
        topic = self.topics["joint_commands"]
        with self.stepper.world() as w:
            self.recording.command("joint_commands", msg)
            try:
                clamped = joints.set_joints(w.motors, msg.name, msg.position, msg.velocity, msg.effort, topic)
            except CommandError as e:
                self._refused(e)
                return
            self.stats.accept(clamped=bool(clamped))
            if clamped:
                self.stats.warn(topic + "/clamp", f"{topic}: {', '.join(clamped)} clamped to the joint's limits")

    def on_joint_trajectory(self, msg) -> None:
        """trajectory_msgs/JointTrajectory: points in simulation time from header.stamp (zero: now)."""
        topic = self.topics["joint_trajectory"]
        with self.stepper.world() as w:
            self.recording.command("joint_trajectory", msg)
            pts = msg.points
            try:
                joints.follow(w.motors, msg.joint_names, [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec
                                                          for p in pts],
                              [list(p.positions) for p in pts], [list(p.velocities) for p in pts], w.state.time,
                              msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec, topic)
            except CommandError as e:
                self._refused(e)
                return
            self.stats.accept()

    def on_clicked_point(self, msg: PointStamped) -> None:
        """A click in Foxglove's 3D panel (publish tool, point): the component of the atom nearest the point
        gets a velocity change of POKE_SPEED, away from the point (towards that atom's centre)."""
        p = np.array([msg.point.x, msg.point.y, msg.point.z], dtype=np.float64)
        if not np.all(np.isfinite(p)):
            self.stats.reject(f"{CLICKED_POINT}: point is {p.tolist()}; every value must be finite", CLICKED_POINT)
            return
        if msg.header.frame_id and msg.header.frame_id != self.p["frame_id"]:
            self.stats.reject(f"{CLICKED_POINT}: header.frame_id {msg.header.frame_id!r}, expected "
                              f"{self.p['frame_id']!r} (no transforms here)", CLICKED_POINT)
            return
        with self.stepper.world() as w:
            st = w.state
            d = st.x - p
            i = int(np.argmin(np.einsum("ij,ij->i", d, d)))
            comp = next(c for c in w.model.components if c.start <= i < c.stop)
            away = d[i] / np.linalg.norm(d[i]) if np.linalg.norm(d[i]) > 0 else np.array([0.0, 0.0, 1.0])
            v = st.v.copy()
            v[comp.start:comp.stop] += POKE_SPEED * away
            w.set_state(st.x, v, st.time, st.step)
        self.stats.accept(poke=True)
        self.log.info(f"{CLICKED_POINT}: poked {comp.name} (atom {i}) by {POKE_SPEED:g} along "
                      f"[{away[0]:.3g}, {away[1]:.3g}, {away[2]:.3g}]")
