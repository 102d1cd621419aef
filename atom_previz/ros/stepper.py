"""The sim node's stepper: the World, its schedule and the batch of steps in flight on the stepping thread.
Pure Python (no rclpy), so its clockwork is tested without ROS.

Only one thread touches the world at a time: the stepping thread while a batch runs, otherwise the node's
own. Everything outside a batch reaches the world through one guarded entry,

    with stepper.world() as w:     # waits for the batch in flight and takes its result first
        ...

and a batch starts only from `start` (the node's tick), after that entry has been left.
"""
from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager

from atom_previz.engine import SimulationError
from atom_previz.engine.jit import use_threads
from atom_previz.engine.slips import SlipWatch
from atom_previz.ros.schedule import RateMeter, Schedule

RTF_WINDOW = 2.0  # s wall over which the achieved real-time factor is measured
LONG_STEP = 0.2  # a step longer than this share of a tick is long: batches then run to the next publication
MAX_HORIZON = 0.05  # s wall: the longest such batch (commands wait for the batch in flight)
MAX_LAG = 0.25  # s wall the simulation may fall behind its schedule and catch up; beyond, the backlog is dropped


class Stepper:
    """Steps `world` on the stepping thread towards where the schedule says the simulation should be.

    on_batch(world): after a batch stepped, on the thread that takes its result (record, report, commands);
    on_fault(error, kind): a blow-up (kind "blowup") or any other fault the node raises through `fail`."""

    def __init__(self, world, *, threads: int, real_time_factor: float, on_batch, on_fault, now: float):
        self._world = world
        self.threads = threads
        self.on_batch, self.on_fault = on_batch, on_fault
        self.schedule = Schedule(world.dt, real_time_factor, now, world.state.step)
        self.meter = RateMeter(RTF_WINDOW)
        self.meter.reset(now, world.state.time)
        self.step_cost: float | None = None  # s per step (EMA)
        self.fault = ""  # why the simulation stopped ("" while it runs); `reset` clears it
        self.drops = 0  # times the backlog was dropped (the simulation could not keep up)
        # pass-through checks on the stepping thread: at most 1 % of its stepping time plus 1 % of a core (and
        # 0.1 s to start with), so a small scene has every step checked and a big one's real time is not spent
        self.slips = SlipWatch(world, share=0.01, allowance=0.1, per_second=0.01)
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="atom_previz_step",
                                        initializer=use_threads, initargs=(threads,))
        self._batch = None  # (future of the steps in flight, number of steps)
        self.last_batch = (0, 0.0)  # (steps, s of wall time) of the last batch taken

    # --- the guarded entry ------------------------------------------------------------------------
    @contextmanager
    def world(self):
        """The world, once no batch runs: `with stepper.world() as w:`."""
        self.join()
        yield self._world

    def in_flight(self) -> bool:
        """A batch is still stepping."""
        return self._batch is not None and not self._batch[0].done()

    def join(self) -> None:
        """Wait for the batch in flight (if any) and take its result: the world is this thread's again."""
        batch, self._batch = self._batch, None
        if batch is None:
            return
        fut, k = batch
        try:
            elapsed = fut.result()
        except SimulationError as e:
            self.fail(e)
            return
        self.last_batch = (k, elapsed)
        cost = elapsed / k
        self.step_cost = cost if self.step_cost is None else 0.8 * self.step_cost + 0.2 * cost
        self.on_batch(self._world)

    def fail(self, error: Exception, kind: str = "blowup") -> None:
        """Stop stepping (the world stays at its last good state) and tell the node."""
        self.fault = str(error)
        self.on_fault(error, kind)

    # --- the batch ------------------------------------------------------------------------------
    def plan(self, now: float, tick_period: float, next_publication: float, limit: float = math.inf) -> int:
        """How many steps the next batch takes (0: none is due): towards the schedule's target within a budget
        of wall time, at most `limit` (the next command expiry, the next recorded state)."""
        st = self._world.state
        horizon = 0.0  # s of wall time the batch may run ahead of now: a tick's worth of steps by default
        budget = 0.8 * tick_period  # s of wall time the batch may take
        if self.step_cost is not None and self.step_cost > LONG_STEP * tick_period:
            horizon = min(max(0.0, next_publication - now), MAX_HORIZON)  # long steps: one batch to the publication
            behind = self.schedule.rtf > 0 and self.schedule.target(now) > st.step  # (as fast as possible: never)
            budget = MAX_HORIZON if behind else max(budget, horizon)  # behind: catch up in the longest batches
        target = self.schedule.target(now + horizon)
        if st.step >= target:
            return 0
        k = 1 if self.step_cost is None else int(max(1, min(target - st.step, budget / self.step_cost)))
        return int(max(1, min(k, limit)))

    def start(self, k: int) -> None:
        """Start `k` steps on the stepping thread (the caller has left `world()`; `join` takes the result)."""
        assert self._batch is None, "a batch is in flight"
        self._batch = (self._pool.submit(self._run, k), k)

    def _run(self, k: int) -> float:
        t0 = time.perf_counter()
        self.slips.advance(self._world.step, k)  # checked for pass-throughs as it steps (engine/slips.py)
        return time.perf_counter() - t0

    def step_once(self) -> None:
        """One step on this thread (paused single-stepping); a blow-up faults as in a batch and is raised."""
        self.join()
        try:
            self.slips.advance(self._world.step, 1)
        except SimulationError as e:
            self.fail(e)
            raise

    def settle(self, now: float) -> None:
        """After stepping: drop the backlog when the simulation fell more than MAX_LAG wall seconds behind (a late
        tick is caught up over the next ticks); feed the real-time-factor meter."""
        st = self._world.state
        if self.schedule.settle(now, st.step, slack_steps=max(1, int(self.schedule.rtf * MAX_LAG / self._world.dt))):
            self.drops += 1
        self.meter.add(now, st.time)

    def anchor(self, now: float, real_time_factor: float) -> None:
        """Restart the absolute schedule (and the real-time-factor window) from the current step at `now`."""
        st = self._world.state
        self.schedule.set_rate(real_time_factor, now, st.step)
        self.meter.reset(now, st.time)

    def achieved_rtf(self, paused: bool) -> float:
        return 0.0 if paused or self.fault else self.meter.value()

    def reset(self, now: float, real_time_factor: float) -> None:
        """Back to the scene's start: the world, the slip watch, the fault, the schedule."""
        self.join()
        self._world.reset()
        self.slips.restart()
        self.fault = ""
        self.anchor(now, real_time_factor)

    def stepping_threads(self) -> int:
        """The threads numba uses on the stepping thread (parameter `threads`)."""
        import numba

        self.join()
        return self._pool.submit(numba.get_num_threads).result()

    def shutdown(self) -> None:
        self.join()
        self._pool.shutdown(wait=True)
