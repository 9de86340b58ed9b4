"""The simulated sensor suite: IMU, magnetometer, barometer and GPS of N vehicles, and a
downward rangefinder (``Rangefinder``, sampled when read, outside the compiled loop).

``SensorSuite.sample`` is called once per physics step with the true state; each sensor
emits on its own schedule (integer microsecond ticks of simulated time, so rates hold
exactly over any run length) and ``None`` otherwise. Errors are white noise per sample plus,
for the inertial sensors, a constant turn-on bias per vehicle and axis. All randomness comes
from the one ``numpy.random.Generator`` handed in, drawn in a fixed order, so the same seed
reproduces every sample bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from common.atmosphere import (
    ISA_EXPONENT,
    ISA_LAPSE_RATE_K_PER_M,
    ISA_SEA_LEVEL_PRESSURE_PA,
    ISA_SEA_LEVEL_TEMPERATURE_K,
    isa_temperature_c,
)
from common.compiled import kernel
from common.geodesy import EARTH_RADIUS_M, PX4_SITL_HOME, GeoPoint
from common.records import BaroSample, DistanceSensor, GpsFix, SensorSample
from common.rotation import rotation_from_quat_into
from sim.airframe import AirframeState
from sim.sensor_failures import GARBAGE_DRAWS, SENSOR_READING, SensorFailures, apply_faults_into


@dataclass(frozen=True)
class SensorParams:
    """Rates (Hz), error magnitudes (1-sigma, per sample) and the environment of the sensors.

    A rate of 0 switches that sensor off (it never emits). Noise is white and redrawn every
    sample; the ``*_bias_std`` values draw one constant bias per vehicle and axis when the
    suite is built. The magnitudes are those of a small drone's MEMS IMU with some
    vibration (the gyro's 3e-3 rad/s at 250 Hz is a density of 0.015 deg/s/sqrt(Hz)), a
    0.1 m-class barometer and a single-band GPS receiver. ``gps_eph_m`` / ``gps_epv_m`` are
    the accuracies the receiver reports, not the noise it has, so ``ideal()`` keeps them.

    The Earth's field is the one at the PX4 SITL home near Zurich (World Magnetic Model):
    0.48 gauss, inclination 63 deg (pointing down), declination 2.5 deg east.
    """

    imu_rate_hz: float = 250.0
    baro_rate_hz: float = 50.0
    mag_rate_hz: float = 50.0
    gps_rate_hz: float = 10.0

    gyro_noise_std: float = 3.0e-3  # rad/s
    gyro_bias_std: float = 5.0e-3  # rad/s (0.3 deg/s)
    accel_noise_std: float = 3.0e-2  # m/s^2
    accel_bias_std: float = 5.0e-2  # m/s^2
    mag_noise_std: float = 3.0e-3  # gauss
    baro_noise_std: float = 1.0  # Pa (about 0.09 m at the home altitude)
    gps_horizontal_noise_std: float = 0.3  # m, per axis north and east
    gps_vertical_noise_std: float = 0.5  # m
    gps_velocity_noise_std: float = 0.05  # m/s, per axis

    gps_eph_m: float = 0.5
    gps_epv_m: float = 0.8
    gps_fix_type: int = 3
    gps_satellites: int = 10

    mag_strength_gauss: float = 0.48
    mag_inclination_deg: float = 63.0
    mag_declination_deg: float = 2.5
    gravity: float = 9.81  # m/s^2, must match the airframe's

    @classmethod
    def ideal(cls, **overrides: float) -> SensorParams:
        """Perfect sensors: every noise and bias is zero (rates and environment unchanged)."""
        zero = {f.name: 0.0 for f in dataclasses.fields(cls) if f.name.endswith("_std")}
        return cls(**{**zero, **overrides})

    @property
    def earth_field_ned(self) -> np.ndarray:
        """The Earth's magnetic field at home, gauss, NED, shape (3,)."""
        inc = np.radians(self.mag_inclination_deg)
        dec = np.radians(self.mag_declination_deg)
        horizontal = self.mag_strength_gauss * np.cos(inc)
        return np.array(
            [
                horizontal * np.cos(dec),
                horizontal * np.sin(dec),
                self.mag_strength_gauss * np.sin(inc),
            ]
        )


def _schedule(rate_hz: float) -> np.ndarray:
    """A sensor schedule for ``schedule_due``: ``[period_us (0: off), t0_us, next_us, set]``."""
    return np.array([1e6 / rate_hz if rate_hz > 0 else 0.0, 0.0, 0.0, 0.0])


@kernel
def schedule_due(s, t_us):  # pragma: no cover - compiled
    """Whether a sample of schedule ``s`` is due at ``t_us`` (microseconds); if so, advance ``s``.

    Due times of one periodic sensor are counted in integer microseconds from its first
    tick: the k-th sample is due at ``t0 + round(k * period)``, computed from k rather than
    accumulated, so no rounding error builds up.
    """
    if s[0] <= 0.0:
        return False
    if s[3] == 0.0:
        s[1] = t_us
        s[2] = t_us
        s[3] = 1.0
    if t_us < s[2]:
        return False
    # Skip any ticks missed by a coarse caller rather than emitting a burst.
    k = int((t_us - s[1]) / s[0]) + 1
    while s[1] + np.rint(k * s[0]) <= t_us:
        k += 1
    s[2] = s[1] + np.rint(k * s[0])
    return True


@kernel
def _due(schedules, t_us, due):  # pragma: no cover - compiled
    for i in range(schedules.shape[0]):
        due[i] = schedule_due(schedules[i], t_us)
    return due[0] or due[1] or due[2] or due[3]


class SensorSuite:
    """Gyro, accelerometer, magnetometer, barometer and GPS of ``n`` vehicles.

    ``home`` is the geodetic point of the local NED origin (the GPS converts through it).
    With ``shared_noise`` every vehicle gets the same noise and bias draws (common random
    numbers, so that a batch of candidate controllers is compared on the same sensors).
    """

    def __init__(
        self,
        n: int,
        params: SensorParams | None = None,
        home: GeoPoint = PX4_SITL_HOME,
        rng: np.random.Generator | None = None,
        shared_noise: bool = False,
    ) -> None:
        self.n = n
        self.shared_noise = shared_noise
        self.params = params if params is not None else SensorParams()
        self.home = home
        self.rng = rng if rng is not None else np.random.default_rng(0)
        p = self.params
        self.gyro_bias = self._normal(p.gyro_bias_std, (n, 3))
        self.accel_bias = self._normal(p.accel_bias_std, (n, 3))
        self._earth_field = p.earth_field_ned
        self._gravity_ned = np.array([0.0, 0.0, p.gravity])
        #: IMU, magnetometer, barometer and GPS schedules, one row each (``schedule_due``);
        #: compiled loops advance them in place.
        rates = (p.imu_rate_hz, p.mag_rate_hz, p.baro_rate_hz, p.gps_rate_hz)
        self.schedules = np.stack([_schedule(rate) for rate in rates])
        self._params = self.packed_params()
        self._draws = self.draws_per_sample()
        self._draw_flags = self.draw_flags()
        self._bias_source: tuple | None = None
        #: Injected faults (``sim.sensor_failures``); none unless a test or the vehicle's
        #: failure injection sets them.
        self.failures = SensorFailures()
        #: Where a sample's noise comes from instead of ``rng`` (its due flags -> the
        #: draws, in ``noise_offsets``'s layout): each vehicle's own generators
        #: (``sim.vehicle_noise``), or None.
        self.noise_for = None

    def sample(self, time_s: float, state: AirframeState, accel_ned: np.ndarray) -> SensorSample:
        """Readings at ``time_s`` (s) of vehicles in ``state`` accelerating at ``accel_ned``.

        ``accel_ned`` is the true kinematic acceleration, m/s^2, NED, (N, 3) (zero for a
        vehicle resting on the ground). Call once per physics step with increasing time.
        """
        due = np.empty(4, dtype=bool)
        if not _due(self.schedules, float(round(time_s * 1e6)), due):
            return SensorSample(time_s=time_s)
        n = self.n
        x = state.x
        if not (x.dtype == np.float64 and x.flags.c_contiguous):
            x = np.ascontiguousarray(x, dtype=float)
        accel_ned = np.asarray(accel_ned, dtype=float)
        if accel_ned.shape != (n, 3) or not accel_ned.flags.c_contiguous:
            accel_ned = np.ascontiguousarray(np.broadcast_to(accel_ned, (n, 3)))
        # All of this sample's draws in one call: the same stream as drawing them in turn.
        if self.noise_for is not None:
            noise = self.noise_for(due)
        else:
            noise = self.rng.standard_normal(int(due @ self._draws))
        # Readings (n, 3) each; the barometer's row is [pressure, pressure altitude, unused].
        gyro, accel, mag, baro, geo, vel = np.empty((6, n, 3))
        _sample_rows(x, accel_ned, self._packed_biases(), self._params, noise, due,
                     self._draw_flags, gyro, accel, mag, baro, geo, vel)  # fmt: skip
        imu_due, mag_due, baro_due, gps_due = due
        if not imu_due:
            gyro = accel = None
        if not mag_due:
            mag = None
        baro_sample = gps = None
        if baro_due:
            alt = self.home.alt_amsl_m - state.position[:, 2]
            baro_sample = BaroSample(
                pressure_pa=baro[:, 0],
                altitude_amsl_m=baro[:, 1],
                temperature_c=isa_temperature_c(alt),
            )
        if gps_due:
            p = self.params
            gps = GpsFix(
                lat_deg=geo[:, 0],
                lon_deg=geo[:, 1],
                alt_amsl_m=geo[:, 2],
                vel_ned=vel,
                eph_m=np.full(n, p.gps_eph_m),
                epv_m=np.full(n, p.gps_epv_m),
                fix_type=np.full(n, p.gps_fix_type, dtype=np.int64),
                satellites_visible=np.full(n, p.gps_satellites, dtype=np.int64),
            )
        out = SensorSample(
            time_s=time_s, gyro=gyro, accel=accel, mag=mag, baro=baro_sample, gps=gps
        )
        return self.failures.apply(out) if self.failures else out

    def _packed_biases(self) -> np.ndarray:
        source = (self.gyro_bias, self.accel_bias)
        if self._bias_source is None or any(
            a is not b for a, b in zip(source, self._bias_source, strict=True)
        ):
            self._bias_source = source
            self._biases = self.packed_biases()
        return self._biases

    # --- compiled loops --------------------------------------------------------------------
    # A compiled loop (``autopilot.closed_loop``) samples the suite itself. It takes the
    # schedules, biases and parameters below, counts the draws its run will make and draws
    # exactly those from ``rng`` in one call (the same stream as drawing them one sample at
    # a time).

    def packed_biases(self) -> np.ndarray:
        """Gyro and accelerometer turn-on biases ``(N, 6)``."""
        out = np.zeros((self.n, 6))
        out[:, :3] = self.gyro_bias
        out[:, 3:] = self.accel_bias
        return out

    def packed_params(self) -> np.ndarray:
        """Noise levels, environment and home for ``sample_into`` (see its indices)."""
        p = self.params
        lat0 = np.radians(self.home.lat_deg)
        lon0 = np.radians(self.home.lon_deg)
        return np.array(
            [
                p.gyro_noise_std,
                p.accel_noise_std,
                p.mag_noise_std,
                p.baro_noise_std,
                p.gps_horizontal_noise_std,
                p.gps_vertical_noise_std,
                p.gps_velocity_noise_std,
                p.gravity,
                *self._earth_field,
                self.home.alt_amsl_m,
                np.sin(lat0),
                np.cos(lat0),
                lon0,
            ]
        )

    def draw_flags(self) -> np.ndarray:
        """Which readings draw noise, and the rows drawn, for ``noise_offsets`` (8,)."""
        p = self.params
        return np.array(
            [
                p.gyro_noise_std != 0.0,
                p.accel_noise_std != 0.0,
                p.mag_noise_std != 0.0,
                p.baro_noise_std != 0.0,
                p.gps_horizontal_noise_std > 0.0,
                p.gps_vertical_noise_std > 0.0,
                p.gps_velocity_noise_std != 0.0,
                1 if self.shared_noise else self.n,
            ],
            dtype=np.int64,
        )

    def draws_per_sample(self) -> np.ndarray:
        """Normal draws one IMU, magnetometer, barometer and GPS sample takes, (4,)."""
        p = self.params
        rows = 1 if self.shared_noise else self.n
        imu = 3 * (p.gyro_noise_std != 0.0) + 3 * (p.accel_noise_std != 0.0)
        gps = (
            2 * (p.gps_horizontal_noise_std > 0.0)
            + (p.gps_vertical_noise_std > 0.0)
            + 3 * (p.gps_velocity_noise_std != 0.0)
        )
        per = [imu, 3 * (p.mag_noise_std != 0.0), p.baro_noise_std != 0.0, gps]
        return rows * np.array(per, dtype=np.int64)

    def _normal(self, std: float, shape: tuple[int, ...]) -> np.ndarray | float:
        """Zero-mean normal draws of ``std``; no draw (and 0.0) when ``std`` is zero."""
        if std == 0.0:
            return 0.0
        if self.shared_noise:
            return np.broadcast_to(std * self.rng.standard_normal((1, *shape[1:])), shape)
        return std * self.rng.standard_normal(shape)


# Single-vehicle readings for compiled loops: the formulas of ``SensorSuite.sample`` with
# ``params`` from ``packed_params`` and noise taken from ``noise`` at the given offsets
# (an offset below 0: that sensor has no noise and draws none).
_P_GYRO, _P_ACCEL, _P_MAG, _P_BARO, _P_GPS_H, _P_GPS_V, _P_GPS_VEL, _P_G = range(8)
#: The white-noise standard deviations lead the packed parameters: this many of them.
SENSOR_NOISE_STDS = _P_G
_P_FIELD, _P_HOME_ALT, _P_SIN_LAT0, _P_COS_LAT0, _P_LON0 = 8, 11, 12, 13, 14


@kernel
def inertial_into(x, accel_ned, bias, params, noise, i_gyro, i_accel, gyro, accel, r):
    """Gyro and accelerometer of the vehicle in state row ``x`` into ``gyro``/``accel`` (3,).

    ``r`` (9,) is the vehicle's rotation matrix (``rotation_from_quat_into``).
    """
    for j in range(3):
        n = params[_P_GYRO] * noise[i_gyro + j] if i_gyro >= 0 else 0.0
        gyro[j] = x[10 + j] + bias[j] + n
    f0 = accel_ned[0] - 0.0
    f1 = accel_ned[1] - 0.0
    f2 = accel_ned[2] - params[_P_G]
    for j in range(3):
        n = params[_P_ACCEL] * noise[i_accel + j] if i_accel >= 0 else 0.0
        accel[j] = f0 * r[j] + f1 * r[3 + j] + f2 * r[6 + j] + bias[3 + j] + n


@kernel
def mag_into(params, noise, i_mag, r, mag):  # pragma: no cover - compiled
    """Magnetometer reading (3,) of a vehicle with rotation matrix ``r`` (9,)."""
    e0, e1, e2 = params[_P_FIELD], params[_P_FIELD + 1], params[_P_FIELD + 2]
    for j in range(3):
        n = params[_P_MAG] * noise[i_mag + j] if i_mag >= 0 else 0.0
        mag[j] = e0 * r[j] + e1 * r[3 + j] + e2 * r[6 + j] + n


@kernel
def baro_into(x, params, noise, i_baro, out):  # pragma: no cover - compiled
    """Pressure (Pa) and pressure altitude (m AMSL) of the vehicle in state row ``x``."""
    alt = params[_P_HOME_ALT] - x[2]
    ratio = 1.0 - ISA_LAPSE_RATE_K_PER_M / ISA_SEA_LEVEL_TEMPERATURE_K * alt
    pressure = ISA_SEA_LEVEL_PRESSURE_PA * ratio**ISA_EXPONENT
    if i_baro >= 0:
        pressure = pressure + params[_P_BARO] * noise[i_baro]
    ratio = (pressure / ISA_SEA_LEVEL_PRESSURE_PA) ** (1.0 / ISA_EXPONENT)
    out[0] = pressure
    out[1] = ISA_SEA_LEVEL_TEMPERATURE_K / ISA_LAPSE_RATE_K_PER_M * (1.0 - ratio)


@kernel
def gps_into(x, params, noise, i_h, i_v, i_vel, geo, vel):  # pragma: no cover - compiled
    """GPS fix of the vehicle in state row ``x``: ``geo`` = [lat, lon (deg), alt (m)], ``vel``."""
    north, east, down = x[0], x[1], x[2]
    if i_h >= 0:
        north = north + params[_P_GPS_H] * noise[i_h]
        east = east + params[_P_GPS_H] * noise[i_h + 1]
    if i_v >= 0:
        down = down + params[_P_GPS_V] * noise[i_v]
    # ``ned_to_geodetic`` term by term.
    sin_lat0, cos_lat0 = params[_P_SIN_LAT0], params[_P_COS_LAT0]
    px = north / EARTH_RADIUS_M
    py = east / EARTH_RADIUS_M
    c = np.hypot(px, py)
    sin_c, cos_c = np.sin(c), np.cos(c)
    y = np.pi * (c / np.pi)
    if y == 0.0:
        y = np.finfo(np.float64).eps
    sinc_c = np.sin(y) / y
    lat = np.arcsin(min(max(cos_c * sin_lat0 + px * sinc_c * cos_lat0, -1.0), 1.0))
    lon = params[_P_LON0] + np.arctan2(py * sin_c, c * cos_lat0 * cos_c - px * sin_lat0 * sin_c)
    geo[0] = lat * (180.0 / np.pi)
    geo[1] = (lon * (180.0 / np.pi) + 180.0) % 360.0 - 180.0
    geo[2] = params[_P_HOME_ALT] - down
    for j in range(3):
        n = params[_P_GPS_VEL] * noise[i_vel + j] if i_vel >= 0 else 0.0
        vel[j] = x[3 + j] + n


@kernel
def noise_offsets(due, flags, start, offsets):  # pragma: no cover - compiled
    """Where each reading's draws start in the noise of one sample, into ``offsets`` (7,).

    ``due`` says which of IMU, magnetometer, barometer and GPS sample, ``flags`` is
    ``SensorSuite.draw_flags()``; the draws follow ``SensorSuite.sample``'s order (gyro,
    accelerometer, magnetometer, barometer, GPS north/east, down, velocity) from ``start``.
    Offsets are per-sample bases (add the vehicle's row times the width), -1 for no draw.
    Returns the offset after the last draw.
    """
    rows = flags[7]
    widths = (3, 3, 3, 1, 2, 1, 3)
    sensor = (0, 0, 1, 2, 3, 3, 3)
    c = start
    for i in range(7):
        offsets[i] = -1
        if due[sensor[i]] and flags[i]:
            offsets[i] = c
            c += widths[i] * rows
    return c


@kernel
def _row_offset(base, row, width):  # pragma: no cover - compiled
    return base + width * row if base >= 0 else -1


@kernel
def sample_vehicle_into(
    x, accel_ned, bias, params, noise, due, offsets, row, gyro, accel, mag, baro, geo, vel, r
):  # pragma: no cover - compiled
    """Every due reading of the vehicle in state row ``x`` (``SensorSuite.sample``).

    Into ``gyro``, ``accel``, ``mag`` (3,), ``baro`` = [pressure (Pa), pressure altitude
    (m AMSL), ...], ``geo`` = [lat, lon (deg), alt (m AMSL)] and ``vel`` (3,) of the GPS fix.
    ``offsets`` come from ``noise_offsets``; ``row`` is the vehicle's row in the noise (0
    with shared noise); ``r`` (9,) is scratch space.
    """
    if due[0] or due[1]:
        rotation_from_quat_into(x[6:10], r)
    if due[0]:
        inertial_into(
            x, accel_ned, bias, params, noise, _row_offset(offsets[0], row, 3),
            _row_offset(offsets[1], row, 3), gyro, accel, r,
        )  # fmt: skip
    if due[1]:
        mag_into(params, noise, _row_offset(offsets[2], row, 3), r, mag)
    if due[2]:
        baro_into(x, params, noise, _row_offset(offsets[3], row, 1), baro)
    if due[3]:
        gps_into(
            x, params, noise, _row_offset(offsets[4], row, 2), _row_offset(offsets[5], row, 1),
            _row_offset(offsets[6], row, 3), geo, vel,
        )  # fmt: skip


@kernel
def sample_rows_into(
    x, accel_ned, biases, params, noise, start, due, flags, gyro, accel, mag, baro, geo, vel
):  # pragma: no cover - compiled
    """``sample_vehicle_into`` for every row, drawing from ``noise`` at ``start``.

    Returns the offset after this sample's draws.
    """
    offsets = np.empty(7, dtype=np.int64)
    r = np.empty(9)
    end = noise_offsets(due, flags, start, offsets)
    shared = flags[7] == 1
    for b in range(x.shape[0]):
        sample_vehicle_into(
            x[b], accel_ned[b], biases[b], params, noise, due, offsets, 0 if shared else b,
            gyro[b], accel[b], mag[b], baro[b], geo[b], vel[b], r,
        )  # fmt: skip
    return end


@kernel
def _sample_rows(x, accel_ned, biases, params, noise, due, flags, gyro, accel, mag, baro, geo, vel):
    sample_rows_into(
        x, accel_ned, biases, params, noise, 0, due, flags, gyro, accel, mag, baro, geo, vel
    )  # pragma: no cover - compiled


# --- one vehicle's sensing step, for the closed-loop step -----------------------------------
#: Rows of one vehicle's latest readings ``(6, 3)``: gyro (rad/s, FRD), specific force
#: (m/s^2, FRD), magnetic field (gauss, FRD), barometer [pressure (Pa), pressure altitude
#: (m AMSL), unused], GPS [lat, lon (deg), alt (m AMSL)], GPS velocity (m/s, NED).
READING_GYRO, READING_ACCEL, READING_MAG, READING_BARO, READING_GEO, READING_GPS_VEL = range(6)
READING_ROWS = 6
#: The first of each reading's rows (IMU, magnetometer, barometer, GPS), and the end.
_FIRST_ROW = np.array([READING_GYRO, READING_MAG, READING_BARO, READING_GEO, READING_ROWS])


@kernel
def fault_noise_bases(due, garbage, n, cursor, bases):  # pragma: no cover - compiled
    """Where each sensor's garbage draws for this sample start (``bases`` (5,)), for the
    sensors of ``sim.sensor_failures.SENSORS`` with a GARBAGE fault in any of ``n``
    vehicles (``garbage`` (5,)) whose reading is ``due``; returns the cursor after them."""
    for sensor in range(5):
        bases[sensor] = -1
        if garbage[sensor] and due[SENSOR_READING[sensor]]:
            bases[sensor] = cursor
            cursor += n * GARBAGE_DRAWS[sensor]
    return cursor


@kernel
def sense_faulty_vehicle(
    x,
    accel_ned,
    bias,
    params,
    noise,
    due,
    offsets,
    row,
    faults,
    held,
    fault_noise,
    fault_bases,
    n,
    reading,
    delivered,
    scratch,
    r,
):  # pragma: no cover - compiled
    """The readings a vehicle with faulty sensors delivers this step.

    Samples every ``due`` sensor into ``scratch`` (6, 3) (``sample_vehicle_into``), rewrites
    the samples as the vehicle's ``faults`` make them
    (``sim.sensor_failures.apply_faults_into``) and copies what is delivered into
    ``reading`` (``READING_*`` rows, the latest of each sensor): an OFF sensor delivers
    nothing and its last reading stays. ``delivered`` (4,) gets which of IMU,
    magnetometer, barometer and GPS delivered; ``r`` (9,) is work space. A healthy
    vehicle's readings go straight into ``reading`` (the closed-loop step's fast path).
    """
    for i in range(4):
        delivered[i] = due[i]
    sample_vehicle_into(
        x, accel_ned, bias, params, noise, due, offsets, row, scratch[0], scratch[1],
        scratch[2], scratch[3], scratch[4], scratch[5], r,
    )  # fmt: skip
    apply_faults_into(faults, delivered, scratch, held, fault_noise, fault_bases, row, n)
    for i in range(4):
        if delivered[i]:
            for k in range(_FIRST_ROW[i], _FIRST_ROW[i + 1]):
                for j in range(3):
                    reading[k, j] = scratch[k, j]


# --- the downward rangefinder -----------------------------------------------------------------
#: MAV_SENSOR_ORIENTATION of a sensor facing down (MAV_SENSOR_ROTATION_PITCH_270).
ORIENTATION_DOWN = 25
#: Where a rangefinder reading's noise comes from: its own stream of the vehicle's seed.
_RANGE_NOISE_STREAM = 0x52414E47  # "RANG"


@dataclass(frozen=True)
class RangefinderParams:
    """A downward laser rangefinder as PX4 SITL's Gazebo Classic lidar (models/lidar: a
    single ray facing down, 0.2 to 15 m, Gaussian noise of 0.02 m, 20 Hz)."""

    rate_hz: float = 20.0
    min_distance_m: float = 0.2
    max_distance_m: float = 15.0
    noise_std_m: float = 0.02


class Rangefinder:
    """One vehicle's downward rangefinder over flat ground, sampled when read.

    Sample ``k`` is taken at ``k / rate_hz`` s; a read returns the latest sample, measured
    on the state it is given at its first read (between two samples the state hardly
    moves). The distance is along the body's down axis to the ground plane, plus noise
    drawn from sample ``k``'s own generator (the same seed gives the same reading at the
    same time, whoever reads it and how often). Outside its range the reading is clamped
    to the nearer limit with signal quality 0, as PX4 SITL's lidar plugin clamps it.
    """

    def __init__(self, params: RangefinderParams | None = None, seed: int = 0) -> None:
        self.params = params if params is not None else RangefinderParams()
        self.seed = seed
        self._latest: DistanceSensor | None = None
        self._latest_k = -1

    def read(
        self, time_s: float, position_down: float, quaternion: np.ndarray, ground_down: float
    ) -> DistanceSensor:
        """The latest reading at ``time_s`` (s) of a vehicle at ``position_down`` (m, NED)
        with attitude ``quaternion`` (w, x, y, z, body to NED) over the ground at
        ``ground_down`` (m, NED)."""
        p = self.params
        k = int(time_s * p.rate_hz + 1e-9)
        if k == self._latest_k and self._latest is not None:
            return self._latest
        _, x, y, _ = (float(c) for c in quaternion)
        cos_tilt = 1.0 - 2.0 * (x * x + y * y)  # the body down axis's NED down component
        height = ground_down - position_down
        distance = height / cos_tilt if cos_tilt > 1e-3 else math.inf
        if p.noise_std_m > 0.0 and math.isfinite(distance):
            rng = np.random.default_rng([self.seed, _RANGE_NOISE_STREAM, k])
            distance += p.noise_std_m * float(rng.standard_normal())
        in_range = p.min_distance_m <= distance <= p.max_distance_m
        self._latest_k = k
        self._latest = DistanceSensor(
            time_s=k / p.rate_hz,
            current_distance_m=min(max(distance, p.min_distance_m), p.max_distance_m),
            min_distance_m=p.min_distance_m,
            max_distance_m=p.max_distance_m,
            variance_m2=p.noise_std_m**2,
            orientation=ORIENTATION_DOWN,
            signal_quality=100 if in_range else 0,
        )
        return self._latest
