"""The join of the world and the flight stack's inner loops, for one vehicle or thousands.

``ClosedLoop`` holds N simulated vehicles (``sim.vehicles.SimulatedVehicles``), their
estimators (``autopilot.estimation.Estimator``, or none: the controllers read the truth)
and their controllers (``autopilot.control.controllers.VehicleControllers``), and
``advance`` flies them through the compiled closed-loop step (``step.fly_steps``). What
sets the controllers' setpoints between two calls is the caller's: the ``pida-sitl``
flight stack at 50 Hz, a scenario's setpoint schedule, the tuner.

Simulated time is ``k * physics_dt``; the control loops run on every ``control_every``-th
step. A run cut into calls anywhere is the same flight, bit for bit.

A large batch flies in parts, one per thread (the compiled step releases the GIL), each a
slice of the vehicles reading its rows of the batch's noise: the same flight, bit for
bit, however many parts it is cut into.
"""

from __future__ import annotations

import itertools
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from autopilot.closed_loop.step import (
    CURSOR_LOG,
    LOG_WIDTH,
    OPT_ALL_ROWS,
    OPT_CONTROL_EVERY,
    OPT_DT,
    OPT_FIRST_ROW,
    OPT_GPS_OK,
    OPT_IDEAL,
    OPT_SIZE,
    fly_schedule,
    fly_steps,
    write_log_row,
)
from autopilot.control.controllers import VehicleControllers
from autopilot.estimation.complementary import (
    PACKED_SIZE,
    Estimator,
    VehicleEstimate,
    estimate_from_truth,
)
from sim.vehicles import SimulatedVehicles

#: Vehicle-steps whose noise is drawn at once (a few MB of random numbers).
CHUNK_VEHICLE_STEPS = 1 << 18

#: The fewest vehicles worth a thread of their own.
VEHICLES_PER_THREAD = 64

_NO_LOG = np.zeros((1, 0, LOG_WIDTH))
_NO_ESTIMATOR = (np.zeros((1, PACKED_SIZE)), np.zeros(30))
_POOL: ThreadPoolExecutor | None = None

# Which members of the packed tuples hold a row per vehicle (sliced for a part of the
# batch); the others are shared, read only, but for the sensors' schedules (index 0 of
# ``sensing``), which each part advances in a copy of its own.
_WORLD_ROWS = (0, 1, 2, 3, 4, 5, 7, 8, 9)
_SENSING_ROWS = (1, 2, 4, 5, 6, 7, 8)
_CONTROL_ROWS = (0, 1, 2)


