"""The node's clockwork, pure Python (tested without ROS): an absolute schedule
of simulation steps against wall time, and the achieved real-time factor."""
from __future__ import annotations

import math
from collections import deque


class Schedule:
    """Step `anchor_step + floor((now - anchor_wall) * rtf / dt)` is due at wall time `now`.

    Due steps are computed from the anchor, never by adding up tick periods, so no
    drift accumulates however irregular the ticks. When the simulation cannot keep
    up, `settle` moves the anchor to now: the backlog is dropped, not queued.
    real_time_factor 0 = as fast as possible (no step is ever "due": run within the budget).
    """

    def __init__(self, dt: float, real_time_factor: float, now: float, step: int = 0):
        self.dt = float(dt)
        self.rtf = float(real_time_factor)
        self.anchor(now, step)

    def anchor(self, now: float, step: int) -> None:
        self.anchor_wall = float(now)
        self.anchor_step = int(step)

    def set_rate(self, real_time_factor: float, now: float, step: int) -> None:
        self.rtf = float(real_time_factor)
        self.anchor(now, step)

    def target(self, now: float) -> float:
        """The step the simulation should have reached at `now` (inf when as fast as possible)."""
        if self.rtf <= 0:
            return math.inf
        return self.anchor_step + math.floor((now - self.anchor_wall) * self.rtf / self.dt + 1e-9)

    def settle(self, now: float, step: int, slack_steps: int) -> bool:
        """After stepping: if more than `slack_steps` are still due, drop the backlog. True if dropped."""
        if self.rtf > 0 and self.target(now) - step > slack_steps:
            self.anchor(now, step)
            return True
        return False


class RateMeter:
    """Achieved real-time factor: simulation time over wall time in a sliding window."""

    def __init__(self, window: float = 2.0):
        self.window = float(window)
        self.samples: deque = deque()

    def reset(self, now: float, sim_time: float) -> None:
        self.samples.clear()
        self.samples.append((now, sim_time))

    def add(self, now: float, sim_time: float) -> None:
        s = self.samples
        s.append((now, sim_time))
        while len(s) > 2 and now - s[1][0] >= self.window:
            s.popleft()

    def value(self) -> float:
        s = self.samples
        if len(s) < 2 or s[-1][0] <= s[0][0]:
            return float("nan")
        return (s[-1][1] - s[0][1]) / (s[-1][0] - s[0][0])
