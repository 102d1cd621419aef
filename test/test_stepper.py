"""The sim node's stepper (atom_previz.ros.stepper) without ROS: the guarded entry to the world, the batch on
the stepping thread, its plan, a blow-up, reset."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from atom_previz.engine import SimulationError, World, load_scene
from atom_previz.ros.stepper import LONG_STEP, Stepper

SCENE = """\
name: two
tau: 0.01
atoms: {positions: [[0, 0, 0], [3, 0, 0]], velocities: [[1, 0, 0], [0, 0, 0]]}
collisions: all
"""


@pytest.fixture
def parts(tmp_path):
    path = tmp_path / "two.yaml"
    path.write_text(SCENE)
    world = World(load_scene(str(path)))
    seen = {"batches": [], "faults": []}
    stepper = Stepper(world, threads=1, real_time_factor=1.0, now=0.0,
                      on_batch=lambda w: seen["batches"].append(w.state.step),
                      on_fault=lambda e, kind: seen["faults"].append((str(e), kind)))
    yield stepper, seen
    stepper.shutdown()


def test_the_world_is_reached_only_after_the_batch_in_flight(parts):
    stepper, seen = parts
    with stepper.world() as w:
        step = w.step
        gate = threading.Event()
        w.step = lambda k: (gate.wait(5), step(k))[1]  # a batch that runs until the test lets it
    stepper.start(7)
    time.sleep(0.05)
    assert stepper.in_flight()
    threading.Timer(0.1, gate.set).start()
    with stepper.world() as w:  # waits for the batch, takes its result, then hands over the world
        assert not stepper.in_flight() and w.state.step == 7
    assert seen["batches"] == [7] and stepper.step_cost > 0


def test_a_second_batch_cannot_start_while_one_is_in_flight(parts):
    stepper, _ = parts
    stepper.start(3)
    with pytest.raises(AssertionError, match="in flight"):
        stepper.start(3)
    stepper.join()


def test_the_plan_follows_the_schedule_and_its_limit(parts):
    stepper, _ = parts
    with stepper.world() as w:
        assert stepper.plan(0.0, 0.01, 0.0) == 0  # nothing due at the anchor
        assert stepper.plan(0.0505, 0.01, 0.0) == 1  # the cost unknown: one step to measure it
        stepper.step_cost = 1e-4
        assert stepper.plan(0.0505, 0.01, 0.0) == 5  # five steps due (dt 0.01 at real time)
        assert stepper.plan(0.0505, 0.01, 0.0, limit=2) == 2  # cut at a command expiry or a recorded state
        assert stepper.plan(10.0, 0.01, 0.0) == int(0.8 * 0.01 / 1e-4)  # within 80 % of a tick
        stepper.step_cost = LONG_STEP * 0.01 * 2  # long steps: one batch up to the next publication
        assert stepper.plan(0.0505, 0.01, 0.0505 + 0.03) > 1
        assert w.state.step == 0


def test_a_blow_up_in_a_batch_faults_and_keeps_the_last_good_state(parts):
    stepper, seen = parts
    with stepper.world() as w:
        w.control.force[0] = [1e12, 0.0, 0.0]
    stepper.start(50)
    with stepper.world() as w:
        assert stepper.fault and "blew up" in stepper.fault
        assert seen["faults"] and seen["faults"][0][1] == "blowup" and seen["batches"] == []
        assert np.isfinite(w.state.x).all()
    assert stepper.achieved_rtf(paused=False) == 0.0
    stepper.reset(1.0, 1.0)
    with stepper.world() as w:
        assert not stepper.fault and w.state.step == 0


def test_a_single_step_raises_its_blow_up_too(parts):
    stepper, seen = parts
    with stepper.world() as w:
        w.control.force[0] = [1e12, 0.0, 0.0]
    with pytest.raises(SimulationError):
        for _ in range(50):
            stepper.step_once()
    assert stepper.fault and seen["faults"]


def test_a_backlog_beyond_max_lag_is_dropped_and_counted(parts):
    stepper, _ = parts
    stepper.settle(0.1)  # 10 steps behind: within the slack, caught up later
    assert stepper.drops == 0
    stepper.settle(1.0)  # 100 steps behind: dropped, the schedule restarts from now
    assert stepper.drops == 1 and stepper.schedule.target(1.0) == 0
    assert stepper.achieved_rtf(paused=False) == 0.0  # no simulated time passed in that wall second
