"""Random numbers of a vehicle's own: each vehicle of a batch draws from its own seed.

A batch's noise arrays hold, for each draw of the flight (a sensor's sample, a step's gusts
and torque, a faulty sensor's garbage), a block of N rows of that draw's width, one row
per vehicle (``sim.sensors.noise_offsets``, ``sim.disturbance.step_draws``,
``sim.sensors.fault_noise_bases``). ``VehicleNoise`` fills each vehicle's rows of every
block, in the blocks' order, from that vehicle's own generators, so that what a vehicle
draws depends on its seed alone and not on the batch it flies in or its place in it:
a campaign's run is the same flight whichever chunk it flies in.

The blocks' widths follow the kernels that consume them: ``noise_blocks`` steps a copy of
the sensors' schedules exactly as the closed-loop step does.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from common.compiled import kernel
from sim.sensor_failures import GARBAGE_DRAWS, SENSOR_READING
from sim.sensors import schedule_due

#: The streams of a vehicle: sensor noise, disturbances, garbage of faulty sensors.
SENSOR_STREAM, DISTURBANCE_STREAM, FAULT_STREAM = range(3)
#: Widths of a sensor sample's draws, in ``noise_offsets``'s order, and whose sample each is.
READING_WIDTH = np.array([3, 3, 3, 1, 2, 1, 3], dtype=np.int64)
READING_SENSOR = np.array([0, 0, 1, 2, 3, 3, 3], dtype=np.int64)
#: A faulty GPS's garbage: north, east, up, then the velocity (``_corrupt_gps``).
_GPS_GARBAGE_WIDTHS = np.array([1, 1, 1, 3], dtype=np.int64)


@kernel
def noise_blocks(sched, k0, n_steps, dt, flags, garbage):  # pragma: no cover - compiled
    """Widths of the sensor-noise and fault-noise blocks the ends of physics steps
    ``k0 .. k0 + n_steps - 1`` draw, in order (``sched`` is read, not advanced)."""
    s = sched.copy()
    due = np.zeros(4, dtype=np.bool_)
    sensor_w = np.empty(7 * n_steps, dtype=np.int64)
    fault_w = np.empty(8 * n_steps, dtype=np.int64)
    ns = nf = 0
    for k in range(k0 + 1, k0 + n_steps + 1):
        t_us = np.rint(k * dt * 1e6)
        any_due = False
        for i in range(4):
            due[i] = schedule_due(s[i], t_us)
            any_due = any_due or due[i]
        if not any_due:
            continue
        for i in range(7):
            if due[READING_SENSOR[i]] and flags[i]:
                sensor_w[ns] = READING_WIDTH[i]
                ns += 1
        for sensor in range(5):
            if garbage[sensor] and due[SENSOR_READING[sensor]]:
                if sensor == 4:
                    for w in _GPS_GARBAGE_WIDTHS:
                        fault_w[nf] = w
                        nf += 1
                else:
                    fault_w[nf] = GARBAGE_DRAWS[sensor]
                    nf += 1
    return sensor_w[:ns], fault_w[:nf]


def disturbance_blocks(k0: int, n_steps: int, dt: float, torque_from_s: float | None,
                       gusty: bool) -> np.ndarray:  # fmt: skip
    """Widths of the disturbance blocks of steps ``k0 .. k0 + n_steps - 1``: the torque's
    (1) from ``torque_from_s`` (None: never), then the gusts' (3), each step."""
    steps = np.arange(k0, k0 + n_steps)
    torque = np.zeros(n_steps, dtype=bool) if torque_from_s is None else steps * dt >= torque_from_s
    widths = np.stack((np.where(torque, 1, 0), np.full(n_steps, 3 if gusty else 0)), axis=1)
    w = widths.ravel()
    return w[w > 0]


class VehicleNoise:
    """Each vehicle's generators, and the batch noise arrays filled from them (module
    docstring). ``seeds``: one per vehicle."""

    def __init__(self, seeds: Sequence[int]) -> None:
        self.n = len(seeds)
        self.seeds = [int(seed) for seed in seeds]
        self._generators: dict[int, list[np.random.Generator]] = {}

    def generators(self, stream: int) -> list[np.random.Generator]:
        """Each vehicle's generator of ``stream`` (made when first drawn from)."""
        found = self._generators.get(stream)
        if found is None:
            found = self._generators[stream] = [
                np.random.default_rng(np.random.SeedSequence([seed, stream])) for seed in self.seeds
            ]
        return found

    def draw(self, stream: int, widths: np.ndarray) -> np.ndarray:
        """A batch noise array of blocks ``widths``, each vehicle's rows from its own
        ``stream`` (its draws in the blocks' order)."""
        w = np.asarray(widths, dtype=np.int64)
        per_vehicle = int(w.sum())
        out = np.empty(self.n * per_vehicle)
        if per_vehicle == 0:
            return out
        draws = np.empty((self.n, per_vehicle))
        for b, generator in enumerate(self.generators(stream)):
            generator.standard_normal(out=draws[b])
        starts = np.concatenate(([0], np.cumsum(self.n * w)[:-1]))
        within = np.arange(per_vehicle) - np.repeat(np.cumsum(w) - w, w)
        first = np.repeat(starts, w) + within  # vehicle 0's draws, in order
        step = np.repeat(w, w)  # from one vehicle's row of a block to the next's
        out[first + np.arange(self.n)[:, None] * step] = draws
        return out

    def rows(self, stream: int, shape: tuple[int, ...]) -> np.ndarray:
        """One draw of ``shape`` per vehicle from its own ``stream``, ``(N, *shape)``."""
        return np.stack([g.standard_normal(shape) for g in self.generators(stream)])
