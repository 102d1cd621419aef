"""What the sim node publishes, built and sent to its sinks (ros/sinks.py): the state (~/markers, ~/cloud,
~/poses), /clock and /diagnostics. A frame is built from a state snapshot, so it is sent while the next
batch steps; nothing here touches the world."""
from __future__ import annotations

import math
import time

from atom_previz.engine.joints import link_frames
from atom_previz.ros import messages
from atom_previz.ros.schedule import RateMeter

CLOUD_WINDOW = 2.0  # s wall over which ~/cloud publications per second are measured


class Outbox:
    """Builds the node's messages and sends them to `sinks`; `p` is the node's live parameter dict, `topics`
    key -> full topic name."""

    def __init__(self, world, p: dict, sinks: list, topics: dict, now: float):
        self.model, self.p, self.sinks, self.topics = world.model, p, sinks, topics
        self.integrator, self.dt = world.integrator, world.dt  # (constants: the world itself is the stepper's)
        self.publish_cost = 0.0  # s building and sending one publication (EMA)
        self._build_cost = 0.0
        self.clouds = 0  # ~/cloud publications so far
        self.cloud_meter = RateMeter(CLOUD_WINDOW)
        self.cloud_meter.reset(now, 0)
        self.clock_step = -1  # the step /clock last said
        self.joints = None  # a robot's joints read from the atoms, continuous ones unwrapped across frames
        if self.model.joints:
            from atom_previz.engine.joints import JointReader

            self.joints = JointReader.of(self.model)

    def _builders(self, state, stamp) -> tuple:
        """(key, on, build) of the state topics."""
        fid, m, bonds = self.p["frame_id"], self.model, self.p["bonds"]
        return (("markers", self.p["markers"], lambda: messages.marker_array_cdr(m, state, stamp, fid, bonds)),
                ("cloud", self.p["cloud"], lambda: messages.point_cloud_cdr(m, state, stamp, fid)),
                ("poses", True, lambda: messages.pose_array_cdr(m, state, stamp, fid)),
                ("joint_states", self.joints is not None, lambda: messages.joint_state(
                    self.joints.names, self.joints.positions(state.x), self.joints.velocities(state.x, state.v),
                    stamp, efforts=state.efforts)),
                ("tf", bool(m.frames), lambda: messages.tf_cdr(link_frames(m, state.x), stamp, fid)))

    def state_frame(self, state, force: bool = False) -> list:
        """The due state messages as (topic, CDR bytes or message, stamp ns, sinks), built from `state` (a
        snapshot or the world's own); a topic no sink wants is not built (a late joiner still gets the last
        frame, then fresh ones). `force`: to DDS whether or not anyone listens."""
        t0 = time.perf_counter()
        stamp = messages.time_msg(state.time)
        ns = messages.to_ns(stamp)
        frame = []
        for key, on, build in self._builders(state, stamp):
            if not on:
                continue
            topic = self.topics[key]
            to = [s for s in self.sinks if s.wants(topic, force)]
            if not to:
                continue
            frame.append((topic, build(), ns, to))
            if key == "cloud":
                self.clouds += 1
                self.cloud_meter.add(time.monotonic(), self.clouds)
        if not frame:
            self._time(ns)
        self._build_cost = time.perf_counter() - t0
        return frame

    def send(self, frame: list) -> None:
        """Send a built frame; reads nothing of the world."""
        if not frame:
            return
        t0 = time.perf_counter()
        for topic, data, ns, to in frame:
            for sink in to:
                sink.send(topic, data, ns)
        self._time(frame[0][2])
        cost = self._build_cost + time.perf_counter() - t0  # publish_time_ms in /diagnostics
        self.publish_cost = 0.8 * self.publish_cost + 0.2 * cost

    def _time(self, ns: int) -> None:
        for sink in self.sinks:
            sink.time(ns)

    def publish(self, key: str, msg, ns: int) -> None:
        """An rclpy message to every sink that wants it (DDS always)."""
        topic = self.topics[key]
        for sink in self.sinks:
            if sink.wants(topic, always=True):
                sink.send(topic, msg, ns)

    def descriptions(self, stamp_ns: int, sinks: list) -> None:
        """/robot_description and ~/robot_model (one robot; with more, ~/NAME/... each) to `sinks`: DDS once at the
        start (they are latched), Foxglove with every /diagnostics (a client may join any time)."""
        from std_msgs.msg import String

        many = len(self.model.descriptions) > 1
        for key, texts in (("robot_description", self.model.descriptions), ("robot_model", self.model.models)):
            for name, text in texts:
                topic = self.topics[f"{name}/{key}" if many else key]
                msg = String(data=text)
                for sink in sinks:
                    if sink.wants(topic, always=True):
                        sink.send(topic, msg, stamp_ns)

    def clock(self, state) -> None:
        msg = messages.clock(messages.time_msg(state.time))
        self.publish("clock", msg, messages.to_ns(msg.clock))
        self.clock_step = state.step

    def cloud_rate(self, now: float) -> float:
        """~/cloud publications per wall second over the last CLOUD_WINDOW (0 when none lately)."""
        self.cloud_meter.add(now, self.clouds)
        rate = self.cloud_meter.value()
        return rate if math.isfinite(rate) else 0.0

    def diagnostics(self, readings: tuple, stats, extra: dict, fault: str, **status) -> None:
        """/diagnostics from `readings` (state, neighbour pairs, contacts: taken from the world while no batch
        ran, so the energy sums run while the next batch steps), the node's `stats`, `extra` values and the
        rest of messages.diagnostics' keywords; ERROR with the fault's text when faulted."""
        state, pairs, contacts = readings
        values = messages.world_values(self.model, state, pairs, contacts, self.integrator, self.dt)
        extra = dict(extra)
        for sink in self.sinks:
            extra.update(sink.values(stats))
        msg = messages.diagnostics(None, messages.time_msg(state.time), values=values, scene=self.model.name,
                                   accepted=stats.accepted, rejected=stats.rejected, extra=extra, **status,
                                   **stats.rejection_values())
        if fault:
            msg.status[0].level = msg.status[0].ERROR
            msg.status[0].message = fault
        self.publish("diagnostics", msg, messages.to_ns(msg.header.stamp))
