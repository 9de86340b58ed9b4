"""Lockstep scheduler: simulated time drives every loop; the wall clock only paces it.

Each physics step (``physics_hz``, 500 Hz) runs, in registration order, every task whose
rate divides into it (navigation 50 Hz, control 250 Hz, physics 500 Hz, MAVLink ...). No
step is ever skipped: when the machine cannot keep up with ``speed_factor`` the simulation
simply runs slower than asked, and ``achieved_speed_factor`` says by how much. When it is
ahead, it waits for the wall clock inside ``wait``, which the vehicle uses to block on its
sockets, so commands are answered while the simulation is idle.

A task may also say how to run itself for several steps at once (``batch``): where its
runs in consecutive steps follow each other with no other task and no pacing between,
``run`` calls that once for all of them, which is the same as the separate calls.

This is the only place that reads the wall clock for the simulation's sake.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

#: Falling this far behind the requested pace re-anchors the pacing instead of sprinting to
#: catch up (s of wall time).
MAX_LAG_S = 0.25
#: Longest cycle of task phases kept as a table (physics steps); beyond it, each step
#: checks every task.
MAX_CYCLE_STEPS = 1000


@dataclass
class _Task:
    name: str
    every: int  # physics steps
    fn: Callable[[], None]
    batch: Callable[[int], None] | None = None  # fn for n steps at once


class LockstepScheduler:
    """Runs registered tasks at fixed rates of simulated time (see module docstring)."""

    def __init__(
        self,
        physics_hz: float,
        speed_factor: float = 1.0,
        wait: Callable[[float], None] | None = None,
        pace_every: int = 2,
    ) -> None:
        if not speed_factor > 0:
            raise ValueError("speed factor must be positive")
        self.physics_hz = physics_hz
        self.dt = 1.0 / physics_hz
        self.speed_factor = speed_factor
        self.wait = wait or time.sleep
        self.pace_every = pace_every
        self.tasks: list[_Task] = []
        #: Per step of the task cycle, the tasks due in it (None: check every task).
        self._due_table: list[tuple[_Task, ...]] | None = [()]
        #: Per step of the task cycle: the task whose runs from it on follow each other and
        #: can be batched, and over how many steps (None: none).
        self._runs: list[tuple[_Task, int] | None] = [None]
        self.step_count = 0
        self._anchor_wall: float | None = None
        self._anchor_sim = 0.0
        self._start_wall: float | None = None
        self._window_wall = time.monotonic()
        self._window_sim = 0.0
        self._recent_factor = speed_factor  # until the first measurement

    def every(
        self,
        name: str,
        rate_hz: float,
        fn: Callable[[], None],
        batch: Callable[[int], None] | None = None,
    ) -> None:
        """Run ``fn`` at ``rate_hz`` of simulated time; the rate must divide physics_hz.

        ``batch(n)``, if given, does what ``n`` calls of ``fn`` in a row do.
        """
        self.tasks.append(_Task(name, self._steps_per_run(name, rate_hz), fn, batch))
        self._plan()

    def set_rate(self, name: str, rate_hz: float) -> None:
        """Run task ``name`` at ``rate_hz`` of simulated time from the next step on (the rate
        must divide physics_hz)."""
        task = next(t for t in self.tasks if t.name == name)
        every = self._steps_per_run(name, rate_hz)
        if every != task.every:
            task.every = every
            self._plan()

    def rate_hz(self, name: str) -> float:
        """The rate task ``name`` runs at, Hz of simulated time."""
        return self.physics_hz / next(t for t in self.tasks if t.name == name).every

    def _steps_per_run(self, name: str, rate_hz: float) -> int:
        n = round(self.physics_hz / rate_hz)
        if n < 1 or not math.isclose(n * rate_hz, self.physics_hz, rel_tol=1e-9):
            raise ValueError(f"{name}: {rate_hz} Hz does not divide {self.physics_hz} Hz")
        return n

    def _plan(self) -> None:
        """The tables of which tasks run in each step of the cycle, and what is batched."""
        cycle = math.lcm(self.pace_every, *(task.every for task in self.tasks))
        if cycle > MAX_CYCLE_STEPS:
            self._due_table = None
            self._runs = [None]
            return
        table = [tuple(t for t in self.tasks if k % t.every == 0) for k in range(cycle)]
        self._due_table = table
        self._runs = [self._run_from(table, k) for k in range(cycle)]

    def _run_from(self, table: list[tuple[_Task, ...]], k: int) -> tuple[_Task, int] | None:
        """The batchable run that starts with the last task of step ``k`` of the cycle: it
        goes on through steps whose first task it is, until another task runs after it
        in a step or a pacing point comes."""
        due = table[k]
        last = due[-1] if due else None
        if last is None or last.batch is None:
            return None
        steps = 1
        while (k + steps) % self.pace_every != 0:
            after = table[(k + steps) % len(table)]
            if not after or after[0] is not last:
                break
            steps += 1
            if len(after) > 1:
                break
        return (last, steps) if steps > 1 else None

    @property
    def sim_time_s(self) -> float:
        return self.step_count * self.dt

    @property
    def achieved_speed_factor(self) -> float:
        """Simulated seconds per wall second since the first step."""
        if self._start_wall is None:
            return 0.0
        wall = time.monotonic() - self._start_wall
        return self.sim_time_s / wall if wall > 0 else 0.0

    @property
    def recent_speed_factor(self) -> float:
        """Simulated seconds per wall second over the last fifth of a wall second."""
        return self._recent_factor

    def _measure(self, now: float) -> None:
        if now - self._window_wall >= 0.2:
            sim = self.sim_time_s
            self._recent_factor = (sim - self._window_sim) / (now - self._window_wall)
            self._window_wall, self._window_sim = now, sim

    def step(self) -> None:
        """One physics step with every task due in it, then pace against the wall clock."""
        if self._start_wall is None:
            self._start_wall = self._anchor_wall = time.monotonic()
        k = self.step_count
        table = self._due_table
        if table is not None:
            for task in table[k % len(table)]:
                task.fn()
        else:
            for task in self.tasks:
                if k % task.every == 0:
                    task.fn()
        self.step_count = k + 1
        if self.step_count % self.pace_every == 0:
            self._pace()

    def _pace(self) -> None:
        target = self._anchor_wall + (self.sim_time_s - self._anchor_sim) / self.speed_factor
        now = time.monotonic()
        self._measure(now)
        if now - target > MAX_LAG_S:
            self._anchor_wall, self._anchor_sim = now, self.sim_time_s
            target = now
        self.wait(max(target - now, 0.0))

    def run(self, keep_going: Callable[[], bool], until_s: float = math.inf) -> None:
        while keep_going() and self.sim_time_s < until_s:
            runs = self._runs
            run = runs[self.step_count % len(runs)]
            if run is not None and self._start_wall is not None:
                steps = run[1]
                if until_s != math.inf:
                    # Not beyond until_s: the steps left before it.
                    steps = min(steps, math.ceil(until_s / self.dt - 1e-9) - self.step_count)
                if steps > 1:
                    self._step_run(run[0], steps)
                    continue
            self.step()

    def _step_run(self, joined: _Task, steps: int) -> None:
        """``steps`` steps whose runs of ``joined`` follow each other: that task batched."""
        table = self._due_table
        k = self.step_count
        for task in table[k % len(table)][:-1]:
            task.fn()
        joined.batch(steps)
        for task in table[(k + steps - 1) % len(table)][1:]:
            task.fn()
        self.step_count = k + steps
        if self.step_count % self.pace_every == 0:
            self._pace()
