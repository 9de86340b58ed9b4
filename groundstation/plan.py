"""QGroundControl ``.plan`` files: the mission, the geofence and the rally points.

A plan is read into three lists of ``PlanItem`` (MISSION_ITEM_INT fields, ready to upload
as mission types 0, 1 and 2) and written back from them, in QGC's format (file version 1,
mission/geofence/rally versions 2):

- mission ``SimpleItem``: ``command``, ``frame``, ``params`` (seven values; ``null`` is
  NaN; params 5-7 are latitude, longitude in degrees and altitude in m, or plain numbers
  in frame 2, MAV_FRAME_MISSION), ``autoContinue``; a DO_JUMP's param1 names the target's
  ``doJumpId`` and becomes its index. ``ComplexItem`` (survey, corridor scan): the simple
  items QGC stored under ``TransectStyleComplexItem.Items``;
- geofence polygons become NAV_FENCE_POLYGON_VERTEX_INCLUSION/EXCLUSION items (param1 the
  vertex count, frame 0) and circles NAV_FENCE_CIRCLE_INCLUSION/EXCLUSION (param1 the
  radius in m);
- rally points become NAV_RALLY_POINT items (frame 3, altitude above home).

A file that is not such a plan raises ``PlanError`` with a one-line reason that names the
file and the place in it.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path

NAV_DO_JUMP = 177
FENCE_POLYGON_INCLUSION = 5001
FENCE_POLYGON_EXCLUSION = 5002
FENCE_CIRCLE_INCLUSION = 5003
FENCE_CIRCLE_EXCLUSION = 5004
RALLY_POINT = 5100
FRAME_GLOBAL = 0
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT = 3
FIRMWARE_PX4 = 12
VEHICLE_QUADROTOR = 2
#: QGC's AltitudeMode by frame: 1 relative to home, 2 AMSL, 3 above terrain.
_ALTITUDE_MODE = {0: 2, 5: 2, 3: 1, 6: 1, 10: 3, 11: 3}


class PlanError(ValueError):
    """A plan file that cannot be read; the message is one line."""


@dataclass(frozen=True)
class PlanItem:
    """One mission, fence or rally item as MISSION_ITEM_INT carries it: x/y in degE7
    (plain integers in frame 2), z in m; the position in the list is its seq."""

    command: int
    frame: int
    param1: float = math.nan
    param2: float = math.nan
    param3: float = math.nan
    param4: float = math.nan
    x: int = 0
    y: int = 0
    z: float = math.nan
    autocontinue: int = 1

    def same_as(self, other: PlanItem) -> bool:
        """Field by field equality with NaN equal to NaN (floats to float32 precision)."""
        for a, b in zip(_values(self), _values(other), strict=True):
            if isinstance(a, float) or isinstance(b, float):
                if not (math.isnan(a) and math.isnan(b)) and not math.isclose(
                    a, b, rel_tol=1e-6, abs_tol=1e-6
                ):
                    return False
            elif a != b:
                return False
        return True


def _values(item: PlanItem) -> tuple:
    return (
        item.command, item.frame, item.param1, item.param2, item.param3, item.param4,
        item.x, item.y, item.z, item.autocontinue,
    )  # fmt: skip


@dataclass
class Plan:
    """A whole plan: the items of mission types 0, 1, 2 and the planned home
    (latitude, longitude in degrees, altitude AMSL in m), if known."""

    mission: list[PlanItem] = field(default_factory=list)
    fence: list[PlanItem] = field(default_factory=list)
    rally: list[PlanItem] = field(default_factory=list)
    home: tuple[float, float, float] | None = None

    def by_type(self) -> dict[int, list[PlanItem]]:
        return {0: self.mission, 1: self.fence, 2: self.rally}


# -- reading -----------------------------------------------------------------------------------


def load_plan(path: str | Path) -> Plan:
    """Read a .plan file (raises ``PlanError``)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise PlanError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise PlanError(f"{path}: not a text file") from None
    return parse_plan(text, str(path))


def parse_plan(text: str, source: str = "plan") -> Plan:
    """Read a plan from its JSON text (raises ``PlanError``); ``source`` names it in errors."""
    try:
        root = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanError(f"{source}: not JSON (line {exc.lineno}: {exc.msg})") from None
    reader = _Reader(source)
    if not isinstance(root, dict) or root.get("fileType") != "Plan":
        raise PlanError(f"{source}: not a QGroundControl plan (fileType is not 'Plan')")
    reader.version(root, 1, "file")
    plan = Plan()
    if "mission" in root:
        plan.mission, plan.home = reader.mission(root["mission"])
    if "geoFence" in root:
        plan.fence = reader.geofence(root["geoFence"])
    if "rallyPoints" in root:
        plan.rally = reader.rally(root["rallyPoints"])
    return plan


