"""Local NED (metres from home) <-> geodetic latitude, longitude and altitude.

The horizontal map is the azimuthal equidistant projection of a sphere of radius
``EARTH_RADIUS_M`` about the home point, the projection PX4 uses for its local frame, so
coordinates reported here agree with a PX4 vehicle's to well under a millimetre over the
few kilometres a flight covers. North ``x`` and east ``y`` are the projected coordinates;
down is ``home.alt_amsl_m - alt_amsl_m``. Every function broadcasts over leading batch
dimensions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Radius of the spherical earth of the local projection, m (PX4's value).
EARTH_RADIUS_M = 6371000.0


@dataclass(frozen=True)
class GeoPoint:
    """A point on the earth: latitude and longitude in degrees (WGS-84), altitude AMSL in m.

    The defaults are PX4 SITL's default home.
    """

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_amsl_m: float = 488.0


#: PX4 SITL's default home (Zurich airfield).
PX4_SITL_HOME = GeoPoint()


def valid_position(lat_deg: float, lon_deg: float, alt_amsl_m: float = 0.0) -> bool:
    """A latitude and longitude on the earth (deg) and an altitude (m AMSL) that MAVLink's
    fields can carry (|lat| <= 90, |lon| <= 180, |alt| within 1e6 m), all finite."""
    return (
        abs(lat_deg) <= 90.0 and abs(lon_deg) <= 180.0 and abs(alt_amsl_m) <= 1e6
    )  # NaN fails every comparison


def ned_to_geodetic(
    ned: np.ndarray, home: GeoPoint = PX4_SITL_HOME
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Latitude (deg), longitude (deg) and altitude AMSL (m) of NED points ``(..., 3)``.

    ``ned`` is relative to ``home`` in metres; the outputs have shape ``(...)``.
    """
    ned = np.asarray(ned, dtype=float)
    lat0 = np.radians(home.lat_deg)
    lon0 = np.radians(home.lon_deg)
    sin_lat0, cos_lat0 = np.sin(lat0), np.cos(lat0)
    x = ned[..., 0] / EARTH_RADIUS_M
    y = ned[..., 1] / EARTH_RADIUS_M
    c = np.hypot(x, y)  # angular distance from home, rad
    sin_c, cos_c = np.sin(c), np.cos(c)
    # sin(c)/c -> 1 at home; writing it through sinc keeps the formula finite there.
    sinc_c = np.sinc(c / np.pi)
    lat = np.arcsin(np.clip(cos_c * sin_lat0 + x * sinc_c * cos_lat0, -1.0, 1.0))
    lon = lon0 + np.arctan2(y * sin_c, c * cos_lat0 * cos_c - x * sin_lat0 * sin_c)
    # At c == 0 the arctan2 above reads atan2(0, 0) = 0, which is the right answer.
    alt = home.alt_amsl_m - ned[..., 2]
    return np.degrees(lat), _wrap_deg(np.degrees(lon)), alt


def ned_point_to_geodetic(
    north_m: float, east_m: float, down_m: float, home: GeoPoint = PX4_SITL_HOME
) -> tuple[float, float, float]:
    """``ned_to_geodetic`` of one point, in Python floats: latitude (deg), longitude (deg),
    altitude AMSL (m). The same formula with ``math`` in place of numpy, whose per-call
    overhead is most of the cost for one point (the vehicle's telemetry, 50 times a
    second)."""
    lat0 = math.radians(home.lat_deg)
    sin_lat0, cos_lat0 = math.sin(lat0), math.cos(lat0)
    x = north_m / EARTH_RADIUS_M
    y = east_m / EARTH_RADIUS_M
    c = math.hypot(x, y)
    sin_c, cos_c = math.sin(c), math.cos(c)
    sinc_c = sin_c / c if c != 0.0 else 1.0
    lat = math.asin(min(1.0, max(-1.0, cos_c * sin_lat0 + x * sinc_c * cos_lat0)))
    lon = math.radians(home.lon_deg) + math.atan2(
        y * sin_c, c * cos_lat0 * cos_c - x * sin_lat0 * sin_c
    )
    lon_deg = (math.degrees(lon) + 180.0) % 360.0 - 180.0
    return math.degrees(lat), lon_deg, home.alt_amsl_m - down_m


def geodetic_to_ned(
    lat_deg: np.ndarray,
    lon_deg: np.ndarray,
    alt_amsl_m: np.ndarray,
    home: GeoPoint = PX4_SITL_HOME,
) -> np.ndarray:
    """NED position (m, relative to ``home``) of geodetic points; output ``(..., 3)``."""
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    dlon = np.radians(np.asarray(lon_deg, dtype=float) - home.lon_deg)
    lat0 = np.radians(home.lat_deg)
    sin_lat0, cos_lat0 = np.sin(lat0), np.cos(lat0)
    sin_lat, cos_lat = np.sin(lat), np.cos(lat)
    cos_dlon = np.cos(dlon)
    cos_c = np.clip(sin_lat0 * sin_lat + cos_lat0 * cos_lat * cos_dlon, -1.0, 1.0)
    c = np.arccos(cos_c)
    # c / sin(c), the equidistant scale; 1 at home.
    k = 1.0 / np.sinc(c / np.pi)
    north = k * (cos_lat0 * sin_lat - sin_lat0 * cos_lat * cos_dlon) * EARTH_RADIUS_M
    east = k * cos_lat * np.sin(dlon) * EARTH_RADIUS_M
    down = home.alt_amsl_m - np.asarray(alt_amsl_m, dtype=float)
    north, east, down = np.broadcast_arrays(north, east, down)
    return np.stack((north, east, down), axis=-1)


def _wrap_deg(lon_deg: np.ndarray) -> np.ndarray:
    """Longitude wrapped to [-180, 180) degrees."""
    return (lon_deg + 180.0) % 360.0 - 180.0
