"""Replay a bag's force and joint commands into a fresh headless World and compare with the recorded states.

    python -m atom_previz verify BAG        # exit 0 when every recorded state is reproduced

The node records every command it receives (accepted or not) at the simulation time it arrived,
and the state at its record rate. `replay_commands` re-applies them through the same `Commands`
object the node uses (same timeout, clamp; rejected ones are rejected again) one step at a time,
which gives the node's force field at every step: the node only re-evaluates it at chunk
boundaries, and it caps its chunks at command arrivals and expiries. Exception: a wrench with a
torque is re-spread from the current positions at each of the node's chunk boundaries, which
depend on wall-clock timing, so such replays agree only approximately (reported, not failed).

States are compared as the cloud stores them (float32): at every recorded state, each atom's
x, y, z, vx, vy, vz rounded to float32 from the replayed float64 must equal the recorded float32
exactly. The first difference is reported by step, atom and field. This is exact agreement at
float32 resolution (relative 6e-8), not of the float64 state: the bag does not hold that.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


FIELDS = ("x", "y", "z", "vx", "vy", "vz")  # the cloud's float32 fields that verify compares


@dataclass
class Command:
    step: int
    kind: str  # "wrench" | "actuators" | "joints" | "trajectory"
    frame_id: str = ""
    force: tuple = (0.0, 0.0, 0.0)
    torque: tuple = (0.0, 0.0, 0.0)
    data: tuple = ()
    joints: dict | None = None  # a joint command's or trajectory's fields (control/joints.py's arguments)

    @property
    def has_torque(self) -> bool:
        return self.kind == "wrench" and any(self.torque)


@dataclass
class ReplayReport:
    states_compared: int = 0
    states_equal: int = 0
    max_abs_diff: float = 0.0
    commands: int = 0
    rejected: int = 0
    last_step: int = 0
    torque_commands: int = 0
    fault: str = ""
    recorded_fault: str = ""
    first_mismatch_step: int | None = None
    energy: dict = field(default_factory=dict)  # the replayed final state's energy terms (World.energy_terms)
    first_mismatch: str = ""  # "step S, atom A (scene order), field F: recorded R, replayed P"
    notes: list = field(default_factory=list)

    @property
    def exact(self) -> bool:
        return self.states_compared > 0 and self.states_equal == self.states_compared


def _step_of(t_ns: int, dt: float) -> int:
    return int(round(t_ns * 1e-9 / dt))


def bag_commands_and_states(bag_path, dt: float):
    """-> (commands in arrival order, {step: cloud structured array}) from a bag."""
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory

    from atom_previz.record.reader import find_mcap
    from atom_previz.record.cloud import cloud_array

    commands, states = [], {}
    with open(find_mcap(bag_path), "rb") as f:
        # file order = the order the node received them (log_time_order could reorder equal times)
        for _sch, ch, msg in make_reader(f).iter_messages(log_time_order=False):
            step = _step_of(msg.log_time, dt)
            if ch.topic.endswith("/wrench"):
                m = deserialize_message(msg.data, WrenchStamped)
                fo, tq = m.wrench.force, m.wrench.torque
                commands.append(Command(step, "wrench", m.header.frame_id, (fo.x, fo.y, fo.z), (tq.x, tq.y, tq.z)))
            elif ch.topic.endswith("/actuators"):
                commands.append(Command(step, "actuators", data=tuple(deserialize_message(msg.data,
                                                                                          Float64MultiArray).data)))
            elif ch.topic.endswith("/joint_commands"):
                m = deserialize_message(msg.data, JointState)
                commands.append(Command(step, "joints", joints={
                    "names": list(m.name), "position": list(m.position), "velocity": list(m.velocity),
                    "effort": list(m.effort)}))
            elif ch.topic.endswith("/joint_trajectory"):
                m = deserialize_message(msg.data, JointTrajectory)
                commands.append(Command(step, "trajectory", joints={
                    "names": list(m.joint_names),
                    "times": [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in m.points],
                    "positions": [list(p.positions) for p in m.points],
                    "velocities": [list(p.velocities) for p in m.points],
                    "start": m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec}))
            elif ch.topic.endswith("/cloud"):
                states[step] = cloud_array(msg.data).copy()
    commands.sort(key=lambda c: c.step)  # stable: arrival order within a step is kept
    return commands, states


def run_commands(world, commands, last_step: int, timeout: float, max_force: float, on_step=None):
    """Drive `world` from its current state to `last_step`, applying `commands` (sorted by step) as the
    node does. on_step(world) is called at every step (before stepping on). -> (applied, rejected, fault)."""
    from atom_previz.engine import SimulationError
    from atom_previz.control import joints
    from atom_previz.control.commands import CommandError, Commands

    cmds = Commands(world.model, timeout, max_force)
    st, force = world.state, world.control.force
    i, rejected = 0, 0
    while True:
        while i < len(commands) and commands[i].step <= st.step:
            c = commands[i]
            i += 1
            try:
                if c.kind == "wrench":
                    cmds.set_wrench(c.frame_id, c.force, c.torque, st.time)
                elif c.kind == "joints":
                    j = c.joints
                    joints.set_joints(world.motors, j["names"], j["position"], j["velocity"], j["effort"])
                elif c.kind == "trajectory":
                    j = c.joints
                    joints.follow(world.motors, j["names"], j["times"], j["positions"], j["velocities"], st.time,
                                  j["start"])
                else:
                    cmds.set_actuators(np.asarray(c.data, dtype=np.float64), st.time)
            except CommandError:
                rejected += 1
        if on_step is not None:
            on_step(world)
        if st.step >= last_step:
            return i, rejected, ""
        cmds.apply(st.x, st.time, force)
        try:
            world.step(1)
        except SimulationError as e:
            return i, rejected, str(e)


def _model_of(info: dict):
    from atom_previz.engine import load_scene
    from atom_previz.engine.scene import load_scene_text

    src = info.get("scene_source", "")
    if info.get("scene_text"):
        model = load_scene_text(info["scene_text"], src or "<bag>")
    else:
        model = load_scene(src)
    return model


def command_rules(info: dict) -> tuple[float, float, str]:
    """(command timeout, max force, a note or "") the bag's commands were applied with.

    A bag names them; one that does not is from before they were written: without a `node` key it was
    recorded by `run`, which holds each command until the next and never clamps (0, 0); a node's bag
    is replayed with the node's defaults (0.5, 100), and the note says so."""
    if "command_timeout" in info and "max_force" in info:
        return float(info["command_timeout"]), float(info["max_force"]), ""
    if "node" not in info:
        return 0.0, 0.0, ("the bag does not name command_timeout/max_force; recorded by `run`, so replayed as run "
                          "applies commands (held until the next, no clamp)")
    return 0.5, 100.0, "the bag does not name command_timeout/max_force; assumed the node's defaults 0.5 and 100"