class _Reader:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, where: str, what: str) -> PlanError:
        return PlanError(f"{self.source}: {where}: {what}")

    def version(self, obj: dict, expected: int, where: str) -> None:
        found = obj.get("version")
        if found != expected:
            raise self.fail(where, f"version {found!r} not supported (expected {expected})")

    def number(self, value, where: str, allow_null: bool = True) -> float:
        if value is None and allow_null:
            return math.nan
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(where, f"not a number: {value!r}")
        return float(value)

    def integer(self, value, where: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, f"not an integer: {value!r}")
        return value

    def latlon(self, point, where: str) -> tuple[int, int]:
        if not isinstance(point, list) or len(point) < 2:
            raise self.fail(where, "expected [latitude, longitude]")
        lat = self.number(point[0], where, allow_null=False)
        lon = self.number(point[1], where, allow_null=False)
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise self.fail(where, f"position out of range: {lat}, {lon}")
        return round(lat * 1e7), round(lon * 1e7)

    def mission(self, mission) -> tuple[list[PlanItem], tuple[float, float, float] | None]:
        if not isinstance(mission, dict):
            raise self.fail("mission", "not an object")
        self.version(mission, 2, "mission")
        raw = mission.get("items", [])
        if not isinstance(raw, list):
            raise self.fail("mission", "'items' is not a list")
        items: list[PlanItem] = []
        jump_ids: dict[int, int] = {}
        for n, entry in enumerate(raw, start=1):
            kind = entry.get("type") if isinstance(entry, dict) else None
            if kind == "SimpleItem":
                simple = [entry]
            elif kind == "ComplexItem":
                simple = self.complex_items(entry, f"mission item {n}")
            else:
                raise self.fail(f"mission item {n}", f"unknown type {kind!r}")
            for sub in simple:
                jump_id = sub.get("doJumpId")
                if isinstance(jump_id, int) and not isinstance(jump_id, bool):
                    jump_ids[jump_id] = len(items)
                items.append(self.simple_item(sub, f"mission item {n}"))
        items = self.resolve_jumps(items, jump_ids)
        home = None
        planned = mission.get("plannedHomePosition")
        if isinstance(planned, list) and len(planned) == 3:
            lat, lon = (self.number(v, "plannedHomePosition", False) for v in planned[:2])
            home = (lat, lon, self.number(planned[2], "plannedHomePosition"))
        return items, home

    def complex_items(self, entry: dict, where: str) -> list[dict]:
        transect = entry.get("TransectStyleComplexItem")
        subitems = transect.get("Items") if isinstance(transect, dict) else entry.get("Items")
        if not isinstance(subitems, list) or not subitems:
            kind = entry.get("complexItemType", "?")
            raise self.fail(where, f"complex item {kind!r} has no items")
        return subitems

    def simple_item(self, entry: dict, where: str) -> PlanItem:
        if not isinstance(entry, dict):
            raise self.fail(where, "not an object")
        for key in ("command", "frame", "params"):
            if key not in entry:
                raise self.fail(where, f"no '{key}'")
        command = self.integer(entry["command"], f"{where} command")
        frame = self.integer(entry["frame"], f"{where} frame")
        params = entry["params"]
        if not isinstance(params, list) or len(params) != 7:
            raise self.fail(where, "'params' must be a list of 7 values")
        p = [self.number(v, f"{where} param{i + 1}") for i, v in enumerate(params)]
        if frame == FRAME_MISSION:
            x, y = (0 if math.isnan(v) else int(v) for v in p[4:6])
        elif math.isnan(p[4]) or math.isnan(p[5]):
            x, y = 0, 0
        else:
            x, y = self.latlon(params[4:6], where)
        return PlanItem(
            command, frame, p[0], p[1], p[2], p[3], x, y, p[6],
            int(bool(entry.get("autoContinue", True))),
        )  # fmt: skip

    def resolve_jumps(self, items: list[PlanItem], jump_ids: dict[int, int]) -> list[PlanItem]:
        out = []
        for seq, item in enumerate(items):
            if item.command == NAV_DO_JUMP:
                target = jump_ids.get(int(item.param1)) if math.isfinite(item.param1) else None
                if target is None:
                    raise self.fail(
                        "mission", f"DO_JUMP (seq {seq}) to unknown doJumpId {item.param1:g}"
                    )
                item = replace(item, param1=float(target))
            out.append(item)
        return out

    def geofence(self, fence) -> list[PlanItem]:
        if not isinstance(fence, dict):
            raise self.fail("geoFence", "not an object")
        self.version(fence, 2, "geoFence")
        items: list[PlanItem] = []
        for n, polygon in enumerate(fence.get("polygons", []), start=1):
            where = f"geoFence polygon {n}"
            points = polygon.get("polygon") if isinstance(polygon, dict) else None
            if not isinstance(points, list) or len(points) < 3:
                raise self.fail(where, "needs at least 3 vertices")
            inclusion = bool(polygon.get("inclusion", True))
            cmd = FENCE_POLYGON_INCLUSION if inclusion else FENCE_POLYGON_EXCLUSION
            for point in points:
                x, y = self.latlon(point, where)
                items.append(PlanItem(cmd, FRAME_GLOBAL, float(len(points)), 0, 0, 0, x, y, 0.0))
        for n, circle in enumerate(fence.get("circles", []), start=1):
            where = f"geoFence circle {n}"
            body = circle.get("circle") if isinstance(circle, dict) else None
            if not isinstance(body, dict):
                raise self.fail(where, "no 'circle'")
            x, y = self.latlon(body.get("center"), where)
            radius = self.number(body.get("radius"), f"{where} radius", allow_null=False)
            if radius <= 0:
                raise self.fail(where, f"radius must be positive, not {radius:g}")
            inclusion = bool(circle.get("inclusion", True))
            cmd = FENCE_CIRCLE_INCLUSION if inclusion else FENCE_CIRCLE_EXCLUSION
            items.append(PlanItem(cmd, FRAME_GLOBAL, radius, 0, 0, 0, x, y, 0.0))
        return items

    def rally(self, rally) -> list[PlanItem]:
        if not isinstance(rally, dict):
            raise self.fail("rallyPoints", "not an object")
        self.version(rally, 2, "rallyPoints")
        items = []
        for n, point in enumerate(rally.get("points", []), start=1):
            where = f"rally point {n}"
            if not isinstance(point, list) or len(point) != 3:
                raise self.fail(where, "expected [latitude, longitude, altitude]")
            x, y = self.latlon(point, where)
            alt = self.number(point[2], where, allow_null=False)
            items.append(PlanItem(RALLY_POINT, FRAME_GLOBAL_RELATIVE_ALT, 0, 0, 0, 0, x, y, alt))
        return items


