"""Batched closed-loop flight in simulated time: airframe, sensors, estimator, controllers.

One ``ClosedLoopSim`` flies N vehicles together (N = 1 for a scenario, hundreds of candidate
gain sets for the tuner, thousands for Monte Carlo). Each physics step (``dt``, 500 Hz) it

1. runs the control loops on their own ticks: the four PIDA channels at ``control_hz``
   (250 Hz, the IMU rate) and, in position mode, the horizontal cascade at
   ``position_hz`` (50 Hz);
2. draws the disturbances and integrates the airframe over one step (RK4);
3. samples the sensors and updates the state estimate the controllers will read.

With ``ideal_sensors`` the estimate is the true state, the only path by which ground truth
reaches control. The setpoint is a callable of simulated time returning either an
``AttitudeAltitudeSetpoint`` (the paper's attitude/altitude flight) or a
``PositionSetpoint``. Every run is seeded: the same seed gives the same flight bit for bit.

``step`` is that loop written out with the component objects, one physics step per call.
``run`` flies the same loop compiled (``_fly_segment`` below, built from the components'
own single-vehicle kernels): one vehicle runs a few hundred times faster than real time.
It draws the same random numbers from the same generators, and its flights agree with
``step``'s up to the order of floating-point operations.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numba
import numpy as np

from autopilot.control.attitude_altitude import (
    AttitudeAltitudeController,
    AttitudeAltitudeSetpoint,
)
from autopilot.control.mixer import Mixer, mix_into
from autopilot.control.pida import PIDAGains, pida_update
from autopilot.control.position import HorizontalPositionController, PositionGains
from autopilot.control.vehicle_model import VehicleModel
from autopilot.estimation import Estimator, VehicleEstimate, estimate_from_truth
from autopilot.estimation import complementary as est
from common.geodesy import GeoPoint
from common.rotation import (
    euler_from_quat,
    euler_from_quat_into,
    wrap_pi_scalar,
)
from sim.airframe import Airframe, AirframeParams, AirframeState, rk4_step
from sim.disturbance import DisturbanceParams, Disturbances
from sim.sensors import (
    SensorParams,
    SensorSuite,
    noise_offsets,
    sample_vehicle_into,
    schedule_due,
)


@dataclass
class PositionSetpoint:
    """Position (m, local NED, ``(N, 3)``) and yaw (rad, ``(N,)``) to hold."""

    position_ned: np.ndarray
    yaw: np.ndarray


Setpoint = AttitudeAltitudeSetpoint | PositionSetpoint


@dataclass
class LoopConfig:
    """Rates, sensors and disturbances of a closed-loop run."""

    physics_dt: float = 0.002  # s
    control_hz: float = 250.0
    position_hz: float = 50.0
    log_hz: float = 100.0
    ideal_sensors: bool = False
    #: Start the estimator converged on the initial state (for runs that begin in flight).
    warm_start_estimator: bool = False
    #: Every vehicle sees the same sensor noise and disturbance draws (for comparing
    #: candidate controllers on equal terms); otherwise each vehicle draws its own.
    common_random_numbers: bool = False
    sensors: SensorParams = field(default_factory=SensorParams)
    disturbance: DisturbanceParams = field(default_factory=DisturbanceParams)
    home: GeoPoint = field(default_factory=GeoPoint)


@dataclass
class FlightLog:
    """Logged run, sampled at ``log_hz``: arrays ``(N, T, ...)`` against ``time_s (T,)``.

    ``euler``/``rates``/``position``/``velocity`` are true; ``euler_est`` is what the
    controllers saw; ``setpoint`` is ``[roll, pitch, yaw, altitude]`` (rad, m);
    ``rotor_speed`` rad/s.
    """

    time_s: np.ndarray
    euler: np.ndarray
    euler_est: np.ndarray
    rates: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    setpoint: np.ndarray
    rotor_speed: np.ndarray

    @property
    def altitude(self) -> np.ndarray:
        """True height above home, m, ``(N, T)``."""
        return -self.position[..., 2]


class ClosedLoopSim:
    """N vehicles under the paper's controller, stepped together (see module docstring)."""

    def __init__(
        self,
        state: AirframeState,
        gains: PIDAGains,
        airframe: AirframeParams | None = None,
        config: LoopConfig | None = None,
        position_gains: PositionGains | None = None,
        seed: int = 0,
    ) -> None:
        self.config = config or LoopConfig()
        self.params = airframe or AirframeParams()
        self.state = state
        n = state.batch_size
        self.n = n
        cfg = self.config
        self.airframe = Airframe(self.params, dt=cfg.physics_dt)
        self.model = VehicleModel.from_airframe(self.params)
        self._control_every = _ticks(cfg.control_hz, cfg.physics_dt)
        self._position_every = _ticks(cfg.position_hz, cfg.physics_dt)
        self._log_every = _ticks(cfg.log_hz, cfg.physics_dt)
        control_dt = self._control_every * cfg.physics_dt
        self.attitude = AttitudeAltitudeController(n, gains, self.model, control_dt)
        self.position = HorizontalPositionController(
            n, position_gains or PositionGains(), self.params.gravity
        )
        self.mixer = Mixer(self.model)
        rng_sensors, rng_dist = (
            np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)
        )
        shared = cfg.common_random_numbers
        self.sensors = SensorSuite(n, cfg.sensors, cfg.home, rng_sensors, shared_noise=shared)
        self.disturbances = Disturbances(
            n, cfg.disturbance, self.params, rng_dist, shared_noise=shared
        )
        self.estimator = None if cfg.ideal_sensors else Estimator(n, home=cfg.home)
        self.time_s = 0.0
        self._k = 0
        self._rotor_cmd = state.rotor_speeds.copy()
        self._attitude_sp: AttitudeAltitudeSetpoint | None = None
        self.estimate: VehicleEstimate = estimate_from_truth(state)
        if self.estimator is not None:
            if cfg.warm_start_estimator:
                self.estimator.warm_start(self.estimate)
            self.estimate = self.estimator.update(self.sensors.sample(0.0, state, np.zeros((n, 3))))

    def _control(self, setpoint: Setpoint) -> None:
        est = self.estimate
        sp = self._attitude_setpoint(setpoint, est)
        torque, thrust = self.attitude.step(sp, est.euler, -est.position_ned[:, 2])
        self._rotor_cmd = self.airframe.motor_command_to_speed(self.mixer.mix(torque, thrust))

    def step(self, setpoint: Setpoint) -> None:
        """Advance all vehicles by one physics step."""
        if self._k % self._control_every == 0:
            self._control(setpoint)
        dt = self.config.physics_dt
        loads = self.disturbances.loads(self.time_s, dt)
        v_before = self.state.velocity.copy()
        self.airframe.step(self.state, self._rotor_cmd, loads)
        self._k += 1
        self.time_s = self._k * dt
        accel = (self.state.velocity - v_before) / dt
        if self.estimator is None:
            self.estimate = estimate_from_truth(self.state, self.time_s)
        else:
            self.estimate = self.estimator.update(
                self.sensors.sample(self.time_s, self.state, accel)
            )

    def run(self, duration_s: float, setpoint: Callable[[float], Setpoint]) -> FlightLog:
        """Fly for ``duration_s`` seconds of simulated time, logging at ``log_hz``.

        ``setpoint`` is called at the control and log ticks, with the simulated time of the
        tick. Once the estimator runs (right after construction, unless a sensor it needs
        is off) the loop runs compiled (see the module docstring); until then, ``step`` by
        ``step``.
        """
        steps = round(duration_s / self.config.physics_dt)
        if self.estimator is not None and not self.estimator.compiled_ready():
            return self._run_stepwise(steps, setpoint)
        return _CompiledRun(self).fly(steps, setpoint)

    def _run_stepwise(self, steps: int, setpoint: Callable[[float], Setpoint]) -> FlightLog:
        """``run`` one ``step`` at a time (the reference the compiled loop reproduces)."""
        rows: dict[str, list] = {k: [] for k in _LOG_FIELDS}
        for _ in range(steps):
            sp = setpoint(self.time_s)
            if self._k % self._log_every == 0:
                self._log(rows, sp)
            self.step(sp)
        self._log(rows, setpoint(self.time_s))
        return FlightLog(
            time_s=np.array(rows["time_s"]),
            **{k: np.stack(v, axis=1) for k, v in rows.items() if k != "time_s"},
        )

    def _attitude_setpoint(
        self, setpoint: Setpoint, est: VehicleEstimate
    ) -> AttitudeAltitudeSetpoint:
        """What the PIDA loops track on this control tick (runs the position cascade)."""
        if isinstance(setpoint, PositionSetpoint):
            if self._k % self._position_every == 0 or self._attitude_sp is None:
                roll, pitch = self.position.step(
                    self._position_every * self.config.physics_dt,
                    est.position_ned[:, :2],
                    est.velocity_ned[:, :2],
                    est.euler[:, 2],
                    setpoint.position_ned[:, :2],
                )
                self._attitude_sp = AttitudeAltitudeSetpoint(
                    roll,
                    pitch,
                    np.broadcast_to(setpoint.yaw, (self.n,)),
                    -setpoint.position_ned[:, 2],
                )
            return self._attitude_sp
        self._attitude_sp = setpoint
        return setpoint

    def _logged_setpoint(self, sp: Setpoint, out: np.ndarray) -> None:
        """The ``[roll, pitch, yaw, altitude]`` row ``(N, 4)`` logged for ``sp``, into ``out``."""
        a = self._attitude_sp if isinstance(sp, PositionSetpoint) and self._attitude_sp else sp
        if isinstance(a, PositionSetpoint):
            out[:] = 0.0
        else:
            out[:, 0] = a.roll
            out[:, 1] = a.pitch
            out[:, 2] = a.yaw
            out[:, 3] = a.altitude

    def _log(self, rows: dict[str, list], sp: Setpoint) -> None:
        s = self.state
        spv = np.empty((self.n, 4))
        self._logged_setpoint(sp, spv)
        rows["time_s"].append(self.time_s)
        rows["euler"].append(euler_from_quat(s.quaternion))
        rows["euler_est"].append(self.estimate.euler.copy())
        rows["rates"].append(s.rates.copy())
        rows["position"].append(s.position.copy())
        rows["velocity"].append(s.velocity.copy())
        rows["setpoint"].append(spv)
        rows["rotor_speed"].append(s.rotor_speeds.copy())


