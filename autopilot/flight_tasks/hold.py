"""Hold (PX4's AUTO.LOITER): stop and stay; DO_REPOSITION flies to a point and holds there."""

from __future__ import annotations

import numpy as np

from autopilot.estimation.complementary import VehicleEstimate
from autopilot.flight_tasks import NavigatorTask, here


class HoldTask(NavigatorTask):
    """Hold where the vehicle is, or at the point of a reposition."""

    def activate(self, estimate: VehicleEstimate) -> None:
        self.navigator.hold(here(estimate))

    def goto(self, estimate: VehicleEstimate, target: np.ndarray, yaw: float) -> None:
        """DO_REPOSITION: fly to ``target`` (NED, m) turning to ``yaw`` (rad, NaN: keep),
        then hold; a target where the vehicle is holds at once."""
        pos = here(estimate)
        if np.allclose(target, pos):
            self.navigator.hold(pos)
        else:
            self.navigator.goto(target, yaw)
