"""The flight core of one vehicle: its world, estimator, controllers and mixer.

``FlightCore`` is ``autopilot.closed_loop.ClosedLoop`` with N = 1, as the vehicle process
drives it: ``step_position`` (at the navigation rate, 50 Hz) hands the navigator's setpoint
or an offboard attitude setpoint to the controllers (the horizontal cascade runs here);
``advance`` flies the compiled closed-loop step (physics 500 Hz, PIDA and mixer 250 Hz) up
to the next tick where Python has work. The scenarios, the tuner and the benchmarks fly
the same step.

What the rotors do depends on ``motors``: ``OFF`` (disarmed, stopped), ``IDLE`` (armed on
the ground, spinning at a low thrust that cannot lift the airframe, controllers held in
reset) or ``FLYING`` (closed loop on ``setpoint``, or on ``attitude_target`` when offboard
attitude or rate setpoints fly it). Ground truth reaches the flight stack only through the
sensors; ``truth`` is exposed for logs and tests. Failures (``inject``) act on the world:
a failed rotor stops whatever the mixer asks of it, a faulty sensor changes what the
estimator is given.
"""

from __future__ import annotations

from enum import Enum

import numpy as np

from autopilot.closed_loop.loop import ClosedLoop, FlightRecorder
from autopilot.control.attitude_altitude import (
    CTL_COLLECTIVE,
    MODE_ALTITUDE,
    MODE_IDLE,
    MODE_OFF,
    MODE_THRUST,
    gains_from_params,
)
from autopilot.control.controllers import (
    IDLE_THRUST_FRACTION,
    RATE_LEASH_RAD,
    VehicleControllers,
    setpoint_rows_into,
)
from autopilot.control.position import SP_SIZE, PositionGains
from autopilot.control.vehicle_model import VehicleModel
from autopilot.estimation import Estimator, VehicleEstimate
from autopilot.params.definitions import derivative_on_estimate
from autopilot.params.registry import ParamRegistry
from common.geodesy import GeoPoint
from common.records import (
    DistanceSensor,
    FailureInjection,
    GpsFix,
    SensorReadings,
    TrajectorySetpoint,
    VehicleAttitudeSetpoint,
    VehicleRatesSetpoint,
    Wind,
)
from sim.airframe import AirframeParams, AirframeState
from sim.disturbance import DisturbanceParams
from sim.sensors import (
    READING_ACCEL,
    READING_BARO,
    READING_GYRO,
    READING_MAG,
    Rangefinder,
    SensorParams,
)
from sim.vehicles import SimulatedVehicles

PHYSICS_HZ = 500.0
CONTROL_HZ = 250.0
POSITION_HZ = 50.0

#: Offboard thrust that holds a hover, 0..1: the thrust setpoint is the fraction of the
#: four rotors' full thrust, linear in thrust as PX4's normalised thrust with
#: THR_MDL_FAC = 0, and this airframe's thrust-to-weight ratio is 2.
HOVER_THRUST = 0.5

__all__ = [
    "CONTROL_HZ",
    "HOVER_THRUST",
    "IDLE_THRUST_FRACTION",
    "PHYSICS_HZ",
    "POSITION_HZ",
    "RATE_LEASH_RAD",
    "FlightCore",
    "Motors",
]


class Motors(Enum):
    OFF = "off"
    IDLE = "idle"
    FLYING = "flying"


