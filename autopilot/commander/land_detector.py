"""Land detector: is the vehicle on the ground, from what the autopilot knows.

It reads the estimate (vertical and horizontal speed, height above the point it took off
from) and the collective thrust it commands, never ground truth, in the spirit of PX4's
``land_detector``: flying becomes landed after ``LNDMC_TRIG_TIME`` of low thrust and near
zero speed; landed becomes flying once the vehicle climbs clear of the ground with the
rotors pushing.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LandDetectorParams:
    trigger_time_s: float = 0.5
    max_vertical_speed: float = 0.3  # m/s
    max_horizontal_speed: float = 1.0  # m/s
    low_thrust_ratio: float = 0.85  # of the hover thrust
    takeoff_height_m: float = 0.3  # above the ground it stood on
    takeoff_climb_rate: float = 0.1  # m/s, upwards
    min_setpoint_below_m: float = 0.5  # the controller must be pushing down


class LandDetector:
    """``landed`` for one vehicle; call ``update`` at the position-loop rate."""

    def __init__(self, params: LandDetectorParams | None = None) -> None:
        self.params = params or LandDetectorParams()
        self.landed = True
        self.ground_down_m = 0.0  # NED down of the ground it last stood on
        self._maybe_landed_s = 0.0

    def update(
        self,
        dt: float,
        armed: bool,
        down_m: float,
        velocity_ned: tuple[float, float, float],
        thrust_n: float,
        hover_thrust_n: float,
        setpoint_below_m: float = 0.0,
        horizontal_valid: bool = True,
    ) -> bool:
        """Advance by ``dt`` s; ``setpoint_below_m`` is how far (m) the position setpoint
        lies below the estimate: a vehicle is only taken for landed while the controller
        pushes it down, so a quiet low-thrust moment in a hover can never disarm it. Without
        a position estimate (``horizontal_valid`` false) the horizontal speed, then only
        dead reckoning, is not checked."""
        p = self.params
        vn, ve, vd = velocity_ned
        if not armed:
            self.landed = True
            self.ground_down_m = down_m
            self._maybe_landed_s = 0.0
            return self.landed
        if self.landed:
            height = self.ground_down_m - down_m
            # Rotors below the low-thrust level cannot lift it: an estimate that settles
            # upwards after a hard touchdown is not a takeoff.
            lifting = thrust_n >= p.low_thrust_ratio * hover_thrust_n
            if height > p.takeoff_height_m and -vd > p.takeoff_climb_rate and lifting:
                self.landed = False
                self._maybe_landed_s = 0.0
            else:
                self.ground_down_m = max(self.ground_down_m, down_m)
            return self.landed
        quiet = (
            setpoint_below_m > p.min_setpoint_below_m
            and abs(vd) < p.max_vertical_speed
            and (not horizontal_valid or (vn * vn + ve * ve) ** 0.5 < p.max_horizontal_speed)
            and thrust_n < p.low_thrust_ratio * hover_thrust_n
        )
        self._maybe_landed_s = self._maybe_landed_s + dt if quiet else 0.0
        if self._maybe_landed_s >= p.trigger_time_s:
            self.landed = True
            self.ground_down_m = down_m
        return self.landed
