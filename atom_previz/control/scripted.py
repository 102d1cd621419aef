"""Scripted controllers: keyframes of actuator targets, each actuator servoed to its target by a PD law.

A script (YAML, e.g. config/controllers/gripper_lift.yaml) says where each actuator's atoms should be
over time, as offsets from where they start (their centroid in the scene):

    kind: scripted
    scene: gripper_lift
    control_dt: 0.05
    duration: 8.0
    gains: {kp: 60, kd: 15, max_accel: 200}
    keyframes:
      - {time: 0.5}                                      # hold the start
      - {time: 2.5, offsets: {gripper/finger_left: [4.3, 0, 0], gripper/finger_right: [-4.3, 0, 0]}}

A keyframe's `offsets` key names an actuator or a prefix of actuator names (a part or component path);
each actuator takes the longest key that matches it, or keeps its offset from the keyframe before.
A keyframe's `joints` (a scene with a robot) names joints and their positions (rad, or m for a prismatic
joint): the script's joint keyframes are one joint trajectory, handed to the robot's motors at the start
(engine/motors.py; a joint no keyframe names before keeps its start position), linear in between.
Between keyframes the targets move linearly. Per atom the servo asks for the acceleration
a = kp (target - centroid) - kd (mean velocity) - gravity, its length clamped to max_accel, and the
actuator's total force is a times its atom count (unit masses): what Env.step and the node take.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

SCRIPT_KEYS = ("kind", "description", "scene", "control_dt", "duration", "gains", "keyframes")
GAIN_KEYS = ("kp", "kd", "max_accel")


class ScriptError(ValueError):
    """A bad script: one line naming the file and the key."""


def resolve_script(spec: str) -> Path:
    """A script file path, or a packaged controller's name (config/controllers/NAME.yaml)."""
    from atom_previz.engine.resources import packaged_file

    p = Path(spec)
    if p.is_file():
        return p
    found = packaged_file(f"controllers/{p.stem if p.suffix in ('.yaml', '.yml') else spec}.yaml")
    if found is None:
        raise ScriptError(f"{spec}: no such controller script file or packaged script")
    return found


