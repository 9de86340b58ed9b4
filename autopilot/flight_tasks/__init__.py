"""Flight tasks: one per flight mode, each turning the estimate into its mode's setpoint.

As PX4's FlightTasks (``src/modules/flight_mode_manager/tasks/``), every mode is one task
with one ``update(estimate, dt)`` that returns the setpoint the position loop flies: a
``common.records.TrajectorySetpoint``, or for offboard attitude and rate setpoints a
``VehicleAttitudeSetpoint`` or ``VehicleRatesSetpoint`` the attitude loops fly directly. A task
is ``activate``-d when the commander enters its mode in flight.

The tasks share the navigator (``autopilot.navigator.navigator.Navigator``): the moving
setpoint that never jumps to a target but moves towards it at PX4's speed limits, so a
switch of mode continues from where the setpoint is. Each task decides where it goes:

- ``hold.HoldTask``: Hold (AUTO.LOITER), and DO_REPOSITION's goto within it;
- ``takeoff.TakeoffTask``, ``land.LandTask``, ``rtl.RtlTask``;
- ``orbit.OrbitTask`` (DO_ORBIT), ``mission.MissionTask`` (AUTO.MISSION);
- ``manual.ManualTask``: Position and Altitude modes on MANUAL_CONTROL's sticks;
- ``offboard.OffboardTask``: the offboard setpoint stream;
- ``follow_me.FollowMeTask`` and ``approach.ApproachTask``: AUTO.FOLLOW_TARGET without and
  with a camera (PX4's follow-me, and the paper's vision approach).

Frames: local NED about the estimator's origin, metres, radians; simulated seconds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from autopilot.estimation.complementary import VehicleEstimate
from autopilot.navigator.navigator import Navigator
from autopilot.params.registry import ParamRegistry
from common.geodesy import GeoPoint
from common.records import (
    Severity,
    TrajectorySetpoint,
    VehicleAttitudeSetpoint,
    VehicleRatesSetpoint,
)

#: What a task's update gives the controllers.
Setpoint = TrajectorySetpoint | VehicleAttitudeSetpoint | VehicleRatesSetpoint


class FlightTask(Protocol):
    """One flight mode's behaviour (see the package docstring)."""

    def activate(self, estimate: VehicleEstimate) -> None:
        """The mode was entered in flight: start from the vehicle's present state."""

    def update(self, estimate: VehicleEstimate, dt: float) -> Setpoint:
        """One navigation step of ``dt`` seconds: the setpoint to fly now."""


@dataclass
class TaskContext:
    """What the tasks share: the ``navigator`` (the moving setpoint), the parameters, the
    status texts (``say``), the local origin, and readers of the simulated time (s), of
    home (None before it is set, and its local NED position, m) and of the simulated
    seconds per wall second the process achieves (inputs that arrive on the wall clock
    time out scaled by it)."""

    navigator: Navigator
    params: ParamRegistry
    say: Callable[[Severity, str], None]
    origin: GeoPoint
    now: Callable[[], float]
    home: Callable[[], tuple[GeoPoint | None, np.ndarray]]
    time_scale: Callable[[], float]
    position_dt: float


def here(estimate: VehicleEstimate) -> np.ndarray:
    """The estimated position (m, NED) of a single vehicle."""
    return estimate.position_ned[0]


def wrap_heading(yaw: float) -> float:
    """A heading (rad) wrapped to [-pi, pi)."""
    return float((yaw + np.pi) % (2 * np.pi) - np.pi)


class NavigatorTask:
    """A task that only moves the navigator's setpoint where its mode put it: the base of
    the tasks whose target is set once, on entry (hold, land, RTL, orbit)."""

    def __init__(self, ctx: TaskContext) -> None:
        self.ctx = ctx
        self.navigator = ctx.navigator

    def activate(self, estimate: VehicleEstimate) -> None:
        """Nothing to start: the command that entered the mode set the target."""

    def update(self, estimate: VehicleEstimate, dt: float) -> Setpoint:
        return self.navigator.update(dt, here(estimate))