def replay_bag(bag_path) -> ReplayReport:
    """Replay the bag's commands headless from the scene's initial state; compare every recorded state."""
    from atom_previz.engine import World
    from atom_previz.record.reader import Bag

    bag = Bag(bag_path)
    info = bag.info
    dt = float(info["dt"])
    world = World(_model_of(info), integrator=info.get("integrator") or None, dt=dt)
    timeout, max_force, note = command_rules(info)
    commands, states = bag_commands_and_states(bag_path, world.dt)
    rep = ReplayReport(commands=len(commands), recorded_fault=info.get("fault", ""))
    if info.get("fault_kind") == "strict":  # the node stopped on a pass-through: no blow-up to replay
        rep.notes.append(f"the node stopped on a pass-through (strict): {rep.recorded_fault}")
        rep.recorded_fault = ""
    rep.torque_commands = sum(c.has_torque for c in commands)
    if note:
        rep.notes.append(note)
    if "command_rules_changed_at" in info:
        rep.notes.append(f"command_timeout or max_force changed at t={info['command_rules_changed_at']} during the "
                         f"recording; replayed with the values it started with ({timeout:g}, {max_force:g})")
    if not states:
        rep.notes.append("no recorded states")
        return rep
    last = max(states) + (1 if rep.recorded_fault else 0)  # a recorded fault: the next step must blow up too

    def compare(w):
        rec = states.get(w.state.step)
        if rec is None:
            return
        got = np.concatenate([w.state.x, w.state.v], axis=1).astype(np.float32)
        want = np.stack([rec[k] for k in FIELDS], axis=1)
        rep.states_compared += 1
        if np.array_equal(got, want):
            rep.states_equal += 1
        else:
            d = float(np.max(np.abs(got.astype(np.float64) - want)))
            rep.max_abs_diff = max(rep.max_abs_diff, d if math.isfinite(d) else math.inf)
            if rep.first_mismatch_step is None:
                rep.first_mismatch_step = w.state.step
                atom_row = rec["atom"].astype(np.int64)  # the cloud's atom field: scene index of each row
                row, col = np.argwhere(~((got == want) | (np.isnan(got) & np.isnan(want))))[0]
                rep.first_mismatch = (f"step {w.state.step}, atom {int(atom_row[row])}, field {FIELDS[col]}: "
                                      f"recorded {want[row, col]!r}, replayed {got[row, col]!r}")

    _, rep.rejected, rep.fault = run_commands(world, commands, last, timeout, max_force, on_step=compare)
    rep.last_step = world.state.step
    rep.energy = world.energy_terms()
    return rep


def state_digest(world) -> str:
    import hashlib

    h = hashlib.sha256()
    h.update(np.ascontiguousarray(world.state.x).tobytes())
    h.update(np.ascontiguousarray(world.state.v).tobytes())
    h.update(str(world.state.step).encode())
    return h.hexdigest()


