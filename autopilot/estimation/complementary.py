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

All arrays have a leading batch dimension N; units SI, local NED about ``home``, body FRD,
radians. Every update builds new arrays, so a ``VehicleEstimate`` once returned never
changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from common.geodesy import EARTH_RADIUS_M, PX4_SITL_HOME, GeoPoint, geodetic_to_ned
from common.records import GpsFix, SensorSample
from common.rotation import (
    euler_from_quat,
    quat_from_euler,
    rotation_from_quat_into,
    wrap_pi,
    wrap_pi_scalar,
)
from sim.airframe import AirframeState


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


class _State:
    """A public state array of ``Estimator``, kept current while the compiled update runs."""

    def __set_name__(self, owner, name: str) -> None:
        self.slot = "_state_" + name

    def __get__(self, obj, objtype=None):
        if obj is None:
            return self
        if obj._packed is not None:
            obj._leave_compiled()
        return obj.__dict__[self.slot]

    def __set__(self, obj, value) -> None:
        if obj.__dict__.get("_packed") is not None:
            obj._leave_compiled()
        obj.__dict__[self.slot] = value


class Estimator:
    """Attitude, velocity and position of ``n`` vehicles from their ``SensorSample`` stream.

    Call ``update`` once per physics step with whatever the sensors produced; it returns
    the newest ``VehicleEstimate``. Attitude initialises from the first accelerometer
    reading (level-flight assumption) and the first magnetometer reading (yaw); position
    and velocity from the first GPS fix, height from the first barometer reading.

    Once every vehicle is initialised, ``update`` runs compiled (``update_rows``) on a
    packed copy of the state; reading one of the public state arrays below hands the state
    back to the attributes, and the next update packs it again.
    """

    q = _State()
    gyro_bias = _State()
    position = _State()
    velocity = _State()
    acceleration = _State()
    accel_bias_down = _State()

    def __init__(
        self, n: int, params: EstimatorParams | None = None, home: GeoPoint = PX4_SITL_HOME
    ) -> None:
        self.n = n
        self.params = params if params is not None else EstimatorParams()
        self.home = home
        #: The state packed for ``update_rows`` while the compiled update runs, else None.
        self._packed: tuple[np.ndarray, np.ndarray] | None = None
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
        # Stand-ins for the readings a compiled update does not get (never read).
        self._no_reading = np.zeros((n, 3))
        self._no_baro = np.zeros(n)
        self._no_fix = np.zeros(n, dtype=bool)
        self._time_s = 0.0
        self._compiled_params = self.packed_params()
        self._estimate = self._make_estimate()

    @property
    def estimate(self) -> VehicleEstimate:
        """The newest estimate (the one ``update`` last returned)."""
        if self._estimate is None:
            self._estimate = self._make_compiled_estimate()
        return self._estimate

    def packed_state_view(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The packed state itself (not a copy) while the compiled update runs, else None.

        A compiled step may advance it in place, then calls ``packed_updated``.
        """
        return self._packed

    def packed_updated(self, time_s: float) -> None:
        """A compiled step fused new readings of ``time_s`` (s) into the packed state.

        The estimate is built from the packed state when it is next read.
        """
        self._time_s = time_s
        self._estimate = None

    def warm_start(self, estimate: VehicleEstimate) -> None:
        """Start from ``estimate`` as a filter that has already converged would.

        For runs that begin in flight (the paper's scenario 1 starts at 50 m and 1 m/s):
        attitude, heading, position and velocity are taken as given; gyro and accelerometer
        biases still have to be learnt, and ``position_valid`` waits for the first GPS fix.
        """
        if self._packed is not None:
            self._leave_compiled()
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
        if self._packed is None and self.compiled_ready():
            self._packed = self.packed_state()
        if self._packed is not None:
            return self._update_compiled(sample)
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

    # --- compiled loops -----------------------------------------------------------------
    # A compiled loop (``autopilot.closed_loop``) runs the same update on a packed copy of
    # the state (one row per vehicle, ``PACKED_*`` columns, plus the shared times) and gives
    # it back when it is done. It covers the running filter, not its initialisation.

    def compiled_ready(self) -> bool:
        """Whether every vehicle is initialised, so that a compiled loop can take over."""
        return (
            self._attitude_init
            and self._heading_init
            and self._altitude_init
            and bool(self._position_init.all())
            and self._t_imu is not None
        )

    def _update_compiled(self, sample: SensorSample) -> VehicleEstimate:
        z, shared = self._packed
        n = self.n
        imu = sample.accel is not None and sample.gyro is not None
        due = np.array(
            [imu, sample.mag is not None, sample.baro is not None, sample.gps is not None]
        )
        empty = self._no_reading
        gyro = _rows(sample.gyro, n, 3) if imu else empty
        accel = _rows(sample.accel, n, 3) if imu else empty
        mag = _rows(sample.mag, n, 3) if due[1] else empty
        baro = _rows(sample.baro.altitude_amsl_m, n, 1) if due[2] else self._no_baro
        if due[3]:
            gps = sample.gps
            geo = np.stack(np.broadcast_arrays(gps.lat_deg, gps.lon_deg, gps.alt_amsl_m), -1)
            geo = _rows(geo, n, 3)
            vel = _rows(gps.vel_ned, n, 3)
            ok = np.ascontiguousarray(np.broadcast_to(gps.fix_type >= 3, (n,)))
        else:
            geo = vel = empty
            ok = self._no_fix
        update_rows(z, shared, sample.time_s, due, gyro, accel, mag, baro, geo, vel, ok,
                    self._compiled_params)  # fmt: skip
        if imu or due[2] or due[3]:
            self._time_s = sample.time_s
            self._estimate = self._make_compiled_estimate()
        return self.estimate

    def _make_compiled_estimate(self) -> VehicleEstimate:
        z, _ = self._packed
        p = self.params
        t = self._time_s
        # One copy; the estimate's arrays are views of it, so they never change.
        s = z[:, : PACKED_T_GPS + 1].copy()
        t_baro = self._packed[1][SHARED_T_BARO]
        baro_fresh = not np.isnan(t_baro) and (t - t_baro) < p.baro_timeout_s
        if self.n == 1:
            # The shared read-only flags: numpy's per-call overhead is most of the cost.
            gps_fresh = (t - s.item(0, PACKED_T_GPS)) < p.gps_timeout_s
            position_valid = self._true if gps_fresh else self._false
            altitude_valid = self._true if gps_fresh or baro_fresh else self._false
        else:
            position_valid = (t - s[:, PACKED_T_GPS]) < p.gps_timeout_s
            altitude_valid = position_valid | baro_fresh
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
            attitude_valid=self._true,
            heading_valid=self._true,
            altitude_valid=altitude_valid,
            position_valid=position_valid,
        )

    def _leave_compiled(self) -> None:
        """Hand the packed state back to the attributes (the Python update takes over)."""
        estimate = self.estimate
        z, shared = self._packed
        self._packed = None
        self.load_packed_state(z, shared)
        self._estimate = estimate

    def packed_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-vehicle state ``(N, PACKED_SIZE)`` and shared state ``(7,)``, as copies."""
        if self._packed is not None:
            return self._packed[0].copy(), self._packed[1].copy()
        z = np.zeros((self.n, PACKED_SIZE))
        for col, width, value in self._packed_columns():
            z[:, col : col + width] = np.asarray(value, dtype=float).reshape(self.n, width)
        if self._pending_mag is not None:
            z[:, PACKED_PENDING_MAG : PACKED_PENDING_MAG + 3] = self._pending_mag
        shared = np.array(
            [
                self._t_imu,
                np.nan if self._t_mag is None else self._t_mag,
                np.nan if self._t_baro is None else self._t_baro,
                self._pending_mag is not None,
                self._pending_mag_dt,
                self._aided_until,
                self._time_s,
            ],
            dtype=float,
        )
        return z, shared

    def load_packed_state(self, z: np.ndarray, shared: np.ndarray) -> None:
        """Take the state back from ``packed_state``'s layout (after a compiled run)."""
        self._packed = None

        def cols(col, width):
            block = z[:, col : col + width].copy()
            return block[:, 0] if width == 1 else block

        self.q = cols(PACKED_Q, 4)
        self._r = cols(PACKED_R, 9).reshape(self.n, 3, 3)
        self._euler = cols(PACKED_EULER, 3)
        self.gyro_bias = cols(PACKED_GYRO_BIAS, 3)
        self.position = cols(PACKED_POSITION, 3)
        self.velocity = cols(PACKED_VELOCITY, 3)
        self.acceleration = cols(PACKED_ACCELERATION, 3)
        self.accel_bias_down = cols(PACKED_ACCEL_BIAS_DOWN, 1)
        self._rates = cols(PACKED_RATES, 3)
        self._t_gps = cols(PACKED_T_GPS, 1)
        self._gps_vel_prev = cols(PACKED_GPS_VEL_PREV, 3)
        self._gps_vel_prev_t = cols(PACKED_GPS_VEL_PREV_T, 1)
        self._dv_predicted = cols(PACKED_DV_PREDICTED, 3)
        self._tilt_applied = cols(PACKED_TILT_APPLIED, 3)
        self._sf_predicted = cols(PACKED_SF_PREDICTED, 3)
        self._sf_gps = cols(PACKED_SF_GPS, 3)
        self._aided_error_ned = cols(PACKED_AIDED_ERROR, 3)
        self._aided = cols(PACKED_AIDED, 1) != 0.0
        self._position_init = cols(PACKED_POSITION_INIT, 1) != 0.0
        t_imu, t_mag, t_baro, pending, pending_dt, aided_until, time_s = shared
        self._t_imu = float(t_imu)
        self._t_mag = None if np.isnan(t_mag) else float(t_mag)
        self._t_baro = None if np.isnan(t_baro) else float(t_baro)
        self._pending_mag = cols(PACKED_PENDING_MAG, 3) if pending else None
        self._pending_mag_dt = float(pending_dt)
        self._aided_until = float(aided_until)
        self._time_s = float(time_s)
        self._estimate = self._make_estimate()

    def _packed_columns(self):
        return (
            (PACKED_Q, 4, self.q),
            (PACKED_R, 9, self._r),
            (PACKED_EULER, 3, self._euler),
            (PACKED_GYRO_BIAS, 3, self.gyro_bias),
            (PACKED_POSITION, 3, self.position),
            (PACKED_VELOCITY, 3, self.velocity),
            (PACKED_ACCELERATION, 3, self.acceleration),
            (PACKED_ACCEL_BIAS_DOWN, 1, self.accel_bias_down),
            (PACKED_RATES, 3, self._rates),
            (PACKED_T_GPS, 1, self._t_gps),
            (PACKED_GPS_VEL_PREV, 3, self._gps_vel_prev),
            (PACKED_GPS_VEL_PREV_T, 1, self._gps_vel_prev_t),
            (PACKED_DV_PREDICTED, 3, self._dv_predicted),
            (PACKED_TILT_APPLIED, 3, self._tilt_applied),
            (PACKED_SF_PREDICTED, 3, self._sf_predicted),
            (PACKED_SF_GPS, 3, self._sf_gps),
            (PACKED_AIDED_ERROR, 3, self._aided_error_ned),
            (PACKED_AIDED, 1, self._aided),
            (PACKED_POSITION_INIT, 1, self._position_init),
        )

    def packed_params(self) -> np.ndarray:
        """Gains and environment for the compiled updates (``_EP_*`` indices)."""
        p = self.params
        lat0 = np.radians(self.home.lat_deg)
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
                *self._k_gps_p,
                *self._k_gps_pv,
                *self._k_gps_v,
                p.gps_accel_bias_gain,
                p.baro_position_gain,
                p.baro_velocity_gain,
                p.baro_accel_bias_gain,
                p.accel_bias_limit,
                p.gps_timeout_s,
                p.baro_timeout_s,
                self._declination,
                p.gravity,
                self.home.alt_amsl_m,
                np.sin(lat0),
                np.cos(lat0),
                self.home.lon_deg,
            ]
        )

    # --- output -------------------------------------------------------------------------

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


