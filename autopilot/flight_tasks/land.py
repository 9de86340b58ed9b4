"""Land (PX4's AUTO.LAND): descend where the vehicle is, slowing to MPC_LAND_SPEED near the
ground, until the land detector reports touchdown."""

from __future__ import annotations

from autopilot.estimation.complementary import VehicleEstimate
from autopilot.flight_tasks import NavigatorTask, here


class LandTask(NavigatorTask):
    def activate(self, estimate: VehicleEstimate) -> None:
        self.navigator.land(here(estimate))