def default_threads(n: int) -> int:
    """Threads for a batch of ``n`` vehicles: one per core, each with at least
    ``VEHICLES_PER_THREAD`` vehicles."""
    return max(1, min(os.cpu_count() or 1, n // VEHICLES_PER_THREAD))


def _pool() -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max_workers=os.cpu_count() or 1,
                                   thread_name_prefix="closed-loop")  # fmt: skip
    return _POOL


def _rows(packed: tuple, per_vehicle: tuple[int, ...], b0: int, b1: int) -> tuple:
    return tuple(a[b0:b1] if i in per_vehicle else a for i, a in enumerate(packed))


class ClosedLoop:
    """N vehicles, their estimators and controllers, flown by one compiled step."""

    def __init__(
        self,
        world: SimulatedVehicles,
        controllers: VehicleControllers,
        estimator: Estimator | None,
        control_every: int,
        threads: int | None = None,
    ) -> None:
        """``threads``: parts the batch flies in (default ``default_threads``)."""
        if controllers.n != world.n or (estimator is not None and estimator.n != world.n):
            raise ValueError("world, estimator and controllers must hold the same vehicles")
        self.world = world
        self.controllers = controllers
        self.estimator = estimator
        self.n = world.n
        self.physics_dt = world.dt
        self.control_every = control_every
        #: Physics steps taken.
        self.k = 0
        self._options = np.zeros(OPT_SIZE)
        self._options[OPT_CONTROL_EVERY] = control_every
        self._options[OPT_DT] = world.dt
        self._options[OPT_IDEAL] = estimator is None
        self._options[OPT_GPS_OK] = world.gps_has_fix
        self._options[OPT_ALL_ROWS] = world.n
        parts = max(1, min(world.n, default_threads(world.n) if threads is None else threads))
        edges = np.linspace(0, world.n, parts + 1).round().astype(int)
        #: The vehicles of each part, ``(first, end)``.
        self.parts = [(int(a), int(b)) for a, b in itertools.pairwise(edges)]
        self._cursors = np.zeros(4, dtype=np.int64)
        c = controllers
        self._control = (c.rows, c.pida_state, c.pida_gains, c.constants,
                         np.ascontiguousarray(c.mixer.inverse_allocation))  # fmt: skip
        self._estimation = (
            _NO_ESTIMATOR if estimator is None else (estimator.rows, estimator.params_vector)
        )
        self._truth: VehicleEstimate | None = None

    @property
    def time_s(self) -> float:
        return self.k * self.physics_dt

    @property
    def estimate(self) -> VehicleEstimate:
        """What the controllers fly on: the estimator's estimate, or the truth without one."""
        if self.estimator is not None:
            return self.estimator.estimate
        if self._truth is None or self._truth.time_s != self.time_s:
            w = self.world
            self._truth = estimate_from_truth(w.state, self.time_s, w.accel)
        return self._truth

    def advance(self, n_steps: int, log: FlightRecorder | None = None) -> None:
        """Fly ``n_steps`` physics steps (log rows into ``log`` on its ticks)."""
        chunk = max(1, CHUNK_VEHICLE_STEPS // self.n)
        end = self.k + n_steps
        while self.k < end:
            steps = min(chunk, end - self.k)
            self._fly(steps, log)

    def _fly(self, n_steps: int, log: FlightRecorder | None) -> None:
        world, sensing = self.world.packed()
        sensor, dist, fault = self.world.draw_noise(self.k, n_steps, self.estimator is not None)
        cursors = self._cursors
        cursors[:3] = 0
        if log is None:
            log_rows, log_every = _NO_LOG, 0
        else:
            log_rows, log_every = log.rows, log.every
            cursors[CURSOR_LOG] = log.count
        noise = (sensor, dist, fault, cursors)
        self._fly_parts(fly_steps, n_steps, world, sensing, noise, (log_rows, log_every))
        self.k += n_steps
        if log is not None:
            log.count = int(cursors[CURSOR_LOG])
        if self.estimator is not None:
            self.estimator.rows_updated()

    def fly_schedule(
        self,
        n_steps: int,
        kind: int,
        rows: np.ndarray,
        every: int,
        log: FlightRecorder | None = None,
    ) -> None:
        """Fly ``n_steps`` physics steps in one compiled call, the controllers' setpoints
        handed over from ``rows`` (``step.SCHEDULE_*`` ``kind``, (T, N, W)) on the steps
        that are multiples of ``every`` from now on: row 0 on the first of them.

        The noise of all the steps is drawn at once: keep ``n_steps * n`` to a few
        ``CHUNK_VEHICLE_STEPS``."""
        world, sensing = self.world.packed()
        sensor, dist, fault = self.world.draw_noise(self.k, n_steps, self.estimator is not None)
        cursors = self._cursors
        cursors[:3] = 0
        log_rows, log_every = (_NO_LOG, 0) if log is None else (log.rows, log.every)
        if log is not None:
            cursors[CURSOR_LOG] = log.count
        c = self.controllers
        first = -(-self.k // every) * every
        plan = (kind, np.ascontiguousarray(rows, dtype=float), every, first,
                c.position.state, c.position_packed)  # fmt: skip
        self._fly_parts(fly_schedule, n_steps, world, sensing, (sensor, dist, fault, cursors),
                        (log_rows, log_every), plan)  # fmt: skip
        self.k += n_steps
        if log is not None:
            log.count = int(cursors[CURSOR_LOG])
        if self.estimator is not None:
            self.estimator.rows_updated()

    def _fly_parts(self, kernel, n_steps, world, sensing, noise, log, plan=None) -> None:
        """``kernel`` (``fly_steps``, or ``fly_schedule`` with ``plan``) over the batch, or
        over each part of it in a thread of its own (module docstring)."""
        args = (self._options, world, sensing, self._estimation, self._control, noise, log)
        if len(self.parts) == 1:
            kernel(self.k, n_steps, *args, *(() if plan is None else (plan,)))
            return
        calls = []
        for b0, b1 in self.parts:
            options = self._options.copy()
            options[OPT_FIRST_ROW] = b0
            part_sensing = _rows(sensing, _SENSING_ROWS, b0, b1)
            part_sensing = (sensing[0].copy(), *part_sensing[1:])
            part_noise = (*noise[:3], noise[3].copy())
            estimation = self._estimation
            if self.estimator is not None:
                estimation = (estimation[0][b0:b1], estimation[1])
            part_log = log if log[1] == 0 else (log[0][b0:b1], log[1])
            part = [options, _rows(world, _WORLD_ROWS, b0, b1), part_sensing, estimation,
                    _rows(self._control, _CONTROL_ROWS, b0, b1), part_noise, part_log]  # fmt: skip
            if plan is not None:
                kind, rows, every, first, position_state, position_gains = plan
                part.append((kind, np.ascontiguousarray(rows[:, b0:b1]), every, first,
                             position_state[b0:b1], position_gains))  # fmt: skip
            calls.append(part)
        pool = _pool()
        futures = [pool.submit(kernel, self.k, n_steps, *part) for part in calls]
        for f in futures:
            f.result()
        # Every part advanced the same schedules and cursors: take the first's.
        sensing[0][:] = calls[0][2][0]
        noise[3][:] = calls[0][5][3]

    def log_now(self, log: FlightRecorder) -> None:
        """One log row at the current step, whatever the log's ticks (the end of a run)."""
        world, _ = self.world.packed()
        write_log_row(world, self._estimation, self._control, self.estimator is None,
                      log.rows, log.count)  # fmt: skip
        log.count += 1


class FlightRecorder:
    """Room for ``capacity`` log rows per vehicle, taken every ``every`` physics steps."""

    def __init__(self, n: int, capacity: int, every: int) -> None:
        self.rows = np.zeros((n, capacity, LOG_WIDTH))
        self.every = every
        self.count = 0
