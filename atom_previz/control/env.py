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
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from atom_previz.engine import Model, World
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

    def step(self, forces) -> Observation:
        """Hold one total force per actuator (A, 3) for one control period; return the observation."""
        self.world.control.set_actuators(self.actuators, forces)
        self.world.step(self.substeps)
        return self.observe()
