"""Injected sensor faults: what a failing gyro, accelerometer, magnetometer, barometer or GPS
of a simulated vehicle reports instead of the truth.

A ``SensorFailures`` holds one ``Fault`` per sensor (none while healthy) and rewrites each
``SensorSample`` the suite produces:

- ``OFF``: the sensor sends nothing (its field is ``None``);
- ``STUCK``: it repeats its last healthy reading;
- ``GARBAGE``: its reading is buried in white noise (``GARBAGE_STD`` per axis);
- ``WRONG``: its reading carries a constant error (``WRONG_OFFSET``).

The gyro and accelerometer arrive together (one IMU), so the IMU cannot be switched off
one sensor at a time: ``OFF`` is refused for them. The fault noise comes from a generator
of its own, so a healthy vehicle's sensor stream is the same with or without this module.
Units are those of the readings (rad/s, m/s^2, gauss, Pa and m AMSL, degrees and m/s).
"""

from __future__ import annotations

import dataclasses
from enum import Enum

import numpy as np

from common.compiled import kernel
from common.records import BaroSample, GpsFix, SensorSample

SENSORS = ("gyro", "accel", "mag", "baro", "gps")


class Fault(Enum):
    """Numbered as MAVLink's FAILURE_TYPE."""

    OFF = 1
    STUCK = 2
    GARBAGE = 3
    WRONG = 4


#: Faults each sensor can have.
SUPPORTED = {
    "gyro": {Fault.STUCK, Fault.GARBAGE, Fault.WRONG},
    "accel": {Fault.STUCK, Fault.GARBAGE, Fault.WRONG},
    "mag": set(Fault),
    "baro": set(Fault),
    "gps": set(Fault),
}

#: White noise of a GARBAGE reading, 1-sigma per axis: gyro rad/s, accel m/s^2, mag gauss,
#: baro Pa, GPS m (position) and m/s (velocity).
GARBAGE_STD = {"gyro": 0.5, "accel": 5.0, "mag": 0.3, "baro": 300.0, "gps": 30.0}
#: Constant error of a WRONG reading: gyro 0.2 rad/s about x, accel 3 m/s^2 along x, the
#: field rotated 90 deg about down, the barometer 20 m high (about 240 Pa low), GPS 50 m
#: north.
WRONG_OFFSET = {"gyro": 0.2, "accel": 3.0, "baro_m": 20.0, "gps_north_m": 50.0}

_M_PER_DEG_LAT = 111_195.0
_PA_PER_M = 12.0  # near the ground in the ISA atmosphere


