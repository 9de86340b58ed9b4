"""Missions through MAVSDK v4's native binding (``mavsdk``, the C++ core through ctypes),
the cases of PX4's ``test_multicopter_mission``: a square of three 20 m legs at 10 m with
RTL after the mission until disarmed, tracked within a 5 m corridor; a straight
fly-through mission with a speed change; download equal to upload; MISSION_SET_CURRENT
onto a DO_JUMP; and a QGroundControl plan imported by ``mission_raw`` and flown. The
binding's calls block; progress and positions arrive on callbacks.
"""

from __future__ import annotations

import json
import math
import threading

import pytest
from mavsdk_helpers import wait_for as _wait

pytestmark = pytest.mark.slow

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan  # noqa: E402
from mavsdk.plugins.mission_raw import MissionItem as RawItem  # noqa: E402
from mavsdk.plugins.mission_raw import MissionRaw  # noqa: E402
from mavsdk.plugins.telemetry import Telemetry  # noqa: E402

SPEED_FACTOR = 10.0
M_PER_DEG = 111_195.0
CORRIDOR_M = 5.0
NAN = float("nan")


class Drone:
    """One connected, ready-to-arm vehicle and the plugins the tests use."""

    def __init__(self, url: str) -> None:
        config = mavsdk.Configuration.create_with_component_type(
            mavsdk.ComponentType.GROUND_STATION
        )
        self.sdk = mavsdk.Mavsdk(config)
        assert self.sdk.add_any_connection(url) == mavsdk.ConnectionResult.SUCCESS
        system = self.sdk.first_autopilot(20.0)
        assert system is not None
        self.telemetry = Telemetry(system)
        self.action = Action(system)
        self.mission = Mission(system)
        self.mission_raw = MissionRaw(system)
        _wait(lambda: self.telemetry.health().is_armable, 30, "armable")
        _wait(lambda: math.isfinite(self.telemetry.home().latitude_deg), 10, "home")
        home = self.telemetry.home()
        self.lat, self.lon = home.latitude_deg, home.longitude_deg
        self.k = math.cos(math.radians(self.lat))

    def global_of(self, north: float, east: float) -> tuple[float, float]:
        return self.lat + north / M_PER_DEG, self.lon + east / (M_PER_DEG * self.k)

    def e7(self, north: float, east: float) -> tuple[int, int]:
        lat, lon = self.global_of(north, east)
        return round(lat * 1e7), round(lon * 1e7)

    def ned(self) -> tuple[float, float, float]:
        p = self.telemetry.position_velocity_ned().position
        return p.north_m, p.east_m, p.down_m

    def close(self) -> None:
        self.sdk.destroy()


def _waypoint(drone: Drone, north: float, east: float, alt: float = 10.0, **kw) -> MissionItem:
    lat, lon = drone.global_of(north, east)
    return MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=alt, **kw)


class Tracker:
    """Mission progress and (progress, NED, ground speed) samples from the callbacks."""

    def __init__(self, drone: Drone) -> None:
        self._lock = threading.Lock()
        self.history: list[int] = []
        self.current = -1
        self.samples: list[tuple[int, tuple, float]] = []
        drone.telemetry.set_rate_position_velocity_ned(10.0)
        drone.mission.subscribe_mission_progress(self._progress)
        drone.telemetry.subscribe_position_velocity_ned(self._position)

    def _progress(self, p, _user) -> None:
        with self._lock:
            self.current = p.current
            if not self.history or self.history[-1] != p.current:
                self.history.append(p.current)

    def _position(self, pv, _user) -> None:
        p, v = pv.position, pv.velocity
        with self._lock:
            sample = (self.current, (p.north_m, p.east_m, p.down_m))
            self.samples.append((*sample, math.hypot(v.north_m_s, v.east_m_s)))


def _segment_distance(p, a, b) -> float:
    ab = [bi - ai for ai, bi in zip(a, b, strict=True)]
    ap = [pi - ai for ai, pi in zip(a, p, strict=True)]
    n2 = sum(c * c for c in ab)
    t = 0.0 if n2 == 0 else max(0.0, min(1.0, sum(x * y for x, y in zip(ap, ab, strict=True)) / n2))
    return math.dist(p, [ai + t * c for ai, c in zip(a, ab, strict=True)])


