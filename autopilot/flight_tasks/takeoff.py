"""Takeoff (PX4's AUTO.TAKEOFF): climb from the ground to a height above home and hold.

A takeoff may be asked for before arming (QGC sends takeoff, then arms): the climb starts
when the vehicle is armed and still on the ground. ``done`` says when the height is
reached; the commander then switches to Hold.
"""

from __future__ import annotations

from autopilot.estimation.complementary import VehicleEstimate
from autopilot.flight_tasks import NavigatorTask, Setpoint, TaskContext, here
from autopilot.navigator.navigator import Phase


class TakeoffTask(NavigatorTask):
    def __init__(self, ctx: TaskContext) -> None:
        super().__init__(ctx)
        #: The height (m above home) of the takeoff asked for; None: MIS_TAKEOFF_ALT.
        self.height: float | None = None

    def request(self, height: float) -> None:
        """Take off to ``height`` (m above home) once armed."""
        self.height = height

    def start(self, estimate: VehicleEstimate) -> None:
        """Start the climb from the ground."""
        height = self.height
        if height is None:
            height = float(self.ctx.params["MIS_TAKEOFF_ALT"])
        _, home_ned = self.ctx.home()
        self.navigator.takeoff(here(estimate), float(home_ned[2]) - height)
        self.height = None

    def update(self, estimate: VehicleEstimate, dt: float) -> Setpoint:
        if self.navigator.phase is Phase.GROUND:
            self.start(estimate)
        return super().update(estimate, dt)

    @property
    def done(self) -> bool:
        return self.navigator.phase not in (Phase.TAKEOFF, Phase.GROUND)