def _number(where: str, v, low: float = -math.inf, strict: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ScriptError(f"{where}: must be a finite number, got {v!r}")
    if v < low or (strict and v == low):
        raise ScriptError(f"{where}: must be {'>' if strict else '>='} {low:g}, got {v!r}")
    return float(v)


class Script:
    """A parsed controller script (see the module docstring)."""

    def __init__(self, data, source: str = "<script>"):
        if not isinstance(data, dict):
            raise ScriptError(f"{source}: a controller script is a mapping of keys")
        for k in data:
            if k not in SCRIPT_KEYS:
                raise ScriptError(f"{source}: {k}: unknown key (expected: {', '.join(SCRIPT_KEYS)})")
        if data.get("kind", "scripted") != "scripted":
            raise ScriptError(f"{source}: kind: must be 'scripted', got {data.get('kind')!r}")
        if not isinstance(data.get("scene"), str) or not data["scene"]:
            raise ScriptError(f"{source}: scene: required: the scene (file or packaged name) it drives")
        self.source = source
        self.scene = data["scene"]
        self.description = str(data.get("description", ""))
        self.control_dt = _number(f"{source}: control_dt", data.get("control_dt", 0.05), 0.0, strict=True)
        gains = data.get("gains", {})
        if not isinstance(gains, dict) or any(k not in GAIN_KEYS for k in gains):
            raise ScriptError(f"{source}: gains: must be a mapping of {', '.join(GAIN_KEYS)}")
        self.kp = _number(f"{source}: gains.kp", gains.get("kp", 60.0), 0.0)
        self.kd = _number(f"{source}: gains.kd", gains.get("kd", 15.0), 0.0)
        self.max_accel = _number(f"{source}: gains.max_accel", gains.get("max_accel", 200.0), 0.0, strict=True)
        frames = data.get("keyframes")
        if not isinstance(frames, list) or not frames:
            raise ScriptError(f"{source}: keyframes: required: a non-empty list of {{time, offsets}}")
        self.times, self.offsets, self.joints = [], [], []
        for i, f in enumerate(frames):
            where = f"{source}: keyframes[{i}]"
            if not isinstance(f, dict) or "time" not in f or any(k not in ("time", "offsets", "joints") for k in f):
                raise ScriptError(f"{where}: must be a mapping {{time, offsets, joints}}")
            t = _number(f"{where}.time", f["time"], 0.0)
            if self.times and t <= self.times[-1]:
                raise ScriptError(f"{where}.time: keyframe times must increase, got {t:g} after {self.times[-1]:g}")
            offs = f.get("offsets", {})
            if not isinstance(offs, dict):
                raise ScriptError(f"{where}.offsets: must be a mapping of actuator (or prefix): [x, y, z]")
            parsed = {}
            for key, v in offs.items():
                if not isinstance(v, list) or len(v) != 3:
                    raise ScriptError(f"{where}.offsets.{key}: must be [x, y, z]")
                parsed[str(key)] = np.array([_number(f"{where}.offsets.{key}", c) for c in v])
            joints = f.get("joints", {})
            if not isinstance(joints, dict):
                raise ScriptError(f"{where}.joints: must be a mapping of joint: position")
            self.joints.append({str(k): _number(f"{where}.joints.{k}", v) for k, v in joints.items()})
            self.times.append(t)
            self.offsets.append(parsed)
        self.duration = _number(f"{source}: duration", data.get("duration", self.times[-1]), 0.0)

    @classmethod
    def load(cls, spec: str) -> "Script":
        """A script file (path) or a packaged script's name (e.g. 'gripper_lift')."""
        import yaml

        path = resolve_script(str(spec))
        try:
            data = yaml.load(path.read_text(), Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
        except (OSError, UnicodeDecodeError) as e:
            raise ScriptError(f"{path}: cannot read controller script: {e}") from None
        except yaml.YAMLError as e:
            raise ScriptError(f"{path}: not valid YAML: {str(e).splitlines()[0]}") from None
        script = cls(data, str(path))
        if not Path(script.scene).is_absolute() and (path.parent / script.scene).is_file():
            script.scene = str(path.parent / script.scene)  # a scene file next to the script
        return script

    def controller(self, model) -> "ScriptedController":
        return ScriptedController(model, self)


def _joint_trajectory(model, script: Script):
    """The script's joint keyframes as (names, times, positions (K, J)), or None without any: each named joint
    at each keyframe, holding its value from the keyframe before (its start position before any)."""
    named = list(dict.fromkeys(k for f in script.joints for k in f))
    if not named:
        return None
    start = {j.name: j.q0 for j in model.joints}
    for f, joints in enumerate(script.joints):
        for name in joints:
            if name not in start:
                raise ScriptError(f"{script.source}: keyframes[{f}].joints.{name}: no joint is named so (joints: "
                                  f"{', '.join(start) or 'none'})")
    rows, cur = [], [start[n] for n in named]
    for joints in script.joints:
        cur = [joints.get(n, c) for n, c in zip(named, cur)]
        rows.append(cur)
    return tuple(named), np.array(script.times), np.array(rows, dtype=np.float64)


def _matches(key: str, name: str) -> bool:
    return name == key or name.startswith(key + "/")


class ScriptedController:
    """A script bound to a model: targets(t) and the servo's forces, one 3-vector per actuator (scene order)."""

    def __init__(self, model, script: Script):
        self.script = script
        self.actuators = tuple(a.name for a in model.actuators)
        self.trajectory = _joint_trajectory(model, script)
        if not self.actuators and self.trajectory is None:
            raise ScriptError(f"{script.source}: scene {model.name!r} has no actuators to drive")
        self.atoms = [np.asarray(a.atoms) for a in model.actuators]
        self.counts = np.array([len(s) for s in self.atoms], dtype=np.float64)
        self.home = np.array([model.x0[s].mean(axis=0) if a.home is None else a.home
                              for s, a in zip(self.atoms, model.actuators)])
        self.gravity = np.asarray(model.gravity, dtype=np.float64)
        self.times = np.array(script.times)
        self.frames = np.zeros((len(script.times), len(self.actuators), 3))  # offset per keyframe, actuator
        prev = np.zeros((len(self.actuators), 3))
        for f, offs in enumerate(script.offsets):
            cur = prev.copy()
            best = np.full(len(self.actuators), -1)
            for key, off in offs.items():
                hit = [a for a, name in enumerate(self.actuators) if _matches(key, name)]
                if not hit:
                    raise ScriptError(f"{script.source}: keyframes[{f}].offsets.{key}: no actuator is named so or "
                                      f"under it (actuators: {', '.join(self.actuators)})")
                for a in hit:
                    if len(key) > best[a]:
                        best[a] = len(key)
                        cur[a] = off
            self.frames[f] = cur
            prev = cur

    def targets(self, t: float) -> np.ndarray:
        """Each actuator's target centroid at simulation time t, (A, 3)."""
        i = int(np.searchsorted(self.times, t, side="right"))
        if i == 0:
            off = self.frames[0]
        elif i == len(self.times):
            off = self.frames[-1]
        else:
            w = (t - self.times[i - 1]) / (self.times[i] - self.times[i - 1])
            off = (1.0 - w) * self.frames[i - 1] + w * self.frames[i]
        return self.home + off

    def forces(self, t: float, positions: np.ndarray, velocities: np.ndarray) -> np.ndarray:
        """The servo: (A, 3) total forces from the actuators' centroids and mean velocities, (A, 3) each."""
        s = self.script
        a = s.kp * (self.targets(t) - positions) - s.kd * velocities - self.gravity
        norm = np.linalg.norm(a, axis=1, keepdims=True)
        a = a * np.minimum(1.0, s.max_accel / np.maximum(norm, 1e-300))
        return a * self.counts[:, None]

    def forces_from_atoms(self, t: float, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The servo from every atom's position and velocity (N, 3), e.g. a decoded ~/cloud."""
        p = np.array([x[s].mean(axis=0) for s in self.atoms])
        q = np.array([v[s].mean(axis=0) for s in self.atoms])
        return self.forces(t, p, q)

    def __call__(self, obs) -> np.ndarray:
        """Env's policy form: an Observation of self.actuators (Env(..., observe=controller.actuators))."""
        return self.forces(obs.time, obs.positions, obs.velocities)


class ScriptedRun:
    """Steps a World with a scripted controller in the loop: forces set every control period, held between."""

    def __init__(self, world, controller: ScriptedController, on_command=None):
        self.world = world
        self.controller = controller
        self.period = max(1, int(round(controller.script.control_dt / world.dt)))
        self.on_command = on_command  # called with each (A, 3) force command (e.g. to record it)
        self.on_trajectory = None  # called with the joint trajectory (names, times, positions) when it starts
        self._joints_started = False
        # commands fall on whole control periods counted from step 0, so a saved run continued from its
        # scene (which holds the last command) commands at the steps the whole run would have
        self._next = -(-world.state.step // self.period) * self.period

    def start_joints(self) -> None:
        """Hand the script's joint trajectory to the robot's motors (times from the scene's start), once."""
        tr = self.controller.trajectory
        if tr is None or self._joints_started:
            return
        from atom_previz.control.joints import follow

        names, times, positions = tr
        w = self.world
        follow(w.motors, names, times, positions, None, w.state.time, w.model.start_time)
        self._joints_started = True
        if self.on_trajectory is not None:
            self.on_trajectory(names, times, positions)

    def step(self, n: int) -> None:
        w = self.world
        self.start_joints()
        end = w.state.step + n
        if not self.controller.actuators:
            w.step(n)
            return
        while w.state.step < end:
            if w.state.step >= self._next:
                st = w.state
                f = self.controller.forces_from_atoms(st.time, st.x, st.v)
                w.control.set_actuators(w.model.actuators, f)
                if self.on_command is not None:
                    self.on_command(f)
                self._next = w.state.step + self.period
            w.step(min(end, self._next) - w.state.step)