class SensorFailures:
    """The injected faults of one sensor suite (see module docstring)."""

    def __init__(self, seed: int = 0) -> None:
        self.faults: dict[str, Fault] = {}
        self._last: dict[str, object] = {}
        self.rng = np.random.default_rng(seed)

    def __bool__(self) -> bool:
        return bool(self.faults)

    def inject(self, sensor: str, fault: Fault | None) -> bool:
        """Set (or with None clear) the fault of ``sensor``; False if it cannot have it."""
        if sensor not in SENSORS:
            return False
        if fault is None:
            self.faults.pop(sensor, None)
            return True
        if fault not in SUPPORTED[sensor]:
            return False
        self.faults[sensor] = fault
        return True

    def observe(self, sample: SensorSample) -> None:
        """Remember the healthy readings (what a STUCK sensor repeats from then on)."""
        for name in SENSORS:
            value = getattr(sample, name)
            if value is not None and name not in self.faults:
                self._last[name] = value

    def apply(self, sample: SensorSample) -> SensorSample:
        """``sample`` as the faulty sensors report it (garbage noise drawn in ``SENSORS``
        order, as the compiled ``apply_faults_into``)."""
        self.observe(sample)
        changes = {}
        for name in SENSORS:
            fault = self.faults.get(name)
            value = getattr(sample, name)
            if fault is None or value is None:
                continue
            if fault is Fault.OFF:
                changes[name] = None
            elif fault is Fault.STUCK:
                changes[name] = self._last.setdefault(name, value)
            else:
                changes[name] = getattr(self, f"_{name}")(value, fault)
        return dataclasses.replace(sample, **changes) if changes else sample

    def _noise(self, sensor: str, shape) -> np.ndarray:
        return GARBAGE_STD[sensor] * self.rng.standard_normal(shape)

    def _gyro(self, gyro: np.ndarray, fault: Fault) -> np.ndarray:
        if fault is Fault.GARBAGE:
            return gyro + self._noise("gyro", gyro.shape)
        return gyro + np.array([WRONG_OFFSET["gyro"], 0.0, 0.0])

    def _accel(self, accel: np.ndarray, fault: Fault) -> np.ndarray:
        if fault is Fault.GARBAGE:
            return accel + self._noise("accel", accel.shape)
        return accel + np.array([WRONG_OFFSET["accel"], 0.0, 0.0])

    def _mag(self, mag: np.ndarray, fault: Fault) -> np.ndarray:
        if fault is Fault.GARBAGE:
            return mag + self._noise("mag", mag.shape)
        return np.stack([-mag[:, 1], mag[:, 0], mag[:, 2]], axis=1)

    def _baro(self, baro: BaroSample, fault: Fault) -> BaroSample:
        if fault is Fault.GARBAGE:
            dp = self._noise("baro", baro.pressure_pa.shape)
        else:
            dp = np.full(baro.pressure_pa.shape, -WRONG_OFFSET["baro_m"] * _PA_PER_M)
        return dataclasses.replace(
            baro,
            pressure_pa=baro.pressure_pa + dp,
            altitude_amsl_m=baro.altitude_amsl_m - dp / _PA_PER_M,
        )

    def _gps(self, gps: GpsFix, fault: Fault) -> GpsFix:
        n = gps.lat_deg.shape[0]
        if fault is Fault.GARBAGE:
            north, east, up = (self._noise("gps", n) for _ in range(3))
            vel = gps.vel_ned + self._noise("gps", gps.vel_ned.shape) * 0.1
        else:
            north, east, up = np.full(n, WRONG_OFFSET["gps_north_m"]), np.zeros(n), np.zeros(n)
            vel = gps.vel_ned
        cos_lat = np.cos(np.radians(gps.lat_deg))
        return dataclasses.replace(
            gps,
            lat_deg=gps.lat_deg + north / _M_PER_DEG_LAT,
            lon_deg=gps.lon_deg + east / (_M_PER_DEG_LAT * cos_lat),
            alt_amsl_m=gps.alt_amsl_m + up,
            vel_ned=vel,
        )


# --- compiled: one vehicle's faults, for the closed-loop step -------------------------------
# ``faults`` (5,) holds one code per sensor of ``SENSORS`` (0 healthy, else ``Fault.value``).
# A vehicle's readings (``sim.sensors.READING_*`` layout) are rewritten in place; ``held``
# keeps the last healthy reading of each sensor (``HELD_*``), which a STUCK one repeats.

#: Columns of ``held``: last healthy gyro, accelerometer, magnetometer, barometer (pressure,
#: pressure altitude), GPS (lat, lon, alt, NED velocity), then one flag per sensor of
#: ``SENSORS`` that a value is held.
HELD_GYRO, HELD_ACCEL, HELD_MAG, HELD_BARO, HELD_GPS, HELD_SET, HELD_SIZE = 0, 3, 6, 9, 11, 17, 22
#: Which reading (IMU, magnetometer, barometer, GPS) each sensor of ``SENSORS`` belongs to,
#: the width of its held value, and how many garbage draws a vehicle's reading takes.
SENSOR_READING = np.array([0, 0, 1, 2, 3], dtype=np.int64)
_HELD_AT = np.array([HELD_GYRO, HELD_ACCEL, HELD_MAG, HELD_BARO, HELD_GPS], dtype=np.int64)
_HELD_WIDTH = np.array([3, 3, 3, 2, 6], dtype=np.int64)
GARBAGE_DRAWS = np.array([3, 3, 3, 1, 6], dtype=np.int64)
_GARBAGE_STD = np.array([GARBAGE_STD[name] for name in SENSORS])
_OFF, _STUCK, _GARBAGE = Fault.OFF.value, Fault.STUCK.value, Fault.GARBAGE.value
_WRONG_GYRO, _WRONG_ACCEL = WRONG_OFFSET["gyro"], WRONG_OFFSET["accel"]
_WRONG_BARO_PA = WRONG_OFFSET["baro_m"] * _PA_PER_M
_WRONG_GPS_NORTH = WRONG_OFFSET["gps_north_m"]


