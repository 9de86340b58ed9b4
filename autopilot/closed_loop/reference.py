"""The closed loop stepped through the component objects, one physics step at a time.

``ReferenceLoop`` flies what ``ClosedLoop`` flies, with the same world, controllers and
control rows, but through the components' own batched interfaces: ``Disturbances.loads``,
``Airframe.step``, ``SensorSuite.sample`` with ``SensorFailures``, the numpy
``ReferenceEstimator``, ``PIDA.step``, ``Mixer.limit_yaw`` and ``Mixer.mix``. It is slow
and plain, written the way ``autopilot.closed_loop.step`` is meant to compute, and the
tests hold the compiled step to it. Nothing flies on it otherwise.
"""

from __future__ import annotations

import numpy as np

from autopilot.closed_loop.loop import FlightRecorder
from autopilot.closed_loop.step import (
    LOG_EULER,
    LOG_EULER_EST,
    LOG_FRACTIONS,
    LOG_POS,
    LOG_RATES,
    LOG_ROTORS,
    LOG_SETPOINT,
    LOG_VEL,
)
from autopilot.control.attitude_altitude import (
    CC_DT,
    CC_IDLE,
    CC_LEASH,
    CC_MEASURED,
    CTL_COLLECTIVE,
    CTL_FEED_FORWARD,
    CTL_FRACTIONS,
    CTL_MODE,
    CTL_RATE_MODE,
    CTL_RATES,
    CTL_SETPOINT,
    CTL_SETPOINT_PREV,
    CTL_THRUST,
    MODE_ALTITUDE,
    MODE_IDLE,
    MODE_THRUST,
    setpoint_steps,
)
from autopilot.control.body_rates import integrate_body_rates
from autopilot.control.controllers import VehicleControllers
from autopilot.control.pida import PIDA
from autopilot.estimation.complementary import Estimator, VehicleEstimate, estimate_from_truth
from autopilot.estimation.reference import ReferenceEstimator
from common.rotation import euler_from_quat, wrap_pi
from sim.sensor_failures import SENSORS, Fault
from sim.vehicles import SimulatedVehicles, keep_readings


