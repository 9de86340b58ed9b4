"""The stored plans: mission, geofence and rally points, by MAVLink mission type.

The MAVLink mission protocol writes them (``autopilot.mavlink.mission``), the mission
executor and the geofence read them. Items are kept exactly as uploaded (MAVLink
MISSION_ITEM_INT fields), so a download returns them unchanged; ``mission_check`` decides
what may be flown, ``unsendable`` what a MISSION_ITEM_INT could not carry back. A host
that keeps the plans on disk (``autopilot.services.dataman``) is told of every change
through ``MissionStore.on_change``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from autopilot.services.mission_check import FRAME_MISSION, MissionResult, Rejection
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


INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
FLOAT32_MAX = 3.4028234663852886e38
_FLOAT_FIELDS = (
    ("param1", MissionResult.INVALID_PARAM1),
    ("param2", MissionResult.INVALID_PARAM2),
    ("param3", MissionResult.INVALID_PARAM3),
    ("param4", MissionResult.INVALID_PARAM4),
    ("z", MissionResult.INVALID_PARAM7),
)


def unsendable(item: MissionItem) -> Rejection | None:
    """Why ``item`` could not be sent back in a MISSION_ITEM_INT (x, y: int32; params and
    z: finite float32, or NaN), with the MISSION_ACK result PX4 gives for that field; None
    if it can."""
    for name, value, result in (
        ("x", item.x, MissionResult.INVALID_PARAM5_X),
        ("y", item.y, MissionResult.INVALID_PARAM6_Y),
    ):
        if not (isinstance(value, int) and INT32_MIN <= value <= INT32_MAX):
            return Rejection(result, item.seq, f"item {item.seq}: {name} {value} out of range")
    for name, result in _FLOAT_FIELDS:
        value = getattr(item, name)
        if not (math.isnan(value) or abs(value) <= FLOAT32_MAX):
            return Rejection(result, item.seq, f"item {item.seq}: {name} {value:g}")
    return None


class MissionStore:
    """The three plans, by MAVLink mission type (0 mission, 1 geofence, 2 rally)."""

    def __init__(self) -> None:
        self.plans: dict[int, list[MissionItem]] = {0: [], 1: [], 2: []}
        #: Incremented on every change of the mission (type 0) plan.
        self.version = 0
        #: Incremented on every change of each plan, by mission type.
        self.versions: dict[int, int] = {0: 0, 1: 0, 2: 0}
        #: Called with the mission type after each change (the host saves the plans).
        self.on_change: Callable[[int], None] | None = None

    def replace(self, mission_type: int, items: list[MissionItem]) -> None:
        self.plans[mission_type] = list(items)
        self.versions[mission_type] = self.versions.get(mission_type, 0) + 1
        if mission_type == 0:
            self.version += 1
        if self.on_change is not None:
            self.on_change(mission_type)

    def items(self, mission_type: int = 0) -> list[MissionItem]:
        return self.plans.get(mission_type, [])
