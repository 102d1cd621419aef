"""The `sim` node: runs a World on an absolute wall-clock schedule, takes force
commands, publishes the atoms. Interface in docs/node.md; its parameters in
atom_previz/ros/params.py; started by atom_previz/commands/sim.py:

    ros2 run atom_previz sim [SCENE] [flags] [--ros-args ...]
    python -m atom_previz sim [SCENE] [flags] [--ros-args ...]

A steady-clock timer ticks at max(publish_rate, 100) Hz on the executor thread. Each tick
finishes the batch of steps started by the last one, publishes what is due (the messages are
built from that state first), then starts the next batch towards where the schedule says the
simulation should be (within a time budget, dropping any backlog instead of queueing it) on a
stepping thread; the kernel releases the GIL, so the batch runs while the executor sends the
messages and serves DDS and Foxglove. Everything else that touches the world (commands,
services, parameters) first waits for the batch in flight (`_join`), so only one thread ever
touches the world at a time.
"""
from __future__ import annotations

import math
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from rclpy.exceptions import ParameterException
from geometry_msgs.msg import PointStamped, WrenchStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from atom_previz.engine import SceneError, SimulationError, World, load_scene
from atom_previz.engine.jit import use_threads
from atom_previz.engine.slips import SlipWatch
from atom_previz.ros import messages, qos
from atom_previz.topics import PUB, SUB, TOPIC, TOPICS
from atom_previz.control.commands import CommandError, Commands
from atom_previz.ros.params import BY_NAME, PARAMETERS, ParamError, check, load_defaults, validate
from atom_previz.ros.schedule import RateMeter, Schedule
from atom_previz.ros.stats import Stats

NODE_NAME = "atom_previz"

LOOPBACK = ("127.0.0.1", "localhost", "::1")
CLICKED_POINT = TOPIC["clicked_point"].name  # Foxglove's 3D panel publishes clicked points here
POKE_SPEED = 1.0  # velocity change (atom radii per time unit) a click gives the nearest component
MIN_LOOP_RATE = 100.0  # Hz: the stepping granularity when publish_rate is lower
DIAGNOSTICS_PERIOD = 1.0  # s wall
RTF_WINDOW = 2.0  # s wall over which the achieved real-time factor is measured
LONG_STEP = 0.2  # a step longer than this share of a tick is long: batches then run to the next publication
MAX_HORIZON = 0.05  # s wall: the longest such batch (commands wait for the batch in flight)
MAX_LAG = 0.25  # s wall the simulation may fall behind its schedule and catch up; beyond, the backlog is dropped



class StartupError(RuntimeError):
    """The node cannot start (bad scene, bad parameter): one line."""


