"""Env: the in-process controller API (no ROS): actuator forces in, observations out.

    env = Env(load_scene("pusher"), observe=["hand", "puck"], control_dt=0.05)
    obs = env.reset()
    while obs.time < 20:
        obs = env.step(policy(obs))       # one force 3-vector per actuator, scene order

A controller only writes forces (through the World's Control); it never touches
the state. Observations are the centroid positions and velocities of named
atom sets (components or actuators); `env.poses()` gives every component's pose
(centroid and rotation from its initial atoms, engine/poses.py), what the node
publishes on ~/poses:

    p, R = env.poses().pose("gripper/finger_left")

A robot's joints (a scene with a `urdf:` component) are read and commanded by name:

    env.command_joints(["elbow_joint"], position=[1.3])     # or velocity=..., effort=...
    env.follow(["elbow_joint"], [1.0, 2.0], [[1.3], [0.8]])  # a trajectory, seconds from now
    env.joints().position("elbow_joint")
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from atom_previz.control.joints import follow, set_joints
from atom_previz.engine import Model, World
from atom_previz.engine.joints import JointReader
from atom_previz.engine.poses import Poses, component_poses


@dataclass
class Observation:
    time: float
    names: tuple
    positions: np.ndarray  # (S, 3) centroid of each observed atom set
    velocities: np.ndarray  # (S, 3) mean velocity of each observed atom set

    def position(self, name: str) -> np.ndarray:
        return self.positions[self.names.index(name)]

    def velocity(self, name: str) -> np.ndarray:
        return self.velocities[self.names.index(name)]


def atom_sets(model: Model, names) -> list[np.ndarray]:
    """Atom indices of each named component or actuator."""
    out = []
    for name in names:
        try:
            c = model.component(name)
            out.append(np.arange(c.start, c.stop))
        except KeyError:
            try:
                out.append(np.asarray(model.actuator(name).atoms))
            except KeyError:
                known = [c.name for c in model.components] + [a.name for a in model.actuators]
                raise KeyError(f"{name!r} is not a component or actuator (have: {', '.join(known)})") from None
    return out


def centroids(x: np.ndarray, v: np.ndarray, sets) -> tuple[np.ndarray, np.ndarray]:
    return (np.array([x[s].mean(axis=0) for s in sets]), np.array([v[s].mean(axis=0) for s in sets]))


@dataclass
class JointReading:
    """A robot's joints at one time: names, positions (rad or m), velocities and motor efforts, in one order."""

    names: tuple
    positions: np.ndarray
    velocities: np.ndarray
    efforts: np.ndarray

    def position(self, name: str) -> float:
        return float(self.positions[self.names.index(name)])


class Env:
    """A World stepped in control periods of control_dt with actuator forces held in between."""

    def __init__(self, model: Model, observe=None, control_dt: float = 0.05, integrator=None, dt=None):
        self.world = World(model, integrator=integrator, dt=dt)
        self.model = self.world.model
        self.names = tuple(observe if observe is not None else [c.name for c in self.model.components])
        self._sets = atom_sets(self.model, self.names)
        self.substeps = max(1, int(round(control_dt / self.model.dt)))
        self.control_dt = self.substeps * self.model.dt
        self.actuators = self.model.actuators
        self._reader = None

    def observe(self) -> Observation:
        st = self.world.state
        p, v = centroids(st.x, st.v, self._sets)
        return Observation(st.time, self.names, p, v)

    def poses(self) -> Poses:
        """Every component's centroid and rotation (Kabsch, from the scene's initial atoms), in scene order."""
        return component_poses(self.model, self.world.state.x)

    def reset(self, x=None, v=None) -> Observation:
        self.world.reset()
        if x is not None or v is not None:
            self.world.set_state(self.model.x0 if x is None else x, self.model.v0 if v is None else v)
        self.world.control.clear()
        return self.observe()

    def step(self, forces=None) -> Observation:
        """Hold one total force per actuator (A, 3) for one control period (None: those held); return the
        observation."""
        if forces is not None:
            self.world.control.set_actuators(self.actuators, forces)
        self.world.step(self.substeps)
        return self.observe()

    # --- a robot's joints (scenes with a urdf: component) -----------------------------
    def joints(self) -> JointReading:
        """Every moving joint's name, position and rate read from the atoms now (engine/joints.py), and its
        motor's effort over the last step."""
        if self._reader is None:
            self._reader = JointReader.of(self.model)
        st = self.world.state
        efforts = np.zeros(len(self._reader.names)) if st.efforts is None else st.efforts.copy()
        return JointReading(tuple(self._reader.names), self._reader.positions(st.x),
                            self._reader.velocities(st.x, st.v), efforts)

    def command_joints(self, names, position=(), velocity=(), effort=()) -> list[str]:
        """Command joints by name with exactly one of position, velocity or effort, as ~/joint_commands takes
        them (control/joints.set_joints); returns the names clamped to their limits."""
        return set_joints(self.world.motors, names, position, velocity, effort)

    def follow(self, names, times, positions, velocities=None) -> None:
        """Run a joint trajectory from now: points `times` s ahead (as ~/joint_trajectory takes them)."""
        follow(self.world.motors, names, times, positions, velocities, self.world.state.time)