def _corridor_worst(samples, waypoints) -> tuple[float, int]:
    """Largest distance from the leg flown (current > 0, as PX4's harness), until the
    vehicle first comes within 1 m of the last waypoint; and the samples checked."""
    worst, checked = 0.0, 0
    for current, ned, _ in samples:
        if math.dist(ned, waypoints[-1]) < 1.0:
            break
        if 0 < current < len(waypoints):
            worst = max(worst, _segment_distance(ned, waypoints[current - 1], waypoints[current]))
            checked += 1
    return worst, checked


@pytest.fixture
def drone(sitl_factory):
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    d = Drone(vehicle.url)
    yield d
    d.close()


def test_mavsdk_native_square_mission_with_rtl_in_corridor(drone):
    drone.action.set_return_to_launch_altitude(15.0)
    legs = [(20.0, 0.0), (20.0, 20.0), (0.0, 20.0)]
    drone.mission.set_return_to_launch_after_mission(True)
    drone.mission.upload_mission(MissionPlan([_waypoint(drone, n, e) for n, e in legs]))
    tracker = Tracker(drone)
    drone.action.arm()
    drone.mission.start_mission()
    _wait(drone.mission.is_mission_finished, 120, "mission finished")
    progress = drone.mission.mission_progress()
    assert (progress.current, progress.total) == (3, 3)
    _wait(lambda: not drone.telemetry.armed(), 60, "landed and disarmed")
    north, east, _ = drone.ned()
    assert math.hypot(north, east) < 1.5
    worst, checked = _corridor_worst(tracker.samples, [(n, e, -10.0) for n, e in legs])
    print({"corridor_worst_m": worst, "samples": checked, "history": tracker.history})
    assert checked > 20
    assert worst < CORRIDOR_M
    assert tracker.history[-1] == 3


def test_mavsdk_native_straight_mission_with_speed_change(drone):
    drone.action.set_return_to_launch_altitude(15.0)
    norths = [0.0, 20.0, 40.0, 60.0, 80.0]
    items = [_waypoint(drone, n, 0.0, is_fly_through=True) for n in norths]
    items[1] = _waypoint(drone, 20.0, 0.0, is_fly_through=True, speed_m_s=8.0)
    drone.mission.set_return_to_launch_after_mission(False)
    drone.mission.upload_mission(MissionPlan(items))
    tracker = Tracker(drone)
    drone.action.arm()
    drone.mission.start_mission()
    _wait(drone.mission.is_mission_finished, 120, "mission finished")
    assert drone.telemetry.in_air()
    drone.action.return_to_launch()
    _wait(lambda: not drone.telemetry.armed(), 90, "returned and disarmed")
    speeds = {i: [s for c, _, s in tracker.samples if c == i] for i in range(5)}
    print({i: (min(v), max(v)) for i, v in speeds.items() if v})
    assert min(speeds[2]) > 4.0  # PX4's check: flown through at speed
    assert max(speeds[1]) < 6.0  # cruise (5 m/s) before the change ...
    assert max(speeds[3]) > 6.5  # ... 8 m/s after it
    worst, checked = _corridor_worst(tracker.samples, [(n, 0.0, -10.0) for n in norths])
    assert checked > 20
    assert worst < CORRIDOR_M


def test_mavsdk_native_mission_download_equals_upload(drone):
    ca, va = MissionItem.CameraAction, MissionItem.VehicleAction
    plan = MissionPlan(
        [
            _waypoint(drone, 0, 0, 5.0, vehicle_action=va.TAKEOFF, acceptance_radius_m=1.0),
            _waypoint(
                drone, 10, 0, 8.0, speed_m_s=6.0, gimbal_pitch_deg=-30.0, gimbal_yaw_deg=10.0,
                camera_action=ca.TAKE_PHOTO, loiter_time_s=2.0, acceptance_radius_m=2.5,
                yaw_deg=45.0,
            ),
            _waypoint(
                drone, 10, 10, 8.0, is_fly_through=True, acceptance_radius_m=3.0,
                camera_action=ca.START_PHOTO_INTERVAL, camera_photo_interval_s=2.0,
            ),
            _waypoint(drone, 0, 0, 0.0, vehicle_action=va.LAND, acceptance_radius_m=1.0),
        ]
    )  # fmt: skip
    drone.mission.set_return_to_launch_after_mission(True)
    drone.mission.upload_mission(plan)
    drone.mission.set_return_to_launch_after_mission(False)
    downloaded = drone.mission.download_mission()
    assert drone.mission.get_return_to_launch_after_mission()  # the RTL item came back
    assert len(downloaded.mission_items) == len(plan.mission_items)
    for up, down in zip(plan.mission_items, downloaded.mission_items, strict=True):
        for name, value in vars(up).items():
            got = getattr(down, name)
            if isinstance(value, float):
                assert (math.isnan(value) and math.isnan(got)) or got == pytest.approx(value), name
            else:
                assert got == value, name


