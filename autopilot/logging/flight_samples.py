"""The samples a flight log is written from, taken at every navigation tick.

Logging must cost the vehicle little (the whole navigation tick takes tens of
microseconds), so a tick copies the flight stack's packed state into one preallocated
row (``SampleBuffer.take``: the estimator's row, the control row, the PIDA state and
gains, the sensors' latest readings, the trajectory setpoint row: six array copies) and
records the few slower things (vehicle status on change, battery, sticks, guidance and
vision fixes) as tuples when they change or fall due. The topics are built from a block
of rows at once when the log is flushed (``autopilot.logging.topic_builders``).

Row layout (``COL_*``): simulated time (s), then the packed arrays, their layouts those
of the code that steps them (``autopilot.estimation.complementary.PACKED_*``,
``autopilot.control.attitude_altitude.CTL_*``, ``autopilot.control.pida.STATE_FIELDS`` /
``GAIN_FIELDS``, ``sim.sensors.READING_*``, ``autopilot.control.position.SP_*``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from autopilot.control.attitude_altitude import CONTROL_SIZE
from autopilot.control.position import SP_SIZE
from autopilot.estimation.complementary import PACKED_SIZE

if TYPE_CHECKING:
    from autopilot.vehicle.vehicle import Vehicle

#: Readings rows of one vehicle (gyro, accel, mag, baro, GPS position, GPS velocity) x 3.
READINGS_SIZE = 18
COL_TIME = 0
COL_EST = 1
COL_CTL = COL_EST + PACKED_SIZE
COL_PIDA = COL_CTL + CONTROL_SIZE
COL_GAINS = COL_PIDA + 4 * 5
COL_READINGS = COL_GAINS + 4 * 8
COL_SP = COL_READINGS + READINGS_SIZE
ROW_SIZE = COL_SP + SP_SIZE
#: Rows of the stage a tick writes into (one second of navigation ticks).
STAGE_ROWS = 50


class SampleBuffer:
    """Rows of navigation-tick samples of one vehicle, ``capacity`` at most between two
    ``drain`` calls (see module docstring), and the slow samples beside them."""

    def __init__(self, vehicle: Vehicle, capacity: int) -> None:
        """``capacity``: rows, rounded up to whole stages (``STAGE_ROWS``)."""
        self.vehicle = vehicle
        capacity = -(-capacity // STAGE_ROWS) * STAGE_ROWS
        self.rows = np.zeros((capacity, ROW_SIZE))
        self.capacity = capacity
        # A tick writes into a small stage that stays in the processor's cache (a row of
        # the large buffer, written once a block, would be fetched from memory first),
        # and a full stage goes into the buffer in one sequential copy.
        self._stage = np.zeros((STAGE_ROWS, ROW_SIZE))
        # Each stage row's packed part as a view made once (indexing a list is cheaper
        # than slicing the array); the times go into a list, set into the rows at drain.
        self._stage_tails = [row[COL_EST:] for row in self._stage]
        self._staged = 0
        self._times: list[float] = []
        #: Rows taken since the last drain.
        self.n = 0
        #: Navigation ticks sampled since the log started (the index of the next row).
        self.tick = 0
        #: Slow samples since the last drain, by topic: lists of tuples.
        self.slow: dict[str, list[tuple]] = {}
        self._bind()

    def _bind(self) -> None:
        """The flight stack's arrays that each tick copies (they are updated in place)."""
        core = self.vehicle.core
        self._loop = core.loop
        c = core.controllers
        self._sources = (
            core.loop.estimator.rows[0, :PACKED_SIZE],
            c.rows[0],
            c.pida_state[0].reshape(-1),
            c.pida_gains[0].reshape(-1),
            core.world.readings[0].reshape(-1),
            core.setpoint_row[0],
        )

    def take(self) -> float:
        """Copy this navigation tick's state into the next row; the tick's time (s)."""
        staged = self._staged
        t = self._loop.time_s
        self._times.append(t)
        np.concatenate(self._sources, out=self._stage_tails[staged])
        staged += 1
        if staged == STAGE_ROWS:
            stored = self.n + 1 - staged
            self.rows[stored : stored + staged] = self._stage
            staged = 0
        self._staged = staged
        self.n += 1
        self.tick += 1
        return t

    def add(self, topic: str, sample: tuple) -> None:
        """A slow sample of ``topic``."""
        samples = self.slow.get(topic)
        if samples is None:
            self.slow[topic] = samples = []
        samples.append(sample)

    def drain(self) -> tuple[np.ndarray, int, dict[str, list[tuple]]]:
        """The rows taken since the last drain (a view: read them before the next
        ``take``), the tick index of the first, and the slow samples; the buffer starts
        empty."""
        n, staged = self.n, self._staged
        if staged:
            self.rows[n - staged : n] = self._stage[:staged]
        rows, first = self.rows[:n], self.tick - n
        rows[:, COL_TIME] = self._times
        self._times = []
        slow, self.slow = self.slow, {}
        self.n = self._staged = 0
        return rows, first, slow
