"""What the vehicle can fly: the check every uploaded item and plan passes before it is kept.

An item the vehicle cannot fly fails the upload with the MISSION_ACK result a PX4 vehicle
gives (the values of MAVLink's MAV_MISSION_RESULT), so that a ground station never leaves
a half-loaded plan behind. The check is lenient where PX4 is lenient: unused parameters
may hold anything (MAVSDK puts NaN there).

Frames (MAV_FRAME): 0 GLOBAL and 5 GLOBAL_INT (altitude AMSL), 3 GLOBAL_RELATIVE_ALT and
6 its INT twin (above home), 10 GLOBAL_TERRAIN_ALT and 11 its INT twin (above the terrain,
which is flat at home altitude here), 2 MISSION (no position). In MISSION_ITEM_INT x and y
are always degE7 in the global frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

# -- MAV_CMD values the vehicle knows ------------------------------------------------------
NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
NAV_DELAY = 93
DO_JUMP = 177
DO_CHANGE_SPEED = 178
DO_SET_HOME = 179
NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
NAV_FENCE_CIRCLE_INCLUSION = 5003
NAV_FENCE_CIRCLE_EXCLUSION = 5004
NAV_RALLY_POINT = 5100

DO_SET_ROI_LOCATION = 195
DO_SET_ROI_NONE = 197
DO_SET_ROI = 201

#: Camera and gimbal commands: accepted and announced; of these only the region of interest
#: acts (the nose points at it), as there is no payload.
PAYLOAD_COMMANDS = {
    195: "ROI location",
    196: "ROI next waypoint",
    197: "ROI none",
    201: "ROI",
    202: "camera configure",
    203: "camera control",
    204: "mount configure",
    205: "mount control",
    206: "camera trigger distance",
    214: "camera trigger interval",
    530: "camera mode",
    531: "camera zoom",
    532: "camera focus",
    1000: "gimbal pitch/yaw",
    1001: "gimbal configure",
    2000: "image capture start",
    2001: "image capture stop",
    2003: "camera trigger control",
    2500: "video capture start",
    2501: "video capture stop",
}

#: Commands with a position (x, y, z) that must be in a global frame.
POSITION_COMMANDS = {
    NAV_WAYPOINT,
    NAV_LOITER_UNLIM,
    NAV_LOITER_TIME,
    NAV_LAND,
    NAV_TAKEOFF,
    195,
    NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    NAV_FENCE_CIRCLE_INCLUSION,
    NAV_FENCE_CIRCLE_EXCLUSION,
    NAV_RALLY_POINT,
}

#: Markers PX4 keeps in a mission and passes over: DO_LAND_START (where a mission landing
#: begins, for RTL types that use it).
MARKER_COMMANDS = {189}

MISSION_COMMANDS = {
    NAV_WAYPOINT,
    NAV_LOITER_UNLIM,
    NAV_LOITER_TIME,
    NAV_RETURN_TO_LAUNCH,
    NAV_LAND,
    NAV_TAKEOFF,
    NAV_DELAY,
    DO_JUMP,
    DO_CHANGE_SPEED,
    DO_SET_HOME,
    *PAYLOAD_COMMANDS,
    *MARKER_COMMANDS,
}
FENCE_COMMANDS = {
    NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    NAV_FENCE_CIRCLE_INCLUSION,
    NAV_FENCE_CIRCLE_EXCLUSION,
}
RALLY_COMMANDS = {NAV_RALLY_POINT}
COMMANDS_BY_TYPE = {0: MISSION_COMMANDS, 1: FENCE_COMMANDS, 2: RALLY_COMMANDS}

FRAME_GLOBAL = 0
FRAME_MISSION = 2
GLOBAL_FRAMES = {0, 3, 5, 6, 10, 11}
AMSL_FRAMES = {0, 5}
ACCEPTED_FRAMES = GLOBAL_FRAMES | {FRAME_MISSION}


class MissionResult(IntEnum):
    """MAVLink's MAV_MISSION_RESULT."""

    ACCEPTED = 0
    ERROR = 1
    UNSUPPORTED_FRAME = 2
    UNSUPPORTED = 3
    NO_SPACE = 4
    INVALID = 5
    INVALID_PARAM1 = 6
    INVALID_PARAM2 = 7
    INVALID_PARAM3 = 8
    INVALID_PARAM4 = 9
    INVALID_PARAM5_X = 10
    INVALID_PARAM6_Y = 11
    INVALID_PARAM7 = 12
    INVALID_SEQUENCE = 13
    DENIED = 14
    OPERATION_CANCELLED = 15


