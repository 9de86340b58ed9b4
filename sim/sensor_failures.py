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
        self._rng = np.random.default_rng(seed)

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
        """``sample`` as the faulty sensors report it."""
        self.observe(sample)
        changes = {}
        for name, fault in self.faults.items():
            value = getattr(sample, name)
            if value is None:
                continue
            if fault is Fault.OFF:
                changes[name] = None
            elif fault is Fault.STUCK:
                changes[name] = self._last.setdefault(name, value)
            else:
                changes[name] = getattr(self, f"_{name}")(value, fault)
        return dataclasses.replace(sample, **changes) if changes else sample

    def _noise(self, sensor: str, shape) -> np.ndarray:
        return GARBAGE_STD[sensor] * self._rng.standard_normal(shape)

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