class ReferenceLoop:
    """``ClosedLoop``'s flight through the component objects (see module docstring).

    The estimator is a ``ReferenceEstimator`` started from the given one's state (its
    first reading, or a warm start); faults apply to the whole batch, as
    ``SensorFailures`` does (those of vehicle 0).
    """

    def __init__(
        self,
        world: SimulatedVehicles,
        controllers: VehicleControllers,
        estimator: Estimator | None,
        control_every: int,
    ) -> None:
        self.world = world
        self.controllers = controllers
        self.n = world.n
        self.physics_dt = world.dt
        self.control_every = control_every
        self.k = 0
        self.estimator = None
        if estimator is not None:
            self.estimator = ReferenceEstimator(estimator.n, estimator.params, estimator.home)
            self.estimator.load_rows(estimator.rows)
        c = controllers
        self._pida = PIDA.from_packed(c.pida_state, c.pida_gains, c.control_dt)

    @property
    def time_s(self) -> float:
        return self.k * self.physics_dt

    @property
    def estimate(self) -> VehicleEstimate:
        if self.estimator is not None:
            return self.estimator.estimate
        w = self.world
        return estimate_from_truth(w.state, self.time_s, w.accel)

    def advance(self, n_steps: int, log: FlightRecorder | None = None) -> None:
        for _ in range(n_steps):
            if log is not None and self.k % log.every == 0:
                self.log_now(log)
            if self.k % self.control_every == 0:
                self._control()
            self._physics()

    def _control(self) -> None:
        """PIDA loops, yaw limit and mixer of every vehicle on its control row."""
        c, w = self.controllers, self.world
        rows, cc = c.rows, c.constants
        est = self.estimate
        euler, altitude = est.euler, -est.position_ned[:, 2]
        for b in np.flatnonzero(rows[:, CTL_RATE_MODE] != 0.0):
            sp = rows[b, CTL_SETPOINT : CTL_SETPOINT + 3]
            sp[:] = integrate_body_rates(sp, euler[b], rows[b, CTL_RATES : CTL_RATES + 3],
                                         cc[CC_DT], cc[CC_LEASH])  # fmt: skip
        modes = rows[:, CTL_MODE]
        thrust_mode = modes == MODE_THRUST
        rows[thrust_mode, CTL_SETPOINT + 3] = altitude[thrust_mode]
        sp = rows[:, CTL_SETPOINT : CTL_SETPOINT + 4].copy()
        errors = sp - np.stack([euler[:, 0], euler[:, 1], euler[:, 2], altitude], axis=1)
        errors[:, 2] = wrap_pi(errors[:, 2])
        measured = cc[CC_MEASURED : CC_MEASURED + 4] != 0.0
        prev = rows[:, CTL_SETPOINT_PREV : CTL_SETPOINT_PREV + 4]
        steps = np.where(measured, setpoint_steps(sp, prev), 0.0)
        flying = modes >= MODE_ALTITUDE
        self._pida.load_packed_state(c.pida_state)
        u = self._pida.step(errors, steps)
        c.pida_state[flying] = self._pida.packed_state()[flying]
        prev[flying] = sp[flying]
        tilt = np.clip(np.cos(euler[:, 0]) * np.cos(euler[:, 1]), 0.5, 1.0)
        hover = c.model.weight / tilt
        thrust = np.where(
            thrust_mode,
            np.clip(rows[:, CTL_THRUST], 0.0, 1.0) * 4.0 * c.model.max_rotor_thrust,
            (hover + u[:, 3]) + rows[:, CTL_FEED_FORWARD],
        )
        mixed = c.mixer.mix(c.mixer.limit_yaw(u[:, :3], thrust), thrust)
        resting = np.where(modes == MODE_IDLE, cc[CC_IDLE], 0.0)
        fractions = np.where(flying[:, None], mixed, resting[:, None])
        rows[:, CTL_FRACTIONS : CTL_FRACTIONS + 4] = fractions
        rows[:, CTL_COLLECTIVE] = fractions.sum(axis=1) * c.model.max_rotor_thrust
        cmd = w.airframe.motor_command_to_speed(fractions)
        cmd[w.failed_rotors] = 0.0
        w.rotor_cmd[:] = cmd

    def _physics(self) -> None:
        """One airframe step under the disturbances, then the sensors and the estimator."""
        w = self.world
        dt = self.physics_dt
        loads = w.disturbances.loads(self.time_s, dt)
        v_before = w.state.velocity.copy()
        w.contact[:] = w.airframe.step(w.state, w.rotor_cmd, loads)
        w.accel[:] = (w.state.velocity - v_before) / dt
        self.k += 1
        if self.estimator is None:
            return
        failures = w.sensors.failures
        failures.faults = {s: Fault(int(c)) for s, c in zip(SENSORS, w.faults[0], strict=True) if c}
        failures.rng = w.fault_rng
        sample = w.sensors.sample(self.time_s, w.state, w.accel)
        keep_readings(sample, w.readings)
        if sample.gps is not None:
            w.gps_time_s[:] = self.time_s
        self.estimator.update(sample)

    def log_now(self, log: FlightRecorder) -> None:
        """One log row of every vehicle (``step.LOG_*`` columns)."""
        w = self.world
        rows = log.rows[:, log.count]
        rows[:, LOG_EULER : LOG_EULER + 3] = euler_from_quat(w.state.quaternion)
        rows[:, LOG_EULER_EST : LOG_EULER_EST + 3] = self.estimate.euler
        rows[:, LOG_RATES : LOG_RATES + 3] = w.state.rates
        rows[:, LOG_POS : LOG_POS + 3] = w.state.position
        rows[:, LOG_VEL : LOG_VEL + 3] = w.state.velocity
        rows[:, LOG_ROTORS : LOG_ROTORS + 4] = w.state.rotor_speeds
        rows[:, LOG_SETPOINT : LOG_SETPOINT + 4] = self.controllers.attitude_setpoint
        rows[:, LOG_FRACTIONS : LOG_FRACTIONS + 4] = self.controllers.thrust_fractions
        log.count += 1
