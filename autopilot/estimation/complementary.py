"""A batched complementary-filter state estimator for N vehicles.

Attitude is a Mahony filter on the quaternion: the bias-corrected gyro propagates it, and
two slow corrections pull it towards references, with an integral that learns the gyro
bias:

- tilt, from the specific force. A multicopter's accelerometer sees almost only thrust, so
  the plain reference "it reads -g" turns every acceleration into a tilt error (10 deg of
  roll while speeding up sideways at 1.7 m/s^2 would read as level). With GPS the
  reference is instead the GPS velocity change: over each GPS interval the mean specific
  force the estimate predicts, ``mean(R f)``, must equal ``dv_gps/dt - g``. Both sides
  average over the same interval and pass the same low-pass, so the GPS differencing
  and its filter add no lag between them; the filtered prediction is rotated along with
  every correction applied, so the loop sees the current attitude error, not an old one.
  Without fresh GPS the filter falls back to the accelerometer against gravity, trusting
  a reading less the further its magnitude is from g (none at ``accel_gate`` off).
- heading, from the magnetometer: the field is rotated into NED with the estimate and only
  its horizontal direction against the declination is used, as a rotation about the NED
  down axis, so the magnetometer never disturbs roll and pitch.

Position and velocity are a fixed-gain observer in NED: the rotated accelerometer (plus
gravity, minus an estimated vertical accelerometer bias) predicts at IMU rate; GPS position
and velocity and barometric height (pressure altitude minus the home altitude) correct it.
The gains are continuous-time rates (1/s, 1/s^2, 1/s^3) applied over each measurement's
interval, so they do not depend on the sensor rates.

One implementation flies everywhere: each vehicle's whole filter state, initialisation
included, is one row of ``PACKED_SIZE`` floats, and ``update_vehicle`` (compiled) fuses one
physics step's readings into it. The closed-loop step calls it for every vehicle of a batch;
``Estimator`` wraps the rows for Python callers. ``autopilot.estimation.reference`` is the
plain-numpy reference the tests hold these row updates to.

All arrays have a leading batch dimension N; units SI, local NED about ``home``, body FRD,
radians. A ``VehicleEstimate`` once returned never changes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from common.compiled import kernel
from common.geodesy import EARTH_RADIUS_M, PX4_SITL_HOME, GeoPoint
from common.records import SensorSample
from common.rotation import (
    euler_from_quat,
    quat_from_euler_into,
    rotation_from_quat_into,
    wrap_pi_scalar,
)


@dataclass(frozen=True)
class VehicleEstimate:
    """The estimated state of N vehicles at ``time_s`` (s, the newest sensor data fused).

    ``position_ned`` (m), ``velocity_ned`` (m/s), ``acceleration_ned`` (m/s^2, kinematic:
    gravity removed): local NED about home, (N, 3). ``quaternion``: ``[w, x, y, z]``, body
    FRD -> NED, (N, 4); ``euler``: Z-Y-X ``[roll, pitch, yaw]``, rad, (N, 3). ``rates``:
    body angular rate, the gyro less its estimated bias, rad/s, FRD, (N, 3).
    ``gyro_bias`` (rad/s, FRD, (N, 3)) and ``accel_bias_down`` (m/s^2, (N,)) are the
    learnt sensor biases. Validity flags, bool (N,): ``attitude_valid`` once initialised
    from the accelerometer, ``heading_valid`` once the magnetometer set the yaw,
    ``altitude_valid`` while a barometer or GPS height is fresh, ``position_valid`` while
    GPS is fresh (both after their first fusion). Read-only arrays may be shared between
    estimates.
    """

    time_s: float
    position_ned: np.ndarray
    velocity_ned: np.ndarray
    acceleration_ned: np.ndarray
    quaternion: np.ndarray
    euler: np.ndarray
    rates: np.ndarray
    gyro_bias: np.ndarray
    accel_bias_down: np.ndarray
    attitude_valid: np.ndarray
    heading_valid: np.ndarray
    altitude_valid: np.ndarray
    position_valid: np.ndarray


@dataclass(frozen=True)
class EstimatorParams:
    """Gains and environment of the estimator.

    Attitude: ``tilt_gain`` and ``heading_gain`` (1/s) are the proportional correction
    rates of the tilt and heading references, ``gyro_bias_gain`` (1/s^2) the integral
    (``tilt_gain**2 / 4`` makes the tilt loop critically damped), ``gyro_bias_limit``
    (rad/s) clips the learnt bias and ``gyro_bias_error_limit`` (rad) the error the integral
    sees (anti-windup). ``accel_compensation`` takes the vehicle's own
    acceleration from the GPS velocity into the tilt reference (both sides low-passed with
    ``gps_accel_time_constant_s``); ``accel_gate`` (m/s^2): without it, or without fresh
    GPS, an accelerometer reading whose magnitude is this far from g gets no weight.

    Position, per NED axis where a triple: ``gps_position_gain`` (1/s) and
    ``gps_position_velocity_gain`` (1/s^2) are how a GPS position error moves the position
    and the velocity, ``gps_velocity_gain`` (1/s) how a GPS velocity error moves the
    velocity; ``baro_*_gain`` the same for the barometric height (1/s, 1/s^2), and
    ``*_accel_bias_gain`` how fast height and vertical-velocity errors feed the vertical
    accelerometer bias (1/s^3, 1/s^2). ``gps_timeout_s`` / ``baro_timeout_s``: age after
    which a sensor no longer counts as fresh for the validity flags.

    ``mag_declination_deg`` (east positive) and ``gravity`` (m/s^2) describe the world at
    home; the defaults are those of the PX4 SITL home near Zurich.
    """

    tilt_gain: float = 1.0
    heading_gain: float = 1.0
    gyro_bias_gain: float = 0.25
    gyro_bias_limit: float = 0.1
    gyro_bias_error_limit: float = 0.01
    accel_gate: float = 3.0
    accel_compensation: bool = True
    gps_accel_time_constant_s: float = 0.5

    gps_position_gain: tuple[float, float, float] = (0.5, 0.5, 0.2)
    gps_position_velocity_gain: tuple[float, float, float] = (0.1, 0.1, 0.05)
    gps_velocity_gain: tuple[float, float, float] = (1.0, 1.0, 0.5)
    gps_accel_bias_gain: float = 0.1
    baro_position_gain: float = 2.0
    baro_velocity_gain: float = 1.2
    baro_accel_bias_gain: float = 0.25
    accel_bias_limit: float = 1.0
    gps_timeout_s: float = 1.0
    baro_timeout_s: float = 0.5

    mag_declination_deg: float = 2.5
    gravity: float = 9.81


class KinematicState(Protocol):
    """What ``estimate_from_truth`` reads of a true state: ``position`` (m, NED),
    ``velocity`` (m/s, NED), ``quaternion`` (body FRD -> NED) and ``rates`` (rad/s, FRD),
    each with a leading batch dimension."""

    @property
    def position(self) -> np.ndarray: ...
    @property
    def velocity(self) -> np.ndarray: ...
    @property
    def quaternion(self) -> np.ndarray: ...
    @property
    def rates(self) -> np.ndarray: ...


class Estimator:
    """Attitude, velocity and position of ``n`` vehicles from their sensor readings.

    Call ``update`` once per physics step with whatever the sensors produced; it returns
    the newest ``VehicleEstimate``. Attitude initialises from the first accelerometer
    reading (level-flight assumption) and the first magnetometer reading (yaw); position
    and velocity from the first GPS fix, height from the first barometer reading.

    The filter state is ``rows`` (N, ``PACKED_SIZE``), one row per vehicle; a compiled loop
    may advance the rows in place with ``update_vehicle`` and then call ``rows_updated``.
    """

    def __init__(
        self, n: int, params: EstimatorParams | None = None, home: GeoPoint = PX4_SITL_HOME
    ) -> None:
        self.n = n
        self.params = params if params is not None else EstimatorParams()
        self.home = home
        #: Gains and environment for the row updates (``_EP_*`` indices).
        self.params_vector = packed_params(self.params, home)
        #: The filter state of every vehicle, one row each.
        self.rows = initial_rows(n, self.params)
        self._true = np.ones(n, dtype=bool)
        self._false = np.zeros(n, dtype=bool)
        self._true.flags.writeable = False
        self._false.flags.writeable = False
        self._estimate: VehicleEstimate | None = None

    @property
    def estimate(self) -> VehicleEstimate:
        """The newest estimate (built from the rows when first read after an update)."""
        if self._estimate is None:
            self._estimate = self._make_estimate()
        return self._estimate

    def rows_updated(self) -> None:
        """The rows were advanced in place: the next ``estimate`` is built from them."""
        self._estimate = None

    def warm_start(self, estimate: VehicleEstimate) -> None:
        """Start from ``estimate`` as a filter that has already converged would.

        For runs that begin in flight (the paper's scenario 1 starts at 50 m and 1 m/s):
        attitude, heading, position and velocity are taken as given; gyro and accelerometer
        biases still have to be learnt, and ``position_valid`` waits for the first GPS fix.
        """
        q = np.asarray(estimate.quaternion, dtype=float).reshape(self.n, 4)
        pos = np.asarray(estimate.position_ned, dtype=float).reshape(self.n, 3)
        vel = np.asarray(estimate.velocity_ned, dtype=float).reshape(self.n, 3)
        warm_start_rows(self.rows, q, pos, vel, float(estimate.time_s))
        self._estimate = None

    def update(self, sample: SensorSample) -> VehicleEstimate:
        """Fuse one tick of sensor data and return the estimate after it."""
        n = self.n
        imu = sample.accel is not None and sample.gyro is not None
        due = np.array(
            [imu, sample.mag is not None, sample.baro is not None, sample.gps is not None]
        )
        if not due.any():
            return self.estimate
        gyro = _rows(sample.gyro, n, 3) if imu else _NO_READING
        accel = _rows(sample.accel, n, 3) if imu else _NO_READING
        mag = _rows(sample.mag, n, 3) if due[1] else _NO_READING
        baro = _rows(sample.baro.altitude_amsl_m, n, 1) if due[2] else _NO_BARO
        if due[3]:
            gps = sample.gps
            geo = np.stack(np.broadcast_arrays(gps.lat_deg, gps.lon_deg, gps.alt_amsl_m), -1)
            geo = _rows(geo, n, 3)
            vel = _rows(gps.vel_ned, n, 3)
            ok = np.ascontiguousarray(np.broadcast_to(gps.fix_type >= 3, (n,)))
        else:
            geo = vel = _NO_READING
            ok = _NO_FIX
        update_rows(self.rows, sample.time_s, due, gyro, accel, mag, baro, geo, vel, ok,
                    self.params_vector)  # fmt: skip
        self._estimate = None
        return self.estimate

    def _make_estimate(self) -> VehicleEstimate:
        z = self.rows
        p = self.params
        # One copy; the estimate's arrays are views of it, so they never change.
        s = z[:, :PACKED_SIZE].copy()
        if self.n == 1:
            # Python floats and the shared read-only flags: for one vehicle, numpy's
            # per-call overhead would be most of the cost.
            r = s[0].tolist()
            t = r[PACKED_TIME]
            gps = (t - r[PACKED_T_GPS]) < p.gps_timeout_s
            baro = (t - r[PACKED_T_BARO]) < p.baro_timeout_s  # NaN: never read
            position_valid, altitude_valid, attitude_valid, heading_valid = (
                self._true if flag else self._false
                for flag in (
                    r[PACKED_POSITION_INIT] != 0.0 and gps,
                    r[PACKED_ALT_INIT] != 0.0 and (gps or baro),
                    r[PACKED_ATT_INIT] != 0.0,
                    r[PACKED_HEAD_INIT] != 0.0,
                )
            )
        else:
            t = float(s[:, PACKED_TIME].max())
            gps_fresh = (t - s[:, PACKED_T_GPS]) < p.gps_timeout_s
            baro_fresh = (t - s[:, PACKED_T_BARO]) < p.baro_timeout_s  # NaN: never read
            position_valid = (s[:, PACKED_POSITION_INIT] != 0.0) & gps_fresh
            altitude_valid = (s[:, PACKED_ALT_INIT] != 0.0) & (gps_fresh | baro_fresh)
            attitude_valid = s[:, PACKED_ATT_INIT] != 0.0
            heading_valid = s[:, PACKED_HEAD_INIT] != 0.0
        return VehicleEstimate(
            time_s=t,
            position_ned=s[:, PACKED_POSITION : PACKED_POSITION + 3],
            velocity_ned=s[:, PACKED_VELOCITY : PACKED_VELOCITY + 3],
            acceleration_ned=s[:, PACKED_ACCELERATION : PACKED_ACCELERATION + 3],
            quaternion=s[:, PACKED_Q : PACKED_Q + 4],
            euler=s[:, PACKED_EULER : PACKED_EULER + 3],
            rates=s[:, PACKED_RATES : PACKED_RATES + 3],
            gyro_bias=s[:, PACKED_GYRO_BIAS : PACKED_GYRO_BIAS + 3],
            accel_bias_down=s[:, PACKED_ACCEL_BIAS_DOWN],
            attitude_valid=attitude_valid,
            heading_valid=heading_valid,
            altitude_valid=altitude_valid,
            position_valid=position_valid,
        )


def _rows(a, n: int, width: int) -> np.ndarray:
    """``a`` as a C-contiguous float array ``(n, width)`` (``(n,)`` for width 1)."""
    shape = (n,) if width == 1 else (n, width)
    a = np.asarray(a, dtype=float)
    if a.shape != shape:
        a = np.broadcast_to(a, shape)
    return np.ascontiguousarray(a)


def estimate_from_truth(
    state: KinematicState, time_s: float = 0.0, acceleration_ned: np.ndarray | None = None
) -> VehicleEstimate:
    """The ideal-sensors estimate: the true state of ``state``, every flag valid.

    ``acceleration_ned`` (m/s^2, NED, (N, 3)) is the true kinematic acceleration if the
    caller has it; zeros otherwise.
    """
    position = np.array(state.position, dtype=float)
    n = position.shape[0]
    q = np.array(state.quaternion, dtype=float)
    acc = np.zeros((n, 3)) if acceleration_ned is None else np.array(acceleration_ned, float)
    valid = np.ones(n, dtype=bool)
    return VehicleEstimate(
        time_s=time_s,
        position_ned=position,
        velocity_ned=np.array(state.velocity, dtype=float),
        acceleration_ned=acc,
        quaternion=q,
        euler=euler_from_quat(q),
        rates=np.array(state.rates, dtype=float),
        gyro_bias=np.zeros((n, 3)),
        accel_bias_down=np.zeros(n),
        attitude_valid=valid,
        heading_valid=valid.copy(),
        altitude_valid=valid.copy(),
        position_valid=valid.copy(),
    )


# --- the packed filter state and its compiled updates ------------------------------------
# One row per vehicle. Quaternion, rotation matrix (row-major) and Euler angles of the
# attitude; the learnt biases; position, velocity and acceleration (NED); the bias-corrected
# rates; the last GPS time and the GPS-aided tilt reference; which parts are initialised;
# the magnetometer reading waiting for the next IMU tick; the last time of each sensor.

PACKED_Q = 0
PACKED_R = 4
PACKED_EULER = 13
PACKED_GYRO_BIAS = 16
PACKED_POSITION = 19
PACKED_VELOCITY = 22
PACKED_ACCELERATION = 25
PACKED_ACCEL_BIAS_DOWN = 28
PACKED_RATES = 29
PACKED_T_GPS = 32
PACKED_GPS_VEL_PREV = 33
PACKED_GPS_VEL_PREV_T = 36
PACKED_DV_PREDICTED = 37
PACKED_TILT_APPLIED = 40
PACKED_SF_PREDICTED = 43
PACKED_SF_GPS = 46
PACKED_AIDED_ERROR = 49
PACKED_AIDED = 52
PACKED_POSITION_INIT = 53
PACKED_PENDING_MAG = 54
#: Times (s) of the last IMU, magnetometer and barometer reading (NaN: none yet), whether a
#: magnetometer reading waits for the next IMU tick and the interval it covers (s), the
#: time of the newest fused reading (s), and the attitude, heading and height initialised.
PACKED_T_IMU, PACKED_T_MAG, PACKED_T_BARO = 57, 58, 59
PACKED_PENDING, PACKED_PENDING_DT, PACKED_TIME = 60, 61, 62
PACKED_ATT_INIT, PACKED_HEAD_INIT, PACKED_ALT_INIT = 63, 64, 65
PACKED_SIZE = 66

_EP_TILT, _EP_HEADING, _EP_BIAS_GAIN, _EP_BIAS_LIMIT, _EP_BIAS_ERR = range(5)
_EP_GATE, _EP_COMP, _EP_TAU, _EP_KP, _EP_KPV, _EP_KV = 5, 6, 7, 8, 11, 14
_EP_GPS_AB, _EP_BARO_P, _EP_BARO_V, _EP_BARO_AB, _EP_AB_LIMIT = 17, 18, 19, 20, 21
_EP_GPS_TIMEOUT, _EP_DECL, _EP_G, _EP_HOME_ALT = 22, 24, 25, 26
_EP_SIN_LAT0, _EP_COS_LAT0, _EP_HOME_LON = 27, 28, 29
PARAMS_SIZE = 30

_NO_READING = np.zeros((1, 3))
_NO_BARO = np.zeros(1)
_NO_FIX = np.zeros(1, dtype=bool)


def packed_params(p: EstimatorParams, home: GeoPoint) -> np.ndarray:
    """Gains and environment for the row updates (``_EP_*`` indices), ``(PARAMS_SIZE,)``."""
    lat0 = np.radians(home.lat_deg)
    return np.array(
        [
            p.tilt_gain,
            p.heading_gain,
            p.gyro_bias_gain,
            p.gyro_bias_limit,
            p.gyro_bias_error_limit,
            p.accel_gate,
            float(p.accel_compensation),
            p.gps_accel_time_constant_s,
            *p.gps_position_gain,
            *p.gps_position_velocity_gain,
            *p.gps_velocity_gain,
            p.gps_accel_bias_gain,
            p.baro_position_gain,
            p.baro_velocity_gain,
            p.baro_accel_bias_gain,
            p.accel_bias_limit,
            p.gps_timeout_s,
            p.baro_timeout_s,
            np.radians(p.mag_declination_deg),
            p.gravity,
            home.alt_amsl_m,
            np.sin(lat0),
            np.cos(lat0),
            home.lon_deg,
        ]
    )


def initial_rows(n: int, p: EstimatorParams) -> np.ndarray:
    """The filter state of ``n`` vehicles before any reading: level, at the origin."""
    z = np.zeros((n, PACKED_SIZE))
    z[:, PACKED_Q] = 1.0
    z[:, PACKED_R] = z[:, PACKED_R + 4] = z[:, PACKED_R + 8] = 1.0
    z[:, PACKED_T_GPS] = -np.inf
    z[:, PACKED_GPS_VEL_PREV_T] = -np.inf
    z[:, PACKED_SF_PREDICTED + 2] = -p.gravity
    z[:, PACKED_SF_GPS + 2] = -p.gravity
    z[:, PACKED_T_IMU : PACKED_T_BARO + 1] = np.nan
    return z


def warm_start_rows(
    z: np.ndarray, q: np.ndarray, position: np.ndarray, velocity: np.ndarray, t: float
) -> None:
    """Rows ``z`` as a converged filter at ``q``, ``position``, ``velocity`` at time ``t`` (s)."""
    for b in range(z.shape[0]):
        z[b, PACKED_Q : PACKED_Q + 4] = q[b]
        _attitude_from_quaternion(z[b])
    z[:, PACKED_POSITION : PACKED_POSITION + 3] = position
    z[:, PACKED_VELOCITY : PACKED_VELOCITY + 3] = velocity
    z[:, PACKED_ATT_INIT] = z[:, PACKED_HEAD_INIT] = z[:, PACKED_ALT_INIT] = 1.0
    z[:, PACKED_POSITION_INIT] = 1.0
    z[:, PACKED_PENDING] = 0.0
    z[:, PACKED_T_IMU] = z[:, PACKED_T_MAG] = z[:, PACKED_T_BARO] = t
    z[:, PACKED_TIME] = t


@kernel(inline="always")
def _clip(v, lim):  # pragma: no cover - compiled
    """``np.minimum(np.maximum(v, -lim), lim)`` of one float (NaN passes)."""
    if v < -lim:
        return -lim
    if v > lim:
        return lim
    return v


@kernel(inline="always")
def _tilt_correction(z, gyro, r, t0, t1, t2, j, tilt_gain, dt, k_bias, clip):  # pragma: no cover
    """Body axis ``j``'s rotation and gyro-bias step from the NED tilt error ``t``."""
    err = t0 * r[j] + t1 * r[3 + j] + t2 * r[6 + j]
    return (gyro[j] - z[PACKED_GYRO_BIAS + j] + tilt_gain * err) * dt, k_bias * _clip(err, clip)


@kernel(inline="always")
def _tilt_error_ned(z, r, accel, t, P):  # pragma: no cover - compiled
    """The small NED rotation (rad) that would bring the tilt onto its reference: the
    GPS-aided one while fresh, else the accelerometer against gravity (see the module
    docstring), trusting a reading less the further its magnitude is from g."""
    if P[_EP_COMP] != 0.0:
        fresh = (t - z[PACKED_GPS_VEL_PREV_T]) < P[_EP_GPS_TIMEOUT]
        if fresh and z[PACKED_AIDED] != 0.0:
            return z[PACKED_AIDED_ERROR], z[PACKED_AIDED_ERROR + 1], z[PACKED_AIDED_ERROR + 2]
    a0, a1, a2 = accel[0], accel[1], accel[2]
    f0 = r[0] * a0 + r[1] * a1 + r[2] * a2
    f1 = r[3] * a0 + r[4] * a1 + r[5] * a2
    f2 = r[6] * a0 + r[7] * a1 + r[8] * a2
    f_norm = np.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    trust = 1.0 - np.abs(f_norm - P[_EP_G]) * (1.0 / P[_EP_GATE])
    if trust < 0.0:
        trust = 0.0
    scale = trust / max(f_norm, 1e-9)
    # (f x -g_hat) / |f| for g_hat = down: [-f_e, f_n, 0] / |f|.
    return -f1 * scale, f0 * scale, 0.0


@kernel(inline="always")
def _rotate_attitude(z, r, rot0, rot1, rot2):  # pragma: no cover - compiled
    """q <- normalise(q (x) [1, tan(|theta|/2) theta/|theta|]) for the body rotation theta
    (rad), with tan(h) ~ h + h^3/3; then the rotation matrix of the new q."""
    q = z[PACKED_Q : PACKED_Q + 4]
    fac = 0.5 + (rot0 * rot0 + rot1 * rot1 + rot2 * rot2) * (1.0 / 24.0)
    v0, v1, v2 = rot0 * fac, rot1 * fac, rot2 * fac
    w, x, y, zz = q[0], q[1], q[2], q[3]
    n0 = w + (-(x * v0) - y * v1 - zz * v2)
    n1 = x + (w * v0 + y * v2 - zz * v1)
    n2 = y + (w * v1 - x * v2 + zz * v0)
    n3 = zz + (w * v2 + x * v1 - y * v0)
    norm = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
    q[0] = n0 / norm
    q[1] = n1 / norm
    q[2] = n2 / norm
    q[3] = n3 / norm
    rotation_from_quat_into(q, r)


@kernel(inline="always")
def _predict_translation(z, r, accel, dt, P):  # pragma: no cover - compiled
    """Position and velocity predicted over ``dt`` (s) with the rotated accelerometer."""
    a0, a1, a2 = accel[0], accel[1], accel[2]
    for i in range(3):
        acc = r[3 * i] * a0 + r[3 * i + 1] * a1 + r[3 * i + 2] * a2
        acc = acc + (P[_EP_G] if i == 2 else 0.0)
        if i == 2:
            acc = acc - z[PACKED_ACCEL_BIAS_DOWN]
        dv = acc * dt
        vel = z[PACKED_VELOCITY + i]
        z[PACKED_POSITION + i] = z[PACKED_POSITION + i] + (vel + 0.5 * dv) * dt
        z[PACKED_VELOCITY + i] = vel + dv
        z[PACKED_ACCELERATION + i] = acc
        z[PACKED_DV_PREDICTED + i] = z[PACKED_DV_PREDICTED + i] + dv


@kernel
def imu_update_row(z, gyro, accel, t, dt, pending, dt_mag, P):  # pragma: no cover - compiled
    """The IMU step of one initialised vehicle (``dt`` already limited): propagate and
    correct the attitude (and the heading with a pending magnetometer reading over
    ``dt_mag``), learn the gyro bias, predict position and velocity.

    The corrections use the attitude of the previous tick: they are slow, so the few
    milliseconds do not matter. The integral sees errors clipped to what a gyro bias can
    cause, so a large initial misalignment is removed by the proportional path.
    """
    r = z[PACKED_R : PACKED_R + 9]
    t0, t1, t2 = _tilt_error_ned(z, r, accel, t, P)
    tilt_gain = P[_EP_TILT]
    clip = P[_EP_BIAS_ERR]
    k_bias = P[_EP_BIAS_GAIN] * dt
    rot0, bias0 = _tilt_correction(z, gyro, r, t0, t1, t2, 0, tilt_gain, dt, k_bias, clip)
    rot1, bias1 = _tilt_correction(z, gyro, r, t0, t1, t2, 1, tilt_gain, dt, k_bias, clip)
    rot2, bias2 = _tilt_correction(z, gyro, r, t0, t1, t2, 2, tilt_gain, dt, k_bias, clip)
    k = tilt_gain * dt
    z[PACKED_TILT_APPLIED] = z[PACKED_TILT_APPLIED] + k * t0
    z[PACKED_TILT_APPLIED + 1] = z[PACKED_TILT_APPLIED + 1] + k * t1
    z[PACKED_TILT_APPLIED + 2] = z[PACKED_TILT_APPLIED + 2] + k * t2

    if pending:
        # Heading: rotate about NED down (row 2 of R is that axis in body coordinates).
        m = z[PACKED_PENDING_MAG : PACKED_PENDING_MAG + 3]
        m0 = r[0] * m[0] + r[1] * m[1] + r[2] * m[2]
        m1 = r[3] * m[0] + r[4] * m[1] + r[5] * m[2]
        heading_err = wrap_pi_scalar(np.arctan2(m1, m0) - P[_EP_DECL])
        k_rot = P[_EP_HEADING] * dt_mag
        k_bias = P[_EP_BIAS_GAIN] * dt_mag
        err = -heading_err * r[6]
        rot0, bias0 = rot0 + k_rot * err, bias0 + k_bias * _clip(err, clip)
        err = -heading_err * r[7]
        rot1, bias1 = rot1 + k_rot * err, bias1 + k_bias * _clip(err, clip)
        err = -heading_err * r[8]
        rot2, bias2 = rot2 + k_rot * err, bias2 + k_bias * _clip(err, clip)

    _rotate_attitude(z, r, rot0, rot1, rot2)
    lim = P[_EP_BIAS_LIMIT]
    for j, step in enumerate((bias0, bias1, bias2)):
        bias = _clip(z[PACKED_GYRO_BIAS + j] - step, lim)
        z[PACKED_GYRO_BIAS + j] = bias
        z[PACKED_RATES + j] = gyro[j] - bias
    _predict_translation(z, r, accel, dt, P)
    z[PACKED_EULER] = np.arctan2(r[7], r[8])
    z[PACKED_EULER + 1] = np.arctan2(-r[6], np.hypot(r[7], r[8]))
    z[PACKED_EULER + 2] = np.arctan2(r[3], r[0])


@kernel(inline="always")
def _bump_accel_bias(z, step, P):  # pragma: no cover - compiled
    z[PACKED_ACCEL_BIAS_DOWN] = _clip(z[PACKED_ACCEL_BIAS_DOWN] + step, P[_EP_AB_LIMIT])


@kernel
def baro_update_row(z, alt_amsl_m, dt, P):  # pragma: no cover - compiled
    """The barometer step of one vehicle with its height already established."""
    down = P[_EP_HOME_ALT] - alt_amsl_m
    err = down - z[PACKED_POSITION + 2]
    z[PACKED_POSITION + 2] += P[_EP_BARO_P] * dt * err
    z[PACKED_VELOCITY + 2] += P[_EP_BARO_V] * dt * err
    _bump_accel_bias(z, -P[_EP_BARO_AB] * dt * err, P)


@kernel
def _sinc(x):  # pragma: no cover - compiled
    """``np.sinc`` of one float."""
    y = np.pi * x
    if y == 0.0:
        y = np.finfo(np.float64).eps
    return np.sin(y) / y


@kernel
def gps_update_row(z, geo, vel, t, ok, altitude_init, P):  # pragma: no cover - compiled
    """The GPS step of one vehicle.

    ``geo`` is the fix's [lat, lon (deg), alt AMSL (m)], ``vel`` its NED velocity (m/s).
    """
    # geodetic_to_ned, term by term.
    lat = geo[0] * (np.pi / 180.0)
    dlon = (geo[1] - P[_EP_HOME_LON]) * (np.pi / 180.0)
    sin_lat0, cos_lat0 = P[_EP_SIN_LAT0], P[_EP_COS_LAT0]
    sin_lat, cos_lat = np.sin(lat), np.cos(lat)
    cos_dlon = np.cos(dlon)
    cos_c = min(max(sin_lat0 * sin_lat + cos_lat0 * cos_lat * cos_dlon, -1.0), 1.0)
    c = np.arccos(cos_c)
    k = 1.0 / _sinc(c / np.pi)
    measured = np.empty(3)
    measured[0] = k * (cos_lat0 * sin_lat - sin_lat0 * cos_lat * cos_dlon) * EARTH_RADIUS_M
    measured[1] = k * cos_lat * np.sin(dlon) * EARTH_RADIUS_M
    measured[2] = P[_EP_HOME_ALT] - geo[2]

    if P[_EP_COMP] != 0.0:
        _update_tilt_reference_row(z, t, ok, vel, P)

    init = z[PACKED_POSITION_INIT] != 0.0
    first = ok and not init
    w = (1.0 if ok and init else 0.0) * min(t - z[PACKED_T_GPS], 0.5)
    err_v2 = vel[2] - z[PACKED_VELOCITY + 2]
    for i in range(3):
        err_p = measured[i] - z[PACKED_POSITION + i]
        err_v = vel[i] - z[PACKED_VELOCITY + i]
        position = z[PACKED_POSITION + i] + w * P[_EP_KP + i] * err_p
        velocity = z[PACKED_VELOCITY + i] + w * (P[_EP_KPV + i] * err_p + P[_EP_KV + i] * err_v)
        if first:
            # First fix: taken as it is, except a barometric height already established.
            keep_height = i == 2 and altitude_init
            position = z[PACKED_POSITION + i] if keep_height else measured[i]
            velocity = vel[i]
        z[PACKED_POSITION + i] = position
        z[PACKED_VELOCITY + i] = velocity
    _bump_accel_bias(z, -P[_EP_GPS_AB] * w * err_v2, P)
    if ok:
        z[PACKED_POSITION_INIT] = 1.0
        z[PACKED_T_GPS] = t


@kernel(inline="always")
def _update_tilt_reference_row(z, t, ok, vel, P):  # pragma: no cover - compiled
    """Fold one GPS interval into the vehicle's GPS-aided tilt reference."""
    g = P[_EP_G]
    interval = t - z[PACKED_GPS_VEL_PREV_T]
    usable = ok and interval > 0.0 and interval < P[_EP_GPS_TIMEOUT]
    if not usable:
        interval = 1.0
    alpha = interval / (P[_EP_TAU] + interval) if usable else 0.0
    sfp = z[PACKED_SF_PREDICTED : PACKED_SF_PREDICTED + 3]
    sfg = z[PACKED_SF_GPS : PACKED_SF_GPS + 3]
    ta = z[PACKED_TILT_APPLIED : PACKED_TILT_APPLIED + 3]
    # previous = sf_predicted + tilt_applied x sf_predicted
    c0 = ta[1] * sfp[2] - ta[2] * sfp[1]
    c1 = ta[2] * sfp[0] - ta[0] * sfp[2]
    c2 = ta[0] * sfp[1] - ta[1] * sfp[0]
    prev = (sfp[0] + c0, sfp[1] + c1, sfp[2] + c2)
    for i in range(3):
        gi = g if i == 2 else 0.0
        sf_pred = z[PACKED_DV_PREDICTED + i] / interval - gi
        sf_gps = (vel[i] - z[PACKED_GPS_VEL_PREV + i]) / interval - gi
        sfp[i] = prev[i] + alpha * (sf_pred - prev[i])
        sfg[i] = sfg[i] + alpha * (sf_gps - sfg[i])
    norm_p = np.sqrt(sfp[0] * sfp[0] + sfp[1] * sfp[1] + sfp[2] * sfp[2])
    norm_g = np.sqrt(sfg[0] * sfg[0] + sfg[1] * sfg[1] + sfg[2] * sfg[2])
    scale = 1.0 / max(norm_p * norm_g, 1e-9)
    z[PACKED_AIDED_ERROR] = (sfp[1] * sfg[2] - sfp[2] * sfg[1]) * scale
    z[PACKED_AIDED_ERROR + 1] = (sfp[2] * sfg[0] - sfp[0] * sfg[2]) * scale
    z[PACKED_AIDED_ERROR + 2] = (sfp[0] * sfg[1] - sfp[1] * sfg[0]) * scale
    if usable:
        z[PACKED_AIDED] = 1.0
    if ok:
        for i in range(3):
            z[PACKED_DV_PREDICTED + i] = 0.0
            z[PACKED_TILT_APPLIED + i] = 0.0
            z[PACKED_GPS_VEL_PREV + i] = vel[i]
        z[PACKED_GPS_VEL_PREV_T] = t


@kernel
def _attitude_from_quaternion(z):  # pragma: no cover - compiled
    """The rotation matrix and Euler angles of row ``z`` from its quaternion."""
    r = z[PACKED_R : PACKED_R + 9]
    rotation_from_quat_into(z[PACKED_Q : PACKED_Q + 4], r)
    z[PACKED_EULER] = np.arctan2(r[7], r[8])
    z[PACKED_EULER + 1] = np.arctan2(-r[6], np.hypot(r[7], r[8]))
    z[PACKED_EULER + 2] = np.arctan2(r[3], r[0])


@kernel
def _set_attitude(z, roll, pitch, yaw):  # pragma: no cover - compiled
    quat_from_euler_into(roll, pitch, yaw, z[PACKED_Q : PACKED_Q + 4])
    _attitude_from_quaternion(z)


@kernel
def _align_heading(z, mag, P):  # pragma: no cover - compiled
    """Yaw from the magnetometer reading ``mag`` (body FRD) at the estimated roll and pitch."""
    roll, pitch = z[PACKED_EULER], z[PACKED_EULER + 1]
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    # The field in the yaw-only frame: undo roll, then pitch.
    north = cp * mag[0] + sp * (sr * mag[1] + cr * mag[2])
    east = cr * mag[1] - sr * mag[2]
    _set_attitude(z, roll, pitch, wrap_pi_scalar(P[_EP_DECL] - np.arctan2(east, north)))
    z[PACKED_HEAD_INIT] = 1.0


@kernel(inline="always")
def _hold_mag(z, mag):  # pragma: no cover - compiled
    """Keep a magnetometer reading (3,) for the next IMU tick."""
    # Element by element: a slice assignment would compile numba's general broadcasting
    # setitem, seconds of every cold start.
    for j in range(3):
        z[PACKED_PENDING_MAG + j] = mag[j]
    z[PACKED_PENDING] = 1.0


@kernel
def _mag_step(z, t, mag, P):  # pragma: no cover - compiled
    """A magnetometer reading: held for the tilt before the attitude is initialised, the
    heading at the first one after, then fused at the next IMU tick."""
    if z[PACKED_ATT_INIT] == 0.0:
        _hold_mag(z, mag)
        z[PACKED_T_MAG] = t
        return
    if z[PACKED_HEAD_INIT] == 0.0:
        _align_heading(z, mag, P)
        z[PACKED_T_MAG] = t
        return
    # Two readings between IMU ticks: the newer one is fused over both intervals.
    carried = z[PACKED_PENDING_DT] if z[PACKED_PENDING] != 0.0 else 0.0
    t_mag = z[PACKED_T_MAG]
    since = t - t_mag if not np.isnan(t_mag) else 0.0
    z[PACKED_PENDING_DT] = min(carried + since, 0.1)
    _hold_mag(z, mag)
    z[PACKED_T_MAG] = t


@kernel
def _imu_step(z, t, gyro, accel, P):  # pragma: no cover - compiled
    """An IMU reading: the first sets the tilt (and the heading, if a magnetometer reading
    waits), later ones run ``imu_update_row``."""
    if z[PACKED_ATT_INIT] == 0.0:
        a0, a1, a2 = accel[0], accel[1], accel[2]
        _set_attitude(z, np.arctan2(-a1, -a2), np.arctan2(a0, np.hypot(a1, a2)), 0.0)
        z[PACKED_ATT_INIT] = 1.0
        if z[PACKED_PENDING] != 0.0:
            _align_heading(z, z[PACKED_PENDING_MAG : PACKED_PENDING_MAG + 3], P)
            z[PACKED_PENDING] = 0.0
        z[PACKED_T_IMU] = t
        for j in range(3):
            z[PACKED_RATES + j] = gyro[j] - z[PACKED_GYRO_BIAS + j]
        return
    dt = min(max(t - z[PACKED_T_IMU], 0.0), 0.1)
    z[PACKED_T_IMU] = t
    pending = z[PACKED_PENDING] != 0.0
    imu_update_row(z, gyro, accel, t, dt, pending, z[PACKED_PENDING_DT], P)
    z[PACKED_PENDING] = 0.0


@kernel
def _baro_step(z, t, alt_amsl_m, P):  # pragma: no cover - compiled
    """A barometer reading: the first sets the height, later ones correct it."""
    if z[PACKED_ALT_INIT] == 0.0:
        z[PACKED_POSITION + 2] = P[_EP_HOME_ALT] - alt_amsl_m
        z[PACKED_ALT_INIT] = 1.0
        z[PACKED_T_BARO] = t
        return
    t_baro = z[PACKED_T_BARO]
    dt = min(max(t - t_baro, 0.0), 0.1) if not np.isnan(t_baro) else 0.0
    z[PACKED_T_BARO] = t
    baro_update_row(z, alt_amsl_m, dt, P)


@kernel
def update_vehicle(z, t, due, gyro, accel, mag, baro_alt, gps_geo, gps_vel, gps_ok, P):
    """Fuse the readings of one physics step at time ``t`` (s) into the vehicle row ``z``.

    ``due`` (4,) says which of IMU, magnetometer, barometer and GPS readings arrived (the
    others are not read): ``gyro`` (rad/s) and ``accel`` (m/s^2, specific force), both FRD;
    ``mag`` (body field, any unit); ``baro_alt`` the pressure altitude (m AMSL); the fix's
    ``gps_geo`` [lat, lon (deg), alt (m AMSL)] and ``gps_vel`` (m/s, NED), ``gps_ok`` for a
    3-D fix. ``P`` is ``packed_params(...)``.
    """  # pragma: no cover - compiled
    if due[1]:
        _mag_step(z, t, mag, P)
    if due[0]:
        _imu_step(z, t, gyro, accel, P)
    if due[2]:
        _baro_step(z, t, baro_alt, P)
    if due[3]:
        gps_update_row(z, gps_geo, gps_vel, t, gps_ok, z[PACKED_ALT_INIT] != 0.0, P)
        if gps_ok:
            z[PACKED_ALT_INIT] = 1.0
    if due[0] or due[2] or due[3]:
        z[PACKED_TIME] = t


@kernel
def update_rows(z, t, due, gyro, accel, mag, baro_alt, gps_geo, gps_vel, gps_ok, P):
    """``update_vehicle`` of every row of ``z`` with the same ``due``; a reading array of
    one row (the stand-ins for readings not due) serves every vehicle."""  # pragma: no cover
    for b in range(z.shape[0]):
        g = gyro[b if gyro.shape[0] > 1 else 0]
        a = accel[b if accel.shape[0] > 1 else 0]
        m = mag[b if mag.shape[0] > 1 else 0]
        h = baro_alt[b if baro_alt.shape[0] > 1 else 0]
        geo = gps_geo[b if gps_geo.shape[0] > 1 else 0]
        vel = gps_vel[b if gps_vel.shape[0] > 1 else 0]
        ok = gps_ok[b if gps_ok.shape[0] > 1 else 0]
        update_vehicle(z[b], t, due, g, a, m, h, geo, vel, ok, P)
