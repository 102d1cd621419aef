"""The `sim` node: runs a World on an absolute wall-clock schedule, takes force
commands, publishes the atoms. Interface in docs/node.md (and ARCHITECTURE.md).

    ros2 run atom_previz sim [SCENE] [flags] [--ros-args ...]
    python -m atom_previz sim [SCENE] [flags] [--ros-args ...]

Everything runs in one executor thread (the numba step holds the GIL anyway):
a steady-clock timer ticks at max(publish_rate, 100) Hz; each tick advances
the simulation to where the schedule says it should be (within a time budget,
dropping any backlog instead of queueing it), then publishes what is due.
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
from rclpy.exceptions import ParameterException
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import MarkerArray

from atom_previz.engine import INTEGRATORS, SceneError, SimulationError, World, load_scene
from atom_previz.ros import messages
from atom_previz.ros.commands import CommandError, Commands
from atom_previz.ros.schedule import RateMeter, Schedule

NODE_NAME = "atom_previz"

# name -> (default, description, read_only). config/sim.yaml holds the same defaults
# (a test keeps them equal); the file wins where it is found.
DEFAULTS = {
    "scene": ("paper_4_6_nonrigid_strings", "a scene file or a packaged scene's name", True),
    "integrator": ("", "euler | symplectic_euler | velocity_verlet | rk4; empty = the scene's", True),
    "dt": (0.0, "integration step (scene time units); 0 = the scene's", True),
    "real_time_factor": (1.0, "simulation seconds per wall second; 0 = as fast as possible", False),
    "publish_rate": (30.0, "Hz (wall time) of ~/markers and ~/cloud", False),
    "frame_id": ("world", "frame of every published header", False),
    "markers": (True, "publish ~/markers", False),
    "cloud": (True, "publish ~/cloud", False),
    "bonds": (False, "add a LINE_LIST of bonds to ~/markers", False),
    "command_timeout": (0.5, "simulation seconds a force command holds; 0 = until replaced", False),
    "max_force": (100.0, "force/torque magnitudes are clamped to this; 0 = no clamp", False),
    "paused": (False, "simulation paused (also the ~/pause service)", False),
    "record": ("", "bag directory to record into (rosbag2, MCAP); empty = no recording", True),
    "record_rate": (30.0, "Hz of simulation time at which states are recorded", True),
}

MIN_LOOP_RATE = 100.0  # Hz: the stepping granularity when publish_rate is lower
MAX_PUBLISH_RATE = 1000.0
DIAGNOSTICS_PERIOD = 1.0  # s wall
RTF_WINDOW = 2.0  # s wall over which the achieved real-time factor is measured
WARN_PERIOD = 2.0  # s wall between two warnings of one kind
MAX_LAG = 0.25  # s wall the simulation may fall behind its schedule and catch up; beyond, the backlog is dropped

VIS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)


class ParamError(ValueError):
    """A bad parameter value: one line naming the parameter."""


class StartupError(RuntimeError):
    """The node cannot start (bad scene, bad parameter): one line."""


# --- parameters ---------------------------------------------------------------------------------
def find_sim_yaml() -> Path | None:
    """config/sim.yaml in the source tree, else share/atom_previz/config/sim.yaml of an install."""
    from atom_previz.engine.scene import packaged_file

    return packaged_file("sim.yaml")


def load_defaults() -> dict:
    """Parameter defaults: DEFAULTS, updated from config/sim.yaml when found."""
    values = {k: d for k, (d, _, _) in DEFAULTS.items()}
    path = find_sim_yaml()
    if path is None:
        return values
    try:
        data = yaml.safe_load(path.read_text()) or {}
        params = next(iter(data.values()))["ros__parameters"]
    except Exception as e:  # noqa: BLE001 - a broken defaults file is a one-line startup error
        raise StartupError(f"{path}: cannot read parameter defaults: {' '.join(str(e).split())}")
    for k, v in params.items():
        if k in values:
            values[k] = v
    return values


def _number(name, value, lo=None, lo_open=False, hi=None):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(f"parameter {name}: must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ParamError(f"parameter {name}: must be finite, got {value!r}")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ParamError(f"parameter {name}: must be {'>' if lo_open else '>='} {lo:g}, got {value!r}")
    if hi is not None and v > hi:
        raise ParamError(f"parameter {name}: must be <= {hi:g}, got {value!r}")
    return v


def validate(name: str, value):
    """A parameter value -> its checked, normalised value; ParamError naming it otherwise."""
    if name in ("scene", "frame_id", "integrator", "record"):
        if not isinstance(value, str):
            raise ParamError(f"parameter {name}: must be a string, got {value!r}")
        if name == "scene" and not value:
            raise ParamError("parameter scene: must name a scene file or packaged scene")
        if name == "frame_id" and not value:
            raise ParamError("parameter frame_id: must not be empty")
        if name == "integrator" and value and value not in INTEGRATORS:
            raise ParamError(f"parameter integrator: {value!r} is not one of {', '.join(INTEGRATORS)} "
                             "(or empty for the scene's)")
        return value
    if name in ("markers", "cloud", "bonds", "paused"):
        if not isinstance(value, bool):
            raise ParamError(f"parameter {name}: must be true or false, got {value!r}")
        return value
    if name == "dt":
        return _number(name, value, lo=0.0)
    if name == "real_time_factor":
        return _number(name, value, lo=0.0, hi=1e6)
    if name == "record_rate":
        return _number(name, value, lo=0.0, lo_open=True, hi=1e6)
    if name == "publish_rate":
        return _number(name, value, lo=0.0, lo_open=True, hi=MAX_PUBLISH_RATE)
    if name in ("command_timeout", "max_force"):
        return _number(name, value, lo=0.0)
    raise ParamError(f"unknown parameter {name}")


# --- the node -------------------------------------------------------------------------------------
class SimNode(Node):
    """Node `atom_previz`: a World on a schedule, force commands in, atoms out."""

    def __init__(self, overrides: dict | None = None, **node_kwargs):
        defaults = load_defaults()
        super().__init__(NODE_NAME, parameter_overrides=[Parameter(k, value=v) for k, v in (overrides or {}).items()],
                         **node_kwargs)
        self.p = {}
        for name, (_, desc, ro) in DEFAULTS.items():
            d = ParameterDescriptor(description=desc, read_only=ro, dynamic_typing=True)
            value = self.declare_parameter(name, defaults[name], d).value
            self.p[name] = validate(name, value)  # ParamError -> caller (startup)
        known = set(DEFAULTS) | {"use_sim_time", "start_type_description_service"}
        unknown = sorted(n for n in getattr(self, "_parameter_overrides", {})
                         if n not in known and not n.startswith("qos_overrides."))
        if unknown:
            self.get_logger().warning(f"ignoring unknown parameter(s) {', '.join(unknown)} "
                                      f"(parameters: {', '.join(DEFAULTS)})")
        try:
            model = load_scene(self.p["scene"])
        except SceneError as e:
            raise StartupError(f"parameter scene: {e}")
        try:
            self.world = World(model, integrator=self.p["integrator"] or None, dt=self.p["dt"] or None)
        except ValueError as e:
            raise StartupError(f"parameter dt/integrator: {e}")
        self.model = self.world.model

        self.pub_markers = self.create_publisher(MarkerArray, "~/markers", VIS_QOS)
        self.pub_cloud = self.create_publisher(PointCloud2, "~/cloud", VIS_QOS)
        self.pub_clock = self.create_publisher(Clock, "/clock", CLOCK_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.sub_wrench = self.create_subscription(WrenchStamped, "~/wrench", self._on_wrench, COMMAND_QOS)
        self.sub_actuators = self.create_subscription(Float64MultiArray, "~/actuators", self._on_actuators,
                                                      COMMAND_QOS)
        self.commands = Commands(self.model, self.p["command_timeout"], self.p["max_force"],
                                 wrench_topic=self.sub_wrench.topic_name,
                                 actuators_topic=self.sub_actuators.topic_name)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(SetBool, "~/pause", self._on_pause)
        self.create_service(Trigger, "~/step", self._on_step)

        self.accepted = 0
        self.rejected = 0
        self._last_rejection = None  # (monotonic time, "topic field: why") of the last rejected command
        self.clamped = 0
        self.fault = ""
        self._last_warn: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}
        self._step_cost = None  # s per step (EMA)
        self._publish_cost = 0.0  # s per publication (EMA)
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
        self.recorder = None
        self._recording_faulted = False  # a fault finished the bag; ~/reset starts the next episode's
        self._episode = 0
        self._open_recorder()
        self._make_timer()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(
            f"scene {self.model.name} ({self.model.source}): {self.model.n_atoms} atoms in "
            f"{len(self.model.components)} component(s), {len(self.model.actuators)} actuator(s); "
            f"{self.world.integrator} dt {self.world.dt:g}; real_time_factor {self.p['real_time_factor']:g}, "
            f"publish_rate {self.p['publish_rate']:g} Hz{' (paused)' if self.p['paused'] else ''}")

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
        if not self.p["paused"] and not self.fault:
            self._advance(now)
        st = self.world.state
        published = st.step != self._last_clock_step
        if published:
            self._publish_clock()
        now = time.monotonic()
        if now >= self._next_pub:
            if not published:
                self._publish_clock()  # paused: the time stays, but late joiners hear it
            self._publish_state()
            period = 1.0 / self.p["publish_rate"]
            self._next_pub += period
            if self._next_pub < now:  # missed publications are skipped, never queued
                self._next_pub = now + period
        if now >= self._next_diag:
            self._publish_diagnostics(now)
            self._next_diag = max(self._next_diag + DIAGNOSTICS_PERIOD, now)

    def _advance(self, now: float) -> None:
        w = self.world
        st = w.state
        budget_end = now + 0.8 * self._tick_period
        target = self.schedule.target(now)
        while st.step < target:
            t = time.monotonic()
            if t >= budget_end and self._step_cost is not None:
                break
            if self._step_cost is None:
                k = 1
            else:
                k = int(max(1, min(target - st.step, (budget_end - t) / self._step_cost)))
            expiry = self.commands.next_expiry()
            if expiry < math.inf:
                k = max(1, min(k, int(math.ceil((expiry - st.time) / w.dt - 1e-9))))
            if self.recorder is not None:
                k = min(k, self.recorder.steps_until_due())
            self.commands.apply(st.x, st.time, w.control.force)
            t0 = time.perf_counter()
            try:
                w.step(k)
            except SimulationError as e:
                self._on_fault(e)
                return
            self._record_state()
            cost = (time.perf_counter() - t0) / k
            self._step_cost = cost if self._step_cost is None else 0.8 * self._step_cost + 0.2 * cost
        self.commands.apply(st.x, st.time, w.control.force)
        end = time.monotonic()
        # cannot keep up: run as fast as we can and drop the backlog (never queue work)
        # a late tick (a publication, the executor, another process) is caught up over the next ticks;
        # only a lag of more than MAX_LAG wall seconds counts as "cannot keep up"
        self.schedule.settle(end, st.step, slack_steps=max(1, int(self.schedule.rtf * MAX_LAG / w.dt)))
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

    def _on_fault(self, e: SimulationError) -> None:
        """Faulted: stopped at the last good state (still published), reason in /diagnostics, any
        recording finished with the fault in its metadata; ~/reset recovers."""
        self.fault = str(e)
        self.get_logger().error(f"{e}; the simulation is stopped at the last good state; call ~/reset")
        self._publish_all()
        if self.recorder is not None:
            self.recorder.add_info({"fault": self.fault, "fault_step": getattr(e, "step", ""),
                                    "fault_sim_time": repr(float(self.world.state.time))})
            self._close_recorder()
            self._recording_faulted = True

    # --- publishing ------------------------------------------------------------------------------
    def _stamp(self):
        return messages.time_msg(self.world.state.time)

    def _publish_clock(self) -> None:
        self.pub_clock.publish(messages.clock(self._stamp()))
        self._last_clock_step = self.world.state.step

    def _publish_state(self, force: bool = False) -> None:
        t0 = time.perf_counter()
        st = self.world.state
        stamp = self._stamp()
        fid = self.p["frame_id"]
        # nothing is built for a topic nobody listens to (a late joiner still gets the last frame, then fresh ones)
        if self.p["markers"] and (force or self.pub_markers.get_subscription_count()):
            self.pub_markers.publish(messages.marker_array_cdr(self.model, st, stamp, fid, self.p["bonds"]))
        if self.p["cloud"] and (force or self.pub_cloud.get_subscription_count()):
            self.pub_cloud.publish(messages.point_cloud_cdr(self.model, st, stamp, fid))
            self._clouds += 1
            self.cloud_meter.add(time.monotonic(), self._clouds)
        self._publish_cost = 0.8 * self._publish_cost + 0.2 * (time.perf_counter() - t0)

    def _publish_diagnostics(self, now: float) -> None:
        extra = {"faulted": bool(self.fault), "commands_clamped": self.clamped, "commands_active": self.commands.active,
                 "step_time_ms": (self._step_cost or 0.0) * 1e3, "publish_time_ms": self._publish_cost * 1e3,
                 "cloud_rate_hz": self._cloud_rate(now)}
        msg = messages.diagnostics(self.world, self._stamp(), real_time_factor=self.achieved_rtf(),
                                   target_real_time_factor=self.p["real_time_factor"], accepted=self.accepted,
                                   rejected=self.rejected, paused=self.p["paused"] or bool(self.fault),
                                   name=self.get_name(), extra=extra, **self._rejection_values())
        if self.fault:
            msg.status[0].level = msg.status[0].ERROR
            msg.status[0].message = self.fault
        self.pub_diag.publish(msg)

    def _publish_all(self) -> None:
        self._publish_clock()
        self._publish_state(force=True)
        self._publish_diagnostics(time.monotonic())

    # --- warnings ---------------------------------------------------------------------------------
    def _warn(self, kind: str, text: str) -> None:
        """A warning at most every WARN_PERIOD s per kind (topic and field), with the count held back."""
        now = time.monotonic()
        last = self._last_warn.get(kind)
        if last is not None and now - last < WARN_PERIOD:
            self._suppressed[kind] = self._suppressed.get(kind, 0) + 1
            return
        held = self._suppressed.pop(kind, 0)
        self._last_warn[kind] = now
        self.get_logger().warning(text + (f" (and {held} more like it)" if held else ""))

    # --- commands ---------------------------------------------------------------------------------
    def _rejected(self, e: CommandError) -> None:
        """Count a rejected command; its reason goes to the log and into /diagnostics (last_rejection)."""
        self.rejected += 1
        self._last_rejection = (time.monotonic(), str(e))
        self._warn(f"{e.topic} {e.field}", f"rejected: {e}")

    def _rejection_values(self) -> dict:
        """last_rejection and since_rejection for messages.diagnostics."""
        if self._last_rejection is None:
            return {}
        at, text = self._last_rejection
        return dict(last_rejection=text, since_rejection=time.monotonic() - at)

    def _on_wrench(self, msg: WrenchStamped) -> None:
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
        if self.recorder is not None:
            self.recorder.record_command("actuators", msg)
        try:
            clamped = self.commands.set_actuators(np.asarray(msg.data, dtype=np.float64), self.world.state.time)
        except CommandError as e:
            self._rejected(e)
            return
        self._accept(clamped, self.sub_actuators.topic_name, "data")

    def _accept(self, clamped: bool, topic: str, field: str) -> None:
        self.accepted += 1
        if clamped:
            self.clamped += 1
            self._warn(topic + "/clamp", f"{topic}: {field} clamped to max_force = {self.p['max_force']:g}")
        st = self.world.state
        self.commands.apply(st.x, st.time, self.world.control.force)

    # --- services ---------------------------------------------------------------------------------
    def _on_reset(self, request, response):
        if self.recorder is not None or self._recording_faulted:  # time restarts at 0: a new bag
            self._close_recorder()
            self._recording_faulted = False
            self._episode += 1
        self.world.reset()
        self.commands.clear()
        self.commands.apply(self.world.state.x, 0.0, self.world.control.force)
        self.world.control.force[:] = 0.0
        self.fault = ""
        self._anchor(time.monotonic())
        if self._episode and self.p["record"]:
            self._open_recorder()
        self._publish_all()
        response.success = True
        response.message = f"reset to the initial state of {self.model.name}, time 0"
        return response

    def _on_pause(self, request, response):
        result = self.set_parameters([Parameter("paused", value=bool(request.data))])[0]
        response.success = result.successful
        st = self.world.state
        response.message = (f"{'paused' if self.p['paused'] else 'running'} at t = {st.time:.9g} (step {st.step})"
                            if result.successful else result.reason)
        return response

    def _on_step(self, request, response):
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
            self.world.step(1)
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

    # --- recording (issue 4; atom_previz.record) ---------------------------------------------------
    def _open_recorder(self) -> None:
        """Start recording into parameter `record` (episode n > 0 after a reset: `record`.reset<n>)."""
        if not self.p["record"]:
            return
        from atom_previz.record.session import WorldRecorder

        directory = self.p["record"] + (f".reset{self._episode}" if self._episode else "")
        rec = WorldRecorder(self.world, directory, rate=self.p["record_rate"], namespace=self.get_fully_qualified_name(),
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
                             accepted=self.accepted, rejected=self.rejected, paused=self.p["paused"],
                             name=self.get_name(), **self._rejection_values())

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
        self._close_recorder()  # Ctrl-C / SIGTERM end here too: the bag is finished properly
        return super().destroy_node()

    # --- parameters at run time -----------------------------------------------------------------
    def _on_set_parameters(self, params) -> SetParametersResult:
        new = {}
        for prm in params:
            if prm.name not in DEFAULTS:
                continue  # e.g. use_sim_time: rclpy's own
            try:
                new[prm.name] = validate(prm.name, prm.value)
            except ParamError as e:
                self._warn("param", f"rejected: {e}")
                return SetParametersResult(successful=False, reason=str(e))
        now = time.monotonic()
        for name, value in new.items():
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
        return SetParametersResult(successful=True)


# --- entry points -------------------------------------------------------------------------------------
def _overrides(args) -> dict:
    from atom_previz.commands.sim import FLAG_PARAMS

    return {k: getattr(args, k) for k in FLAG_PARAMS if getattr(args, k, None) is not None}


def _make_node(overrides: dict) -> "SimNode":
    try:
        return SimNode(overrides)
    except ParameterException as e:
        raise ParamError(f"parameter: {' '.join(str(e).split())}") from None


def run(args, ros_argv: list[str]) -> int:
    """Start the node with CLI flags `args` (override parameters) and ROS arguments; spin until stopped."""
    from atom_previz.cli import fail
    from atom_previz.ros.spin import spin

    overrides = _overrides(args)
    for name, value in overrides.items():
        try:
            validate(name, value)
        except ParamError as e:
            return fail(str(e))
    return spin(lambda: _make_node(overrides), ros_argv, (ParamError, StartupError))


def main(argv: list[str] | None = None) -> int:
    """Console script `sim` (what `ros2 run atom_previz sim` executes)."""
    from rclpy.utilities import remove_ros_args

    from atom_previz.cli import OneLineParser
    from atom_previz.commands import sim

    argv = list(sys.argv if argv is None else argv)
    parser = OneLineParser(prog="sim", description="the atom_previz ROS 2 node")
    sim.add_arguments(parser)
    try:
        user = remove_ros_args(argv)[1:]
    except Exception as e:  # noqa: BLE001
        print(f"sim: error: --ros-args: {e}", file=sys.stderr)
        return 2
    args = parser.parse_args(user)
    args.ros_args = None
    return run(args, argv)


if __name__ == "__main__":
    sys.exit(main())