def _rows(a, n: int, width: int) -> np.ndarray:
    """``a`` as a C-contiguous float array ``(n, width)`` (``(n,)`` for width 1)."""
    shape = (n,) if width == 1 else (n, width)
    a = np.asarray(a, dtype=float)
    if a.shape != shape:
        a = np.broadcast_to(a, shape)
    return np.ascontiguousarray(a)


def estimate_from_truth(
    state: AirframeState, time_s: float = 0.0, acceleration_ned: np.ndarray | None = None
) -> VehicleEstimate:
    """The ideal-sensors estimate: the true state of ``state``, every flag valid.

    ``acceleration_ned`` (m/s^2, NED, (N, 3)) is the true kinematic acceleration if the
    caller has it; zeros otherwise.
    """
    n = state.batch_size
    q = state.quaternion.copy()
    acc = np.zeros((n, 3)) if acceleration_ned is None else np.array(acceleration_ned, float)
    valid = np.ones(n, dtype=bool)
    return VehicleEstimate(
        time_s=time_s,
        position_ned=state.position.copy(),
        velocity_ned=state.velocity.copy(),
        acceleration_ned=acc,
        quaternion=q,
        euler=euler_from_quat(q),
        rates=state.rates.copy(),
        gyro_bias=np.zeros((n, 3)),
        accel_bias_down=np.zeros(n),
        attitude_valid=valid,
        heading_valid=valid.copy(),
        altitude_valid=valid.copy(),
        position_valid=valid.copy(),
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


# --- compiled updates (one vehicle, packed state) ----------------------------------------
# The formulas of ``Estimator._imu_update``, ``_baro_update`` and ``_gps_update`` for the
# running filter, term by term in the same order, on one row ``z`` of ``packed_state``.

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
PACKED_SIZE = 57
#: Shared state: IMU, magnetometer and barometer times, pending magnetometer reading and
#: its interval, the time until which all GPS aiding is fresh, the estimate's time.
SHARED_T_IMU, SHARED_T_MAG, SHARED_T_BARO, SHARED_PENDING, SHARED_PENDING_DT = range(5)
SHARED_AIDED_UNTIL, SHARED_TIME = 5, 6

_EP_TILT, _EP_HEADING, _EP_BIAS_GAIN, _EP_BIAS_LIMIT, _EP_BIAS_ERR = range(5)
_EP_GATE, _EP_COMP, _EP_TAU, _EP_KP, _EP_KPV, _EP_KV = 5, 6, 7, 8, 11, 14
_EP_GPS_AB, _EP_BARO_P, _EP_BARO_V, _EP_BARO_AB, _EP_AB_LIMIT = 17, 18, 19, 20, 21
_EP_GPS_TIMEOUT, _EP_DECL, _EP_G, _EP_HOME_ALT = 22, 24, 25, 26
_EP_SIN_LAT0, _EP_COS_LAT0, _EP_HOME_LON = 27, 28, 29


@numba.njit(cache=True)
def _clip(v, lim):  # pragma: no cover - compiled
    """``np.minimum(np.maximum(v, -lim), lim)`` of one float (NaN passes)."""
    if v < -lim:
        return -lim
    if v > lim:
        return lim
    return v


@numba.njit(cache=True)
def _tilt_correction(z, gyro, r, t0, t1, t2, j, tilt_gain, dt, k_bias, clip):  # pragma: no cover
    """Body axis ``j``'s rotation and gyro-bias step from the NED tilt error ``t``."""
    err = t0 * r[j] + t1 * r[3 + j] + t2 * r[6 + j]
    return (gyro[j] - z[PACKED_GYRO_BIAS + j] + tilt_gain * err) * dt, k_bias * _clip(err, clip)


@numba.njit(cache=True)
def imu_update_row(z, gyro, accel, t, dt, aided_until, pending, dt_mag, P):
    """``Estimator._imu_update`` of one initialised vehicle (``dt`` already limited)."""
    r = z[PACKED_R : PACKED_R + 9]
    a0, a1, a2 = accel[0], accel[1], accel[2]
    if t < aided_until:
        t0 = z[PACKED_AIDED_ERROR]
        t1 = z[PACKED_AIDED_ERROR + 1]
        t2 = z[PACKED_AIDED_ERROR + 2]
    else:
        f0 = r[0] * a0 + r[1] * a1 + r[2] * a2
        f1 = r[3] * a0 + r[4] * a1 + r[5] * a2
        f2 = r[6] * a0 + r[7] * a1 + r[8] * a2
        f_norm = np.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
        trust = 1.0 - np.abs(f_norm - P[_EP_G]) * (1.0 / P[_EP_GATE])
        if trust < 0.0:
            trust = 0.0
        scale = trust / max(f_norm, 1e-9)
        t0 = -f1 * scale
        t1 = f0 * scale
        t2 = 0.0
        if P[_EP_COMP] != 0.0:
            fresh = (t - z[PACKED_GPS_VEL_PREV_T]) < P[_EP_GPS_TIMEOUT]
            if fresh and z[PACKED_AIDED] != 0.0:
                t0 = z[PACKED_AIDED_ERROR]
                t1 = z[PACKED_AIDED_ERROR + 1]
                t2 = z[PACKED_AIDED_ERROR + 2]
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

    # q <- normalise(q (x) [1, tan(|theta|/2) theta/|theta|]), see _rotate_quaternion.
    q = z[PACKED_Q : PACKED_Q + 4]
    th0, th1, th2 = rot0, rot1, rot2
    fac = 0.5 + (th0 * th0 + th1 * th1 + th2 * th2) * (1.0 / 24.0)
    v0, v1, v2 = th0 * fac, th1 * fac, th2 * fac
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
    lim = P[_EP_BIAS_LIMIT]
    for j, step in enumerate((bias0, bias1, bias2)):
        bias = _clip(z[PACKED_GYRO_BIAS + j] - step, lim)
        z[PACKED_GYRO_BIAS + j] = bias
        z[PACKED_RATES + j] = gyro[j] - bias

    # Translation: predict with the rotated accelerometer.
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
    z[PACKED_EULER] = np.arctan2(r[7], r[8])
    z[PACKED_EULER + 1] = np.arctan2(-r[6], np.hypot(r[7], r[8]))
    z[PACKED_EULER + 2] = np.arctan2(r[3], r[0])


@numba.njit(cache=True)
def _bump_accel_bias(z, step, P):  # pragma: no cover - compiled
    z[PACKED_ACCEL_BIAS_DOWN] = _clip(z[PACKED_ACCEL_BIAS_DOWN] + step, P[_EP_AB_LIMIT])


@numba.njit(cache=True)
def baro_update_row(z, alt_amsl_m, dt, P):  # pragma: no cover - compiled
    """``Estimator._baro_update`` of one vehicle with height already established."""
    down = P[_EP_HOME_ALT] - alt_amsl_m
    err = down - z[PACKED_POSITION + 2]
    z[PACKED_POSITION + 2] += P[_EP_BARO_P] * dt * err
    z[PACKED_VELOCITY + 2] += P[_EP_BARO_V] * dt * err
    _bump_accel_bias(z, -P[_EP_BARO_AB] * dt * err, P)


@numba.njit(cache=True)
def _sinc(x):  # pragma: no cover - compiled
    """``np.sinc`` of one float."""
    y = np.pi * x
    if y == 0.0:
        y = np.finfo(np.float64).eps
    return np.sin(y) / y


@numba.njit(cache=True)
def gps_update_row(z, geo, vel, t, ok, altitude_init, P):  # pragma: no cover - compiled
    """``Estimator._gps_update`` of one vehicle; the caller then refreshes the aiding time.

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


@numba.njit(cache=True)
def _update_tilt_reference_row(z, t, ok, vel, P):  # pragma: no cover - compiled
    """``Estimator._update_tilt_reference`` of one vehicle."""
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


@numba.njit(cache=True)
def update_rows(z, shared, t, due, gyro, accel, mag, baro_alt, gps_geo, gps_vel, gps_ok, P):
    """``Estimator.update`` of initialised vehicles on the packed state, in place.

    ``due`` says which of IMU, magnetometer, barometer and GPS readings arrived (the
    arrays of the others are not read): ``gyro``, ``accel``, ``mag`` (N, 3), the pressure
    altitude ``baro_alt`` (N,), the fix's ``gps_geo`` [lat, lon, alt] and ``gps_vel``
    (N, 3) with ``gps_ok`` (N,) for a 3-D fix. ``P`` is ``Estimator.packed_params()``.
    """  # pragma: no cover - compiled
    timing = update_begin(shared, t, due)
    for b in range(z.shape[0]):
        update_vehicle(
            z[b], t, due, timing, gyro[b], accel[b], mag[b], baro_alt[b], gps_geo[b],
            gps_vel[b], gps_ok[b], P,
        )  # fmt: skip
    update_end(z, shared, t, due, P)


@numba.njit(cache=True)
def update_begin(shared, t, due):  # pragma: no cover - compiled
    """The shared part of ``update_rows`` before the vehicles: returns their ``timing``."""
    if due[1]:
        # Two readings between IMU ticks: the newer one is fused over both intervals.
        carried = shared[SHARED_PENDING_DT] if shared[SHARED_PENDING] != 0.0 else 0.0
        t_mag = shared[SHARED_T_MAG]
        since = t - t_mag if not np.isnan(t_mag) else 0.0
        shared[SHARED_PENDING_DT] = min(carried + since, 0.1)
        shared[SHARED_PENDING] = 1.0
        shared[SHARED_T_MAG] = t
    dt_imu = dt_baro = 0.0
    if due[0]:
        dt_imu = min(max(t - shared[SHARED_T_IMU], 0.0), 0.1)
        shared[SHARED_T_IMU] = t
    if due[2]:
        dt_baro = min(max(t - shared[SHARED_T_BARO], 0.0), 0.1)
        shared[SHARED_T_BARO] = t
    pending = shared[SHARED_PENDING] != 0.0
    return pending, shared[SHARED_PENDING_DT], dt_imu, dt_baro, shared[SHARED_AIDED_UNTIL]


@numba.njit(cache=True)
def update_vehicle(
    zb, t, due, timing, gyro, accel, mag, baro_alt, gps_geo, gps_vel, gps_ok, P
):  # pragma: no cover - compiled
    """The part of ``update_rows`` of the vehicle with packed row ``zb``."""
    pending, dt_mag, dt_imu, dt_baro, aided_until = timing
    if due[1]:
        for j in range(3):
            zb[PACKED_PENDING_MAG + j] = mag[j]
    if due[0]:
        imu_update_row(zb, gyro, accel, t, dt_imu, aided_until, pending, dt_mag, P)
    if due[2]:
        baro_update_row(zb, baro_alt, dt_baro, P)
    if due[3]:
        gps_update_row(zb, gps_geo, gps_vel, t, gps_ok, True, P)


@numba.njit(cache=True)
def update_end(z, shared, t, due, P):  # pragma: no cover - compiled
    """The shared part of ``update_rows`` after the vehicles."""
    if due[0]:
        shared[SHARED_PENDING] = 0.0
    if due[3] and P[_EP_COMP] != 0.0:
        all_aided = True
        earliest = np.inf
        for b in range(z.shape[0]):
            all_aided = all_aided and z[b, PACKED_AIDED] != 0.0
            earliest = min(earliest, z[b, PACKED_GPS_VEL_PREV_T])
        if all_aided:
            shared[SHARED_AIDED_UNTIL] = earliest + P[_EP_GPS_TIMEOUT]
    if due[0] or due[2] or due[3]:
        shared[SHARED_TIME] = t