_LOG_FIELDS = (
    "time_s",
    "euler",
    "euler_est",
    "rates",
    "position",
    "velocity",
    "setpoint",
    "rotor_speed",
)


def _ticks(rate_hz: float, dt: float) -> int:
    n = round(1.0 / (rate_hz * dt))
    if n < 1 or abs(n * rate_hz * dt - 1.0) > 1e-9:
        raise ValueError(f"{rate_hz} Hz is not a whole number of {dt} s physics steps")
    return n


# --- the compiled loop ----------------------------------------------------------------------
# ``_fly_segment`` steps the whole closed loop of every vehicle between two ticks where
# Python has work (calling the setpoint, logging): control on the segment's first step,
# then per physics step the disturbances, the airframe, the sensors and the estimator, with
# the components' own compiled single-vehicle functions. Random numbers are drawn up front,
# exactly as many as the stepwise loop would draw and from the same generators, and the
# states are handed back to the component objects at the end of the run.
# numba's on-disk cache does not notice edits to compiled functions called from another
# module (here: the components' kernels): after changing one, delete the __pycache__
# entries of the modules that call it, or this kernel runs the old code.

#: Columns of a compiled log row: true Euler angles, estimated Euler angles, body rates,
#: position, velocity, rotor speeds.
_LOG_EULER, _LOG_EULER_EST, _LOG_RATES, _LOG_POS, _LOG_VEL, _LOG_ROTORS = 0, 3, 6, 9, 12, 15
_LOG_WIDTH = 19

