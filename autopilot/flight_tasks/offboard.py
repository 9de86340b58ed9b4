"""Offboard (PX4's OFFBOARD): the setpoints a companion computer streams.

Position, velocity, position with velocity (the position tracked with the velocity as its
feed-forward), acceleration (integrated into a velocity from the estimated one) and yaw or
yaw rate move the navigator's setpoint; velocities are limited to ``MPC_XY_VEL_MAX`` and
``MPC_Z_VEL_MAX_UP``/``_DN`` as PX4 limits them, accelerations to ``ACCEL_SETPOINT_MAX``.
Attitude and body-rate setpoints (SET_ATTITUDE_TARGET) are flown by the attitude loops
directly: the task returns a ``VehicleAttitudeSetpoint`` or ``VehicleRatesSetpoint``. On
the ground the vehicle stays put until a setpoint asks it to climb (a thrust above hover,
for attitude setpoints).

What happens when the setpoints stop (COM_OF_LOSS_T) is the commander's failsafe.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from autopilot.estimation.complementary import VehicleEstimate
from autopilot.flight_tasks import Setpoint, TaskContext, here, wrap_heading
from autopilot.navigator.navigator import Phase
from common.records import OffboardSetpoint, VehicleAttitudeSetpoint, VehicleRatesSetpoint

#: Largest offboard acceleration setpoint flown, m/s^2 per axis (what the tilt limit allows).
ACCEL_SETPOINT_MAX = 10.0


class OffboardTask:
    """Follows the latest offboard setpoint (``setpoint()``); ``hover_thrust`` (0..1) is the
    thrust an attitude setpoint must exceed to leave the ground."""

    def __init__(
        self,
        ctx: TaskContext,
        setpoint: Callable[[], OffboardSetpoint | None],
        hover_thrust: float,
    ) -> None:
        self.ctx = ctx
        self.navigator = ctx.navigator
        self._setpoint = setpoint
        self.hover_thrust = hover_thrust
        self._accel_velocity: np.ndarray | None = None  # integrated acceleration setpoint
        #: The attitude or rate setpoint flown on the last step (None: the position stack).
        self.attitude_target: VehicleAttitudeSetpoint | VehicleRatesSetpoint | None = None

    def activate(self, estimate: VehicleEstimate) -> None:
        self._follow(estimate)

    def update(self, estimate: VehicleEstimate, dt: float) -> Setpoint:
        self._follow(estimate)
        sp = self.navigator.update(dt, here(estimate))
        return sp if self.attitude_target is None else self.attitude_target

    def stop(self) -> None:
        """The setpoints are no longer followed."""
        self.attitude_target = None

    def _follow(self, estimate: VehicleEstimate) -> None:
        sp = self._setpoint()
        if sp is None:
            self.attitude_target = None
            return
        if sp.is_attitude:
            self._follow_attitude(sp, estimate)
            return
        self.attitude_target = None
        self._follow_position(sp, estimate)

    def _follow_position(self, sp: OffboardSetpoint, estimate: VehicleEstimate) -> None:
        nav = self.navigator
        pos = here(estimate)
        velocity = None if sp.velocity is None else self._limit_velocity(sp.velocity)
        if sp.acceleration is not None and velocity is None:
            velocity = self._integrate_acceleration(sp.acceleration, estimate)
        else:
            self._accel_velocity = None
        target = sp.position
        if target is not None and not np.isfinite(target).any():
            target = None
        if target is not None and sp.velocity is None:
            velocity = None  # a position with an acceleration alone is flown as a position
        if nav.phase is Phase.GROUND:
            climb = (
                target is not None and math.isfinite(target[2]) and target[2] < pos[2] - 0.3
            ) or (velocity is not None and velocity[2] < -0.1)
            if not climb:
                return
        nav.offboard(pos, target, velocity, sp.yaw)
        if sp.yaw is None and sp.yaw_rate is not None and math.isfinite(sp.yaw_rate):
            step = sp.yaw_rate * self.ctx.position_dt
            nav.yaw_target = wrap_heading(nav.setpoint.yaw + step)

    def _integrate_acceleration(self, accel: np.ndarray, estimate: VehicleEstimate) -> np.ndarray:
        """Acceleration setpoint (NED, m/s^2) -> the velocity it builds up, within the
        MPC_* speed limits, starting from the estimated velocity."""
        if self._accel_velocity is None:
            self._accel_velocity = np.array(estimate.velocity_ned[0], dtype=float)
        a = np.clip(np.nan_to_num(accel), -ACCEL_SETPOINT_MAX, ACCEL_SETPOINT_MAX)
        v = self._limit_velocity(self._accel_velocity + a * self.ctx.position_dt)
        self._accel_velocity = v
        return v

    def _limit_velocity(self, velocity: np.ndarray) -> np.ndarray:
        """An offboard velocity (NED, m/s) within MPC_XY_VEL_MAX horizontally and
        MPC_Z_VEL_MAX_UP / _DN vertically, as PX4 limits it; NaN components stay NaN."""
        p = self.ctx.params
        v = np.array(velocity, dtype=float)
        v_xy_max = float(p["MPC_XY_VEL_MAX"])
        horizontal = v[:2]
        finite = np.isfinite(horizontal)
        speed = float(np.hypot(*np.where(finite, horizontal, 0.0)))
        if speed > v_xy_max:
            v[:2] = np.where(finite, horizontal * (v_xy_max / speed), horizontal)
        up, down = float(p["MPC_Z_VEL_MAX_UP"]), float(p["MPC_Z_VEL_MAX_DN"])
        if math.isfinite(v[2]):
            v[2] = min(max(v[2], -up), down)
        return v

    def _follow_attitude(self, sp: OffboardSetpoint, estimate: VehicleEstimate) -> None:
        """SET_ATTITUDE_TARGET: the attitude loops fly it; on the ground the vehicle stays
        at idle until the thrust exceeds hover."""
        nav = self.navigator
        thrust = float(sp.thrust)
        if nav.phase is Phase.GROUND:
            if thrust <= self.hover_thrust:
                self.attitude_target = None
                return
            pos = here(estimate)
            nav.offboard(pos, pos, None, None)  # airborne; its setpoint is not flown
        if sp.body_rates is not None:
            # Integrated by the control step from where the attitude setpoint is.
            self.attitude_target = VehicleRatesSetpoint(np.array(sp.body_rates), thrust)
        else:
            euler = np.array(sp.attitude, dtype=float)
            if not math.isfinite(euler[2]):
                euler[2] = float(estimate.euler[0, 2])
            self.attitude_target = VehicleAttitudeSetpoint(euler, thrust)