def test_mavsdk_native_set_current_onto_do_jump(drone):
    nan4 = (NAN, NAN, NAN, NAN)

    def raw(seq, command, frame, xy, z, params=(0.0, 0.0, 0.0, NAN)):
        return RawItem(seq, frame, command, int(seq == 0), 1, *params, *xy, z, 0)

    drone.mission_raw.upload_mission(
        [
            raw(0, 22, 6, drone.e7(0, 0), 6.0, nan4),
            raw(1, 16, 6, drone.e7(10, 0), 6.0),
            raw(2, 16, 6, drone.e7(10, 10), 6.0),
            raw(3, 177, 2, (0, 0), 0.0, (1.0, 1.0, 0.0, 0.0)),  # jump to 1, once
            raw(4, 16, 6, drone.e7(0, 10), 6.0),
            raw(5, 21, 6, drone.e7(0, 0), 0.0, nan4),
        ]
    )
    currents: list[int] = []

    def on_progress(p, _user) -> None:
        if not currents or currents[-1] != p.current:
            currents.append(p.current)

    drone.mission_raw.subscribe_mission_progress(on_progress)
    drone.action.arm()
    drone.mission_raw.start_mission()
    _wait(lambda: drone.mission_raw.mission_progress().current == 2, 60, "item 2")
    mark = len(currents)
    drone.mission_raw.set_current_mission_item(3)  # raises unless MISSION_CURRENT echoes 3
    _wait(drone.mission_raw.is_mission_finished, 120, "mission finished")
    _wait(lambda: not drone.telemetry.armed(), 60, "landed and disarmed")
    # How soon the progress callbacks show the 3 depends on the machine's load: only the
    # order after the request counts.
    after = currents[mark:]
    print(currents)
    # The jump sends the mission back to item 1 (reported as 2 once reached), then on.
    assert 3 in after and 2 in after[after.index(3) :]
    assert currents[-1] == 6


def test_mavsdk_native_imports_qgc_plan_and_flies_it(drone, tmp_path):
    def simple(n, command, frame, params):
        return {"type": "SimpleItem", "command": command, "frame": frame, "params": params,
                "doJumpId": n, "autoContinue": True}  # fmt: skip

    corners = [list(drone.global_of(n, e)) for n, e in ((-60, -60), (60, -60), (60, 60), (-60, 60))]
    plan = {
        "fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
        "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2,
                    "plannedHomePosition": [drone.lat, drone.lon, 488.0],
                    "items": [simple(1, 22, 3, [0, 0, 0, None, *drone.global_of(0, 0), 5]),
                              simple(2, 16, 3, [0, 1, 0, None, *drone.global_of(10, 5), 5]),
                              simple(3, 21, 3, [0, 0, 0, None, *drone.global_of(10, 5), 0])]},
        "geoFence": {"version": 2, "circles": [],
                     "polygons": [{"inclusion": True, "polygon": corners, "version": 1}]},
        "rallyPoints": {"version": 2, "points": [[*drone.global_of(-10, 0), 12.0]]},
    }  # fmt: skip
    path = tmp_path / "native.plan"
    path.write_text(json.dumps(plan))
    imported = drone.mission_raw.import_qgroundcontrol_mission(str(path))
    counts = (len(imported.mission_items), len(imported.geofence_items), len(imported.rally_items))
    assert counts == (3, 4, 1)
    drone.mission_raw.upload_mission(imported.mission_items)
    drone.mission_raw.upload_geofence(imported.geofence_items)
    drone.mission_raw.upload_rally_points(imported.rally_items)

    def fields(items):
        return [(i.seq, i.frame, i.command, i.x, i.y, round(i.z, 3), i.mission_type) for i in items]

    assert fields(drone.mission_raw.download_mission()) == fields(imported.mission_items)
    assert fields(drone.mission_raw.download_geofence()) == fields(imported.geofence_items)
    assert fields(drone.mission_raw.download_rallypoints()) == fields(imported.rally_items)
    drone.action.arm()
    drone.mission_raw.start_mission()
    _wait(drone.mission_raw.is_mission_finished, 120, "mission finished")
    _wait(lambda: not drone.telemetry.armed(), 60, "landed and disarmed")
    north, east, _ = drone.ned()
    assert math.hypot(north - 10.0, east - 5.0) < 1.5  # landed where the plan says
