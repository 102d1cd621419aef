"""WorldRecorder: what a previsualization bag holds, written from a World at a record rate.

    rec = WorldRecorder(world, "run1", rate=30.0)      # opens run1/ (errors reported, never raised)
    rec.record_state()                                   # markers, cloud, poses, /clock, /diagnostics at state.time
    world.step(rec.steps_until_due()); rec.maybe_record_state()
    rec.record_command("/atom_previz/wrench", msg)       # every force command received, at state.time
    rec.close()

Log times are simulation time in nanoseconds (as `ros2 bag record --use-sim-time`), and every
header stamp equals its message's log time, so a bag replays at simulated speed.
"""
from __future__ import annotations

import datetime
import json
import math
from pathlib import Path

from atom_previz.topics import TOPICS, recorded

from atom_previz.record.writer import Recorder

NAMESPACE = "/atom_previz"


def topic_specs(namespace: str = NAMESPACE, robot: bool = False) -> dict:
    """full topic name -> (type name, offered QoS) of everything a bag holds (atom_previz.topics: ~/markers,
    ~/cloud and ~/poses are transient local, so RViz or a controller joining late gets the last state)."""
    from atom_previz.record.schema import qos_profile

    return {name: (t.type, [qos_profile(durability="transient_local" if t.latched else "volatile")])
            for name, t in recorded(namespace, robot).items()}


def scene_info(model, rate: float, extra: dict | None = None) -> dict:
    """The `atom_previz` metadata record: enough to know next week what this bag is."""
    text = ""
    try:
        if model.source and Path(model.source).is_file():
            text = Path(model.source).read_text(encoding="utf-8")
    except OSError:
        text = ""
    from atom_previz import __version__

    info = {
        "atom_previz": __version__, "scene": model.name, "scene_source": str(model.source),
        "description": model.description,
        "atoms": model.n_atoms, "bonds": model.n_bonds, "dt": repr(float(model.dt)), "tau": repr(float(model.tau)),
        "integrator": model.integrator, "record_rate": repr(float(rate)),
        "components": json.dumps([[c.name, c.start, c.stop] for c in model.components]),
        "actuators": json.dumps([a.name for a in model.actuators]),
        "fixed_components": json.dumps(model.fixed_components()),
        "planes": json.dumps([[name, p.tolist(), n.tolist()] for name, p, n in model.planes_list()]),
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "scene_text": text,
    }
    info.update(extra or {})
    return {k: str(v) for k, v in info.items()}


def stamp_ns(seconds: float) -> int:
    return int(round(float(seconds) * 1e9))


class WorldRecorder:
    """Records a World into a bag at `rate` Hz of simulation time (plus any commands)."""

    def __init__(self, world, directory, rate: float = 30.0, namespace: str = NAMESPACE, compression: str = "none",
                 on_error=None, info: dict | None = None, bonds: bool = False, frame_id: str = "world"):
        if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
            raise ValueError(f"record rate must be a positive number of Hz, got {rate!r}")
        self.world = world
        self.rate = float(rate)
        self.frame_id = frame_id
        self.bonds = bonds
        self.topic = {t.key: t.resolve(namespace) for t in TOPICS}  # key -> full name
        self.recorder = Recorder(on_error=on_error)
        self.joints = None  # a robot's joints, read from the atoms at each recorded state
        if world.model.joints:
            from atom_previz.engine.joints import JointReader

            self.joints = JointReader.of(world.model)
        self.recorder.open(directory, topic_specs(namespace, bool(world.model.joints)),
                           info=scene_info(world.model, rate, info),
                           compression=compression)
        self.states = 0
        self.commands = 0
        self.last_step = None

    @property
    def ok(self) -> bool:
        return self.recorder.active

    @property
    def error(self):
        return self.recorder.error

    def _next_due(self) -> float:
        """Simulation time of the next record tick after the last recorded state."""
        t = self.world.state.time
        return (math.floor(t * self.rate + 1e-9) + 1) / self.rate

    def steps_until_due(self) -> int:
        dt = self.world.dt
        return max(1, math.ceil((self._next_due() - self.world.state.time) / dt - 1e-9))

    def due(self) -> bool:
        """True when the state reached a new record tick since the last recorded state."""
        if self.last_step is None:
            return True
        st = self.world.state
        if st.step == self.last_step:
            return False
        last_t = self._last_time
        return math.floor(st.time * self.rate + 1e-9) > math.floor(last_t * self.rate + 1e-9)

    def maybe_record_state(self, **diag) -> bool:
        return self.record_state(**diag) if self.due() else False

    def record_state(self, real_time_factor: float = float("nan"), **diag) -> bool:
        """Write markers, cloud, poses, /clock and /diagnostics of the current state (stamp = log time)."""
        if not self.recorder.active:
            return False
        from builtin_interfaces.msg import Time

        from atom_previz.ros import messages as m

        w = self.world
        ns = stamp_ns(w.state.time)
        stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        rec = self.recorder
        topic = self.topic
        ok = (rec.write(topic["markers"], m.marker_array_cdr(w.model, w.state, stamp, self.frame_id, self.bonds), ns)
              and rec.write(topic["cloud"], m.point_cloud_cdr(w.model, w.state, stamp, self.frame_id), ns)
              and rec.write(topic["poses"], m.pose_array_cdr(w.model, w.state, stamp, self.frame_id), ns)
              and rec.write(topic["clock"], m.clock(stamp), ns)
              and rec.write(topic["diagnostics"], m.diagnostics(w, stamp, real_time_factor=real_time_factor, **diag),
                            ns)
              and self._record_robot(stamp, ns))
        if ok:
            self.states += 1
            self.last_step = w.state.step
            self._last_time = w.state.time
        return ok

    def _record_robot(self, stamp, ns: int) -> bool:
        """A robot's joint states at this state, and its description with the first state."""
        if self.joints is None:
            return True
        from atom_previz.ros import messages as m

        w = self.world
        ok = True
        if self.states == 0 and len(w.model.descriptions) == 1:
            from std_msgs.msg import String

            ok = (self.recorder.write(self.topic["robot_description"], String(data=w.model.descriptions[0][1]), ns)
                  and self.recorder.write(self.topic["robot_model"], String(data=w.model.models[0][1]), ns))
        from atom_previz.engine.joints import link_frames

        return (ok and self.recorder.write(self.topic["joint_states"], m.joint_state(
            self.joints.names, self.joints.positions(w.state.x), self.joints.velocities(w.state.x, w.state.v), stamp,
            efforts=w.state.efforts),
            ns) and self.recorder.write(self.topic["tf"], m.tf_cdr(link_frames(w.model, w.state.x), stamp,
                                                                   self.frame_id), ns))

    def record_command(self, topic: str, msg) -> bool:
        """Write a received force command (message or CDR bytes) at the current simulation time.

        `topic` is the full name (e.g. /atom_previz/wrench), or its key in the topic table ('wrench')."""
        full = self.topic.get(topic, topic)
        ok = self.recorder.write(full, msg, stamp_ns(self.world.state.time))
        self.commands += ok
        return ok

    def flush(self) -> bool:
        return self.recorder.flush()

    def add_info(self, extra: dict) -> bool:
        """Add keys (e.g. `fault`) to the bag's `atom_previz` metadata."""
        return self.recorder.add_info(extra)

    def close(self) -> dict | None:
        return self.recorder.close()


