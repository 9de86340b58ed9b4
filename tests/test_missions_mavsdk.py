"""Missions through MAVSDK's classic gRPC API (``mavsdk_grpc``, the ``mavsdk<4`` API), as
PX4's own ``test_multicopter_mission`` flies them: a square of three 20 m legs at 10 m with
RTL after the mission until disarmed, tracked within a 5 m corridor; a straight fly-through
mission with a speed change; download equal to upload; MISSION_SET_CURRENT onto a DO_JUMP;
and a QGroundControl plan imported by ``mission_raw`` and flown.

Simulated time drives the vehicle at speed factor 10; waits are in wall seconds.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math

import pytest
from mavsdk_helpers import classic_system
from mavsdk_helpers import first as _first

mavsdk_grpc = pytest.importorskip("mavsdk_grpc")
from mavsdk_grpc.mission import MissionItem, MissionPlan  # noqa: E402
from mavsdk_grpc.mission_raw import MissionItem as RawItem  # noqa: E402

pytestmark = [pytest.mark.slow, pytest.mark.filterwarnings("ignore::DeprecationWarning")]

SPEED_FACTOR = 10.0
M_PER_DEG = 111_195.0
CORRIDOR_M = 5.0
NAN = float("nan")


@contextlib.asynccontextmanager
async def _connected(url: str):
    """A ready-to-arm classic-API ``System``; its server stops on exit."""
    async with classic_system(url) as drone:
        await _first(drone.telemetry.health(), lambda h: h.is_armable, 30)
        yield drone


class Home:
    """Home and a flat-earth local frame about it (ample for 100 m)."""

    def __init__(self, home) -> None:
        self.lat, self.lon = home.latitude_deg, home.longitude_deg
        self.k = math.cos(math.radians(self.lat))

    def global_of(self, north: float, east: float) -> tuple[float, float]:
        return self.lat + north / M_PER_DEG, self.lon + east / (M_PER_DEG * self.k)

    def e7(self, north: float, east: float) -> tuple[int, int]:
        lat, lon = self.global_of(north, east)
        return round(lat * 1e7), round(lon * 1e7)


def _segment_distance(p, a, b) -> float:
    """Distance (m) of point ``p`` from the segment ``a``-``b`` (3-vectors)."""
    ab = [bi - ai for ai, bi in zip(a, b, strict=True)]
    ap = [pi - ai for ai, pi in zip(a, p, strict=True)]
    n2 = sum(c * c for c in ab)
    t = 0.0 if n2 == 0 else max(0.0, min(1.0, sum(x * y for x, y in zip(ap, ab, strict=True)) / n2))
    closest = [ai + t * c for ai, c in zip(a, ab, strict=True)]
    return math.dist(p, closest)


def _waypoint(home: Home, north: float, east: float, alt: float = 10.0, **kw) -> MissionItem:
    lat, lon = home.global_of(north, east)
    fields = {
        "speed_m_s": NAN,
        "is_fly_through": False,
        "gimbal_pitch_deg": NAN,
        "gimbal_yaw_deg": NAN,
        "camera_action": MissionItem.CameraAction.NONE,
        "loiter_time_s": NAN,
        "camera_photo_interval_s": 1.0,
        "acceptance_radius_m": NAN,
        "yaw_deg": NAN,
        "camera_photo_distance_m": NAN,
        "vehicle_action": MissionItem.VehicleAction.NONE,
    }
    fields.update(kw)
    return MissionItem(lat, lon, alt, **fields)


class Tracker:
    """Samples position, velocity and mission progress while a mission flies."""

    def __init__(self, drone) -> None:
        self.current = -1
        self.total = 0
        self.history: list[int] = []
        self.samples: list[tuple[int, tuple, float]] = []  # (current, NED, ground speed)
        self._tasks = [
            asyncio.ensure_future(self._progress(drone)),
            asyncio.ensure_future(self._positions(drone)),
        ]

    async def _progress(self, drone) -> None:
        async for p in drone.mission.mission_progress():
            self.current, self.total = p.current, p.total
            if not self.history or self.history[-1] != p.current:
                self.history.append(p.current)

    async def _positions(self, drone) -> None:
        async for pv in drone.telemetry.position_velocity_ned():
            p, v = pv.position, pv.velocity
            ned = (p.north_m, p.east_m, p.down_m)
            self.samples.append((self.current, ned, math.hypot(v.north_m_s, v.east_m_s)))

    def cancel(self) -> None:
        for task in self._tasks:
            task.cancel()


def _corridor_worst(samples, waypoints, stop_at_last: bool = True) -> tuple[float, int]:
    """Largest distance from the leg being flown (current > 0, as PX4's harness) and the
    number of samples checked; with ``stop_at_last`` it stops once the vehicle has come
    within 1 m of the last waypoint (what follows, an RTL, leaves the legs)."""
    worst, checked = 0.0, 0
    last = waypoints[-1]
    for current, ned, _ in samples:
        if stop_at_last and math.dist(ned, last) < 1.0:
            break
        if 0 < current < len(waypoints):
            worst = max(worst, _segment_distance(ned, waypoints[current - 1], waypoints[current]))
            checked += 1
    return worst, checked


async def _wait_finished(drone, timeout_s: float) -> None:
    async def poll():
        while not await drone.mission.is_mission_finished():
            await asyncio.sleep(0.05)

    await asyncio.wait_for(poll(), timeout_s)


async def _square_with_rtl(url: str) -> dict:
    async with _connected(url) as drone:
        home = Home(await _first(drone.telemetry.home(), lambda h: True, 10))
        await drone.action.set_return_to_launch_altitude(15.0)
        await drone.telemetry.set_rate_position_velocity_ned(10.0)
        legs = [(20.0, 0.0), (20.0, 20.0), (0.0, 20.0)]
        await drone.mission.set_return_to_launch_after_mission(True)
        await drone.mission.upload_mission(MissionPlan([_waypoint(home, n, e) for n, e in legs]))
        tracker = Tracker(drone)
        try:
            await drone.action.arm()
            await drone.mission.start_mission()
            await _wait_finished(drone, 120)
            await asyncio.sleep(0.3)
            report = {"progress": (tracker.current, tracker.total)}
            await _first(drone.telemetry.armed(), lambda a: not a, 60)
            pv = await _first(drone.telemetry.position_velocity_ned(), lambda pv: True, 5)
            report["landed_from_home_m"] = math.hypot(pv.position.north_m, pv.position.east_m)
        finally:
            tracker.cancel()
        waypoints = [(n, e, -10.0) for n, e in legs]
        report["corridor_worst_m"], report["corridor_samples"] = _corridor_worst(
            tracker.samples, waypoints
        )
        report["history"] = tracker.history
        return report


def test_mavsdk_classic_square_mission_with_rtl_in_corridor(sitl_factory):
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    report = asyncio.run(asyncio.wait_for(_square_with_rtl(vehicle.url), 180))
    print(report)
    assert report["progress"] == (3, 3)
    assert report["history"][-1] == 3
    assert report["corridor_samples"] > 20
    assert report["corridor_worst_m"] < CORRIDOR_M
    assert report["landed_from_home_m"] < 1.5


async def _straight_with_speed_change(url: str) -> dict:
    async with _connected(url) as drone:
        home = Home(await _first(drone.telemetry.home(), lambda h: True, 10))
        await drone.action.set_return_to_launch_altitude(15.0)
        await drone.telemetry.set_rate_position_velocity_ned(10.0)
        norths = [0.0, 20.0, 40.0, 60.0, 80.0]
        items = [_waypoint(home, n, 0.0, is_fly_through=True) for n in norths]
        items[1] = _waypoint(home, 20.0, 0.0, is_fly_through=True, speed_m_s=8.0)
        await drone.mission.set_return_to_launch_after_mission(False)
        await drone.mission.upload_mission(MissionPlan(items))
        tracker = Tracker(drone)
        try:
            await drone.action.arm()
            await drone.mission.start_mission()
            await _wait_finished(drone, 120)
            await _first(drone.telemetry.in_air(), bool, 5)
            await drone.action.return_to_launch()
            await _first(drone.telemetry.armed(), lambda a: not a, 90)
        finally:
            tracker.cancel()
        speeds = {i: [s for c, _, s in tracker.samples if c == i] for i in range(5)}
        waypoints = [(n, 0.0, -10.0) for n in norths]
        worst, checked = _corridor_worst(tracker.samples, waypoints)
        return {
            "slowest_on_item_2": min(speeds[2]),
            "fastest_on_item_1": max(speeds[1]),
            "fastest_on_item_3": max(speeds[3]),
            "corridor_worst_m": worst,
            "corridor_samples": checked,
        }


def test_mavsdk_classic_straight_mission_with_speed_change(sitl_factory):
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    report = asyncio.run(asyncio.wait_for(_straight_with_speed_change(vehicle.url), 180))
    print(report)
    # PX4's check: flown through, never slower than 4 m/s on the leg to item 2 ...
    assert report["slowest_on_item_2"] > 4.0
    # ... and the speed change to 8 m/s (after item 1) shows against the 5 m/s cruise.
    assert report["fastest_on_item_1"] < 6.0
    assert report["fastest_on_item_3"] > 6.5
    assert report["corridor_samples"] > 20
    assert report["corridor_worst_m"] < CORRIDOR_M


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, abs=1e-6)
    return a == b


_ITEM_FIELDS = (
    "latitude_deg", "longitude_deg", "relative_altitude_m", "speed_m_s", "is_fly_through",
    "gimbal_pitch_deg", "gimbal_yaw_deg", "camera_action", "loiter_time_s",
    "camera_photo_interval_s", "acceptance_radius_m", "yaw_deg", "camera_photo_distance_m",
    "vehicle_action",
)  # fmt: skip


def _varied_plan(home: Home) -> MissionPlan:
    ca, va = MissionItem.CameraAction, MissionItem.VehicleAction
    return MissionPlan(
        [
            _waypoint(home, 0, 0, 5.0, vehicle_action=va.TAKEOFF, acceptance_radius_m=1.0),
            _waypoint(
                home, 10, 0, 8.0, speed_m_s=6.0, gimbal_pitch_deg=-30.0, gimbal_yaw_deg=10.0,
                camera_action=ca.TAKE_PHOTO, loiter_time_s=2.0, acceptance_radius_m=2.5,
                yaw_deg=45.0,
            ),
            _waypoint(
                home, 10, 10, 8.0, is_fly_through=True, camera_action=ca.START_PHOTO_INTERVAL,
                camera_photo_interval_s=2.0, acceptance_radius_m=3.0,
            ),
            _waypoint(
                home, 0, 10, 8.0, camera_action=ca.START_PHOTO_DISTANCE,
                camera_photo_distance_m=5.0, acceptance_radius_m=1.5,
            ),
            _waypoint(home, 0, 0, 0.0, vehicle_action=va.LAND, acceptance_radius_m=1.0),
        ]
    )  # fmt: skip


async def _download_equals_upload(url: str) -> tuple[MissionPlan, MissionPlan, bool]:
    async with _connected(url) as drone:
        home = Home(await _first(drone.telemetry.home(), lambda h: True, 10))
        plan = _varied_plan(home)
        await drone.mission.set_return_to_launch_after_mission(True)
        await drone.mission.upload_mission(plan)
        await drone.mission.set_return_to_launch_after_mission(False)
        downloaded = await drone.mission.download_mission()
        return plan, downloaded, await drone.mission.get_return_to_launch_after_mission()


def test_mavsdk_classic_mission_download_equals_upload(sitl_factory):
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    plan, downloaded, rtl = asyncio.run(asyncio.wait_for(_download_equals_upload(vehicle.url), 60))
    assert len(downloaded.mission_items) == len(plan.mission_items)
    for up, down in zip(plan.mission_items, downloaded.mission_items, strict=True):
        for name in _ITEM_FIELDS:
            assert _same(getattr(up, name), getattr(down, name)), (name, up, down)
    assert rtl  # the RTL item came back too


def _raw(seq, command, frame, x, y, z, params=(0.0, 0.0, 0.0, NAN)) -> RawItem:
    return RawItem(seq, frame, command, int(seq == 0), 1, *params, x, y, z, 0)


def _jump_mission(home: Home) -> list[RawItem]:
    nan4 = (NAN, NAN, NAN, NAN)
    return [
        _raw(0, 22, 6, *home.e7(0, 0), 6.0, nan4),  # takeoff
        _raw(1, 16, 6, *home.e7(10, 0), 6.0),
        _raw(2, 16, 6, *home.e7(10, 10), 6.0),
        _raw(3, 177, 2, 0, 0, 0.0, (1.0, 1.0, 0.0, 0.0)),  # jump to 1, once
        _raw(4, 16, 6, *home.e7(0, 10), 6.0),
        _raw(5, 21, 6, *home.e7(0, 0), 0.0, nan4),  # land at home
    ]


async def _set_current_onto_jump(url: str) -> dict:
    report = {"currents": []}
    async with _connected(url) as drone:
        home = Home(await _first(drone.telemetry.home(), lambda h: True, 10))
        await drone.mission_raw.upload_mission(_jump_mission(home))

        async def follow():
            async for p in drone.mission_raw.mission_progress():
                if not report["currents"] or report["currents"][-1] != p.current:
                    report["currents"].append(p.current)

        task = asyncio.ensure_future(follow())
        try:
            await drone.action.arm()
            await drone.mission_raw.start_mission()
            await _first(drone.mission_raw.mission_progress(), lambda p: p.current == 2, 60)
            report["mark"] = len(report["currents"])
            await drone.mission_raw.set_current_mission_item(3)  # raises unless echoed
            report["set_current"] = True

            async def finished():
                while not await drone.mission_raw.is_mission_finished():
                    await asyncio.sleep(0.05)

            await asyncio.wait_for(finished(), 120)
            await _first(drone.telemetry.armed(), lambda a: not a, 60)
            report["disarmed"] = True
        finally:
            task.cancel()
    return report


def test_mavsdk_classic_set_current_onto_do_jump(sitl_factory):
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    report = asyncio.run(asyncio.wait_for(_set_current_onto_jump(vehicle.url), 180))
    print(report)
    assert report["set_current"] and report["disarmed"]
    after = report["currents"][report["mark"] :]
    # Set onto the jump, which sends the mission back to item 1 (MAVSDK then reports 2
    # once item 1 is reached again) and on to the landing, the last item. (How soon the
    # progress stream shows the 3 depends on the machine's load, so only the order counts.)
    assert 3 in after and 2 in after[after.index(3) :]
    assert report["currents"][-1] == 6


def _qgc_plan(home: Home) -> dict:
    lat, lon = home.lat, home.lon

    def simple(seq, command, frame, params, north=None, east=None, alt=0.0):
        p = [*params, None, None, alt]
        if north is not None:
            p[4], p[5] = home.global_of(north, east)
        return {"type": "SimpleItem", "autoContinue": True, "command": command,
                "doJumpId": seq + 1, "frame": frame, "params": p}  # fmt: skip

    corner = [list(home.global_of(n, e)) for n, e in ((-60, -60), (60, -60), (60, 60), (-60, 60))]
    return {
        "fileType": "Plan", "groundStation": "QGroundControl", "version": 1,
        "mission": {
            "version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 5,
            "hoverSpeed": 5, "plannedHomePosition": [lat, lon, 488],
            "items": [
                simple(0, 22, 3, [0, 0, 0, None], 0, 0, 6.0),
                simple(1, 16, 3, [0, 0, 0, None], 15, 0, 6.0),
                simple(2, 178, 2, [1, 3, -1, 0], alt=0),
                simple(3, 16, 3, [0, 0, 0, None], 15, 15, 6.0),
                simple(4, 20, 2, [0, 0, 0, 0], alt=0),
            ],
        },
        "geoFence": {
            "version": 2,
            "polygons": [{"inclusion": True, "polygon": corner, "version": 1}],
            "circles": [
                {"circle": {"center": list(home.global_of(200, 0)), "radius": 20.0},
                 "inclusion": False, "version": 1}
            ],
        },
        "rallyPoints": {"version": 2, "points": [[*home.global_of(-20, 0), 15.0]]},
    }  # fmt: skip


def _raw_fields(item) -> tuple:
    return tuple(
        "nan" if isinstance(v, float) and math.isnan(v) else v
        for v in (
            item.seq, item.frame, item.command, item.current, item.autocontinue, item.param1,
            item.param2, item.param3, item.param4, item.x, item.y, item.z, item.mission_type,
        )
    )  # fmt: skip


async def _import_plan_and_fly(url: str, path) -> dict:
    report = {}
    async with _connected(url) as drone:
        home = Home(await _first(drone.telemetry.home(), lambda h: True, 10))
        path.write_text(json.dumps(_qgc_plan(home)))
        await drone.action.set_return_to_launch_altitude(10.0)
        imported = await drone.mission_raw.import_qgroundcontrol_mission(str(path))
        report["counts"] = (
            len(imported.mission_items),
            len(imported.geofence_items),
            len(imported.rally_items),
        )
        await drone.mission_raw.upload_mission(imported.mission_items)
        await drone.mission_raw.upload_geofence(imported.geofence_items)
        await drone.mission_raw.upload_rally_points(imported.rally_items)
        pairs = (
            (imported.mission_items, await drone.mission_raw.download_mission()),
            (imported.geofence_items, await drone.mission_raw.download_geofence()),
            (imported.rally_items, await drone.mission_raw.download_rallypoints()),
        )
        report["round_trip"] = all(
            [_raw_fields(i) for i in up] == [_raw_fields(i) for i in down] for up, down in pairs
        )
        report["frames"] = sorted({i.frame for i in imported.mission_items})
        await drone.action.arm()
        await drone.mission_raw.start_mission()

        async def finished():
            while not await drone.mission_raw.is_mission_finished():
                await asyncio.sleep(0.05)

        await asyncio.wait_for(finished(), 120)
        await _first(drone.telemetry.armed(), lambda a: not a, 60)
        pv = await _first(drone.telemetry.position_velocity_ned(), lambda pv: True, 5)
        report["landed_from_home_m"] = math.hypot(pv.position.north_m, pv.position.east_m)
    return report


def test_mavsdk_classic_imports_qgc_plan_and_flies_it(sitl_factory, tmp_path):
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    report = asyncio.run(
        asyncio.wait_for(_import_plan_and_fly(vehicle.url, tmp_path / "m.plan"), 180)
    )
    print(report)
    assert report["counts"] == (5, 5, 1)
    assert 3 in report["frames"]  # QGC's non-INT relative frame, inside MISSION_ITEM_INT
    assert report["round_trip"]
    assert report["landed_from_home_m"] < 1.5