# -- writing -----------------------------------------------------------------------------------


def _json_number(value: float) -> float | None:
    return None if math.isnan(value) else value


def _simple_item(seq: int, item: PlanItem) -> dict:
    p1 = item.param1
    if item.command == NAV_DO_JUMP and math.isfinite(p1):
        p1 = p1 + 1  # to the target's doJumpId (seq + 1, as written here)
    if item.frame == FRAME_MISSION:
        x, y = float(item.x), float(item.y)
    elif item.x == 0 and item.y == 0:
        x = y = math.nan
    else:
        x, y = item.x * 1e-7, item.y * 1e-7
    entry = {
        "autoContinue": bool(item.autocontinue),
        "command": item.command,
        "doJumpId": seq + 1,
        "frame": item.frame,
        "params": [
            _json_number(v) for v in (p1, item.param2, item.param3, item.param4, x, y, item.z)
        ],
        "type": "SimpleItem",
    }
    if item.frame in _ALTITUDE_MODE and math.isfinite(item.z):
        entry["AMSLAltAboveTerrain"] = None
        entry["Altitude"] = item.z
        entry["AltitudeMode"] = _ALTITUDE_MODE[item.frame]
    return entry


def _fence_json(items: list[PlanItem]) -> dict:
    polygons, circles = [], []
    i = 0
    while i < len(items):
        item = items[i]
        if item.command in (FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION):
            n = max(int(item.param1), 1)
            vertices = items[i : i + n]
            polygons.append(
                {
                    "inclusion": item.command == FENCE_POLYGON_INCLUSION,
                    "polygon": [[v.x * 1e-7, v.y * 1e-7] for v in vertices],
                    "version": 1,
                }
            )
            i += n
            continue
        if item.command in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION):
            circles.append(
                {
                    "circle": {"center": [item.x * 1e-7, item.y * 1e-7], "radius": item.param1},
                    "inclusion": item.command == FENCE_CIRCLE_INCLUSION,
                    "version": 1,
                }
            )
        i += 1
    return {"circles": circles, "polygons": polygons, "version": 2}


def plan_json(plan: Plan) -> dict:
    """The plan as QGC's JSON object."""
    home = plan.home
    if home is None:
        first = next((i for i in plan.mission if i.frame != FRAME_MISSION and (i.x or i.y)), None)
        home = (first.x * 1e-7, first.y * 1e-7, 0.0) if first else (0.0, 0.0, 0.0)
    return {
        "fileType": "Plan",
        "geoFence": _fence_json(plan.fence),
        "groundStation": "pida-gcs",
        "mission": {
            "cruiseSpeed": 15,
            "firmwareType": FIRMWARE_PX4,
            "hoverSpeed": 5,
            "items": [_simple_item(seq, item) for seq, item in enumerate(plan.mission)],
            "plannedHomePosition": [_json_number(v) for v in home],
            "vehicleType": VEHICLE_QUADROTOR,
            "version": 2,
        },
        "rallyPoints": {
            "points": [[i.x * 1e-7, i.y * 1e-7, _json_number(i.z)] for i in plan.rally],
            "version": 2,
        },
        "version": 1,
    }


def dump_plan(plan: Plan) -> str:
    return json.dumps(plan_json(plan), indent=4, allow_nan=False) + "\n"


def save_plan(plan: Plan, path: str | Path) -> None:
    """Write the plan to ``path`` atomically (a reader never sees half a file)."""
    path = Path(path)
    text = dump_plan(plan)
    fd, tmp = tempfile.mkstemp(dir=path.parent or ".", prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
