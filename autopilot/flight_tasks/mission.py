"""Mission (PX4's AUTO.MISSION): the items of the uploaded mission, one after the other.

The mission executor (``autopilot.navigator.mission.MissionExecutor``) walks the items and
moves the navigator's setpoint; this task runs it while home is known (a mission's
altitudes are relative to it).
"""

from __future__ import annotations

from autopilot.estimation.complementary import VehicleEstimate
from autopilot.flight_tasks import Setpoint, TaskContext, here
from autopilot.navigator.mission import MissionActions, MissionExecutor


class MissionTask:
    """Runs ``executor``; ``actions`` are what its items may ask of the vehicle."""

    def __init__(self, ctx: TaskContext, executor: MissionExecutor, actions: MissionActions):
        self.ctx = ctx
        self.navigator = ctx.navigator
        self.executor = executor
        self.actions = actions

    def activate(self, estimate: VehicleEstimate) -> None:
        """The executor started (or resumed) when the mode was entered."""

    def update(self, estimate: VehicleEstimate, dt: float) -> Setpoint:
        pos = here(estimate)
        home, home_ned = self.ctx.home()
        if home is not None:
            ctx = self.ctx
            self.executor.update(
                ctx.now(), self.navigator, pos, home, home_ned, ctx.origin, self.actions
            )
        return self.navigator.update(dt, pos)
