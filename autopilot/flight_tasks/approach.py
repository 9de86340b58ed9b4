"""The vision approach (flight mode APPROACH, PX4's AUTO.FOLLOW_TARGET with a camera).

``ApproachMode`` sits between three parts: the camera task that hands it perception's
measurements (``observe``), ``ApproachTask`` that flies its velocity and heading commands
at the navigation rate, and the MAVLink side that reports the latest target fix
(``fresh_report``, streamed as LANDING_TARGET). It owns one
:class:`autopilot.guidance.approach.VisionApproach` per engagement. When guidance gives up
(the target not found), the task asks for Hold.

Frames: local NED about the estimator's origin, metres; perception computes the target
from the *estimated* pose, so guidance never sees ground truth.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from autopilot.estimation.complementary import VehicleEstimate
from autopilot.flight_tasks import Setpoint, TaskContext, here, wrap_heading
from autopilot.guidance.approach import (
    ApproachCommand,
    ApproachState,
    VisionApproach,
    config_from_params,
)
from autopilot.navigator.navigator import Phase
from common.flight_mode import FlightMode
from common.records import LandingTarget, Severity

#: A target fix older than this (s) is no longer reported.
REPORT_MAX_AGE_S = 0.5


class ApproachMode:
    """See the module docstring; ``camera`` is False until a camera task is attached."""

    def __init__(self, params) -> None:
        self.params = params
        self.camera = False
        self.approach: VisionApproach | None = None
        self.report: LandingTarget | None = None
        #: Perception's latest ``TargetMeasurement`` (any, for logs); None before the first.
        self.measurement = None
        self._intrinsics = None

    @property
    def active(self) -> bool:
        return self.approach is not None

    def attach_camera(self, intrinsics) -> None:
        """A camera task feeds this vehicle; ``intrinsics`` (fu, fv, cu, cv) in px."""
        self.camera = True
        self._intrinsics = intrinsics

    def start(self, time_s: float, velocity_ned, safe_distance=None, n=None) -> None:
        config = config_from_params(self.params, safe_distance, n)
        self.approach = VisionApproach(config, time_s, velocity_ned)

    def stop(self) -> None:
        self.approach = None

    def observe(self, measurement) -> None:
        """A perception ``TargetMeasurement``; only visible, localised fixes count."""
        m = self.measurement = measurement
        if not m.visible or m.position_ned is None:
            return
        if self.approach is not None:
            trusted = m.source == "detector"
            self.approach.observe(m.time_s, m.position_ned, m.covariance_ned, trusted)
        fu, fv, cu, cv = self._intrinsics
        x1, y1, x2, y2 = (float(v) for v in m.box)
        self.report = LandingTarget(
            m.time_s,
            np.array(m.position_ned, float),
            float(m.range_m),
            math.atan(((x1 + x2) / 2 - cu) / fu),
            math.atan(((y1 + y2) / 2 - cv) / fv),
            (x2 - x1) / fu,
            (y2 - y1) / fv,
        )

    def fresh_report(self, time_s: float) -> LandingTarget | None:
        r = self.report
        return r if r is not None and time_s - r.time_s <= REPORT_MAX_AGE_S else None

    def step(self, time_s: float, dt: float, estimate, reference) -> ApproachCommand:
        """One guidance step; ``reference`` is the position setpoint flown (NED m)."""
        return self.approach.step(
            time_s,
            dt,
            estimate.position_ned[0],
            estimate.velocity_ned[0],
            float(estimate.euler[0, 2]),
            reference,
        )

    @property
    def state(self) -> ApproachState | None:
        return None if self.approach is None else self.approach.state


class ApproachTask:
    """Flies ``approach``'s guidance: its velocity command moves the navigator's setpoint
    (guidance steers the setpoint, not the estimate), its heading or yaw rate turns the
    nose; ``enter`` switches the mode when the approach fails."""

    def __init__(
        self, ctx: TaskContext, approach: ApproachMode, enter: Callable[[FlightMode], None]
    ) -> None:
        self.ctx = ctx
        self.navigator = ctx.navigator
        self.approach = approach
        self._enter = enter

    def activate(self, estimate: VehicleEstimate) -> None:
        """The approach started with the command that entered the mode."""

    def update(self, estimate: VehicleEstimate, dt: float) -> Setpoint:
        nav = self.navigator
        if nav.phase is not Phase.GROUND and self.approach.active:
            self._fly(estimate)
        return nav.update(dt, here(estimate))

    def _fly(self, estimate: VehicleEstimate) -> None:
        nav, ctx = self.navigator, self.ctx
        cmd = self.approach.step(ctx.now(), ctx.position_dt, estimate, nav.setpoint.position_ned)
        for text in cmd.events:
            bad = cmd.state is ApproachState.FAILED or "lost" in text
            ctx.say(Severity.WARNING if bad else Severity.INFO, text)
        if cmd.state is ApproachState.FAILED:
            self.approach.stop()
            self._enter(FlightMode.HOLD)
            return
        nav.offboard(here(estimate), None, cmd.velocity_ned, cmd.yaw)
        if cmd.yaw_rate is not None:
            nav.yaw_target = wrap_heading(nav.setpoint.yaw + cmd.yaw_rate * ctx.position_dt)
