"""A plain-numpy reference of the complementary-filter estimator (``complementary``).

The flight stack, the scenarios and the tuner all fly the compiled row updates of
``autopilot.estimation.complementary``; this module writes the same filter once more with
numpy over the whole batch, as the readable reference that tests hold the compiled one to.
The module docstring of ``complementary`` describes the filter.
"""

from __future__ import annotations

import numpy as np

from autopilot.estimation import complementary
from autopilot.estimation.complementary import EstimatorParams, VehicleEstimate
from common.geodesy import PX4_SITL_HOME, GeoPoint, geodetic_to_ned
from common.records import GpsFix, SensorSample
from common.rotation import quat_from_euler, wrap_pi


class ReferenceEstimator:
    """The estimator of ``complementary.Estimator`` written with numpy over the batch.

    The same filter, term by term: ``update`` takes one tick of sensor data for all ``n``
    vehicles and returns the newest ``VehicleEstimate``. It is the reference the compiled
    row updates are held to (``tests/test_closed_loop_reference.py``); nothing flies on it.
    """

    def __init__(
        self, n: int, params: EstimatorParams | None = None, home: GeoPoint = PX4_SITL_HOME
    ) -> None:
        self.n = n
        self.params = params if params is not None else EstimatorParams()
        self.home = home
        p = self.params
        self._g_ned = np.array([0.0, 0.0, p.gravity])
        self._declination = np.radians(p.mag_declination_deg)
        self._k_gps_p = np.asarray(p.gps_position_gain, dtype=float)
        self._k_gps_pv = np.asarray(p.gps_position_velocity_gain, dtype=float)
        self._k_gps_v = np.asarray(p.gps_velocity_gain, dtype=float)

        self.q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        self._r = _rotation_matrix(self.q)
        self._euler = np.zeros((n, 3))
        self.gyro_bias = np.zeros((n, 3))
        self.position = np.zeros((n, 3))
        self.velocity = np.zeros((n, 3))
        self.acceleration = np.zeros((n, 3))
        self.accel_bias_down = np.zeros(n)
        self._rates = np.zeros((n, 3))

        self._attitude_init = False
        self._heading_init = False
        self._altitude_init = False
        self._position_init = np.zeros(n, dtype=bool)
        self._t_imu: float | None = None
        self._t_mag: float | None = None
        self._t_baro: float | None = None
        self._t_gps = np.full(n, -np.inf)
        self._pending_mag: np.ndarray | None = None
        self._pending_mag_dt = 0.0

        # GPS-aided tilt reference (see the module docstring). Over the current GPS
        # interval: the velocity change the estimate predicts and the NED rotation the tilt
        # correction applied. Low-passed per interval: the predicted and the GPS-measured
        # mean specific force, and the tilt error between them.
        self._gps_vel_prev = np.zeros((n, 3))
        self._gps_vel_prev_t = np.full(n, -np.inf)
        self._dv_predicted = np.zeros((n, 3))
        self._tilt_applied = np.zeros((n, 3))
        self._sf_predicted = np.tile(-self._g_ned, (n, 1))
        self._sf_gps = np.tile(-self._g_ned, (n, 1))
        self._aided_error_ned = np.zeros((n, 3))
        self._aided = np.zeros(n, dtype=bool)
        self._aided_until = -np.inf  # s; until then every vehicle's GPS aiding is fresh

        self._true = np.ones(n, dtype=bool)
        self._false = np.zeros(n, dtype=bool)
        self._true.flags.writeable = False
        self._false.flags.writeable = False
        self._time_s = 0.0
        self._estimate = self._make_estimate()

    @property
    def estimate(self) -> VehicleEstimate:
        """The newest estimate (the one ``update`` last returned)."""
        return self._estimate

    def load_rows(self, z: np.ndarray) -> None:
        """Take the state of the compiled estimator's rows (``complementary.PACKED_*``);
        the per-vehicle times and flags are read from the first row."""
        c = complementary

        def cols(col: int, width: int) -> np.ndarray:
            block = np.array(z[:, col : col + width], dtype=float)
            return block[:, 0] if width == 1 else block

        def time_or_none(value: float) -> float | None:
            return None if np.isnan(value) else float(value)

        self.q = cols(c.PACKED_Q, 4)
        self._r = cols(c.PACKED_R, 9).reshape(self.n, 3, 3)
        self._euler = cols(c.PACKED_EULER, 3)
        self.gyro_bias = cols(c.PACKED_GYRO_BIAS, 3)
        self.position = cols(c.PACKED_POSITION, 3)
        self.velocity = cols(c.PACKED_VELOCITY, 3)
        self.acceleration = cols(c.PACKED_ACCELERATION, 3)
        self.accel_bias_down = cols(c.PACKED_ACCEL_BIAS_DOWN, 1)
        self._rates = cols(c.PACKED_RATES, 3)
        self._t_gps = cols(c.PACKED_T_GPS, 1)
        self._gps_vel_prev = cols(c.PACKED_GPS_VEL_PREV, 3)
        self._gps_vel_prev_t = cols(c.PACKED_GPS_VEL_PREV_T, 1)
        self._dv_predicted = cols(c.PACKED_DV_PREDICTED, 3)
        self._tilt_applied = cols(c.PACKED_TILT_APPLIED, 3)
        self._sf_predicted = cols(c.PACKED_SF_PREDICTED, 3)
        self._sf_gps = cols(c.PACKED_SF_GPS, 3)
        self._aided_error_ned = cols(c.PACKED_AIDED_ERROR, 3)
        self._aided = cols(c.PACKED_AIDED, 1) != 0.0
        self._position_init = cols(c.PACKED_POSITION_INIT, 1) != 0.0
        first = z[0]
        pending = first[c.PACKED_PENDING] != 0.0
        self._pending_mag = cols(c.PACKED_PENDING_MAG, 3) if pending else None
        self._pending_mag_dt = float(first[c.PACKED_PENDING_DT])
        self._t_imu = time_or_none(first[c.PACKED_T_IMU])
        self._t_mag = time_or_none(first[c.PACKED_T_MAG])
        self._t_baro = time_or_none(first[c.PACKED_T_BARO])
        self._attitude_init = bool(first[c.PACKED_ATT_INIT])
        self._heading_init = bool(first[c.PACKED_HEAD_INIT])
        self._altitude_init = bool(first[c.PACKED_ALT_INIT])
        self._time_s = float(first[c.PACKED_TIME])
        self._aided_until = -np.inf
        if self._aided.all():
            self._aided_until = float(self._gps_vel_prev_t.min()) + self.params.gps_timeout_s
        self._estimate = self._make_estimate()

    def warm_start(self, estimate: VehicleEstimate) -> None:
        """Start from ``estimate`` as a filter that has already converged would.

        For runs that begin in flight (the paper's scenario 1 starts at 50 m and 1 m/s):
        attitude, heading, position and velocity are taken as given; gyro and accelerometer
        biases still have to be learnt, and ``position_valid`` waits for the first GPS fix.
        """
        self._set_attitude(np.array(estimate.quaternion, dtype=float))
        self.position = np.array(estimate.position_ned, dtype=float)
        self.velocity = np.array(estimate.velocity_ned, dtype=float)
        self._attitude_init = True
        self._heading_init = True
        self._altitude_init = True
        self._position_init = np.ones(self.n, dtype=bool)
        self._pending_mag = None
        t = float(estimate.time_s)
        self._t_imu = self._t_mag = self._t_baro = t
        self._estimate = self._make_estimate()

    def update(self, sample: SensorSample) -> VehicleEstimate:
        """Fuse one tick of sensor data and return the estimate after it."""
        t = sample.time_s
        changed = False
        if sample.mag is not None:
            self._take_mag(t, sample.mag)
        if sample.accel is not None and sample.gyro is not None:
            self._imu_update(t, sample.gyro, sample.accel)
            changed = True
        if sample.baro is not None:
            self._baro_update(t, sample.baro.altitude_amsl_m)
            changed = True
        if sample.gps is not None:
            self._gps_update(t, sample.gps)
            changed = True
        if changed:
            self._time_s = t
            self._estimate = self._make_estimate()
        return self._estimate

    # --- attitude -----------------------------------------------------------------------

    def _take_mag(self, t: float, mag: np.ndarray) -> None:
        if not self._attitude_init:
            # Held until the accelerometer gives the tilt the heading needs.
            self._pending_mag, self._t_mag = mag, t
            return
        if not self._heading_init:
            self._align_heading(mag)
            self._t_mag = t
            return
        # Two readings between IMU ticks: the newer one is fused over both intervals.
        carried = self._pending_mag_dt if self._pending_mag is not None else 0.0
        since = t - self._t_mag if self._t_mag is not None else 0.0
        self._pending_mag_dt = min(carried + since, 0.1)
        self._pending_mag, self._t_mag = mag, t

    def _imu_update(self, t: float, gyro: np.ndarray, accel: np.ndarray) -> None:
        p = self.params
        if not self._attitude_init:
            self._initialise_attitude(accel)
            self._t_imu = t
            self._rates = gyro - self.gyro_bias
            return
        dt = min(max(t - self._t_imu, 0.0), 0.1)
        self._t_imu = t
        # The corrections use the attitude of the previous tick: they are slow, so the few
        # milliseconds do not matter, and it saves a second rotation matrix per tick.
        r = self._r

        tilt_ned = self._tilt_error_ned(t, r, accel)
        err = _to_body(r, tilt_ned)
        rotation = (gyro - self.gyro_bias + p.tilt_gain * err) * dt
        # The integral sees errors clipped to what a gyro bias can cause, so a large initial
        # misalignment is removed by the proportional path instead of winding it up.
        clip = p.gyro_bias_error_limit
        bias_step = (p.gyro_bias_gain * dt) * np.minimum(np.maximum(err, -clip), clip)
        self._tilt_applied = self._tilt_applied + (p.tilt_gain * dt) * tilt_ned

        if self._pending_mag is not None:
            # Heading: rotate about NED down (row 2 of R is that axis in body coordinates).
            m_ned = (r @ self._pending_mag[:, :, None])[:, :, 0]
            heading_err = wrap_pi(np.arctan2(m_ned[:, 1], m_ned[:, 0]) - self._declination)
            err_mag = -heading_err[:, None] * r[:, 2, :]
            dt_mag = self._pending_mag_dt
            rotation = rotation + (p.heading_gain * dt_mag) * err_mag
            clipped = np.minimum(np.maximum(err_mag, -clip), clip)
            bias_step = bias_step + (p.gyro_bias_gain * dt_mag) * clipped
            self._pending_mag = None

        self.q = _normalise(_rotate_quaternion(self.q, rotation))
        self._r = r = _rotation_matrix(self.q)
        lim = p.gyro_bias_limit
        self.gyro_bias = np.minimum(np.maximum(self.gyro_bias - bias_step, -lim), lim)
        self._rates = gyro - self.gyro_bias

        # Translation: predict with the rotated accelerometer.
        acc = (r @ accel[:, :, None])[:, :, 0] + self._g_ned
        acc[:, 2] -= self.accel_bias_down
        dv = acc * dt
        self.position = self.position + (self.velocity + 0.5 * dv) * dt
        self.velocity = self.velocity + dv
        self.acceleration = acc
        self._dv_predicted = self._dv_predicted + dv
        self._euler = _euler_from_rotation(r)

    def _tilt_error_ned(self, t: float, r: np.ndarray, accel: np.ndarray) -> np.ndarray:
        """Small NED rotation (rad, (N, 3)) that would bring the tilt onto its reference."""
        if t < self._aided_until:
            return self._aided_error_ned
        # Unaided: the measured specific force, rotated to NED, should point straight up.
        f_ned = (r @ accel[:, :, None])[:, :, 0]
        f_norm = _norm(f_ned)
        g = self.params.gravity
        trust = np.maximum(1.0 - np.abs(f_norm - g) * (1.0 / self.params.accel_gate), 0.0)
        # (f x -g_hat) / |f| for g_hat = down: [-f_e, f_n, 0] / |f|.
        scale = trust / np.maximum(f_norm, 1e-9)
        unaided = np.stack((-f_ned[:, 1] * scale, f_ned[:, 0] * scale, np.zeros(self.n)), axis=1)
        if not self.params.accel_compensation:
            return unaided
        aided = (t - self._gps_vel_prev_t) < self.params.gps_timeout_s
        return np.where((aided & self._aided)[:, None], self._aided_error_ned, unaided)

    def _initialise_attitude(self, accel: np.ndarray) -> None:
        roll, pitch = _tilt_from_accel(accel)
        self._set_attitude(quat_from_euler(roll, pitch, np.zeros_like(roll)))
        self._attitude_init = True
        if self._pending_mag is not None:
            self._align_heading(self._pending_mag)
            self._pending_mag = None

    def _align_heading(self, mag: np.ndarray) -> None:
        roll, pitch = self._euler[:, 0], self._euler[:, 1]
        yaw = _yaw_from_mag(mag, roll, pitch, self._declination)
        self._set_attitude(quat_from_euler(roll, pitch, yaw))
        self._heading_init = True

    def _set_attitude(self, q: np.ndarray) -> None:
        self.q = q
        self._r = _rotation_matrix(q)
        self._euler = _euler_from_rotation(self._r)

    # --- translation --------------------------------------------------------------------

    def _baro_update(self, t: float, alt_amsl_m: np.ndarray) -> None:
        p = self.params
        down = self.home.alt_amsl_m - alt_amsl_m
        if not self._altitude_init:
            self.position = self.position.copy()
            self.position[:, 2] = down
            self._altitude_init = True
            self._t_baro = t
            return
        dt = min(max(t - self._t_baro, 0.0), 0.1)
        self._t_baro = t
        err = down - self.position[:, 2]
        self.position = self.position.copy()
        self.velocity = self.velocity.copy()
        self.position[:, 2] += p.baro_position_gain * dt * err
        self.velocity[:, 2] += p.baro_velocity_gain * dt * err
        self._bump_accel_bias(-p.baro_accel_bias_gain * dt * err)

    def _gps_update(self, t: float, gps: GpsFix) -> None:
        p = self.params
        ok = gps.fix_type >= 3
        measured = geodetic_to_ned(gps.lat_deg, gps.lon_deg, gps.alt_amsl_m, self.home)
        vel = gps.vel_ned

        if p.accel_compensation:
            self._update_tilt_reference(t, ok, vel)

        first = ok & ~self._position_init
        fuse = ok & self._position_init
        dt = np.minimum(t - self._t_gps, 0.5)[:, None]
        err_p = measured - self.position
        err_v = vel - self.velocity
        w = np.where(fuse, 1.0, 0.0)[:, None] * dt
        position = self.position + w * self._k_gps_p * err_p
        velocity = self.velocity + w * (self._k_gps_pv * err_p + self._k_gps_v * err_v)
        self._bump_accel_bias(-p.gps_accel_bias_gain * w[:, 0] * err_v[:, 2])

        # First fix: take it as it is, but keep a barometric height already established.
        snap = measured.copy()
        if self._altitude_init:
            snap[:, 2] = self.position[:, 2]
        self.position = np.where(first[:, None], snap, position)
        self.velocity = np.where(first[:, None], vel, velocity)
        self._position_init = self._position_init | ok
        self._t_gps = np.where(ok, t, self._t_gps)
        if not self._altitude_init and ok.all():
            self._altitude_init = True

    def _update_tilt_reference(self, t: float, ok: np.ndarray, vel: np.ndarray) -> None:
        """Fold one GPS interval into the GPS-aided tilt reference of the vehicles ``ok``."""
        p = self.params
        interval = t - self._gps_vel_prev_t
        usable = ok & (interval > 0.0) & (interval < p.gps_timeout_s)
        interval = np.where(usable, interval, 1.0)[:, None]
        sf_predicted = self._dv_predicted / interval - self._g_ned
        sf_gps = (vel - self._gps_vel_prev) / interval - self._g_ned
        # Turn the filtered prediction with the corrections made since it was formed.
        previous = self._sf_predicted + _cross(self._tilt_applied, self._sf_predicted)
        alpha = np.where(usable[:, None], interval / (p.gps_accel_time_constant_s + interval), 0.0)
        self._sf_predicted = previous + alpha * (sf_predicted - previous)
        self._sf_gps = self._sf_gps + alpha * (sf_gps - self._sf_gps)
        scale = 1.0 / np.maximum(_norm(self._sf_predicted) * _norm(self._sf_gps), 1e-9)
        self._aided_error_ned = _cross(self._sf_predicted, self._sf_gps) * scale[:, None]
        self._aided = self._aided | usable

        restart = ok[:, None]
        self._dv_predicted = np.where(restart, 0.0, self._dv_predicted)
        self._tilt_applied = np.where(restart, 0.0, self._tilt_applied)
        self._gps_vel_prev = np.where(restart, vel, self._gps_vel_prev)
        self._gps_vel_prev_t = np.where(ok, t, self._gps_vel_prev_t)
        if self._aided.all():
            self._aided_until = float(self._gps_vel_prev_t.min()) + p.gps_timeout_s

    def _bump_accel_bias(self, step: np.ndarray) -> None:
        lim = self.params.accel_bias_limit
        self.accel_bias_down = np.minimum(np.maximum(self.accel_bias_down + step, -lim), lim)

    def _make_estimate(self) -> VehicleEstimate:
        p = self.params
        t = self._time_s
        gps_fresh = (t - self._t_gps) < p.gps_timeout_s
        baro_fresh = self._t_baro is not None and (t - self._t_baro) < p.baro_timeout_s
        altitude_valid = gps_fresh | baro_fresh if self._altitude_init else self._false
        return VehicleEstimate(
            time_s=t,
            position_ned=self.position,
            velocity_ned=self.velocity,
            acceleration_ned=self.acceleration,
            quaternion=self.q,
            euler=self._euler,
            rates=self._rates,
            gyro_bias=self.gyro_bias,
            accel_bias_down=self.accel_bias_down,
            attitude_valid=self._true if self._attitude_init else self._false,
            heading_valid=self._true if self._heading_init else self._false,
            altitude_valid=altitude_valid,
            position_valid=self._position_init & gps_fresh,
        )