@dataclass(frozen=True)
class Rejection:
    """Why an item (``seq``) or a plan cannot be flown."""

    result: MissionResult
    seq: int
    reason: str


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def check_item(item, mission_type: int) -> Rejection | None:
    """None if ``item`` (a ``MissionItem``) can be stored in a plan of ``mission_type``."""
    seq, cmd, frame = item.seq, item.command, item.frame
    allowed = COMMANDS_BY_TYPE.get(mission_type)
    if allowed is None:
        return Rejection(MissionResult.UNSUPPORTED, seq, f"mission type {mission_type}")
    if cmd not in allowed:
        return Rejection(MissionResult.UNSUPPORTED, seq, f"item {seq}: command {cmd} not supported")
    if frame not in ACCEPTED_FRAMES:
        return Rejection(MissionResult.UNSUPPORTED_FRAME, seq, f"item {seq}: frame {frame}")
    if cmd in POSITION_COMMANDS:
        if frame not in GLOBAL_FRAMES:
            return Rejection(
                MissionResult.UNSUPPORTED_FRAME, seq, f"item {seq}: frame {frame} has no position"
            )
        # A takeoff or landing "here" may carry garbage coordinates (MAVSDK casts NaN).
        lenient = cmd in (NAV_TAKEOFF, NAV_LAND)
        if not lenient and not -900_000_000 <= item.x <= 900_000_000:
            return Rejection(MissionResult.INVALID_PARAM5_X, seq, f"item {seq}: latitude")
        if not lenient and not -1_800_000_000 <= item.y <= 1_800_000_000:
            return Rejection(MissionResult.INVALID_PARAM6_Y, seq, f"item {seq}: longitude")
        needs_altitude = {NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LOITER_UNLIM, NAV_TAKEOFF}
        if cmd in needs_altitude | RALLY_COMMANDS and not _finite(item.z):
            return Rejection(MissionResult.INVALID_PARAM7, seq, f"item {seq}: altitude")
    return _check_params(item)


#: Largest magnitude of an item's float fields (params 1-4, z): beyond it, or infinite,
#: the item is corrupt (NaN stays "default" where the command allows it).
FIELD_LIMIT = 1e6
_FIELD_RESULTS = (
    ("param1", MissionResult.INVALID_PARAM1),
    ("param2", MissionResult.INVALID_PARAM2),
    ("param3", MissionResult.INVALID_PARAM3),
    ("param4", MissionResult.INVALID_PARAM4),
    ("z", MissionResult.INVALID_PARAM7),
)


def _check_params(item) -> Rejection | None:
    seq, cmd = item.seq, item.command
    for name, result in _FIELD_RESULTS:
        value = getattr(item, name)
        if not (math.isnan(value) or abs(value) <= FIELD_LIMIT):
            return Rejection(result, seq, f"item {seq}: {name} {value:g}")
    p1, p2 = item.param1, item.param2
    if cmd == NAV_WAYPOINT:
        if _finite(p1) and p1 < 0:
            return Rejection(MissionResult.INVALID_PARAM1, seq, f"item {seq}: hold time < 0")
        if _finite(p2) and p2 < 0:
            return Rejection(MissionResult.INVALID_PARAM2, seq, f"item {seq}: acceptance < 0")
    elif cmd in (NAV_LOITER_TIME, NAV_DELAY):
        if not _finite(p1) or p1 < 0:
            return Rejection(MissionResult.INVALID_PARAM1, seq, f"item {seq}: delay")
    elif cmd == DO_JUMP:
        if not _finite(p1) or p1 < 0 or p1 != int(p1):
            return Rejection(MissionResult.INVALID_PARAM1, seq, f"item {seq}: jump target")
        if not _finite(p2):
            return Rejection(MissionResult.INVALID_PARAM2, seq, f"item {seq}: repeat count")
    elif cmd == DO_CHANGE_SPEED:
        if not _finite(p2):
            return Rejection(MissionResult.INVALID_PARAM2, seq, f"item {seq}: speed")
    elif cmd in (NAV_FENCE_POLYGON_VERTEX_INCLUSION, NAV_FENCE_POLYGON_VERTEX_EXCLUSION):
        if not _finite(p1) or p1 < 3 or p1 != int(p1):
            return Rejection(MissionResult.INVALID_PARAM1, seq, f"item {seq}: vertex count")
    elif cmd in (NAV_FENCE_CIRCLE_INCLUSION, NAV_FENCE_CIRCLE_EXCLUSION) and (
        not _finite(p1) or p1 < 0
    ):
        # Radius 0 is stored (PX4 takes it, and MAVSDK-Python's geofence example sends one
        # beside its polygon); the geofence passes over a circle without area.
        return Rejection(MissionResult.INVALID_PARAM1, seq, f"item {seq}: radius")
    return None


def check_plan(items: list, mission_type: int) -> Rejection | None:
    """None if the complete plan can be kept (each item checked, then the whole)."""
    for item in items:
        rejection = check_item(item, mission_type)
        if rejection is not None:
            return rejection
    if mission_type == 0:
        for item in items:
            if item.command == DO_JUMP and not 0 <= int(item.param1) < len(items):
                return Rejection(
                    MissionResult.INVALID_PARAM1, item.seq, f"item {item.seq}: no jump target"
                )
            if item.command == DO_JUMP and int(item.param1) == item.seq:
                return Rejection(
                    MissionResult.INVALID_PARAM1, item.seq, f"item {item.seq}: jumps to itself"
                )
    if mission_type == 1:
        return _check_polygons(items)
    return None


def _check_polygons(items: list) -> Rejection | None:
    """Each polygon's vertices come together, as many as each vertex's param1 says."""
    i = 0
    while i < len(items):
        item = items[i]
        if item.command in (NAV_FENCE_POLYGON_VERTEX_INCLUSION, NAV_FENCE_POLYGON_VERTEX_EXCLUSION):
            n = int(item.param1)
            group = items[i : i + n]
            if len(group) < n or any(
                g.command != item.command or int(g.param1) != n for g in group
            ):
                return Rejection(
                    MissionResult.INVALID_PARAM1, item.seq, f"item {item.seq}: polygon incomplete"
                )
            i += n
        else:
            i += 1
    return None
