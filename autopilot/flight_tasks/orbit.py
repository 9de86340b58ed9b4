"""Orbit (DO_ORBIT, PX4's POSCTL.ORBIT): out to the circle, then round it.

``OrbitTask`` flies the circle; ``resolve_orbit`` turns DO_ORBIT's parameters into it, by
PX4's rules:

``radius`` (m) positive is clockwise seen from above, negative anticlockwise; NaN or 0
keeps the orbit under way's, else ``ORBIT_RADIUS_MIN_M``; limited to
[``ORBIT_RADIUS_MIN_M``, ``MC_ORBIT_RAD_MAX``]. ``speed`` (m/s along the circle; NaN: the
orbit under way's, else ``ORBIT_DEFAULT_SPEED``) is limited to ``MPC_XY_VEL_MAX`` and to
what ``ORBIT_ACCEL_MAX`` allows round that radius (a small radius matters more than a high
speed, as PX4 has it). ``yaw_behaviour`` is MAVLink's ORBIT_YAW_BEHAVIOUR (NaN:
``MC_ORBIT_YAW_MOD``). The centre (local north/east, m) and height (local down, m) are
resolved by the caller from the command's latitude, longitude and altitude.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.flight_tasks import NavigatorTask
from autopilot.navigator.navigator import ACCEL_XY, OrbitPlan, OrbitYaw

#: Smallest radius (m) and the speed when none is given (m/s), PX4's.
ORBIT_RADIUS_MIN_M = 1.0
ORBIT_DEFAULT_SPEED = 1.0
#: Largest centripetal acceleration (m/s^2): the navigator's, what the position loop of
#: this airframe follows without drifting outwards.
ORBIT_ACCEL_MAX = ACCEL_XY


def known_yaw_behaviour(value: float) -> bool:
    """NaN (default) or one of ORBIT_YAW_BEHAVIOUR's values."""
    return not math.isfinite(value) or int(value) in OrbitYaw._value2member_map_


def resolve_orbit(
    params,
    under_way: OrbitPlan | None,
    radius: float,
    speed: float,
    yaw_behaviour: float,
    center_ne: np.ndarray | None,
    down: float | None,
    heading: float,
    default_down: float,
    here_ne: np.ndarray,
) -> OrbitPlan:
    """The circle to fly. ``center_ne``/``down`` None: the orbit under way's centre and
    height if there is one, else ``here_ne`` / ``default_down``; ``heading`` (rad) is kept
    for ORBIT_YAW_BEHAVIOUR 1 (initial heading)."""
    given = math.isfinite(radius) and radius != 0
    if given:
        clockwise, r = radius > 0, abs(radius)
    elif under_way is not None:
        clockwise, r = under_way.speed >= 0, under_way.radius
    else:
        clockwise, r = True, ORBIT_RADIUS_MIN_M
    r = min(max(r, ORBIT_RADIUS_MIN_M), float(params["MC_ORBIT_RAD_MAX"]))
    if math.isfinite(speed):
        v = abs(speed)
    else:
        v = abs(under_way.speed) if under_way is not None else ORBIT_DEFAULT_SPEED
    v = min(v, float(params["MPC_XY_VEL_MAX"]), math.sqrt(ORBIT_ACCEL_MAX * r))
    code = yaw_behaviour if math.isfinite(yaw_behaviour) else params["MC_ORBIT_YAW_MOD"]
    if center_ne is None:
        center_ne = under_way.center_ne if under_way is not None else here_ne
    if down is None:
        down = under_way.down if under_way is not None else default_down
    return OrbitPlan(
        np.array(center_ne[:2], dtype=float),
        r,
        v if clockwise else -v,
        float(down),
        OrbitYaw(int(code)),
        float(heading),
    )


class OrbitTask(NavigatorTask):
    """Flies ``plan``: the navigator goes out to the nearest point of the circle at its
    height, then round it (see ``autopilot.navigator.navigator.OrbitPlan``)."""

    def start(self, plan: OrbitPlan) -> None:
        self.navigator.orbit(plan)

    @property
    def plan(self) -> OrbitPlan | None:
        """The circle being flown (None before the first orbit)."""
        return self.navigator.orbit_plan