def _tilt_from_accel(accel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch (rad) at which a resting vehicle would read specific force ``accel``."""
    fx, fy, fz = accel[:, 0], accel[:, 1], accel[:, 2]
    return np.arctan2(-fy, -fz), np.arctan2(fx, np.hypot(fy, fz))


def _yaw_from_mag(
    mag: np.ndarray, roll: np.ndarray, pitch: np.ndarray, declination: float
) -> np.ndarray:
    """Yaw (rad) of a vehicle at ``roll``/``pitch`` reading body field ``mag`` (any unit)."""
    mx, my, mz = mag[:, 0], mag[:, 1], mag[:, 2]
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    # The field in the yaw-only frame: undo roll, then pitch.
    north = cp * mx + sp * (sr * my + cr * mz)
    east = cr * my - sr * mz
    return wrap_pi(declination - np.arctan2(east, north))


# Bilinear maps written as one small matrix product over an outer product: far cheaper than
# a dozen separate operations on length-N arrays when N is small (this runs every 4 ms).
def _bilinear_table(entries: dict[tuple[int, int, int], float], a: int, b: int, out: int):
    table = np.zeros((a, b, out))
    for (i, j, k), v in entries.items():
        table[i, j, k] = v
    return table.reshape(a * b, out)


# q ⊗ [0, v] for a quaternion q and a vector v.
_QMUL_VECTOR = _bilinear_table(
    {
        (1, 0, 0): -1, (2, 1, 0): -1, (3, 2, 0): -1,
        (0, 0, 1): 1, (2, 2, 1): 1, (3, 1, 1): -1,
        (0, 1, 2): 1, (1, 2, 2): -1, (3, 0, 2): 1,
        (0, 2, 3): 1, (1, 1, 3): 1, (2, 0, 3): -1,
    },
    4, 3, 4,
)  # fmt: skip
_QQ_TO_R = _bilinear_table(
    {
        (0, 0, 0): 1, (1, 1, 0): 1, (2, 2, 0): -1, (3, 3, 0): -1,
        (0, 0, 4): 1, (1, 1, 4): -1, (2, 2, 4): 1, (3, 3, 4): -1,
        (0, 0, 8): 1, (1, 1, 8): -1, (2, 2, 8): -1, (3, 3, 8): 1,
        (1, 2, 1): 2, (0, 3, 1): -2, (1, 3, 2): 2, (0, 2, 2): 2,
        (1, 2, 3): 2, (0, 3, 3): 2, (2, 3, 5): 2, (0, 1, 5): -2,
        (1, 3, 6): 2, (0, 2, 6): -2, (2, 3, 7): 2, (0, 1, 7): 2,
    },
    4, 4, 9,
)  # fmt: skip
_CROSS = _bilinear_table(
    {(1, 2, 0): 1, (2, 1, 0): -1, (2, 0, 1): 1, (0, 2, 1): -1, (0, 1, 2): 1, (1, 0, 2): -1},
    3, 3, 3,
)  # fmt: skip


def _outer(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a[:, :, None] * b[:, None, :]).reshape(a.shape[0], -1)


def _rotation_matrix(q: np.ndarray) -> np.ndarray:
    """Body-to-NED rotation matrices (N, 3, 3) of unit quaternions (N, 4)."""
    return (_outer(q, q) @ _QQ_TO_R).reshape(q.shape[0], 3, 3)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (N, 3) arrays."""
    return _outer(a, b) @ _CROSS


def _to_body(r: np.ndarray, v_ned: np.ndarray) -> np.ndarray:
    """``R^T v`` for rotation matrices (N, 3, 3) and NED vectors (N, 3)."""
    return (v_ned[..., None, :] @ r)[:, 0, :]


def _norm(v: np.ndarray) -> np.ndarray:
    return np.sqrt((v * v).sum(axis=1))


def _normalise(q: np.ndarray) -> np.ndarray:
    return q / _norm(q)[:, None]


def _rotate_quaternion(q: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """``q ⊗ dq(theta)``, unnormalised, for body-frame rotation vectors ``theta`` (N, 3), rad.

    ``dq`` is written as ``[1, tan(|theta|/2) theta/|theta|]``, a multiple of the rotation's
    unit quaternion, with tan(h) ~ h + h^3/3: the angle is exact to 1e-8 rad at the largest
    rotation one 4 ms IMU tick sees (25 rad/s). The caller normalises.
    """
    v = theta * (0.5 + (theta * theta).sum(axis=1, keepdims=True) * (1.0 / 24.0))
    return q + _outer(q, v) @ _QMUL_VECTOR


def _euler_from_rotation(r: np.ndarray) -> np.ndarray:
    """Z-Y-X Euler angles ``[roll, pitch, yaw]`` (N, 3), rad, of rotation matrices (N, 3, 3).

    Pitch is ``atan2(-R20, hypot(R21, R22))``, the same angle as ``asin(-R20)`` without
    its loss of precision near +-90 deg, so all three come from one arctan2.
    """
    flat = r.reshape(r.shape[0], 9)
    num = flat[:, _EULER_NUM]
    den = flat[:, _EULER_DEN]
    num[:, 1] = -num[:, 1]
    den[:, 1] = np.hypot(flat[:, 7], flat[:, 8])
    return np.arctan2(num, den)


_EULER_NUM = np.array([7, 6, 3])  # R21 (roll), R20 (pitch), R10 (yaw)
_EULER_DEN = np.array([8, 0, 0])  # R22, (replaced), R00
