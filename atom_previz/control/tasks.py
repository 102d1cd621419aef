"""Packaged controller tasks: scene + observation + success measure.

PushTask (scene `pusher`): a rigid 4-atom hand, pushed by one actuator force
(the controller's output, limited to `max_force`), must push a free 4-atom
puck to TARGET on a table (the plane z = 0; damping stands in for friction).
Success: the puck's centroid ends within SUCCESS_RADIUS of the target after
EPISODE_TIME simulated seconds. Score: the final distance (lower is better).
Each seed perturbs the initial hand and puck positions by up to 0.5 in x and y.
"""
from __future__ import annotations

import numpy as np

from atom_previz.engine import load_scene

from .env import Env, Observation

TARGET = np.array([6.0, 4.0, 0.0])
SUCCESS_RADIUS = 1.0
EPISODE_TIME = 20.0
CONTROL_DT = 0.05
MAX_FORCE = 40.0  # total force on the hand; 10 per atom (scene units: acceleration of a unit-mass atom)
OBS_SIZE = 8
ACT_SIZE = 2


def features(puck: np.ndarray, puck_v: np.ndarray, hand: np.ndarray, hand_v: np.ndarray) -> np.ndarray:
    """Policy input: puck relative to hand, target relative to puck, both velocities (x, y only)."""
    return np.concatenate([(puck - hand)[:2] / 5.0, (TARGET - puck)[:2] / 5.0, hand_v[:2] / 2.0, puck_v[:2] / 2.0])


def forces_from_action(action: np.ndarray) -> np.ndarray:
    """Policy output (fx, fy) -> the one actuator's force 3-vector (planar task: fz = 0)."""
    f = np.zeros((1, 3))
    f[0, :2] = np.clip(action, -MAX_FORCE, MAX_FORCE)
    return f


class PushTask:
    def __init__(self, scene: str = "pusher"):
        self.model = load_scene(scene)
        self.env = Env(self.model, observe=["hand", "puck"], control_dt=CONTROL_DT)
        self.steps = int(round(EPISODE_TIME / self.env.control_dt))

    def reset(self, seed: int | None = None) -> Observation:
        x = self.model.x0.copy()
        if seed is not None:
            rng = np.random.default_rng(seed)
            for c in self.model.components:
                x[c.start:c.stop, :2] += rng.uniform(-0.5, 0.5, 2)
        return self.env.reset(x=x)

    @staticmethod
    def features(obs: Observation) -> np.ndarray:
        return features(obs.position("puck"), obs.velocity("puck"), obs.position("hand"), obs.velocity("hand"))

    def distance(self, obs: Observation) -> float:
        return float(np.linalg.norm(obs.position("puck") - TARGET))

    def episode(self, policy, seed: int | None = None) -> dict:
        """Run one episode with policy(features) -> (fx, fy); return score, success and a shaped cost."""
        obs = self.reset(seed)
        dists = []
        for _ in range(self.steps):
            obs = self.env.step(forces_from_action(policy(self.features(obs))))
            dists.append(self.distance(obs))
        final = dists[-1]
        return {"score": final, "success": final < SUCCESS_RADIUS, "cost": final + 0.1 * float(np.mean(dists)),
                "sim_time": obs.time}
