"""Return (PX4's AUTO.RTL for a multicopter): climb to RTL_RETURN_ALT above home if lower, fly
to the closest safe point (home or a rally point, by RTL_TYPE) and land there."""

from __future__ import annotations

import numpy as np

from autopilot.estimation.complementary import VehicleEstimate
from autopilot.flight_tasks import NavigatorTask, here
from common.records import Severity


class RtlTask(NavigatorTask):
    def activate(self, estimate: VehicleEstimate) -> None:
        nav = self.navigator
        pos = here(estimate)
        _, home_ned = self.ctx.home()
        nav.return_to_launch(pos, home_ned)
        if nav.rtl_rally_index is not None:
            distance = float(np.hypot(*(nav.rtl_destination_ne - pos[:2])))
            self.ctx.say(
                Severity.INFO,
                f"RTL: return to rally point {nav.rtl_rally_index + 1}, {distance:.0f} m away",
            )
