"""The flight core of one vehicle: airframe, sensors, estimator, controllers and mixer.

The same pieces as ``autopilot.closed_loop.ClosedLoopSim`` with N = 1, split into the three
loops the lockstep scheduler calls at their own rates:

- ``step_physics`` (500 Hz): disturbances, one RK4 airframe step, sensors, estimator;
- ``step_control`` (250 Hz): the paper's PIDA attitude/altitude loops and the mixer;
- ``step_position`` (50 Hz): the horizontal cascade, position setpoint -> roll/pitch.

What the rotors do depends on ``motors``: ``OFF`` (disarmed, stopped), ``IDLE`` (armed on
the ground, spinning at a low thrust that cannot lift the airframe, controllers held in
reset) or ``FLYING`` (closed loop on ``setpoint``, or on ``attitude_target`` when offboard
attitude or rate setpoints fly it). Ground truth reaches the flight stack only through the
sensors; ``truth`` is exposed for logs and tests.

Injected failures act here as they would on a real airframe: a failed motor
(``failed_motors``) stops whatever the mixer asks of it, and the sensors' faults
(``sensors.failures``) change what the estimator is given.

Physics and the usual control path run through single-vehicle compiled steps
(``autopilot.vehicle.kernels``) while no sensor fault is injected and the estimator runs
on its packed state; otherwise through the component objects. Both give the same flight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from autopilot.control.attitude_altitude import (
    AttitudeAltitudeController,
    AttitudeAltitudeSetpoint,
    gains_from_params,
)
from autopilot.control.mixer import Mixer
from autopilot.control.position import HorizontalPositionController, PositionGains
from autopilot.control.vehicle_model import VehicleModel
from autopilot.estimation import Estimator, VehicleEstimate
from autopilot.navigator.setpoint import FlightSetpoint
from autopilot.params.registry import ParamRegistry
from autopilot.vehicle import kernels
from common.geodesy import GeoPoint
from common.records import GpsFix
from common.rotation import wrap_pi_scalar
from sim.airframe import Airframe, AirframeParams, AirframeState, ExternalLoads, initial_state
from sim.disturbance import DisturbanceParams, Disturbances
from sim.sensors import SensorParams, SensorSuite

PHYSICS_HZ = 500.0
CONTROL_HZ = 250.0
POSITION_HZ = 50.0

#: Readings after which the estimator has a new estimate (the magnetometer's waits for the
#: next IMU tick).
_ESTIMATE_UPDATED = kernels.IMU_DUE | kernels.BARO_DUE | kernels.GPS_DUE

#: Thrust fraction of each rotor while armed on the ground (PX4's idle spin).
IDLE_THRUST_FRACTION = 0.05


#: Offboard thrust that holds a hover, 0..1: the thrust setpoint is the fraction of the
#: four rotors' full thrust, linear in thrust as PX4's normalised thrust with
#: THR_MDL_FAC = 0, and this airframe's thrust-to-weight ratio is 2.
HOVER_THRUST = 0.5
#: How far (rad) an integrated rate setpoint may lead the estimated roll/pitch.
RATE_LEASH_RAD = 0.3


@dataclass(frozen=True)
class SensorReadings:
    """The latest reading of each simulated sensor, as the autopilot saw it: ``gyro``
    (rad/s, FRD), ``accel`` (specific force, m/s^2, FRD), ``mag`` (gauss, FRD),
    ``pressure_pa`` (Pa) and the barometer's ``pressure_alt_m`` (m AMSL). Zero before
    the first reading."""

    gyro: np.ndarray
    accel: np.ndarray
    mag: np.ndarray
    pressure_pa: float
    pressure_alt_m: float


class Motors(Enum):
    OFF = "off"
    IDLE = "idle"
    FLYING = "flying"


@dataclass
class AttitudeTarget:
    """An offboard attitude setpoint: ``euler`` = Z-Y-X [roll, pitch, yaw] (rad) and
    collective ``thrust`` as a fraction 0..1 of full thrust (``HOVER_THRUST`` hovers).

    With ``body_rates`` (rad/s, FRD) the vehicle turns at those rates instead: they are
    integrated into ``euler`` at the control rate, which the PIDA attitude loops track.
    """

    euler: np.ndarray
    thrust: float
    body_rates: np.ndarray | None = None


class FlightCore:
    """One simulated vehicle under the PIDA controller (see module docstring)."""

    def __init__(
        self,
        params: ParamRegistry,
        origin: GeoPoint,
        seed: int = 0,
        airframe: AirframeParams | None = None,
        sensors: SensorParams | None = None,
        disturbance: DisturbanceParams | None = None,
    ) -> None:
        self.physics_dt = 1.0 / PHYSICS_HZ
        self.control_dt = 1.0 / CONTROL_HZ
        self.position_dt = 1.0 / POSITION_HZ
        self.params = params
        self.airframe_params = airframe or AirframeParams()
        self.origin = origin
        self.airframe = Airframe(self.airframe_params, dt=self.physics_dt)
        self.model = VehicleModel.from_airframe(self.airframe_params)
        self.state: AirframeState = initial_state(1, self.airframe_params, hovering=False)
        rng_sensors, rng_dist = (
            np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)
        )
        self.sensors = SensorSuite(1, sensors or SensorParams(), origin, rng_sensors)
        self.disturbances = Disturbances(
            1,
            disturbance or DisturbanceParams(channel=None),
            self.airframe_params,
            rng_dist,
        )
        d = self.disturbances.params
        calm = d.channel is None and not any(d.wind_ned) and not np.any(np.asarray(d.gust_std))
        # Still air and no disturbance torque: the same zero loads every step.
        self._calm_loads = ExternalLoads.zeros(1) if calm else None
        self.estimator = Estimator(1, home=origin)
        # Angles: derivative on the estimate, since the position loop's attitude setpoints
        # step at 50 Hz and Eq 25's derivative of the error turned each step into a rotor
        # kick. Altitude keeps Eq 25: its setpoint moves smoothly, and the derivative of
        # its ramp is the climb's damping feed-forward.
        self.attitude = AttitudeAltitudeController(
            1, gains_from_params(params), self.model, self.control_dt,
            derivative_on_measurement=(True, True, True, False),
        )  # fmt: skip
        self.position = HorizontalPositionController(
            1, PositionGains.from_params(params), self.airframe_params.gravity
        )
        self.mixer = Mixer(self.model)
        self.time_s = 0.0
        self._k = 0
        self._motors = Motors.OFF
        self._rotor_cmd = np.zeros((1, 4))
        self.thrust_fraction = np.zeros(4)
        self.collective_thrust_n = 0.0
        self.contact = True
        self.last_gps: GpsFix | None = None
        #: Rotors (0-based, Eq 7 order) that an injected failure has stopped.
        self.failed_motors: set[int] = set()
        #: Offboard attitude/rate setpoint; None while the position stack flies.
        self.attitude_target: AttitudeTarget | None = None
        self.setpoint = FlightSetpoint(np.zeros(3), 0.0)
        self._attitude_sp: AttitudeAltitudeSetpoint | None = None
        self._attitude_sp_packed: tuple[AttitudeAltitudeSetpoint | None, np.ndarray] = (
            None,
            np.zeros(4),
        )
        self._init_compiled()
        self.estimator.update(self.sensors.sample(0.0, self.state, np.zeros((1, 3))))

    def _init_compiled(self) -> None:
        """Constants and scratch arrays of the compiled steps (``kernels``)."""
        sensors = self.sensors
        self._constants = kernels.physics_constants(
            self.physics_dt,
            self.airframe._p,
            sensors.packed_params(),
            self.estimator.packed_params(),
            sensors.params.gps_fix_type >= 3,
        )
        self._draw_flags = sensors.draw_flags()
        self._draws = sensors.draws_per_sample()
        self._out = np.zeros(kernels.OUT_SIZE)
        self._no_noise = np.zeros(0)
        self._bias_source: tuple | None = None
        self._biases = np.zeros((1, 6))
        if self._calm_loads is not None:
            self._packed_calm_loads = np.zeros((3, 3))
        p = sensors.params
        # Shared by every fix (read-only): what the receiver reports besides the solution.
        self._gps_constants = tuple(
            _read_only(np.full(1, value, dtype=dtype))
            for value, dtype in (
                (p.gps_eph_m, float),
                (p.gps_epv_m, float),
                (p.gps_fix_type, np.int64),
                (p.gps_satellites, np.int64),
            )
        )
        m = self.model
        self._control_constants = kernels.control_constants(
            self.attitude.pida.dt,
            m.weight,
            m.arm_length,
            m.yaw_moment_coefficient,
            self.mixer._f_max,
            self.airframe_params.max_rotor_speed,
        )

    @property
    def estimate(self) -> VehicleEstimate:
        """The newest state estimate (the estimator's)."""
        return self.estimator.estimate

    # -- configuration --------------------------------------------------------------------

    @property
    def weight_n(self) -> float:
        return self.airframe_params.weight

    @property
    def motors(self) -> Motors:
        return self._motors

    @motors.setter
    def motors(self, value: Motors) -> None:
        if value is Motors.FLYING and self._motors is not Motors.FLYING:
            self.attitude.reset()
            self.position.reset()
            self._attitude_sp = None
        self._motors = value

    def reload_gains(self) -> None:
        """Take new PIDA_* / MPC_* parameter values into the running controllers."""
        self.attitude.set_gains(gains_from_params(self.params))
        self.position.gains = PositionGains.from_params(self.params)

    # -- the three loops ------------------------------------------------------------------

    def step_position(self) -> None:
        """Horizontal cascade: setpoint position -> roll and pitch (50 Hz)."""
        if self._motors is not Motors.FLYING:
            return
        if self.attitude_target is not None:
            self.position.reset()
            return
        est = self.estimate
        sp = self.setpoint
        if not sp.horizontal:
            self.position.reset()
            level = np.zeros(1)
            self._attitude_sp = AttitudeAltitudeSetpoint(
                level, level, np.array([sp.yaw]), np.array([-sp.position_ned[2]])
            )
            return
        roll, pitch = self.position.step(
            self.position_dt,
            est.position_ned[:, :2],
            est.velocity_ned[:, :2],
            est.euler[:, 2],
            sp.position_ned[None, :2],
            velocity_ff=sp.velocity_ne[None, :],
            accel_ff=None if sp.accel_ne is None else sp.accel_ne[None, :],
        )
        self._attitude_sp = AttitudeAltitudeSetpoint(
            roll, pitch, np.array([sp.yaw]), np.array([-sp.position_ned[2]])
        )

    def step_control(self) -> None:
        """PIDA attitude and altitude loops and the mixer (250 Hz)."""
        if self._motors is Motors.FLYING and self.attitude_target is not None:
            torque, thrust = self._fly_attitude_target()
            torque = self._yaw_last(torque, thrust)
            fractions = self.mixer.mix(torque, thrust)
        elif self._motors is Motors.FLYING:
            if self._attitude_sp is None:
                self.step_position()
            if self.estimator.packed_state_view() is not None:
                self._step_control_compiled()
                return
            est = self.estimate
            torque, thrust = self.attitude.step(
                self._attitude_sp, est.euler, -est.position_ned[:, 2]
            )
            thrust = thrust + self._vertical_feed_forward()
            torque = self._yaw_last(torque, thrust)
            fractions = self.mixer.mix(torque, thrust)
        elif self._motors is Motors.IDLE:
            fractions = np.full((1, 4), IDLE_THRUST_FRACTION)
        else:
            fractions = np.zeros((1, 4))
        self.thrust_fraction = fractions[0]
        self.collective_thrust_n = float(fractions.sum() * self.model.max_rotor_thrust)
        self._rotor_cmd = self.airframe.motor_command_to_speed(fractions)
        for rotor in self.failed_motors:
            self._rotor_cmd[0, rotor] = 0.0

    def _step_control_compiled(self) -> None:
        """``step_control``'s position-stack path through ``kernels.control_step``."""
        z = self.estimator.packed_state_view()[0]
        sp = self._attitude_sp
        held, packed = self._attitude_sp_packed
        if held is not sp:
            packed = np.array([sp.roll[0], sp.pitch[0], sp.yaw[0], sp.altitude[0]], dtype=float)
            self._attitude_sp_packed = (sp, packed)
        pida = self.attitude.pida
        fractions = np.empty(4)
        rotor_cmd = np.empty((1, 4))
        attitude = self.attitude
        total = kernels.control_step(
            z, packed, attitude.setpoint_prev[0], attitude.derivative_on_measurement,
            self._vertical_feed_forward(),
            (pida.integral, pida.error_prev, pida.d1, pida.d2), pida._fresh, pida._gains,
            self._control_constants, self.mixer._inv, fractions, rotor_cmd,
        )  # fmt: skip
        self.thrust_fraction = fractions
        self.collective_thrust_n = total * self.model.max_rotor_thrust
        self._rotor_cmd = rotor_cmd
        for rotor in self.failed_motors:
            rotor_cmd[0, rotor] = 0.0

    def _fly_attitude_target(self) -> tuple[np.ndarray, np.ndarray]:
        """The PIDA angle loops on ``attitude_target``; the collective thrust is the
        setpoint's, so the altitude channel is held (zero error) meanwhile."""
        target = self.attitude_target
        est = self.estimate
        euler = est.euler[0]
        if target.body_rates is not None:
            target.euler = _integrate_body_rates(
                target.euler, euler, target.body_rates, self.control_dt
            )
        sp = AttitudeAltitudeSetpoint(
            np.array([target.euler[0]]),
            np.array([target.euler[1]]),
            np.array([target.euler[2]]),
            -est.position_ned[:, 2],
        )
        torque, _ = self.attitude.step(sp, est.euler, -est.position_ned[:, 2])
        thrust = min(max(target.thrust, 0.0), 1.0) * 4.0 * self.model.max_rotor_thrust
        return torque, np.array([thrust])

    def _yaw_last(self, torque: np.ndarray, thrust: np.ndarray) -> np.ndarray:
        """Yaw torque cut to what the rotors can add on top of thrust and roll/pitch.

        The yaw authority of a quadcopter is small (drag torque only); left unlimited, a
        heading change takes all the rotors' headroom and the collective thrust is cut, so
        the vehicle sinks while it turns. As in PX4's mixer, yaw has the lowest priority.
        """
        m = self.model
        roll, pitch, yaw = torque[0].tolist()
        per_rotor = float(thrust[0]) / 4.0
        rp = max(abs(roll), abs(pitch)) / (2.0 * m.arm_length)
        swing = max(0.0, min(m.max_rotor_thrust - per_rotor - rp, per_rotor - rp))
        limit = 4.0 * m.yaw_moment_coefficient * swing
        if abs(yaw) <= limit:
            return torque
        out = torque.copy()
        out[0, 2] = limit if yaw > 0 else -limit
        return out

    def _vertical_feed_forward(self) -> float:
        """Thrust (N) the moving setpoint's climb needs beyond hover: ``m a + drag v``.

        Left to the PIDA integrator, a climb winds it up and the vehicle overshoots the
        altitude it stops at; the feed-forward takes that load off it.
        """
        sp = self.setpoint
        up_v, up_a = -sp.velocity_down, -sp.accel_down
        return self.airframe_params.mass * up_a + self.airframe_params.linear_drag[2] * up_v

    def step_physics(self, n_steps: int = 1) -> None:
        """``n_steps`` airframe steps, each followed by sensors and estimator (500 Hz).

        The same as ``n_steps`` calls; in still air the compiled path takes them at once.
        """
        packed = self.estimator.packed_state_view()
        if packed is not None and not self.sensors.failures and self._calm_loads is not None:
            self._step_physics_compiled(n_steps, self._packed_calm_loads, packed)
            return
        for _ in range(n_steps):
            self._step_physics_one()

    def _step_physics_one(self) -> None:
        dt = self.physics_dt
        loads = self._calm_loads or self.disturbances.loads(self.time_s, dt)
        packed = self.estimator.packed_state_view()
        if packed is not None and not self.sensors.failures:
            packed_loads = np.concatenate([loads.wind_ned, loads.force_ned, loads.torque_body])
            self._step_physics_compiled(1, packed_loads, packed)
            return
        v_before = self.state.velocity.copy()
        contact = self.airframe.step(self.state, self._rotor_cmd, loads)
        self.contact = bool(contact[0])
        self._k += 1
        self.time_s = self._k * dt
        accel = (self.state.velocity - v_before) / dt
        sample = self.sensors.sample(self.time_s, self.state, accel)
        if sample.gps is not None:
            self.last_gps = sample.gps
        self._keep_readings(sample)
        self.estimator.update(sample)

    def _step_physics_compiled(
        self, n_steps: int, loads: np.ndarray, packed: tuple[np.ndarray, np.ndarray]
    ) -> None:
        """``step_physics`` through ``kernels.physics_steps`` (the same draws, in order);
        ``loads`` (3, 3) as that kernel takes them."""
        sensors = self.sensors
        sched = sensors._schedules
        k0 = self._k
        dt = self.physics_dt
        n_draws = kernels.draws_due(sched, k0, n_steps, dt, self._draws)
        noise = sensors.rng.standard_normal(n_draws) if n_draws else self._no_noise
        source = self._bias_source
        if (
            source is None
            or source[0] is not sensors.gyro_bias
            or source[1] is not sensors.accel_bias
        ):
            self._bias_source = (sensors.gyro_bias, sensors.accel_bias)
            self._biases = sensors.packed_biases()
        bits = kernels.physics_steps(
            n_steps, k0, self.state.x, self._rotor_cmd, loads, self._constants, sched,
            self._biases, noise, self._draw_flags, packed[0], packed[1], self._out,
        )  # fmt: skip
        self._k = k = k0 + n_steps
        self.time_s = k * dt
        # The estimate is as of the last step that fused a reading.
        for i in range(n_steps - 1, -1, -1):
            if (bits >> (i * kernels.STEP_BITS)) & _ESTIMATE_UPDATED:
                self.estimator.packed_updated((k0 + i + 1) * dt)
                break
        self.contact = bool((bits >> ((n_steps - 1) * kernels.STEP_BITS)) & kernels.CONTACT)
        if bits & kernels.any_step(kernels.GPS_DUE, n_steps):
            g = self._out[kernels.OUT_GPS : kernels.OUT_GPS + 6].copy()
            eph, epv, fix, sats = self._gps_constants
            self.last_gps = GpsFix(
                lat_deg=g[0:1], lon_deg=g[1:2], alt_amsl_m=g[2:3], vel_ned=g[None, 3:6],
                eph_m=eph, epv_m=epv, fix_type=fix, satellites_visible=sats,
            )  # fmt: skip

    def _keep_readings(self, sample) -> None:
        """Store a Python-path sample's readings where the compiled path puts them."""
        out, k = self._out, kernels
        if sample.gyro is not None:
            out[k.OUT_IMU : k.OUT_IMU + 3] = sample.gyro[0]
        if sample.accel is not None:
            out[k.OUT_IMU + 3 : k.OUT_IMU + 6] = sample.accel[0]
        if sample.mag is not None:
            out[k.OUT_MAG : k.OUT_MAG + 3] = sample.mag[0]
        if sample.baro is not None:
            out[k.OUT_BARO] = sample.baro.pressure_pa[0]
            out[k.OUT_BARO + 1] = sample.baro.altitude_amsl_m[0]

    @property
    def sensor_readings(self) -> SensorReadings:
        out, k = self._out, kernels
        return SensorReadings(
            gyro=out[k.OUT_IMU : k.OUT_IMU + 3].copy(),
            accel=out[k.OUT_IMU + 3 : k.OUT_IMU + 6].copy(),
            mag=out[k.OUT_MAG : k.OUT_MAG + 3].copy(),
            pressure_pa=float(out[k.OUT_BARO]),
            pressure_alt_m=float(out[k.OUT_BARO + 1]),
        )

    @property
    def attitude_setpoint(self) -> tuple[np.ndarray, float] | None:
        """What the attitude loops fly now: Z-Y-X [roll, pitch, yaw] (rad) and the
        collective thrust as a fraction 0..1 of full thrust; None while not flying."""
        if self._motors is not Motors.FLYING:
            return None
        thrust = float(np.mean(self.thrust_fraction))
        if self.attitude_target is not None:
            return np.array(self.attitude_target.euler, dtype=float), thrust
        sp = self._attitude_sp
        if sp is None:
            return None
        euler = np.array([float(sp.roll[0]), float(sp.pitch[0]), float(sp.yaw[0])])
        return euler, thrust

    # -- ground truth (for logs and tests, never for control) -----------------------------

    @property
    def truth_position_ned(self) -> np.ndarray:
        return self.state.position[0].copy()


def _read_only(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def _integrate_body_rates(
    target: np.ndarray, estimate: np.ndarray, rates: np.ndarray, dt: float
) -> np.ndarray:
    """Advance Z-Y-X Euler ``target`` (rad) by body ``rates`` (rad/s, FRD) for ``dt`` s.

    The Euler rates are those of the body rates at the estimated attitude; roll and pitch
    stay within ``RATE_LEASH_RAD`` of the estimate, so a vehicle that cannot turn as fast
    as asked does not wind the setpoint up.
    """
    roll, pitch = float(estimate[0]), float(estimate[1])
    p, q, r = (float(v) for v in rates)
    cr, sr = math.cos(roll), math.sin(roll)
    cp = max(math.cos(pitch), 0.1)
    tp = math.sin(pitch) / cp
    d_roll = p + (q * sr + r * cr) * tp
    d_pitch = q * cr - r * sr
    d_yaw = (q * sr + r * cr) / cp
    out = np.array(target, dtype=float)
    for i, d in enumerate((d_roll, d_pitch)):
        lo, hi = float(estimate[i]) - RATE_LEASH_RAD, float(estimate[i]) + RATE_LEASH_RAD
        out[i] = min(max(out[i] + d * dt, lo), hi)
    out[2] = wrap_pi_scalar(out[2] + d_yaw * dt)
    return out
