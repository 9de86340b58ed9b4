"""The records that cross the boundary between the simulated world and the autopilot.

The simulator hands the autopilot one ``SensorSample`` per physics step and takes back a
``MotorCommand``; nothing else of the simulator's state is visible to the flight stack.
Every array has a leading batch dimension N (one row per vehicle stepped together).
Frames: body FRD, local NED; units SI except where a field name says otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np


@dataclass(frozen=True)
class BaroSample:
    """One barometer reading per vehicle.

    ``pressure_pa``: static pressure, Pa, shape (N,). ``altitude_amsl_m``: the pressure
    altitude the sensor derives from it with the ISA standard atmosphere, m above mean sea
    level, (N,). ``temperature_c``: air temperature at the sensor, deg C, (N,).
    """

    pressure_pa: np.ndarray
    altitude_amsl_m: np.ndarray
    temperature_c: np.ndarray


@dataclass(frozen=True)
class GpsFix:
    """One GNSS receiver solution per vehicle.

    ``lat_deg``, ``lon_deg``: WGS-84 degrees, (N,). ``alt_amsl_m``: altitude above mean sea
    level, m, (N,). ``vel_ned``: velocity over ground, local NED, m/s, (N, 3). ``eph_m``,
    ``epv_m``: the receiver's own 1-sigma horizontal and vertical position accuracy, m, (N,).
    ``fix_type``: 0 none, 2 2-D, 3 3-D (MAVLink ``GPS_FIX_TYPE``), int (N,).
    ``satellites_visible``: int (N,).
    """

    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_amsl_m: np.ndarray
    vel_ned: np.ndarray
    eph_m: np.ndarray
    epv_m: np.ndarray
    fix_type: np.ndarray
    satellites_visible: np.ndarray


@dataclass(frozen=True)
class SensorSample:
    """What the sensor suite produced at simulated time ``time_s`` (s).

    A field is ``None`` when that sensor has no new reading this tick; the inertial fields
    ``gyro`` and ``accel`` always arrive together.

    ``gyro``: body angular rate, rad/s, FRD, (N, 3). ``accel``: specific force (the
    non-gravitational acceleration the accelerometer measures), m/s^2, FRD, (N, 3); a vehicle
    resting level reads about (0, 0, -9.81). ``mag``: magnetic flux density, gauss, FRD,
    (N, 3). ``baro``: see ``BaroSample``. ``gps``: see ``GpsFix``.
    """

    time_s: float
    gyro: np.ndarray | None = None
    accel: np.ndarray | None = None
    mag: np.ndarray | None = None
    baro: BaroSample | None = None
    gps: GpsFix | None = None


@dataclass(frozen=True)
class MotorCommand:
    """Normalised thrust demand per rotor, ``thrust_fraction`` of shape (N, 4) in [0, 1].

    1 is a rotor's full thrust; the airframe makes steady thrust linear in the command.
    Rotor order follows ``sim.airframe`` (1 rear, 2 left, 3 front, 4 right).
    """

    thrust_fraction: np.ndarray


class FailureType(IntEnum):
    """What an injected failure does, numbered as MAVLink's FAILURE_TYPE."""

    OK = 0
    OFF = 1
    STUCK = 2
    GARBAGE = 3
    WRONG = 4


@dataclass(frozen=True)
class FailureInjection:
    """``failure_injection``: what the world must break (or, with ``OK``, restore).

    Either a ``sensor`` ("gyro", "accel", "mag", "baro" or "gps") or ``rotors`` (0-based,
    Eq 7 order: 0 rear, 1 left, 2 front, 3 right). ``vehicles`` picks rows of a batch
    (None: every vehicle).
    """

    kind: FailureType
    sensor: str | None = None
    rotors: tuple[int, ...] | None = None
    vehicles: tuple[int, ...] | None = None


@dataclass
class TrajectorySetpoint:
    """``trajectory_setpoint`` of one vehicle: where to be and how it moves there.

    ``position_ned`` (m, local NED about the origin) and ``yaw`` (rad); for a setpoint
    that moves, its horizontal velocity ``velocity_ne`` (m/s, north/east), its horizontal
    acceleration where it turns ``accel_ne`` (m/s^2, north/east; None: none) and its
    vertical velocity and acceleration (m/s, m/s^2, down), all feed-forwards for the
    position cascade. ``horizontal`` False: hold the attitude level instead of the
    horizontal position (no position estimate, as PX4's descend).
    """

    position_ned: np.ndarray
    yaw: float
    velocity_ne: np.ndarray = field(default_factory=lambda: np.zeros(2))
    accel_ne: np.ndarray | None = None
    velocity_down: float = 0.0
    accel_down: float = 0.0
    horizontal: bool = True


@dataclass(frozen=True)
class TrajectorySetpoints:
    """``TrajectorySetpoint`` of N vehicles, each field with a leading vehicle axis:
    ``position_ned`` (N, 3), ``yaw`` (N,), ``velocity_ne`` (N, 2), ``accel_ne`` (N, 2) or
    None, ``velocity_down`` and ``accel_down`` (N,), ``horizontal`` bool (N,)."""

    position_ned: np.ndarray
    yaw: np.ndarray
    velocity_ne: np.ndarray
    accel_ne: np.ndarray | None
    velocity_down: np.ndarray
    accel_down: np.ndarray
    horizontal: np.ndarray

    @classmethod
    def of(cls, sp: TrajectorySetpoint, n: int = 1) -> TrajectorySetpoints:
        """``sp`` for each of ``n`` vehicles."""
        accel = None if sp.accel_ne is None else np.tile(sp.accel_ne, (n, 1))
        return cls(
            position_ned=np.tile(sp.position_ned, (n, 1)),
            yaw=np.full(n, float(sp.yaw)),
            velocity_ne=np.tile(sp.velocity_ne, (n, 1)),
            accel_ne=accel,
            velocity_down=np.full(n, float(sp.velocity_down)),
            accel_down=np.full(n, float(sp.accel_down)),
            horizontal=np.full(n, bool(sp.horizontal)),
        )
