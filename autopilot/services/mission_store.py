"""The stored plans: mission, geofence and rally points, by MAVLink mission type.

The MAVLink mission protocol writes them (``autopilot.mavlink.mission``), the mission
executor and the geofence read them. Items are kept exactly as uploaded (MAVLink
MISSION_ITEM_INT fields), so a download returns them unchanged; ``mission_check`` decides
what may be stored.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from autopilot.services.mission_check import FRAME_MISSION
from common.geodesy import GeoPoint, geodetic_to_ned


class MissionState(IntEnum):
    """As MAVLink's MISSION_STATE."""

    UNKNOWN = 0
    NO_MISSION = 1
    NOT_STARTED = 2
    ACTIVE = 3
    PAUSED = 4
    COMPLETE = 5


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT as received (x, y: degE7 in global frames; z: m)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = 0

    def local_ne(self, origin: GeoPoint) -> np.ndarray:
        """The item's latitude/longitude (x/y, degE7) as north/east metres about
        ``origin``, shape (2,)."""
        return geodetic_to_ned(self.x * 1e-7, self.y * 1e-7, origin.alt_amsl_m, origin)[:2]

    @property
    def has_position(self) -> bool:
        return (
            self.frame != FRAME_MISSION
            and (self.x != 0 or self.y != 0)
            and abs(self.x) <= 900_000_000
            and abs(self.y) <= 1_800_000_000
        )


class MissionStore:
    """The three plans, by MAVLink mission type (0 mission, 1 geofence, 2 rally)."""

    def __init__(self) -> None:
        self.plans: dict[int, list[MissionItem]] = {0: [], 1: [], 2: []}
        #: Incremented on every change of the mission (type 0) plan.
        self.version = 0
        #: Incremented on every change of each plan, by mission type.
        self.versions: dict[int, int] = {0: 0, 1: 0, 2: 0}

    def replace(self, mission_type: int, items: list[MissionItem]) -> None:
        self.plans[mission_type] = list(items)
        self.versions[mission_type] = self.versions.get(mission_type, 0) + 1
        if mission_type == 0:
            self.version += 1

    def items(self, mission_type: int = 0) -> list[MissionItem]:
        return self.plans.get(mission_type, [])
