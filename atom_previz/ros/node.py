"""The `sim` node: runs a World on an absolute wall-clock schedule, takes force commands, publishes the atoms.
Interface in docs/node.md; its parameters in atom_previz/ros/params.py, its topics in atom_previz/topics.py;
started by atom_previz/commands/sim.py:

    ros2 run atom_previz sim [SCENE] [flags] [--ros-args ...]
    python -m atom_previz sim [SCENE] [flags] [--ros-args ...]

The node wires parts with one job each:
- `Stepper` (ros/stepper.py): the world, its schedule and the batch of steps in flight on the stepping thread;
  everything else reaches the world through `with stepper.world() as w:`, which takes that batch first;
- `Inputs` (ros/inputs.py): the command and click handlers; `Stats` (ros/stats.py): counters, every refusal;
- `Outbox` (ros/outbox.py): builds the messages and sends them to the sinks (ros/sinks.py: DDS, Foxglove);
- `Recording` (ros/recording.py): the bag, one per episode.

A steady-clock timer ticks at max(publish_rate, 100) Hz on the executor thread. Each tick takes the batch
started by the last one, publishes what is due (built from that state), then starts the next batch towards
where the schedule says the simulation should be (within a time budget, dropping any backlog instead of
queueing it); the kernel releases the GIL, so the batch runs while the executor sends the messages and
serves DDS and Foxglove.
"""
from __future__ import annotations

import math
import sys
import time

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

from atom_previz.control.commands import Commands
from atom_previz.engine import SceneError, SimulationError, World, load_scene
from atom_previz.engine.jit import use_threads
from atom_previz.ros import messages, qos
from atom_previz.ros.inputs import Inputs
from atom_previz.ros.outbox import Outbox
from atom_previz.ros.params import PARAMETERS, ParamError, check, load_defaults, validate
from atom_previz.ros.recording import Recording
from atom_previz.ros.services import Services
from atom_previz.ros.sinks import DdsSink, foxglove_sink
from atom_previz.ros.stats import Stats
from atom_previz.ros.stepper import Stepper
from atom_previz.topics import PUB, SUB, TOPIC, TOPICS

NODE_NAME = "atom_previz"
MIN_LOOP_RATE = 100.0  # Hz: the stepping granularity when publish_rate is lower
DIAGNOSTICS_PERIOD = 1.0  # s wall


class StartupError(RuntimeError):
    """The node cannot start (bad scene, bad parameter): one line."""


