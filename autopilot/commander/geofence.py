"""Geofence geometry: the uploaded fence (mission type 1) and the distance limits.

A fence is any number of polygons and circles, each an inclusion or an exclusion zone, as
MAVLink's NAV_FENCE_* items describe them (spec section 8):

- ``NAV_FENCE_POLYGON_VERTEX_INCLUSION`` / ``_EXCLUSION`` (5001 / 5002): one item per
  vertex, ``param1`` the polygon's vertex count, x/y degE7;
- ``NAV_FENCE_CIRCLE_INCLUSION`` / ``_EXCLUSION`` (5003 / 5004): centre x/y degE7,
  ``param1`` radius in m.

As PX4 decides it, a position is inside the fence when it lies in no exclusion zone and,
if there are inclusion zones, in at least one of them. ``GF_MAX_HOR_DIST`` (horizontal
distance from home) and ``GF_MAX_VER_DIST`` (height above home) are further limits, 0 when
disabled. Geometry is flat: local north/east metres about the estimator's origin, which is
exact enough for fences a few kilometres across.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.geodesy import GeoPoint
from common.records import BreachType

FENCE_POLYGON_INCLUSION = 5001
FENCE_POLYGON_EXCLUSION = 5002
FENCE_CIRCLE_INCLUSION = 5003
FENCE_CIRCLE_EXCLUSION = 5004
FENCE_COMMANDS = {
    FENCE_POLYGON_INCLUSION,
    FENCE_POLYGON_EXCLUSION,
    FENCE_CIRCLE_INCLUSION,
    FENCE_CIRCLE_EXCLUSION,
}


@dataclass(frozen=True)
class Polygon:
    """Vertices ``(K, 2)``: north, east (m) about the local origin, in order."""

    vertices: np.ndarray
    inclusion: bool

    def contains(self, north: float, east: float) -> bool:
        """Even-odd rule (a point on an edge may fall either way)."""
        v = self.vertices
        inside = False
        j = len(v) - 1
        for i in range(len(v)):
            (ni, ei), (nj, ej) = v[i], v[j]
            if (ei > east) != (ej > east):
                n_cross = ni + (east - ei) * (nj - ni) / (ej - ei)
                if north < n_cross:
                    inside = not inside
            j = i
        return inside


@dataclass(frozen=True)
class Circle:
    """Centre north, east (m) about the local origin and radius (m)."""

    north: float
    east: float
    radius: float
    inclusion: bool

    def contains(self, north: float, east: float) -> bool:
        return (north - self.north) ** 2 + (east - self.east) ** 2 <= self.radius**2


Zone = Polygon | Circle


@dataclass(frozen=True)
class Geofence:
    """The zones of one uploaded fence (see module docstring)."""

    zones: tuple[Zone, ...] = ()

    @classmethod
    def from_items(cls, items, origin: GeoPoint) -> Geofence:
        """Zones from fence items (objects with MISSION_ITEM_INT fields), in their order.

        Items that are not fence zones (a return point, say) are passed over, as are
        circles of radius 0; a polygon whose vertices run out early is dropped.
        """
        zones: list[Zone] = []
        i = 0
        items = list(items)
        while i < len(items):
            item = items[i]
            cmd = int(item.command)
            if cmd in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION):
                if float(item.param1) > 0:
                    north, east = _local(item, origin)
                    inclusion = cmd == FENCE_CIRCLE_INCLUSION
                    zones.append(Circle(north, east, float(item.param1), inclusion))
                i += 1
            elif cmd in (FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION):
                count = int(item.param1)
                group = items[i : i + count]
                if count >= 3 and len(group) == count and all(int(g.command) == cmd for g in group):
                    vertices = np.array([_local(g, origin) for g in group])
                    zones.append(Polygon(vertices, cmd == FENCE_POLYGON_INCLUSION))
                    i += count
                else:
                    i += 1
            else:
                i += 1
        return cls(tuple(zones))

    def __bool__(self) -> bool:
        return bool(self.zones)

    def contains(self, north: float, east: float) -> bool:
        """Inside every exclusion's outside and, if any inclusion exists, inside one."""
        had_inclusion = inside_inclusion = False
        for zone in self.zones:
            inside = zone.contains(north, east)
            if zone.inclusion:
                had_inclusion = True
                inside_inclusion = inside_inclusion or inside
            elif inside:
                return False
        return inside_inclusion or not had_inclusion


def _local(item, origin: GeoPoint) -> tuple[float, float]:
    north, east = item.local_ne(origin)
    return float(north), float(east)


def check_breach(
    fence: Geofence,
    position_ned: np.ndarray,
    home_ned: np.ndarray | None,
    max_horizontal_m: float,
    max_vertical_m: float,
) -> BreachType:
    """Which limit ``position_ned`` (m, local NED) violates, ``BreachType.NONE`` if none.

    The distance limits (m; 0 or less disables one) are measured from ``home_ned`` and not
    checked without a home.
    """
    north, east, down = (float(v) for v in position_ned)
    if home_ned is not None:
        if max_vertical_m > 0 and float(home_ned[2]) - down > max_vertical_m:
            return BreachType.MAXALT
        d = float(np.hypot(north - home_ned[0], east - home_ned[1]))
        if max_horizontal_m > 0 and d > max_horizontal_m:
            return BreachType.BOUNDARY
    if fence and not fence.contains(north, east):
        return BreachType.BOUNDARY
    return BreachType.NONE
