"""The node's clockwork (atom_previz.ros.schedule) with a fake wall clock: no ROS, no sleeping."""
import math

import numpy as np

from atom_previz.ros.schedule import RateMeter, Schedule


def test_due_steps_follow_the_anchor_without_drift():
    s = Schedule(dt=0.01, real_time_factor=1.0, now=100.0)
    rng = np.random.default_rng(1)
    now, step = 100.0, 0
    for _ in range(10_000):  # irregular ticks around 10 ms
        now += 0.01 * rng.uniform(0.3, 1.7)
        step = s.target(now)  # a simulation that keeps up takes exactly the due steps
        assert not s.settle(now, step, slack_steps=1)
    assert step == math.floor((now - 100.0) / 0.01 + 1e-9)  # ~ 10,000 ticks later, not one step off


def test_real_time_factor_and_as_fast_as_possible():
    s = Schedule(dt=0.01, real_time_factor=0.5, now=0.0)
    assert s.target(1.0) == 50
    s.set_rate(2.0, now=1.0, step=50)
    assert s.target(2.0) == 250
    s.set_rate(0.0, now=2.0, step=250)
    assert s.target(3.0) == math.inf
    assert not s.settle(3.0, 260, slack_steps=1)


def test_falling_behind_drops_the_backlog():
    s = Schedule(dt=0.01, real_time_factor=1.0, now=0.0)
    # a slow simulation: 3 steps per 10 ms tick instead of 1... i.e. here 1 step per 30 ms
    step = 0
    for i in range(1, 101):
        now = 0.03 * i
        step += 1
        s.settle(now, step, slack_steps=1)
        assert s.target(now) - step <= 1  # never more than a tick of work queued
    assert step == 100


def test_a_late_tick_is_caught_up_not_dropped():
    """The node's slack (MAX_LAG of wall time): one tick 60 ms late (a big publication) costs no
    simulated time when the simulation is fast enough to catch up (here 3 steps per 10 ms tick)."""
    from atom_previz.ros.stepper import MAX_LAG

    dt = 0.01
    s = Schedule(dt=dt, real_time_factor=1.0, now=0.0)
    slack = max(1, int(1.0 * MAX_LAG / dt))
    step, now, dropped = 0, 0.0, 0
    for i in range(1, 201):
        now += 0.07 if i == 50 else 0.01
        step = min(s.target(now), step + 3)  # at most 3 steps per tick
        dropped += s.settle(now, step, slack_steps=slack)
    assert dropped == 0
    assert step == s.target(now) == math.floor(now / dt + 1e-9)  # caught up: no simulated time lost
    # with a one-step slack the same hiccup would have dropped steps for good
    s = Schedule(dt=dt, real_time_factor=1.0, now=0.0)
    step, now = 0, 0.0
    for i in range(1, 201):
        now += 0.07 if i == 50 else 0.01
        step = min(s.target(now), step + 3)
        s.settle(now, step, slack_steps=1)
    assert step < math.floor(now / dt + 1e-9) - 3


def test_rate_meter():
    m = RateMeter(window=2.0)
    m.reset(0.0, 0.0)
    assert math.isnan(m.value())
    for i in range(1, 101):
        m.add(0.1 * i, 0.05 * i)  # half real time
    assert abs(m.value() - 0.5) < 1e-9
    assert m.samples[-1][0] - m.samples[0][0] <= 2.0 + 0.1 + 1e-9  # a sliding window