_ALTITUDE_MODE = np.array([MODE_ALTITUDE])
_THRUST_MODE = np.array([MODE_THRUST])
_MOTOR_MODES = {Motors.OFF: MODE_OFF, Motors.IDLE: MODE_IDLE, Motors.FLYING: MODE_ALTITUDE}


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
        self.world = SimulatedVehicles(
            1, self.airframe_params, sensors, disturbance, origin, seed,
            physics_dt=self.physics_dt,
        )  # fmt: skip
        self.model = VehicleModel.from_airframe(self.airframe_params)
        self.controllers = VehicleControllers(
            1, gains_from_params(params), self.model, self.control_dt, self.position_dt,
            PositionGains.from_params(params), derivative_on_estimate(params),
            vertical_drag=self.airframe_params.linear_drag[2],
        )  # fmt: skip
        estimator = Estimator(1, home=origin)
        estimator.update(self.world.sample_now(0.0))
        self.loop = ClosedLoop(
            self.world, self.controllers, estimator, round(self.control_dt / self.physics_dt)
        )
        self._motors = Motors.OFF
        #: Offboard attitude or rate setpoint; None while the position stack flies.
        self.attitude_target: VehicleAttitudeSetpoint | VehicleRatesSetpoint | None = None
        self.setpoint = TrajectorySetpoint(np.zeros(3), 0.0)
        #: A log of the closed loop's steps while set (the autotune reads every motor
        #: command of its manoeuvres from it); None: nothing logged.
        self.recorder: FlightRecorder | None = None
        self._setpoint_row = np.zeros((1, SP_SIZE))
        #: The downward rangefinder (PX4 SITL's lidar), measured when its topic is read.
        self.rangefinder = Rangefinder(seed=seed)

    # -- state ----------------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        return self.loop.time_s

    @property
    def estimate(self) -> VehicleEstimate:
        """The newest state estimate (the estimator's)."""
        return self.loop.estimate

    @property
    def state(self) -> AirframeState:
        """The true state (for logs and tests, never for control)."""
        return self.world.state

    @property
    def weight_n(self) -> float:
        return self.airframe_params.weight

    @property
    def thrust_fraction(self) -> np.ndarray:
        """The four rotors' commanded thrust fractions, 0..1 (the mixer's output)."""
        return self.controllers.thrust_fractions[0]

    @property
    def collective_thrust_n(self) -> float:
        """The thrust the rotors are commanded to make together, N."""
        return float(self.controllers.rows[0, CTL_COLLECTIVE])

    @property
    def contact(self) -> bool:
        return bool(self.world.contact[0])

    @property
    def last_gps(self) -> GpsFix | None:
        return self.world.last_gps(0)

    @property
    def sensor_readings(self) -> SensorReadings:
        r = self.world.readings[0]
        return SensorReadings(
            gyro=r[READING_GYRO].copy(),
            accel=r[READING_ACCEL].copy(),
            mag=r[READING_MAG].copy(),
            pressure_pa=float(r[READING_BARO, 0]),
            pressure_alt_m=float(r[READING_BARO, 1]),
        )

    @property
    def distance_sensor(self) -> DistanceSensor:
        """The downward rangefinder's latest reading of the distance to the ground."""
        s = self.world.state
        ground = self.airframe_params.ground_down
        return self.rangefinder.read(self.time_s, float(s.position[0, 2]), s.quaternion[0], ground)

    @property
    def wind(self) -> Wind:
        """The world's wind at the vehicle now, mean and gust (ground truth: the flight
        stack has no wind estimator)."""
        d = self.world.disturbances
        return Wind(d.wind_mean[0] + d.gust_ned[0], d.gust_std[0].copy())

    @property
    def attitude_setpoint(self) -> tuple[np.ndarray, float] | None:
        """What the attitude loops fly now: Z-Y-X [roll, pitch, yaw] (rad) and the
        collective thrust as a fraction 0..1 of full thrust; None while not flying."""
        if self._motors is not Motors.FLYING:
            return None
        fractions = self.thrust_fraction.tolist()
        thrust = sum(fractions) / len(fractions)
        return self.controllers.attitude_setpoint[0, :3].copy(), thrust

    @property
    def setpoint_row(self) -> np.ndarray:
        """The trajectory setpoint the position loop last flew, as its row (1, ``SP_SIZE``,
        ``autopilot.control.position.SP_*``), updated in place at each navigation tick."""
        return self._setpoint_row

    @property
    def truth_position_ned(self) -> np.ndarray:
        return self.world.state.position[0].copy()

    # -- configuration --------------------------------------------------------------------

    @property
    def motors(self) -> Motors:
        return self._motors

    @motors.setter
    def motors(self, value: Motors) -> None:
        self._motors = value
        if value is not Motors.FLYING:
            self.controllers.set_modes(np.array([_MOTOR_MODES[value]]))
        elif self.controllers.modes[0] < MODE_ALTITUDE:
            self.controllers.set_modes(np.array([MODE_ALTITUDE]))

    def reload_gains(self) -> None:
        """Take new PIDA_* / MPC_* parameter values into the running controllers."""
        self.controllers.set_gains(
            gains_from_params(self.params), PositionGains.from_params(self.params)
        )

    def inject(self, failure: FailureInjection) -> bool:
        """Break or restore a sensor or rotors (False if the world cannot simulate it)."""
        return self.world.inject(failure)

    # -- the loops ------------------------------------------------------------------------

    def step_position(self) -> None:
        """Hand the setpoint to the controllers: the horizontal cascade on ``setpoint``, or
        the PIDA angle loops on ``attitude_target`` (50 Hz)."""
        if self._motors is not Motors.FLYING:
            return
        c = self.controllers
        target = self.attitude_target
        if target is not None:
            c.set_modes(_THRUST_MODE)
            if isinstance(target, VehicleRatesSetpoint):
                c.track_rates_setpoint(self.estimate, target)
            else:
                c.track_attitude_setpoint(target)
            return
        c.set_modes(_ALTITUDE_MODE)
        setpoint_rows_into(self.setpoint, self._setpoint_row)
        c.track_setpoint_rows(self.estimate, self._setpoint_row)

    def advance(self, n_steps: int = 1) -> None:
        """``n_steps`` physics steps (500 Hz), the PIDA loops and mixer on their ticks
        (logged into ``recorder`` while one is set)."""
        self.loop.advance(n_steps, self.recorder)
