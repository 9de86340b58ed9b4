"""Home: where RTL returns to and what relative altitudes are measured from.

Set from the position estimate when it first becomes valid and again at every arming, as
PX4 does, or by DO_SET_HOME. ``version`` changes with every new home, so the MAVLink side
knows to send HOME_POSITION again.

A home given by position must lie within ``MAX_DISTANCE_M`` of the vehicle
(``home_too_far``): RTL, the geofence's distance limits and every relative altitude are
measured from it, and a home out of reach makes them all meaningless.
"""

from __future__ import annotations

import numpy as np

from common.geodesy import GeoPoint, geodetic_to_ned, ned_to_geodetic

#: Farthest home (m, horizontally or vertically) from the vehicle. PX4's commander takes
#: any finite position (Commander.cpp, VEHICLE_CMD_DO_SET_HOME) and ArduPilot refuses one
#: more than 50 km from its EKF origin (EKF_ORIGIN_MAX_DIST_M, "EKF origin and waypoints
#: (including home) must be within 50km"): the same limit, measured from the vehicle.
MAX_DISTANCE_M = 50_000.0


def home_too_far(home_ned: np.ndarray, position_ned: np.ndarray) -> float | None:
    """How far (m) a home at ``home_ned`` is from the vehicle at ``position_ned`` (both
    local NED, m) when that is beyond ``MAX_DISTANCE_M``; None when it is within."""
    offset = np.asarray(home_ned, dtype=float) - np.asarray(position_ned, dtype=float)
    distance = max(float(np.hypot(offset[0], offset[1])), abs(float(offset[2])))
    return distance if distance > MAX_DISTANCE_M else None


class Home:
    """Home of one vehicle about the local ``origin`` (None until it is set)."""

    def __init__(self, origin: GeoPoint) -> None:
        self.origin = origin
        self.point: GeoPoint | None = None
        #: Home in local NED about the origin (m); the origin until home is set.
        self.ned = np.zeros(3)
        self.version = 0

    @property
    def alt_amsl_m(self) -> float:
        """Home's altitude (m AMSL), the origin's until home is set."""
        return self.point.alt_amsl_m if self.point is not None else self.origin.alt_amsl_m

    def set_here(self, position_ned: np.ndarray) -> None:
        """Home at ``position_ned`` (m, local NED)."""
        self.ned = np.array(position_ned, dtype=float)
        lat, lon, alt = (float(v) for v in ned_to_geodetic(self.ned, self.origin))
        self.point = GeoPoint(lat, lon, alt)
        self.version += 1

    def set_at(self, lat: float, lon: float, alt_amsl: float) -> None:
        """Home at latitude/longitude (deg) and altitude (m AMSL)."""
        self.point = GeoPoint(lat, lon, alt_amsl)
        self.ned = geodetic_to_ned(lat, lon, alt_amsl, self.origin)
        self.version += 1