class SimNode(Node):
    """Node `atom_previz`: a World on a schedule, force commands in, atoms out."""

    def __init__(self, overrides: dict | None = None, **node_kwargs):
        super().__init__(NODE_NAME, parameter_overrides=[Parameter(k, value=v) for k, v in (overrides or {}).items()],
                         **node_kwargs)
        self.p = self._declare_parameters()
        log = self.get_logger()
        try:
            model = load_scene(self.p["scene"])
        except SceneError as e:
            raise StartupError(f"parameter scene: {e}") from None
        self.threads = use_threads(self.p["threads"])  # this thread's (world set-up, services) and the stepper's
        try:
            world = World(model, integrator=self.p["integrator"] or None, dt=self.p["dt"] or None)
        except ValueError as e:
            raise StartupError(f"parameter dt/integrator: {e}") from None
        self.model = model
        for line in model.warnings:
            log.warning(line)
        now = time.monotonic()
        self.stats = Stats(log.warning)
        self.stepper = Stepper(world, threads=self.threads, real_time_factor=self.p["real_time_factor"],
                               on_batch=self._on_batch, on_fault=self._on_fault, now=now)
        self._slips_reported = 0

        # the topic table (atom_previz.topics): a publisher per published topic, a handler per taken one
        self.pubs = {t.key: self.create_publisher(qos.message_class(t.type), t.name, qos.offered(t))
                     for t in TOPICS if t.direction == PUB and t.dds and (model.joints or not t.robot)}
        names = {k: pub.topic_name for k, pub in self.pubs.items()}  # key -> full topic name (remapped)
        # what goes to Foxglove (and bags) only: name -> type
        self.foxglove_only = {t.resolve(self.get_fully_qualified_name()): t.type for t in TOPICS
                              if t.direction == PUB and not t.dds and (model.joints or not t.robot)}
        names.update({t.key: t.resolve(self.get_fully_qualified_name()) for t in TOPICS
                      if t.resolve(self.get_fully_qualified_name()) in self.foxglove_only})
        self.commands = Commands(model, self.p["command_timeout"], self.p["max_force"],
                                 wrench_topic=self.resolve_topic_name(TOPIC["wrench"].name),
                                 actuators_topic=self.resolve_topic_name(TOPIC["actuators"].name))
        self.recording = Recording(world, self.p["record"], rate=self.p["record_rate"],
                                   namespace=self.get_fully_qualified_name(), frame_id=self.p["frame_id"],
                                   bonds=self.p["bonds"], values=self._recorded_values, log_info=self._log_info,
                                   log_error=log.error,
                                   info={"node": self.get_fully_qualified_name(),
                                         "command_timeout": repr(self.p["command_timeout"]),
                                         "max_force": repr(self.p["max_force"])})
        self.inputs = Inputs(self.stepper, self.commands, self.stats, self.recording, self.p, log, names)
        self.subs = {t.key: self.create_subscription(qos.message_class(t.type), t.name, self.inputs.handlers[t.key],
                                                     qos.offered(t))
                     for t in TOPICS if t.direction == SUB and t.dds and (model.joints or not t.robot)}
        names.update({k: sub.topic_name for k, sub in self.subs.items()})
        self.service_table = {k: (type_name, cls, self.create_service(cls, f"~/{k}", callback), callback)
                              for k, (type_name, cls, callback) in Services(self).kinds().items()}

        if len(model.descriptions) > 1:  # several robots: ~/NAME/robot_description and ~/NAME/robot_model each
            for kind in ("robot_description", "robot_model"):
                t = TOPIC[kind]
                for robot, _ in model.descriptions:
                    key = f"{robot}/{kind}"
                    self.pubs[key] = self.create_publisher(qos.message_class(t.type), f"~/{key}", qos.offered(t))
                    names[key] = self.pubs[key].topic_name
        self.sinks = [DdsSink({pub.topic_name: pub for pub in self.pubs.values()})]
        self.outbox = Outbox(world, self.p, self.sinks, names, now)
        self.outbox.descriptions(messages.to_ns(messages.time_msg(world.state.time)), self.sinks[:1])
        self._steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self._next_pub = self._next_diag = now
        self._timer = None
        self._make_timer()
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.foxglove = foxglove_sink(self, self.inputs.handlers, self.service_table)
        if self.foxglove is not None:
            self.sinks.append(self.foxglove)
        log.info(f"scene {model.name} ({model.source}): {model.n_atoms} atoms in {len(model.components)} "
                 f"component(s), {len(model.actuators)} actuator(s); {world.integrator} dt {world.dt:g}, "
                 f"{self.threads} thread(s); real_time_factor {self.p['real_time_factor']:g}, "
                 f"publish_rate {self.p['publish_rate']:g} Hz{' (paused)' if self.p['paused'] else ''}")
        self._report_slips()  # deep overlaps and atoms behind a plane at the start (strict: faulted at once)

    def _declare_parameters(self) -> dict:
        """Declare the parameter table (ros/params.py) with its defaults (config/sim.yaml); -> name: value."""
        defaults, p = load_defaults(), {}
        for prm in PARAMETERS:
            d = ParameterDescriptor(description=prm.description, read_only=not prm.run_time, dynamic_typing=True,
                                    additional_constraints=prm.range_text)
            p[prm.name] = validate(prm.name, self.declare_parameter(prm.name, defaults[prm.name], d).value)
        known = {prm.name for prm in PARAMETERS} | {"use_sim_time", "start_type_description_service"}
        unknown = sorted(n for n in getattr(self, "_parameter_overrides", {})
                         if n not in known and not n.startswith("qos_overrides."))
        if unknown:
            self.get_logger().warning(f"ignoring unknown parameter(s) {', '.join(unknown)} "
                                      f"(parameters: {', '.join(prm.name for prm in PARAMETERS)})")
        return p

    @property
    def fault(self) -> str:
        """Why the simulation stopped ("" while it runs)."""
        return self.stepper.fault

    # --- the tick ---------------------------------------------------------------------------------
    def _make_timer(self) -> None:
        if self._timer is not None:
            self.destroy_timer(self._timer)
        self.tick_period = 1.0 / max(self.p["publish_rate"], MIN_LOOP_RATE)
        self._timer = self.create_timer(self.tick_period, self.tick, clock=self._steady)

    def _serve(self) -> None:
        for sink in self.sinks:
            sink.serve()  # what Foxglove clients sent since the last tick, on this thread

    def tick(self) -> None:
        """The timer: take the finished batch, publish what is due, start the next batch."""
        now = time.monotonic()
        if self.stepper.in_flight() and now < min(self._next_pub, self._next_diag):
            self._serve()
            return  # a batch spanning ticks (long steps) and nothing to read the world for yet
        k, readings, frozen = 0, None, None
        with self.stepper.world() as w:
            self._serve()
            running = not self.p["paused"] and not self.fault
            if running:
                self.stepper.settle(time.monotonic())
            st = w.state
            published = st.step != self.outbox.clock_step
            if published:
                self.outbox.clock(st)
            now = time.monotonic()
            due_pub, due_diag = now >= self._next_pub, now >= self._next_diag
            # what is built after the next batch starts reads a copy of the state (none runs: the state itself)
            if due_pub or due_diag:
                frozen = st.copy() if running else st
            if due_pub:
                if not published:
                    self.outbox.clock(st)  # paused: the time stays, but late joiners hear it
                period = 1.0 / self.p["publish_rate"]
                self._next_pub = self._next_pub + period if self._next_pub + period >= now else now + period
            if due_diag:
                readings = (frozen, w.neighbor_pairs(), w.contacts())
                self._next_diag = max(self._next_diag + DIAGNOSTICS_PERIOD, now)
            if running:
                k = self._plan(w, time.monotonic())
        if k:
            self.stepper.start(k)
        if due_pub:
            self.outbox.send(self.outbox.state_frame(frozen))  # while the batch steps
        if readings is not None:
            self.publish_diagnostics(now, readings)

    def _plan(self, w, now: float) -> int:
        """The next batch's steps: to the schedule, cut at the next command expiry and the next recorded state."""
        limit = self.recording.steps_until_due()
        expiry = self.commands.next_expiry()
        if expiry < math.inf:
            limit = min(limit, max(1, math.ceil((expiry - w.state.time) / w.dt - 1e-9)))
        k = self.stepper.plan(now, self.tick_period, self._next_pub, limit)
        if k:
            self.inputs.apply(w)
        return k

    def _on_batch(self, w) -> None:
        """After each batch (on the thread that took it): record, report slips, the commands now in force."""
        self.recording.state()
        self._report_slips()
        self.inputs.apply(w)

    def _report_slips(self) -> None:
        """A warning (throttled) when atoms passed through a plane or each other since the last report; with
        `strict`, the node faults on it as on a blow-up."""
        s = self.stepper.slips
        if s.count > self._slips_reported:
            self._slips_reported = s.count
            self.stats.warn("slips", f"{self.model.source}: {s.last.describe(self.model)} ({s.count} in all; "
                                     "/diagnostics slips, last_slip)")
            if self.p["strict"] and not self.fault:
                self.stepper.fail(SimulationError(f"{s.last.describe(self.model)} (strict)", s.last.step,
                                                  list(s.last.atoms)), kind="strict")

    def _on_fault(self, e: SimulationError, kind: str) -> None:
        """Faulted: stopped at the last good state (still published), reason in /diagnostics, any recording
        finished with the fault (and its kind: blowup, or strict for a pass-through) in its metadata;
        ~/reset recovers."""
        self.get_logger().error(f"{e}; the simulation is stopped at the last good state; call ~/reset")
        self.publish_all()
        with self.stepper.world() as w:
            self.recording.fault({"fault": self.fault, "fault_kind": kind, "fault_step": getattr(e, "step", ""),
                                  "fault_sim_time": repr(float(w.state.time))})

    # --- publishing -------------------------------------------------------------------------------
    def publish_state(self, force: bool = False) -> None:
        """The state topics now (`force`: to DDS whether or not anyone listens)."""
        with self.stepper.world() as w:
            self.outbox.send(self.outbox.state_frame(w.state, force))

    def publish_diagnostics(self, now: float | None = None, readings: tuple | None = None) -> None:
        """/diagnostics from `readings` (taken in the tick: the sums run while the next batch steps) or now."""
        now = time.monotonic() if now is None else now
        if readings is None:
            with self.stepper.world() as w:
                readings = (w.state, w.neighbor_pairs(), w.contacts())
        s, st = self.stepper.slips, self.stats
        extra = {"faulted": bool(self.fault), "commands_clamped": st.clamped, "commands_active": self.commands.active,
                 "step_time_ms": (self.stepper.step_cost or 0.0) * 1e3,
                 "publish_time_ms": self.outbox.publish_cost * 1e3, "cloud_rate_hz": self.outbox.cloud_rate(now),
                 "schedule_drops": self.stepper.drops, "slips": s.count,
                 "last_slip": s.last.describe(self.model) if s.last else "", "slip_checked_share": s.checked}
        if self.foxglove is not None:  # a Foxglove client may have joined since
            self.outbox.descriptions(messages.to_ns(messages.time_msg(readings[0].time)), [self.foxglove])
        self.outbox.diagnostics(readings, st, extra, self.fault, real_time_factor=self.achieved_rtf(),
                                target_real_time_factor=self.p["real_time_factor"],
                                paused=self.p["paused"] or bool(self.fault), name=self.get_name())

    def publish_all(self) -> None:
        with self.stepper.world() as w:
            self.outbox.clock(w.state)
        self.publish_state(force=True)
        self.publish_diagnostics()

    def achieved_rtf(self) -> float:
        return self.stepper.achieved_rtf(self.p["paused"])

    def _recorded_values(self) -> dict:
        """The /diagnostics values a recorded state carries."""
        return dict(real_time_factor=self.achieved_rtf(), target_real_time_factor=self.p["real_time_factor"],
                    accepted=self.stats.accepted, rejected=self.stats.rejected, paused=self.p["paused"],
                    name=self.get_name(), **self.stats.rejection_values())

    def _log_info(self, text: str) -> None:
        if self.context.ok():
            self.get_logger().info(text)
        else:  # shutting down: /rosout is gone
            print(f"[atom_previz]: {text}", file=sys.stderr)

    def call(self, name: str, request):
        """Service `~/NAME` (reset, pause, step) called in this process, as DDS or Foxglove would: -> response."""
        type_name, cls, _, callback = self.service_table[name]
        return callback(request, cls.Response())

    # --- parameters at run time ---------------------------------------------------------------------
    def _check_parameters(self, params) -> SetParametersResult:
        """On-set callback: accept or refuse the whole set (params.check); changes nothing."""
        for prm in params:
            if prm.name not in self.p:
                continue  # e.g. use_sim_time: rclpy's own
            error = check(prm.name, prm.value)
            if error is not None:
                self.stats.warn("param", f"rejected: {error}")
                return SetParametersResult(successful=False, reason=error)
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params) -> None:
        """Post-set callback: the accepted values take effect."""
        self.stepper.join()
        now = time.monotonic()
        for prm in params:
            if prm.name not in self.p:
                continue
            name, value = prm.name, validate(prm.name, prm.value)
            old, self.p[name] = self.p[name], value
            if value == old:
                continue
            if name in ("real_time_factor", "paused"):
                self.stepper.anchor(now, self.p["real_time_factor"])
                if name == "paused" and value:
                    self.publish_all()
            elif name == "publish_rate":
                self._next_pub = now
                self._make_timer()
            elif name in ("command_timeout", "max_force"):
                self.commands.timeout, self.commands.max_force = self.p["command_timeout"], self.p["max_force"]
                with self.stepper.world() as w:  # the bag names the rules it started with; verify says from when
                    self.recording.note({"command_rules_changed_at": repr(w.state.time)})  # they no longer held

    def destroy_node(self):
        self.stepper.shutdown()
        self.recording.close()  # Ctrl-C / SIGTERM end here too: the bag is finished properly
        sinks, self.sinks[:] = list(self.sinks), []
        for sink in sinks:
            if not sink.stop():
                print("[atom_previz]: foxglove: the server did not stop; exiting without it", file=sys.stderr)
        return super().destroy_node()


def make_node(overrides: dict) -> SimNode:
    """SimNode with parameter overrides; rclpy's refusal of a value is a one-line ParamError."""
    try:
        return SimNode(overrides)
    except ParameterException as e:
        raise ParamError(f"parameter: {' '.join(str(e).split())}") from None
