"""Position and Altitude modes (PX4's POSCTL, ALTCTL) on MANUAL_CONTROL's sticks.

Sticks command a velocity (``MANUAL_SPEED`` at full stick horizontally, the MPC_Z_VEL_MAX_*
limits vertically) and a yaw rate (``MANUAL_YAW_RATE``), in the frame of the vehicle's
heading; centred sticks hold where the vehicle is, and so does no stick input at all. On
the ground the vehicle stays until the throttle is raised.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from autopilot.estimation.complementary import VehicleEstimate
from autopilot.flight_tasks import Setpoint, TaskContext, here
from autopilot.navigator.navigator import Phase
from common.records import ManualControlSetpoint

#: Stick travel below this is ignored.
STICK_DEADBAND = 0.05
#: Full stick: horizontal speed (m/s) and yaw rate (rad/s) in Position/Altitude mode.
MANUAL_SPEED = 5.0
MANUAL_YAW_RATE = math.radians(45.0)


class ManualTask:
    """Flies the sticks ``sticks()`` gives (None: none arrive)."""

    def __init__(
        self, ctx: TaskContext, sticks: Callable[[], ManualControlSetpoint | None]
    ) -> None:
        self.ctx = ctx
        self.navigator = ctx.navigator
        self._sticks = sticks
        self._active = False  # the sticks moved the vehicle since they were last centred

    def activate(self, estimate: VehicleEstimate) -> None:
        self.navigator.hold(here(estimate))

    def update(self, estimate: VehicleEstimate, dt: float) -> Setpoint:
        self._follow(estimate)
        return self.navigator.update(dt, here(estimate))

    def _follow(self, estimate: VehicleEstimate) -> None:
        nav = self.navigator
        pos = here(estimate)
        m = self._sticks()
        if m is None:
            if self._active and nav.phase is not Phase.GROUND:
                nav.hold(pos)
            self._active = False
            return
        fwd, right, turn = _stick(m.x), _stick(m.y), _stick(m.r)
        up = _stick(2.0 * m.z - 1.0)
        p = self.ctx.params
        climb = float(p["MPC_Z_VEL_MAX_UP"]) if up > 0 else float(p["MPC_Z_VEL_MAX_DN"])
        yaw = float(estimate.euler[0, 2])
        c, s = math.cos(yaw), math.sin(yaw)
        v = np.array(
            [
                MANUAL_SPEED * (c * fwd - s * right),
                MANUAL_SPEED * (s * fwd + c * right),
                -climb * up,
            ]
        )
        if nav.phase is Phase.GROUND and up <= 0.2:
            return  # on the ground until the throttle is raised
        if not (fwd or right or turn or up) and not self._active:
            return  # centred and nothing moved yet: keep holding
        self._active = True
        yaw_target = yaw + turn * MANUAL_YAW_RATE * 0.1 if turn else None
        nav.offboard(pos, None, v, yaw_target)


def _stick(v: float) -> float:
    """One stick's travel in -1..1, zero within the deadband."""
    return 0.0 if abs(v) < STICK_DEADBAND else max(-1.0, min(1.0, v))