# Entries of the loop's parameter vector.
(
    _L_DT,
    _L_CONTROL_DT,
    _L_WEIGHT,
    _L_F_MAX,
    _L_MAX_SPEED,
    _L_IDEAL,
    _L_GPS_OK,
    _L_TORQUE_ON,
    _L_TORQUE_START,
    _L_TORQUE_AXIS,
    _L_TORQUE_INERTIA,
    _L_TORQUE_MEAN,
    _L_TORQUE_SIGMA,
    _L_GUSTY,
    _L_GUST_DECAY,
) = range(15)
_L_GUST_DRIVE, _L_WIND, _L_DIST_ROWS, _L_SIZE = 15, 18, 21, 22

#: Vehicle-steps whose noise is drawn at once (a few MB of random numbers).
_CHUNK_VEHICLE_STEPS = 1 << 18


class _CompiledRun:
    """One ``ClosedLoopSim.run`` through ``_fly_segment``: packs, flies, hands back."""

    def __init__(self, sim: ClosedLoopSim) -> None:
        self.sim = sim

    def fly(self, steps: int, setpoint: Callable[[float], Setpoint]) -> FlightLog:
        sim = self.sim
        n, dt = sim.n, sim.config.physics_dt
        k0 = sim._k
        k_end = k0 + steps
        ideal = sim.estimator is None
        x = sim.state.x
        if not (x.dtype == np.float64 and x.flags.c_contiguous):
            raise ValueError("the airframe state must be a C-contiguous float64 array")
        rotor_cmd = np.array(sim._rotor_cmd, dtype=float).reshape(n, 4)
        if ideal:
            z, shared = np.zeros((n, est.PACKED_SIZE)), np.zeros(7)
            est_params = np.zeros(30)
        else:
            z, shared = sim.estimator.packed_state()
            est_params = sim.estimator.packed_params()
        pida = sim.attitude.pida
        pida_state, pida_gains = pida.packed_state(), pida.packed_gains()
        sensors = sim.sensors
        sched = sensors.packed_schedules()
        sensor_params = sensors.packed_params()
        biases = sensors.packed_biases()
        p = sensors.params
        sensor_draws = sensors.draw_flags()

        dist = sim.disturbances
        dp = dist.params
        torque_on = dp.torque_enabled
        gusty = dist._gusty
        if gusty:
            dist.prepare_gusts(dt)
        rows_d = dist._draw_rows
        axis = {"roll": 0, "pitch": 1, "yaw": 2}.get(dp.channel, 0)
        gust = np.ascontiguousarray(dist.gust_ned, dtype=float).copy()

        loop = np.zeros(_L_SIZE)
        loop[_L_DT] = dt
        loop[_L_CONTROL_DT] = pida.dt
        loop[_L_WEIGHT] = sim.attitude.model.weight
        loop[_L_F_MAX] = sim.mixer._f_max
        loop[_L_MAX_SPEED] = sim.params.max_rotor_speed
        loop[_L_IDEAL] = ideal
        loop[_L_GPS_OK] = p.gps_fix_type >= 3
        loop[_L_TORQUE_ON] = torque_on
        loop[_L_TORQUE_START] = dp.start_time_s if torque_on else 0.0
        loop[_L_TORQUE_AXIS] = axis
        loop[_L_TORQUE_INERTIA] = dist._inertia[axis]
        loop[_L_TORQUE_MEAN] = dp.mean
        loop[_L_TORQUE_SIGMA] = dp.sigma
        loop[_L_GUSTY] = gusty
        loop[_L_GUST_DECAY] = dist._gust_decay
        loop[_L_GUST_DRIVE : _L_GUST_DRIVE + 3] = dist._gust_drive
        loop[_L_WIND : _L_WIND + 3] = dist._wind_mean
        loop[_L_DIST_ROWS] = rows_d
        air_params = sim.airframe._p
        inv = np.ascontiguousarray(sim.mixer._inv)
        cursors = np.zeros(2, dtype=np.int64)
        sp_now = np.zeros((n, 4))

        ce, le = sim._control_every, sim._log_every
        n_logs = len(range(-(-k0 // le) * le, k_end, le)) + 1
        log = np.zeros((n, n_logs, _LOG_WIDTH))
        log_sp = np.zeros((n, n_logs, 4))
        log_t = np.zeros(n_logs)

        sensor_noise = dist_noise = np.zeros(0)

        def draw(k: int, k_stop: int) -> None:
            """Draw the noise of steps ``k .. k_stop - 1``, as the stepwise loop would."""
            nonlocal sensor_noise, dist_noise
            cursors[:] = 0
            if not ideal:
                counts = _count_samples(sched.copy(), k, k_stop - k, dt)
                sensor_noise = sensors.rng.standard_normal(counts @ sensors.draws_per_sample())
            torque_steps = 0
            if torque_on:
                after = np.arange(k, k_stop) * dt >= dp.start_time_s
                torque_steps = int(np.count_nonzero(after))
            gust_draws = 3 * (k_stop - k) if gusty else 0
            dist_noise = dist.rng.standard_normal(rows_d * (torque_steps + gust_draws))

        def segment(k: int, n_steps: int, control: bool, log_index: int) -> None:
            _fly_segment(
                k, n_steps, control, log_index, x, rotor_cmd, z, shared, pida_state,
                pida_gains, sp_now, sched, biases, gust, sensor_noise, dist_noise, cursors,
                sensor_draws, air_params, est_params, sensor_params, loop, inv, log,
            )  # fmt: skip

        # The noise is drawn a chunk of steps at a time, to bound the memory it takes.
        chunk = max(1, _CHUNK_VEHICLE_STEPS // n)
        chunk_end = k0
        li = 0
        k = k0
        while k < k_end:
            if k == chunk_end:
                chunk_end = min(k + chunk, k_end)
                draw(k, chunk_end)
            control = k % ce == 0
            logging = k % le == 0
            nxt = min((k // ce + 1) * ce, (k // le + 1) * le, chunk_end)
            if control or logging:
                sp = setpoint(sim.time_s)
                if logging:
                    sim._logged_setpoint(sp, log_sp[:, li])
                    log_t[li] = sim.time_s
                if control:
                    self._set_attitude_setpoint(sp, z, sp_now)
            segment(k, nxt - k, control, li if logging else -1)
            if logging:
                li += 1
            k = nxt
            sim._k = k
            sim.time_s = k * dt
        sp = setpoint(sim.time_s)
        sim._logged_setpoint(sp, log_sp[:, li])
        log_t[li] = sim.time_s
        segment(k, 0, False, li)

        # Hand the state back to the components.
        sim._rotor_cmd = rotor_cmd
        pida.load_packed_state(pida_state)
        sensors.load_packed_schedules(sched)
        dist.gust_ned = gust
        if ideal:
            sim.estimate = estimate_from_truth(sim.state, sim.time_s)
        else:
            sim.estimator.load_packed_state(z, shared)
            sim.estimate = sim.estimator.estimate

        def cols(c, w):
            return np.ascontiguousarray(log[:, :, c : c + w])

        return FlightLog(
            time_s=log_t,
            euler=cols(_LOG_EULER, 3),
            euler_est=cols(_LOG_EULER_EST, 3),
            rates=cols(_LOG_RATES, 3),
            position=cols(_LOG_POS, 3),
            velocity=cols(_LOG_VEL, 3),
            setpoint=log_sp,
            rotor_speed=cols(_LOG_ROTORS, 4),
        )

    def _set_attitude_setpoint(self, sp: Setpoint, z: np.ndarray, out: np.ndarray) -> None:
        sim = self.sim
        if isinstance(sp, PositionSetpoint):
            if sim.estimator is None:
                x = sim.state
                view = _EstimateView(x.position, x.velocity, euler_from_quat(x.quaternion))
            else:
                view = _EstimateView(
                    z[:, est.PACKED_POSITION : est.PACKED_POSITION + 3],
                    z[:, est.PACKED_VELOCITY : est.PACKED_VELOCITY + 3],
                    z[:, est.PACKED_EULER : est.PACKED_EULER + 3],
                )
            a = sim._attitude_setpoint(sp, view)
        else:
            a = sim._attitude_setpoint(sp, None)
        out[:, 0] = a.roll
        out[:, 1] = a.pitch
        out[:, 2] = a.yaw
        out[:, 3] = a.altitude


@dataclass
class _EstimateView:
    """The part of an estimate the position cascade reads."""

    position_ned: np.ndarray
    velocity_ned: np.ndarray
    euler: np.ndarray


@numba.njit(cache=True)
def _count_samples(sched, k0, steps, dt):  # pragma: no cover - compiled
    """How many IMU, magnetometer, barometer and GPS samples the steps ``k0..`` produce."""
    counts = np.zeros(4, dtype=np.int64)
    for k in range(k0 + 1, k0 + steps + 1):
        t_us = np.rint(k * dt * 1e6)
        for i in range(4):
            if schedule_due(sched[i], t_us):
                counts[i] += 1
    return counts


@numba.njit(cache=True)
def _fly_segment(
    k0, n_steps, control, log_index, x, rotor_cmd, z, shared, pida_state, pida_gains,
    setpoint, sched, biases, gust, sensor_noise, dist_noise, cursors, sensor_draws,
    air_params, est_params, sensor_params, loop, inv, log,
):  # fmt: skip  # pragma: no cover - compiled
    """Log (``log_index >= 0``), control (``control``), then ``n_steps`` physics steps."""
    n = x.shape[0]
    ideal = loop[_L_IDEAL] != 0.0
    dt = loop[_L_DT]
    euler = np.empty(3)
    if log_index >= 0:
        for b in range(n):
            row = log[b, log_index]
            euler_from_quat_into(x[b, 6:10], euler)
            for j in range(3):
                row[_LOG_EULER + j] = euler[j]
                row[_LOG_EULER_EST + j] = euler[j] if ideal else z[b, est.PACKED_EULER + j]
                row[_LOG_RATES + j] = x[b, 10 + j]
                row[_LOG_POS + j] = x[b, j]
                row[_LOG_VEL + j] = x[b, 3 + j]
            for j in range(4):
                row[_LOG_ROTORS + j] = x[b, 13 + j]

    if control:
        u = np.empty(4)
        fractions = np.empty(4)
        for b in range(n):
            if ideal:
                euler_from_quat_into(x[b, 6:10], euler)
                altitude = -x[b, 2]
            else:
                for j in range(3):
                    euler[j] = z[b, est.PACKED_EULER + j]
                altitude = -z[b, est.PACKED_POSITION + 2]
            sp = setpoint[b]
            errors = (
                sp[0] - euler[0],
                sp[1] - euler[1],
                wrap_pi_scalar(sp[2] - euler[2]),
                sp[3] - altitude,
            )
            for c in range(4):
                u[c] = pida_update(
                    errors[c], 0.0, pida_state[b, c], pida_gains[b, c], loop[_L_CONTROL_DT]
                )
            tilt = np.cos(euler[0]) * np.cos(euler[1])
            tilt = min(max(tilt, 0.5), 1.0)
            thrust = loop[_L_WEIGHT] / tilt + u[3]
            mix_into(u, thrust, inv, loop[_L_F_MAX], fractions)
            for i in range(4):
                f = fractions[i]
                if np.isnan(f):
                    f = 0.0
                f = min(max(f, 0.0), 1.0)
                rotor_cmd[b, i] = loop[_L_MAX_SPEED] * np.sqrt(f)

    k1 = np.empty(17)
    k2 = np.empty(17)
    k3 = np.empty(17)
    k4 = np.empty(17)
    k_tmp = np.empty(17)
    wind = np.empty(3)
    force = np.zeros(3)
    torque = np.zeros(3)
    accel = np.empty((n, 3))
    # This step's readings (the estimator reads only the due ones).
    due = np.zeros(4, dtype=np.bool_)
    gyro = np.zeros(3)
    specific = np.zeros(3)
    mag = np.zeros(3)
    baro = np.zeros(3)
    geo = np.zeros(3)
    gps_vel = np.zeros(3)
    r = np.empty(9)
    offsets = np.empty(7, dtype=np.int64)
    gps_ok = loop[_L_GPS_OK] != 0.0
    rows_d = int(loop[_L_DIST_ROWS])
    rows_s = sensor_draws[7]
    axis = int(loop[_L_TORQUE_AXIS])
    for step in range(n_steps):
        k = k0 + step
        t = k * dt
        torque_now = loop[_L_TORQUE_ON] != 0.0 and t >= loop[_L_TORQUE_START]
        c_torque = cursors[1]
        if torque_now:
            cursors[1] += rows_d
        c_gust = cursors[1]
        if loop[_L_GUSTY] != 0.0:
            cursors[1] += 3 * rows_d
        for b in range(n):
            bd = b if rows_d > 1 else 0
            torque[axis] = 0.0
            if torque_now:
                sigma_z = loop[_L_TORQUE_SIGMA] * dist_noise[c_torque + bd]
                torque[axis] = loop[_L_TORQUE_INERTIA] * (loop[_L_TORQUE_MEAN] + sigma_z)
            for j in range(3):
                if loop[_L_GUSTY] != 0.0:
                    drive = loop[_L_GUST_DRIVE + j] * dist_noise[c_gust + 3 * bd + j]
                    gust[b, j] = loop[_L_GUST_DECAY] * gust[b, j] + drive
                wind[j] = loop[_L_WIND + j] + gust[b, j]
            s = x[b]
            v0, v1, v2 = s[3], s[4], s[5]
            rk4_step(s, rotor_cmd[b], wind, force, torque, air_params, dt, k1, k2, k3, k4, k_tmp)
            accel[b, 0] = (s[3] - v0) / dt
            accel[b, 1] = (s[4] - v1) / dt
            accel[b, 2] = (s[5] - v2) / dt
        if ideal:
            continue

        # Sensors and estimator at the new time.
        t = (k + 1) * dt
        t_us = np.rint(t * 1e6)
        for i in range(4):
            due[i] = schedule_due(sched[i], t_us)
        if not (due[0] or due[1] or due[2] or due[3]):
            continue
        cursors[0] = noise_offsets(due, sensor_draws, cursors[0], offsets)
        timing = est.update_begin(shared, t, due)
        for b in range(n):
            sample_vehicle_into(
                x[b], accel[b], biases[b], sensor_params, sensor_noise, due, offsets,
                b if rows_s > 1 else 0, gyro, specific, mag, baro, geo, gps_vel, r,
            )  # fmt: skip
            est.update_vehicle(
                z[b], t, due, timing, gyro, specific, mag, baro[1], geo, gps_vel, gps_ok,
                est_params,
            )  # fmt: skip
        est.update_end(z, shared, t, due, est_params)