# --- the node -------------------------------------------------------------------------------------
class SimNode(Node):
    """Node `atom_previz`: a World on a schedule, force commands in, atoms out."""

    def __init__(self, overrides: dict | None = None, **node_kwargs):
        defaults = load_defaults()
        super().__init__(NODE_NAME, parameter_overrides=[Parameter(k, value=v) for k, v in (overrides or {}).items()],
                         **node_kwargs)
        self.p = {}
        for prm in PARAMETERS:
            d = ParameterDescriptor(description=prm.description, read_only=not prm.run_time, dynamic_typing=True,
                                    additional_constraints=prm.range_text)
            value = self.declare_parameter(prm.name, defaults[prm.name], d).value
            self.p[prm.name] = validate(prm.name, value)  # ParamError -> caller (startup)
        known = {prm.name for prm in PARAMETERS} | {"use_sim_time", "start_type_description_service"}
        unknown = sorted(n for n in getattr(self, "_parameter_overrides", {})
                         if n not in known and not n.startswith("qos_overrides."))
        if unknown:
            self.get_logger().warning(f"ignoring unknown parameter(s) {', '.join(unknown)} "
                                      f"(parameters: {', '.join(prm.name for prm in PARAMETERS)})")
        try:
            model = load_scene(self.p["scene"])
        except SceneError as e:
            raise StartupError(f"parameter scene: {e}") from None
        self.threads = use_threads(self.p["threads"])  # this thread's (world set-up, services) and the stepper's
        try:
            self.world = World(model, integrator=self.p["integrator"] or None, dt=self.p["dt"] or None)
        except ValueError as e:
            raise StartupError(f"parameter dt/integrator: {e}") from None
        self.model = self.world.model
        for line in self.model.warnings:
            self.get_logger().warning(line)

        # the topic table (atom_previz.topics): publishers, and the handlers of what the node takes
        self.pubs = {t.key: self.create_publisher(qos.message_class(t.type), t.name, qos.offered(t))
                     for t in TOPICS if t.direction == PUB}
        self.pub_markers, self.pub_cloud, self.pub_poses = (self.pubs[k] for k in ("markers", "cloud", "poses"))
        self.pub_clock, self.pub_diag = self.pubs["clock"], self.pubs["diagnostics"]
        self.handlers = {"wrench": self._on_wrench, "actuators": self._on_actuators,
                         "clicked_point": self._on_clicked_point}
        self.subs = {t.key: self.create_subscription(qos.message_class(t.type), t.name, self.handlers[t.key],
                                                     qos.offered(t))
                     for t in TOPICS if t.direction == SUB and t.dds}
        self.sub_wrench, self.sub_actuators = self.subs["wrench"], self.subs["actuators"]
        self.commands = Commands(self.model, self.p["command_timeout"], self.p["max_force"],
                                 wrench_topic=self.sub_wrench.topic_name,
                                 actuators_topic=self.sub_actuators.topic_name)
        self._srv = {"reset": self.create_service(Trigger, "~/reset", self._on_reset),
                         "pause": self.create_service(SetBool, "~/pause", self._on_pause),
                         "step": self.create_service(Trigger, "~/step", self._on_step)}

        self.stats = Stats(self.get_logger().warning)  # counters and the last refusal (ros/stats.py)
        self.fault = ""
        self._step_cost = None  # s per step (EMA)
        self._publish_cost = 0.0  # s per publication (EMA)
        self._build_cost = 0.0  # s building the last publication
        self._last_clock_step = -1
        self._steady = RosClock(clock_type=ClockType.STEADY_TIME)
        now = time.monotonic()
        self.schedule = Schedule(self.world.dt, self.p["real_time_factor"], now, self.world.state.step)
        self.meter = RateMeter(RTF_WINDOW)
        self.cloud_meter = RateMeter(RTF_WINDOW)  # ~/cloud publications per wall second
        self._clouds = 0
        self.cloud_meter.reset(now, 0)
        self._anchor(now)
        self._next_pub = now
        self._next_diag = now
        self._timer = None
        self._stepper = ThreadPoolExecutor(max_workers=1, thread_name_prefix="atom_previz_step",
                                           initializer=use_threads, initargs=(self.threads,))
        self._batch = None  # (future of the steps in flight, number of steps)
        # pass-through checks on the stepping thread: at most 1 % of its stepping time plus 1 % of a core (and
        # 0.1 s to start with), so a small scene has every step checked and a big one's real time is not spent
        self.slips = SlipWatch(self.world, share=0.01, allowance=0.1, per_second=0.01)
        self._slips_reported = 0
        self.recorder = None
        self._recording_faulted = False  # a fault finished the bag; ~/reset starts the next episode's
        self._episode = 0
        self._open_recorder()
        self._make_timer()
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.fox = self._start_foxglove()
        self.get_logger().info(
            f"scene {self.model.name} ({self.model.source}): {self.model.n_atoms} atoms in "
            f"{len(self.model.components)} component(s), {len(self.model.actuators)} actuator(s); "
            f"{self.world.integrator} dt {self.world.dt:g}, {self.threads} thread(s); "
            f"real_time_factor {self.p['real_time_factor']:g}, "
            f"publish_rate {self.p['publish_rate']:g} Hz{' (paused)' if self.p['paused'] else ''}")
        self._report_slips()  # deep overlaps and atoms behind a plane at the start (strict: faulted at once)

    # --- schedule -------------------------------------------------------------------------------
    def _anchor(self, now: float) -> None:
        """Restart the absolute schedule (and the RTF window) from the current step at wall time `now`."""
        self.schedule.set_rate(self.p["real_time_factor"], now, self.world.state.step)
        self.meter.reset(now, self.world.state.time)

    def _make_timer(self) -> None:
        if self._timer is not None:
            self.destroy_timer(self._timer)
        period = 1.0 / max(self.p["publish_rate"], MIN_LOOP_RATE)
        self._tick_period = period
        self._timer = self.create_timer(period, self._tick, clock=self._steady)

    def _tick(self) -> None:
        now = time.monotonic()
        if self._batch is not None and not self._batch[0].done() and now < min(self._next_pub, self._next_diag):
            if self.fox is not None:
                self.fox.serve()
            return  # a batch spanning ticks (long steps, see _launch) and nothing to read the world for yet
        self._join()
        if self.fox is not None:
            self.fox.serve()  # what Foxglove clients sent since the last tick, on this thread
        running = not self.p["paused"] and not self.fault
        if running:
            self._settle()
        st = self.world.state
        published = st.step != self._last_clock_step
        if published:
            self._publish_clock()
        now = time.monotonic()
        due_pub, due_diag = now >= self._next_pub, now >= self._next_diag
        # what is built after the next batch starts reads a copy of the state (none runs: the state itself)
        frozen = (st.copy() if running else st) if due_pub or due_diag else None
        if due_pub:
            if not published:
                self._publish_clock()  # paused: the time stays, but late joiners hear it
            period = 1.0 / self.p["publish_rate"]
            self._next_pub += period
            if self._next_pub < now:  # missed publications are skipped, never queued
                self._next_pub = now + period
        readings = None
        if due_diag:
            readings = self._readings(frozen)
            self._next_diag = max(self._next_diag + DIAGNOSTICS_PERIOD, now)
        if running:
            self._launch(time.monotonic())
        if due_pub:
            self._send(self._build_state(state=frozen))  # while the batch steps
        if readings is not None:
            self._publish_diagnostics(now, readings)

    def _launch(self, now: float) -> None:
        """Start the next batch of steps towards the schedule's target on the stepping thread."""
        w = self.world
        st = w.state
        horizon = 0.0  # s of wall time the batch may run ahead of now: a tick's worth of steps by default
        budget = 0.8 * self._tick_period  # s of wall time the batch may take
        if self._step_cost is not None and self._step_cost > LONG_STEP * self._tick_period:
            horizon = min(max(0.0, self._next_pub - now), MAX_HORIZON)  # long steps: one batch to the publication
            behind = self.schedule.rtf > 0 and self.schedule.target(now) > st.step  # (as fast as possible: never)
            budget = MAX_HORIZON if behind else max(budget, horizon)  # behind: catch up in the longest batches
        target = self.schedule.target(now + horizon)
        if st.step >= target:
            return
        if self._step_cost is None:
            k = 1
        else:
            k = int(max(1, min(target - st.step, budget / self._step_cost)))
        expiry = self.commands.next_expiry()
        if expiry < math.inf:
            k = max(1, min(k, int(math.ceil((expiry - st.time) / w.dt - 1e-9))))
        if self.recorder is not None:
            k = min(k, self.recorder.steps_until_due())
        self.commands.apply(st.x, st.time, w.control.force)
        self._batch = (self._stepper.submit(self._run_batch, k), k)

    def _run_batch(self, k: int) -> float:
        t0 = time.perf_counter()
        self.slips.advance(self.world.step, k)  # checked for pass-throughs as it steps (engine/slips.py)
        return time.perf_counter() - t0

    def _join(self) -> None:
        """Wait for the batch in flight (if any) and take its result: the world is this thread's again."""
        batch, self._batch = self._batch, None
        if batch is None:
            return
        fut, k = batch
        try:
            elapsed = fut.result()
        except SimulationError as e:
            self._on_fault(e)
            return
        self._record_state()
        self._report_slips()
        cost = elapsed / k
        self._step_cost = cost if self._step_cost is None else 0.8 * self._step_cost + 0.2 * cost
        st = self.world.state
        self.commands.apply(st.x, st.time, self.world.control.force)

    def _report_slips(self) -> None:
        """A warning (throttled) when atoms passed through a plane or each other since the last report; with
        `strict`, the node faults on it as on a blow-up."""
        w = self.slips
        if w.count > self._slips_reported:
            self._slips_reported = w.count
            self._warn("slips", f"{self.model.source}: {w.last.describe(self.model)} ({w.count} in all; "
                                "/diagnostics slips, last_slip)")
            if self.p["strict"] and not self.fault:
                self._on_fault(SimulationError(f"{w.last.describe(self.model)} (strict)", w.last.step,
                                               list(w.last.atoms)), kind="strict")

    def _settle(self) -> None:
        w = self.world
        st = w.state
        end = time.monotonic()
        # cannot keep up: run as fast as we can and drop the backlog (never queue work)
        # a late tick (a publication, the executor, another process) is caught up over the next ticks;
        # only a lag of more than MAX_LAG wall seconds counts as "cannot keep up"
        if self.schedule.settle(end, st.step, slack_steps=max(1, int(self.schedule.rtf * MAX_LAG / w.dt))):
            self.stats.schedule_drops += 1  # /diagnostics schedule_drops: how often a backlog was dropped
        self.meter.add(end, st.time)

    def achieved_rtf(self) -> float:
        if self.p["paused"] or self.fault:
            return 0.0
        return self.meter.value()

    def _cloud_rate(self, now: float) -> float:
        """~/cloud publications per wall second over the last RTF_WINDOW (0 when none lately)."""
        self.cloud_meter.add(now, self._clouds)
        rate = self.cloud_meter.value()
        return rate if math.isfinite(rate) else 0.0

    def _on_fault(self, e: SimulationError, kind: str = "blowup") -> None:
        """Faulted: stopped at the last good state (still published), reason in /diagnostics, any
        recording finished with the fault (and its kind: blowup, or strict for a pass-through) in its
        metadata; ~/reset recovers."""
        self.fault = str(e)
        self.get_logger().error(f"{e}; the simulation is stopped at the last good state; call ~/reset")
        self._publish_all()
        if self.recorder is not None:
            self.recorder.add_info({"fault": self.fault, "fault_kind": kind, "fault_step": getattr(e, "step", ""),
                                    "fault_sim_time": repr(float(self.world.state.time))})
            self._close_recorder()
            self._recording_faulted = True

    # --- publishing ------------------------------------------------------------------------------
    def _stamp(self):
        return messages.time_msg(self.world.state.time)

    def _publish_clock(self) -> None:
        msg = messages.clock(self._stamp())
        self.pub_clock.publish(msg)
        if self.fox is not None and self.fox.wanted("/clock"):
            self.fox.log("/clock", serialize_message(msg), messages.to_ns(msg.clock))
        self._last_clock_step = self.world.state.step

    def _publish_state(self, force: bool = False) -> None:
        self._send(self._build_state(force))

    def _send(self, sends: list) -> None:
        """Publish built messages (DDS and/or Foxglove); reads nothing of the world."""
        if not sends:
            return
        t0 = time.perf_counter()
        for pub, data, dds, web, ns in sends:
            if dds:
                pub.publish(data)
            if web:
                self.fox.log(pub.topic_name, data, ns)
        if self.fox is not None:
            self.fox.time(sends[0][4])  # the server's time is simulation time
        # publish_time_ms: building and sending one publication, as an EMA
        cost = self._build_cost + time.perf_counter() - t0
        self._publish_cost = 0.8 * self._publish_cost + 0.2 * cost

    def _build_state(self, force: bool = False, state=None) -> list:
        """The due messages as (publisher, CDR bytes, to DDS, to Foxglove, stamp ns), built from `state` (a
        snapshot) or the world now."""
        t0 = time.perf_counter()
        st = self.world.state if state is None else state
        stamp = messages.time_msg(st.time)
        fid = self.p["frame_id"]
        fox = self.fox
        ns = messages.to_ns(stamp)
        sends = []
        # nothing is built for a topic nobody listens to (a late joiner still gets the last frame, then fresh ones)
        for pub, on, make in ((self.pub_markers, self.p["markers"],
                               lambda: messages.marker_array_cdr(self.model, st, stamp, fid, self.p["bonds"])),
                              (self.pub_cloud, self.p["cloud"],
                               lambda: messages.point_cloud_cdr(self.model, st, stamp, fid)),
                              (self.pub_poses, True, lambda: messages.pose_array_cdr(self.model, st, stamp, fid))):
            if not on:
                continue
            dds = force or pub.get_subscription_count() > 0
            web = fox is not None and fox.wanted(pub.topic_name)
            if not (dds or web):
                continue
            sends.append((pub, make(), dds, web, ns))
            if pub is self.pub_cloud:
                self._clouds += 1
                self.cloud_meter.add(time.monotonic(), self._clouds)
        if not sends and fox is not None:
            fox.time(ns)
        self._build_cost = time.perf_counter() - t0
        return sends

    def _readings(self, state=None) -> tuple:
        """What /diagnostics needs of the world itself (the state or `state`, a copy of it; its neighbour
        pairs; the contact count), taken while no batch runs; the energy sums over them come later
        (_publish_diagnostics)."""
        w = self.world
        return (w.state if state is None else state), w.neighbor_pairs(), w.contacts()

    def _publish_diagnostics(self, now: float, readings: tuple | None = None) -> None:
        """/diagnostics from `readings` (_readings, taken earlier: the sums run while the next batch steps)
        or from the world now."""
        state, pairs, contacts = self._readings() if readings is None else readings
        values = messages.world_values(self.model, state, pairs, contacts, self.world.integrator, self.world.dt)
        st = self.stats
        extra = {"faulted": bool(self.fault), "commands_clamped": st.clamped, "commands_active": self.commands.active,
                 "step_time_ms": (self._step_cost or 0.0) * 1e3, "publish_time_ms": self._publish_cost * 1e3,
                 "cloud_rate_hz": self._cloud_rate(now), "schedule_drops": st.schedule_drops,
                 "slips": self.slips.count, "last_slip": self.slips.last.describe(self.model) if self.slips.last
                 else "", "slip_checked_share": self.slips.checked}
        if self.fox is not None:
            clients, behind = self.fox.clients()
            extra.update(foxglove_rejected=st.foxglove_rejected, foxglove_dropped=self.fox.dropped(),
                         foxglove_clients=clients, foxglove_clients_behind=behind, pokes=st.pokes)
        msg = messages.diagnostics(self.world, messages.time_msg(state.time), values=values,
                                   real_time_factor=self.achieved_rtf(),
                                   target_real_time_factor=self.p["real_time_factor"], accepted=st.accepted,
                                   rejected=st.rejected, paused=self.p["paused"] or bool(self.fault),
                                   name=self.get_name(), extra=extra, **st.rejection_values())
        if self.fault:
            msg.status[0].level = msg.status[0].ERROR
            msg.status[0].message = self.fault
        self.pub_diag.publish(msg)
        if self.fox is not None and self.fox.wanted("/diagnostics"):
            self.fox.log("/diagnostics", serialize_message(msg), messages.to_ns(msg.header.stamp))

    def _publish_all(self) -> None:
        self._publish_clock()
        self._publish_state(force=True)
        self._publish_diagnostics(time.monotonic())

    # --- commands ---------------------------------------------------------------------------------
    def _warn(self, kind: str, text: str) -> None:
        self.stats.warn(kind, text)

    def _rejected(self, e: CommandError) -> None:
        """A refused command: counted, its reason in the log and in /diagnostics (last_rejection)."""
        self.stats.reject(str(e), f"{e.topic} {e.field}")

    def _on_wrench(self, msg: WrenchStamped) -> None:
        self._join()
        if self.recorder is not None:
            self.recorder.record_command("wrench", msg)  # every command received, accepted or not
        f, t = msg.wrench.force, msg.wrench.torque
        try:
            clamped = self.commands.set_wrench(msg.header.frame_id, (f.x, f.y, f.z), (t.x, t.y, t.z),
                                               self.world.state.time)
        except CommandError as e:
            self._rejected(e)
            return
        self._accept(clamped, self.sub_wrench.topic_name, "wrench.force/wrench.torque")

    def _on_actuators(self, msg: Float64MultiArray) -> None:
        self._join()
        if self.recorder is not None:
            self.recorder.record_command("actuators", msg)
        try:
            clamped = self.commands.set_actuators(np.asarray(msg.data, dtype=np.float64), self.world.state.time)
        except CommandError as e:
            self._rejected(e)
            return
        self._accept(clamped, self.sub_actuators.topic_name, "data")

    def _accept(self, clamped: bool, topic: str, field: str) -> None:
        self.stats.accept(clamped=clamped)
        if clamped:
            self._warn(topic + "/clamp", f"{topic}: {field} clamped to max_force = {self.p['max_force']:g}")
        st = self.world.state
        self.commands.apply(st.x, st.time, self.world.control.force)

    # --- services ---------------------------------------------------------------------------------
    def _on_reset(self, request, response):
        self._join()
        if self.recorder is not None or self._recording_faulted:  # time restarts at 0: a new bag
            self._close_recorder()
            self._recording_faulted = False
            self._episode += 1
        self.world.reset()
        self.slips.restart()
        self.commands.clear()
        self.commands.apply(self.world.state.x, self.world.state.time, self.world.control.force)
        self.world.control.force[:] = 0.0
        self.fault = ""
        self._anchor(time.monotonic())
        if self._episode and self.p["record"]:
            self._open_recorder()
        self._publish_all()
        response.success = True
        response.message = f"reset to the initial state of {self.model.name}, time {self.model.start_time:g}"
        return response

    def _on_pause(self, request, response):
        self._join()
        result = self.set_parameters([Parameter("paused", value=bool(request.data))])[0]
        response.success = result.successful
        st = self.world.state
        response.message = (f"{'paused' if self.p['paused'] else 'running'} at t = {st.time:.9g} (step {st.step})"
                            if result.successful else result.reason)
        return response

    def _on_step(self, request, response):
        self._join()
        st = self.world.state
        if not self.p["paused"]:
            response.success = False
            response.message = "not paused: call ~/pause with data: true first"
            return response
        if self.fault:
            response.success = False
            response.message = f"stopped by a blow-up ({self.fault}); call ~/reset"
            return response
        self.commands.apply(st.x, st.time, self.world.control.force)
        try:
            self.slips.advance(self.world.step, 1)
        except SimulationError as e:
            self._on_fault(e)
            response.success = False
            response.message = str(e)
            return response
        self.commands.apply(st.x, st.time, self.world.control.force)
        self._record_state()
        self._publish_all()
        response.success = True
        response.message = f"t = {st.time:.9g} (step {st.step})"
        return response

    # --- recording (atom_previz.record; docs/recording.md) ------------------------------------------------
    def _open_recorder(self) -> None:
        """Start recording into parameter `record` (episode n > 0 after a reset: `record`.reset<n>)."""
        if not self.p["record"]:
            return
        from atom_previz.ros.recording import WorldRecorder

        directory = self.p["record"] + (f".reset{self._episode}" if self._episode else "")
        rec = WorldRecorder(self.world, directory, rate=self.p["record_rate"],
                            namespace=self.get_fully_qualified_name(),
                            frame_id=self.p["frame_id"], bonds=self.p["bonds"],
                            on_error=lambda text: self.get_logger().error(f"recording: {text}"),
                            info={"node": self.get_fully_qualified_name(),
                                  "command_timeout": repr(self.p["command_timeout"]),
                                  "max_force": repr(self.p["max_force"])})
        if rec.ok:
            self.recorder = rec
            self.get_logger().info(f"recording into {directory} at {self.p['record_rate']:g} Hz of simulation time")
            self._record_state()

    def _record_state(self) -> None:
        rec = self.recorder
        if rec is None:
            return
        if not rec.ok:  # an I/O error was reported; the simulation goes on without recording
            self.recorder = None
            return
        if rec.due():
            rec.record_state(real_time_factor=self.achieved_rtf(), target_real_time_factor=self.p["real_time_factor"],
                             accepted=self.stats.accepted, rejected=self.stats.rejected, paused=self.p["paused"],
                             name=self.get_name(), **self.stats.rejection_values())

    def _close_recorder(self) -> None:
        rec, self.recorder = self.recorder, None
        if rec is not None:
            if rec.ok and rec.last_step != self.world.state.step:
                rec.record_state()
            meta = rec.close()
            if meta is not None:
                text = f"bag {rec.recorder.directory} closed: {meta['message_count']} messages"
                if self.context.ok():
                    self.get_logger().info(text)
                else:  # shutting down: /rosout is gone
                    print(f"[atom_previz]: {text}", file=sys.stderr)

    def destroy_node(self):
        self._join()
        self._stepper.shutdown(wait=True)
        self._close_recorder()  # Ctrl-C / SIGTERM end here too: the bag is finished properly
        fox, self.fox = self.fox, None
        if fox is not None and not fox.stop():
            print("[atom_previz]: foxglove: the server did not stop; exiting without it", file=sys.stderr)
        return super().destroy_node()

    # --- Foxglove (atom_previz.ros.foxglove; docs/foxglove.md) ------------------------------------------
    def _start_foxglove(self):
        """The Foxglove server on foxglove_host:foxglove_port, or None (port 0, or it cannot bind: one warning)."""
        port, host = self.p["foxglove_port"], self.p["foxglove_host"]
        if not port:
            return None
        from atom_previz.ros import foxglove

        if host not in LOOPBACK:
            self.get_logger().warning(f"foxglove_host {host}: the Foxglove server is open beyond this machine; "
                                      "anyone who can reach it can push the atoms and reset the simulation")
        inputs = {t.resolve(self.get_fully_qualified_name()): (qos.message_class(t.type), self.handlers[t.key])
                  for t in TOPICS if t.direction == SUB}
        kinds = {"reset": ("std_srvs/srv/Trigger", Trigger), "pause": ("std_srvs/srv/SetBool", SetBool),
                 "step": ("std_srvs/srv/Trigger", Trigger)}
        handlers = {"reset": self._on_reset, "pause": self._on_pause, "step": self._on_step}
        services = {self.resolve_service_name(srv.srv_name): (*kinds[k], handlers[k]) for k, srv in self._srv.items()}
        try:
            fox = foxglove.FoxgloveServer(host, port, name=self.get_fully_qualified_name(), inputs=inputs,
                                          services=services, get_params=self._foxglove_params,
                                          set_param=self._foxglove_set_param, reject=self._foxglove_reject)
        except RuntimeError as e:
            reason = " ".join(str(e).split()).replace("FoxgloveError: ", "")
            self.get_logger().warning(f"foxglove: cannot serve on {host}:{port} ({reason}); running without the "
                                      "Foxglove server (--foxglove-port PORT to choose another, 0 for none)")
            return None
        for t in TOPICS:
            if t.direction == PUB:
                fox.channel(self.pubs[t.key].topic_name, t.type)
        from atom_previz.engine.scene import packaged_file

        layout = packaged_file("foxglove/atom_previz.json")
        self.get_logger().info(f"Foxglove: open ws://{host}:{fox.port} (Open connection > Foxglove WebSocket)"
                               + (f", layout {layout}" if layout is not None else ""))
        return fox

    def _foxglove_params(self) -> dict:
        return dict(self.p)

    def _foxglove_set_param(self, name: str, value) -> str:
        """A parameter set from Foxglove's Parameters panel, through the same path as `ros2 param set`:
        '' when applied, else the reason it was refused."""
        prm = BY_NAME.get(name)
        if prm is None:
            return f"unknown parameter {name} (parameters: {', '.join(BY_NAME)})"
        if prm.type is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)  # the panel sends 2 for 2.0
        try:
            result = self.set_parameters([Parameter(name, value=value)])[0]
        except Exception as e:  # noqa: BLE001 - e.g. a value type rclpy has no parameter type for
            return f"parameter {name}: {' '.join(str(e).split())}"
        return "" if result.successful else (result.reason or f"parameter {name}: refused")

    def _foxglove_reject(self, kind: str, text: str) -> None:
        self.stats.reject(text, f"foxglove {kind}", foxglove=True)

    def _on_clicked_point(self, msg: PointStamped) -> None:
        """A click in Foxglove's 3D panel (publish tool, point): the component of the atom nearest the point
        gets a velocity change of POKE_SPEED, away from the point (towards that atom's centre)."""
        self._join()
        p = np.array([msg.point.x, msg.point.y, msg.point.z], dtype=np.float64)
        if not np.all(np.isfinite(p)):
            self.stats.reject(f"{CLICKED_POINT}: point is {p.tolist()}; every value must be finite", CLICKED_POINT)
            return
        if msg.header.frame_id and msg.header.frame_id != self.p["frame_id"]:
            self.stats.reject(f"{CLICKED_POINT}: header.frame_id {msg.header.frame_id!r}, expected "
                              f"{self.p['frame_id']!r} (no transforms here)", CLICKED_POINT)
            return
        st = self.world.state
        d = st.x - p
        i = int(np.argmin(np.einsum("ij,ij->i", d, d)))
        comp = next(c for c in self.model.components if c.start <= i < c.stop)
        away = d[i] / np.linalg.norm(d[i]) if np.linalg.norm(d[i]) > 0 else np.array([0.0, 0.0, 1.0])
        v = st.v.copy()
        v[comp.start:comp.stop] += POKE_SPEED * away
        self.world.set_state(st.x, v, st.time, st.step)
        self.stats.accept(poke=True)
        self.get_logger().info(f"{CLICKED_POINT}: poked {comp.name} (atom {i}) by {POKE_SPEED:g} along "
                               f"[{away[0]:.3g}, {away[1]:.3g}, {away[2]:.3g}]")

    # --- parameters at run time -----------------------------------------------------------------

    def _check_parameters(self, params) -> SetParametersResult:
        """On-set callback: accept or refuse the whole set (params.check); changes nothing."""
        for prm in params:
            if prm.name not in self.p:
                continue  # e.g. use_sim_time: rclpy's own
            error = check(prm.name, prm.value)
            if error is not None:
                self._warn("param", f"rejected: {error}")
                return SetParametersResult(successful=False, reason=error)
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params) -> None:
        """Post-set callback: the accepted values take effect."""
        self._join()
        now = time.monotonic()
        for prm in params:
            if prm.name not in self.p:
                continue
            name, value = prm.name, validate(prm.name, prm.value)
            old = self.p[name]
            self.p[name] = value
            if name == "real_time_factor" and value != old:
                self._anchor(now)
            elif name == "publish_rate" and value != old:
                self._next_pub = now
                self._make_timer()
            elif name == "paused" and value != old:
                self._anchor(now)
                if value:
                    self._publish_all()
            elif name == "command_timeout":
                self.commands.timeout = value
            elif name == "max_force":
                self.commands.max_force = value
            if name in ("command_timeout", "max_force") and value != old and self.recorder is not None:
                # the bag names the rules it started with; verify says from when they no longer held
                self.recorder.add_info({"command_rules_changed_at": repr(self.world.state.time)})


# --- start-up ---------------------------------------------------------------------------------------
def make_node(overrides: dict) -> SimNode:
    """SimNode with parameter overrides; rclpy's refusal of a value is a one-line ParamError."""
    try:
        return SimNode(overrides)
    except ParameterException as e:
        raise ParamError(f"parameter: {' '.join(str(e).split())}") from None