def fault_codes(failures: SensorFailures) -> np.ndarray:
    """The faults of ``failures`` as one code per sensor of ``SENSORS`` (5,)."""
    return np.array([f.value if (f := failures.faults.get(s)) else 0 for s in SENSORS])


@kernel
def _held_value(values, held, sensor, first):  # pragma: no cover - compiled
    """Write ``values`` into ``held`` while healthy; a stuck sensor reads ``held`` back."""
    at, width = _HELD_AT[sensor], _HELD_WIDTH[sensor]
    if held[HELD_SET + sensor] == 0.0 or first:
        for j in range(width):
            held[at + j] = values[j]
        held[HELD_SET + sensor] = 1.0
    for j in range(width):
        values[j] = held[at + j]


@kernel
def apply_faults_into(faults, due, reading, held, noise, bases, row, n):  # pragma: no cover
    """Rewrite one vehicle's due readings as its faulty sensors report them.

    ``due`` (4,) is cleared where a sensor is OFF. ``reading`` holds the readings as
    ``sim.sensors.sample_vehicle_into`` wrote them: ``reading[0]`` gyro, ``[1]`` accel,
    ``[2]`` mag (3,), ``[3]`` baro [pressure, pressure altitude, -], ``[4]`` GPS
    [lat, lon, alt], ``[5]`` GPS velocity. ``noise`` is the garbage noise, each sensor's
    block of this sample starting at ``bases[sensor]`` and the vehicle's draws at ``row``
    times their count, ``n`` vehicles (as ``SensorFailures.apply`` draws them for all
    vehicles at once).
    """
    gps = np.empty(6)
    for sensor in range(5):
        i = SENSOR_READING[sensor]
        if not due[i]:
            continue
        code = faults[sensor]
        if sensor < 3:
            values = reading[sensor]
        elif sensor == 3:
            values = reading[3][:2]
        else:
            for j in range(3):
                gps[j] = reading[4][j]
                gps[3 + j] = reading[5][j]
            values = gps
        if code == 0:
            _held_value(values, held, sensor, True)
            continue
        if code == _OFF:
            due[i] = False
        elif code == _STUCK:
            _held_value(values, held, sensor, False)
        else:
            _corrupt(sensor, code == _GARBAGE, values, noise, bases[sensor], row, n)
        if sensor == 4:
            for j in range(3):
                reading[4][j] = gps[j]
                reading[5][j] = gps[3 + j]


@kernel
def _corrupt(sensor, garbage, values, noise, base, row, n):  # pragma: no cover - compiled
    """A GARBAGE (white noise) or WRONG (constant error) reading, as ``SensorFailures``."""
    std = _GARBAGE_STD[sensor]
    if sensor < 2:
        if garbage:
            for j in range(3):
                values[j] += std * noise[base + 3 * row + j]
        else:
            values[0] += _WRONG_GYRO if sensor == 0 else _WRONG_ACCEL
    elif sensor == 2:
        if garbage:
            for j in range(3):
                values[j] += std * noise[base + 3 * row + j]
        else:
            m0, m1 = values[0], values[1]
            values[0], values[1] = -m1, m0
    elif sensor == 3:
        dp = std * noise[base + row] if garbage else -_WRONG_BARO_PA
        values[0] += dp
        values[1] -= dp / _PA_PER_M
    else:
        _corrupt_gps(garbage, std, values, noise, base, row, n)


@kernel
def _corrupt_gps(garbage, std, values, noise, base, row, n):  # pragma: no cover - compiled
    """``SensorFailures._gps`` of one vehicle; its draws for all ``n`` vehicles are north,
    east, up (one block of ``n`` each), then the velocity (``n``, 3)."""
    if garbage:
        north = std * noise[base + row]
        east = std * noise[base + n + row]
        up = std * noise[base + 2 * n + row]
        for j in range(3):
            values[3 + j] += std * noise[base + 3 * n + 3 * row + j] * 0.1
    else:
        north, east, up = _WRONG_GPS_NORTH, 0.0, 0.0
    cos_lat = np.cos(np.radians(values[0]))
    values[0] = values[0] + north / _M_PER_DEG_LAT
    values[1] = values[1] + east / (_M_PER_DEG_LAT * cos_lat)
    values[2] = values[2] + up