class Recording:
    """The sim node's bag: parameter `record` (a folder; "" records nothing, and every call is a no-op), one
    bag per episode (after each ~/reset, `record`.reset<n>). A fault finishes the bag with the fault in its
    metadata; the next ~/reset starts the next episode's. An I/O error is reported once, and the simulation
    goes on without recording."""

    def __init__(self, world, directory: str, *, rate: float, namespace: str, frame_id: str, bonds: bool,
                 info: dict, values, log_info, log_error):
        self.world, self.directory, self.rate = world, directory, rate
        self.values = values  # () -> the /diagnostics keywords a recorded state carries
        self.namespace, self.frame_id, self.bonds, self.info = namespace, frame_id, bonds, info
        self.log_info, self.log_error = log_info, log_error
        self.bag: WorldRecorder | None = None  # the episode's bag while it records
        self.episode = 0
        self._finished = False  # a fault finished the episode's bag
        self.open()

    @property
    def active(self) -> bool:
        return self.bag is not None

    def open(self) -> None:
        """Start recording this episode (the world is at its start or where the episode begins)."""
        if not self.directory:
            return
        directory = self.directory + (f".reset{self.episode}" if self.episode else "")
        rec = WorldRecorder(self.world, directory, rate=self.rate, namespace=self.namespace, frame_id=self.frame_id,
                            bonds=self.bonds, on_error=lambda text: self.log_error(f"recording: {text}"),
                            info=self.info)
        if rec.ok:
            self.bag = rec
            self.log_info(f"recording into {directory} at {self.rate:g} Hz of simulation time")
            self.state()

    def steps_until_due(self) -> float:
        """Steps to the next recorded state (a batch stops there); inf when not recording."""
        return self.bag.steps_until_due() if self.bag is not None else math.inf

    def state(self) -> None:
        """Record the world's state when a record tick is due."""
        rec = self.bag
        if rec is None:
            return
        if not rec.ok:  # an I/O error was reported; the simulation goes on without recording
            self.bag = None
            return
        if rec.due():
            rec.record_state(**self.values())

    def command(self, key: str, msg) -> None:
        """A command received (accepted or not), at the current simulation time."""
        if self.bag is not None:
            self.bag.record_command(key, msg)

    def note(self, extra: dict) -> None:
        """Keys for the bag's `atom_previz` metadata (e.g. command_rules_changed_at)."""
        if self.bag is not None:
            self.bag.add_info(extra)

    def fault(self, extra: dict) -> None:
        """A fault: the bag is finished with `extra` (the fault, its kind, step and time) in its metadata."""
        if self.bag is not None:
            self.bag.add_info(extra)
            self.close()
            self._finished = True

    def reset(self, restart) -> None:
        """~/reset: `restart()` takes the world back to the scene's start; time restarts, so a new bag (the next
        episode) when one was recording or a fault finished it."""
        new = self.bag is not None or self._finished
        if new:
            self.close()
            self._finished = False
            self.episode += 1
        restart()
        if new:
            self.open()

    def close(self) -> None:
        """Finish the bag (its last state recorded); a line says how many messages it holds."""
        rec, self.bag = self.bag, None
        if rec is None:
            return
        if rec.ok and rec.last_step != self.world.state.step:
            rec.record_state()
        meta = rec.close()
        if meta is not None:
            self.log_info(f"bag {rec.recorder.directory} closed: {meta['message_count']} messages")
