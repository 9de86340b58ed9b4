"""Geofence geometry, failsafe decisions and sensor faults, then failsafes and injected
failures acting on a vehicle flown in-process (its three loops stepped directly, no
sockets): each test flies the situation it names and checks what the vehicle does."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.commander.failsafe import Action, BatteryLevel, Failsafes
from autopilot.commander.geofence import (
    FENCE_CIRCLE_EXCLUSION,
    FENCE_CIRCLE_INCLUSION,
    FENCE_POLYGON_EXCLUSION,
    FENCE_POLYGON_INCLUSION,
    Circle,
    Geofence,
    Polygon,
    check_breach,
)
from autopilot.params.definitions import default_registry
from autopilot.services.mission_check import NAV_RALLY_POINT
from autopilot.services.mission_store import MissionItem
from autopilot.vehicle.core import PHYSICS_HZ
from autopilot.vehicle.vehicle import Vehicle
from common.flight_mode import FlightMode
from common.geodesy import PX4_SITL_HOME, ned_to_geodetic
from common.records import BreachType, Severity, SystemStatus
from sim.airframe import AirframeParams, initial_state
from sim.sensor_failures import Fault
from sim.sensors import SensorSuite

FAILURE_MOTOR, FAILURE_BATTERY, FAILURE_GPS, FAILURE_BARO = 101, 100, 4, 3
OFF, OK, WRONG = 1, 0, 4

# -- geofence geometry ---------------------------------------------------------------------


def _square(half: float, inclusion: bool, centre=(0.0, 0.0)) -> Polygon:
    n, e = centre
    v = [(n - half, e - half), (n - half, e + half), (n + half, e + half), (n + half, e - half)]
    return Polygon(np.array(v), inclusion)


def test_polygon_contains_points_inside_and_not_outside():
    square = _square(10.0, True)
    assert square.contains(0.0, 0.0)
    assert square.contains(9.9, -9.9)
    assert not square.contains(10.1, 0.0)
    assert not square.contains(0.0, -30.0)


def test_concave_polygon_excludes_its_notch():
    # A "U": the notch between the arms (north of 0, |east| < 2) is outside.
    u = Polygon(
        np.array([(-5, -5), (-5, 5), (5, 5), (5, 2), (0, 2), (0, -2), (5, -2), (5, -5)], float),
        True,
    )
    assert u.contains(3.0, 4.0) and u.contains(3.0, -4.0) and u.contains(-3.0, 0.0)
    assert not u.contains(3.0, 0.0)


def test_circle_contains_within_radius():
    c = Circle(10.0, -5.0, 3.0, True)
    assert c.contains(10.0, -5.0) and c.contains(12.9, -5.0)
    assert not c.contains(13.1, -5.0)


def test_inside_means_in_one_inclusion_and_no_exclusion():
    fence = Geofence(
        (
            _square(10.0, True),
            Circle(50.0, 0.0, 5.0, True),
            Circle(5.0, 5.0, 2.0, False),
            _square(1.0, False, centre=(-5.0, -5.0)),
        )
    )
    assert fence.contains(0.0, 0.0)  # first inclusion
    assert fence.contains(52.0, 0.0)  # second inclusion
    assert not fence.contains(30.0, 0.0)  # in none
    assert not fence.contains(5.5, 5.5)  # excluded circle inside an inclusion
    assert not fence.contains(-5.2, -4.9)  # excluded square
    only_exclusion = Geofence((Circle(0.0, 0.0, 5.0, False),))
    assert only_exclusion.contains(100.0, 0.0) and not only_exclusion.contains(1.0, 1.0)


def _item(seq: int, command: int, north: float, east: float, param1: float) -> MissionItem:
    lat, lon, _ = ned_to_geodetic(np.array([north, east, 0.0]), PX4_SITL_HOME)
    return MissionItem(
        seq, 5, command, 0, 0, param1, 0.0, 0.0, 0.0, round(lat * 1e7), round(lon * 1e7), 0.0, 1
    )


def test_fence_items_become_zones_in_local_metres():
    items = [
        _item(i, FENCE_POLYGON_INCLUSION, n, e, 4)
        for i, (n, e) in enumerate([(-20, -20), (-20, 20), (20, 20), (20, -20)])
    ]
    items.append(_item(4, FENCE_CIRCLE_EXCLUSION, 10, 10, 3.0))
    items += [
        _item(5 + i, FENCE_POLYGON_EXCLUSION, n, e, 3)
        for i, (n, e) in enumerate([(-15, -15), (-15, -10), (-10, -15)])
    ]
    items.append(_item(8, FENCE_CIRCLE_INCLUSION, 100, 0, 5.0))
    fence = Geofence.from_items(items, PX4_SITL_HOME)
    kinds = [(type(z).__name__, z.inclusion) for z in fence.zones]
    assert kinds == [("Polygon", True), ("Circle", False), ("Polygon", False), ("Circle", True)]
    np.testing.assert_allclose(fence.zones[0].vertices[2], [20.0, 20.0], atol=0.01)
    assert fence.zones[1].north == pytest.approx(10.0, abs=0.01)
    assert fence.zones[1].radius == 3.0
    assert fence.contains(0.0, 0.0) and fence.contains(101.0, 2.0)
    assert not fence.contains(10.5, 10.5) and not fence.contains(-14.0, -14.0)


def test_circle_of_radius_zero_is_passed_over():
    # MAVSDK-Python's geofence example uploads one beside its polygon, as PX4 takes it.
    items = [_item(i, FENCE_POLYGON_INCLUSION, n, e, 4) for i, (n, e) in
             enumerate([(-10, -10), (10, -10), (10, 10), (-10, 10)])]  # fmt: skip
    items.append(_item(4, FENCE_CIRCLE_INCLUSION, 0, 0, 0.0))
    fence = Geofence.from_items(items, PX4_SITL_HOME)
    assert [type(z).__name__ for z in fence.zones] == ["Polygon"]
    assert fence.contains(0.0, 0.0) and not fence.contains(20.0, 0.0)


def test_polygon_with_missing_vertices_is_dropped():
    items = [_item(0, FENCE_POLYGON_INCLUSION, 0, 0, 4), _item(1, FENCE_POLYGON_INCLUSION, 5, 0, 4)]
    assert not Geofence.from_items(items, PX4_SITL_HOME)


def test_breach_of_distance_limits_and_fence():
    home = np.array([0.0, 0.0, 0.0])
    none = Geofence()
    assert check_breach(none, np.array([30.0, 40.0, -10.0]), home, 49.0, 0.0) is BreachType.BOUNDARY
    assert check_breach(none, np.array([30.0, 40.0, -10.0]), home, 51.0, 0.0) is BreachType.NONE
    assert check_breach(none, np.array([0.0, 0.0, -21.0]), home, 0.0, 20.0) is BreachType.MAXALT
    assert check_breach(none, np.array([0.0, 0.0, -21.0]), None, 0.0, 20.0) is BreachType.NONE
    fence = Geofence((Circle(0.0, 0.0, 10.0, True),))
    assert check_breach(fence, np.array([11.0, 0.0, -5.0]), home, 0, 0) is BreachType.BOUNDARY


# -- failsafe decisions ----------------------------------------------------------------------


def test_battery_thresholds_and_low_battery_action():
    params = default_registry()
    params.set("COM_LOW_BAT_ACT", 3)  # return at critical, land at emergency
    f = Failsafes(params)
    no = BreachType.NONE
    assert f.update(0.0, True, 0.5, no) == []
    (low,) = f.update(1.0, True, 0.14, no)
    assert low.action is Action.WARN and "Low battery" in low.text
    (crit,) = f.update(2.0, True, 0.06, no)
    assert crit.action is Action.RTL and crit.severity is Severity.CRITICAL
    assert f.battery is BatteryLevel.CRITICAL
    (emer,) = f.update(3.0, True, 0.04, no)
    assert emer.action is Action.LAND and emer.severity is Severity.EMERGENCY
    assert f.update(4.0, True, 0.03, no) == []  # announced once
    params.set("COM_LOW_BAT_ACT", 0)
    warn_only = Failsafes(params)
    (d,) = warn_only.update(0.0, True, 0.06, no)
    assert d.action is Action.WARN


def test_data_link_loss_after_timeout_and_regain():
    params = default_registry()
    params.set("NAV_DLL_ACT", 2)
    params.set("COM_DL_LOSS_T", 5.0)
    f = Failsafes(params)
    assert f.update(100.0, True, 1.0, BreachType.NONE) == []  # never connected: no failsafe
    f.gcs_heartbeat(100.0)
    assert f.update(104.0, True, 1.0, BreachType.NONE) == []
    (lost,) = f.update(105.5, True, 1.0, BreachType.NONE)
    assert lost.action is Action.RTL and f.link_lost
    f.gcs_heartbeat(106.0)
    (back,) = f.update(106.1, True, 1.0, BreachType.NONE)
    assert back.action is Action.NONE and not f.link_lost


@pytest.mark.parametrize(
    "gf_action, expected",
    [(1, Action.WARN), (2, Action.HOLD), (3, Action.RTL), (4, Action.TERMINATE), (5, Action.LAND)],
)
def test_geofence_action_follows_gf_action(gf_action, expected):
    params = default_registry()
    params.set("GF_ACTION", gf_action)
    f = Failsafes(params)
    (d,) = f.update(1.0, True, 1.0, BreachType.BOUNDARY)
    assert d.action is expected and f.breach_count == 1
    assert len(d.text) <= 50  # one STATUSTEXT
    assert f.update(2.0, True, 1.0, BreachType.BOUNDARY) == []  # once per breach


def test_offboard_loss_stick_modes_fall_back_to_hold_without_sticks():
    params = default_registry()
    f = Failsafes(params)
    assert f.offboard_loss(sticks=False).action is Action.HOLD  # default 0: Position
    assert f.offboard_loss(sticks=True).action is Action.POSCTL
    params.set("COM_OBL_RC_ACT", 4)
    assert f.offboard_loss(sticks=False).action is Action.LAND


# -- sensor faults ---------------------------------------------------------------------------


def _suite_samples(inject=None, steps=500):
    suite = SensorSuite(1, rng=np.random.default_rng(3))
    state = initial_state(1, AirframeParams(), hovering=False)
    out = []
    for k in range(1, steps + 1):
        if inject is not None and k == steps // 2:
            inject(suite)
        out.append(suite.sample(k / PHYSICS_HZ, state, np.zeros((1, 3))))
    return out


def test_healthy_stream_unchanged_by_a_fault_set_and_cleared():
    plain = _suite_samples()

    def set_and_clear(suite):
        suite.failures.inject("gyro", Fault.GARBAGE)
        suite.failures.inject("gyro", None)

    touched = _suite_samples(set_and_clear)
    for a, b in zip(plain, touched, strict=True):
        if a.gyro is not None:
            np.testing.assert_array_equal(a.gyro, b.gyro)


def test_gps_off_baro_stuck_gyro_garbage():
    def inject(suite):
        suite.failures.inject("gps", Fault.OFF)
        suite.failures.inject("baro", Fault.STUCK)
        suite.failures.inject("gyro", Fault.GARBAGE)

    samples = _suite_samples(inject, steps=1000)
    before, after = samples[:499], samples[500:]
    assert any(s.gps is not None for s in before)
    assert all(s.gps is None for s in after)
    stuck = {float(s.baro.pressure_pa[0]) for s in after if s.baro is not None}
    assert len(stuck) == 1
    gyro_before = np.std([s.gyro[0] for s in before if s.gyro is not None])
    gyro_after = np.std([s.gyro[0] for s in after if s.gyro is not None])
    assert gyro_after > 20 * gyro_before


def test_imu_cannot_be_switched_off_alone():
    suite = SensorSuite(1)
    assert not suite.failures.inject("gyro", Fault.OFF)
    assert suite.failures.inject("accel", Fault.WRONG)


# -- in-process flights ----------------------------------------------------------------------


class Flight:
    """A vehicle stepped in-process: navigation 50 Hz, then the closed loop (control
    250 Hz, physics 500 Hz)."""

    def __init__(self, **params) -> None:
        self.v = Vehicle()
        for name, value in params.items():
            self.v.params.set(name, value)
        self.texts: list[str] = []
        self.statuses: set[SystemStatus] = set()

    def run(self, seconds: float, each=None) -> None:
        v = self.v
        for k in range(int(round(seconds * PHYSICS_HZ))):
            if k % 10 == 0:
                if each is not None:
                    each(v)
                v.navigation_tick()
                while v.messages:
                    self.texts.append(v.messages.popleft()[1])
                self.statuses.add(v.system_status)
            v.physics_tick()

    def run_until(self, done, max_seconds: float, each=None) -> bool:
        """Step in 0.1 s slices until ``done()``; whether it came true in time."""
        for _ in range(int(max_seconds * 10)):
            self.run(0.1, each)
            if done():
                return True
        return False

    def hover(self, height: float = 10.0, each=None) -> None:
        self.run(3.0, each)
        self.v.params.set("MIS_TAKEOFF_ALT", height)
        assert self.v.arm().accepted and self.v.takeoff(None).accepted
        self.run(height / 1.5 + 6.0, each)
        assert self.v.mode is FlightMode.HOLD and abs(self.height - height) < 0.5

    @property
    def height(self) -> float:
        """True height above the ground, m."""
        return -float(self.v.core.truth_position_ned[2])

    def said(self, words: str) -> bool:
        return any(words in t for t in self.texts)


def test_failure_injection_refused_while_sys_failure_en_is_0():
    f = Flight()
    f.hover(5.0)
    outcome = f.v.inject_failure(FAILURE_MOTOR, OFF, 1)
    assert outcome.result.name == "DENIED"
    f.run(2.0)
    assert not f.v.core.world.failed_rotors.any() and abs(f.height - 5.0) < 0.5


def test_motor_off_makes_the_vehicle_fall_and_report_emergency():
    f = Flight(SYS_FAILURE_EN=1)
    f.hover(10.0)
    assert f.v.inject_failure(FAILURE_MOTOR, OFF, 1).accepted
    f.run(6.0)
    assert f.height < 0.5  # on the ground
    assert f.said("Attitude failure detected")
    assert SystemStatus.EMERGENCY in f.statuses


def test_motor_restored_before_a_fall_keeps_it_flying():
    f = Flight(SYS_FAILURE_EN=1)
    f.hover(10.0)
    assert f.v.inject_failure(FAILURE_MOTOR, OFF, 3).accepted
    f.run(0.05)
    assert f.v.inject_failure(FAILURE_MOTOR, OK, 3).accepted
    f.run(5.0)
    assert not f.v.core.world.failed_rotors.any() and f.height > 7.0


def test_gps_off_lands_the_vehicle():
    f = Flight(SYS_FAILURE_EN=1)
    f.hover(8.0)
    assert f.v.inject_failure(FAILURE_GPS, OFF, 0).accepted
    f.run(3.0)
    assert f.v.mode is FlightMode.LAND and f.said("Position estimate lost")
    assert SystemStatus.CRITICAL in f.statuses
    f.run(25.0)
    assert not f.v.armed and f.height < 0.3


def test_baro_stuck_misleads_the_height_estimate():
    f = Flight(SYS_FAILURE_EN=1)
    f.hover(5.0)
    assert f.v.inject_failure(FAILURE_BARO, 2, 0).accepted  # STUCK
    lat, lon, alt = f.v.geodetic
    f.v.reposition(lat, lon, alt + 5.0, math.nan)
    f.run(25.0)
    estimate = -float(f.v.estimate.position_ned[0, 2])
    # The stuck barometer holds the estimate down, so the vehicle climbs far past 10 m
    # while it believes itself near there.
    assert f.height > 15.0 and estimate < 12.0


def test_battery_critical_returns_and_empty_lands():
    f = Flight(SYS_FAILURE_EN=1, COM_LOW_BAT_ACT=3)
    f.hover(6.0)
    lat, lon, alt = f.v.geodetic
    f.v.reposition(lat + 15.0 / 111_195.0, lon, alt, math.nan)
    f.run(8.0)
    assert f.v.inject_failure(FAILURE_BATTERY, WRONG, 0).accepted
    f.run(0.5)
    assert f.v.mode is FlightMode.RTL and f.said("Failsafe: battery critical (7%): returning")
    assert f.v.inject_failure(FAILURE_BATTERY, OFF, 0).accepted
    f.run(0.5)
    assert f.v.mode is FlightMode.LAND and f.said("Failsafe: battery emergency (0%): landing")
    assert SystemStatus.EMERGENCY in f.statuses


def test_geofence_breach_returns_home():
    f = Flight(GF_ACTION=3, RTL_RETURN_ALT=8.0)
    items = [_item(0, FENCE_CIRCLE_INCLUSION, 0.0, 0.0, 12.0)]
    f.v.missions.replace(1, items)
    f.hover(5.0)
    lat, lon, alt = f.v.geodetic
    f.v.reposition(lat + 25.0 / 111_195.0, lon, alt, math.nan)
    assert f.run_until(lambda: f.v.fence_breach is BreachType.BOUNDARY, 10.0)
    assert f.said("Geofence boundary breached: returning") and f.v.mode is FlightMode.RTL
    assert f.v.failsafes.breach_count == 1
    f.run(40.0)
    assert not f.v.armed
    pos = f.v.core.truth_position_ned
    assert math.hypot(pos[0], pos[1]) < 1.5 and f.v.fence_breach is BreachType.NONE


def test_max_height_breach_holds():
    f = Flight(GF_ACTION=2, GF_MAX_VER_DIST=8.0)
    f.hover(5.0)
    lat, lon, alt = f.v.geodetic
    f.v.reposition(lat, lon, alt + 10.0, math.nan)
    f.run(10.0)
    # Asked for 15 m; the breach at 8 m stops the climb there.
    assert f.said("Geofence altitude breached: holding") and f.v.mode is FlightMode.HOLD
    assert 7.0 < f.height < 9.5


def test_data_link_loss_lands():
    f = Flight(NAV_DLL_ACT=3, COM_DL_LOSS_T=5.0)
    f.hover(5.0, each=lambda v: v.gcs_heartbeat())
    f.run(4.0)
    assert f.v.mode is FlightMode.HOLD  # not yet 5 s
    f.run(2.0)
    assert f.said("Failsafe: data link lost: landing") and f.v.mode is FlightMode.LAND
    assert SystemStatus.CRITICAL in f.statuses


def _stream(setpoint):
    def each(v):
        v.offboard_setpoint(setpoint(v))

    return each


def test_offboard_loss_action_lands():
    from autopilot.vehicle.vehicle import OffboardSetpoint

    f = Flight(COM_OBL_RC_ACT=4)
    f.hover(5.0)
    hold_here = _stream(lambda v: OffboardSetpoint(v.time_s, position=np.array([0.0, 0.0, -5.0])))
    f.run(0.1, each=hold_here)
    assert f.v.set_mode(FlightMode.OFFBOARD).accepted
    f.run(2.0, each=hold_here)
    assert f.v.mode is FlightMode.OFFBOARD
    f.run(1.5)  # the stream stops: COM_OF_LOSS_T is 1 s
    assert f.said("Offboard control lost: landing") and f.v.mode is FlightMode.LAND


def test_offboard_attitude_tilts_and_moves_the_vehicle():
    from autopilot.vehicle.vehicle import OffboardSetpoint

    f = Flight()
    f.hover(10.0)
    pitch = math.radians(-15.0)
    forward = _stream(
        lambda v: OffboardSetpoint(v.time_s, attitude=np.array([0.0, pitch, 0.0]), thrust=0.53)
    )
    f.run(0.1, each=forward)
    assert f.v.set_mode(FlightMode.OFFBOARD).accepted
    start = f.v.core.truth_position_ned
    f.run(3.0, each=forward)
    euler = f.v.estimate.euler[0]
    moved = f.v.core.truth_position_ned - start
    assert abs(math.degrees(euler[1] - pitch)) < 2.0 and abs(math.degrees(euler[0])) < 2.0
    assert moved[0] > 5.0 and abs(moved[1]) < 1.0  # nose down flies north (heading 0)


def test_offboard_body_rates_turn_the_vehicle():
    from autopilot.vehicle.vehicle import OffboardSetpoint

    f = Flight()
    f.hover(10.0)
    turn = _stream(
        lambda v: OffboardSetpoint(v.time_s, body_rates=np.array([0.0, 0.0, 0.5]), thrust=0.5)
    )
    f.run(0.1, each=turn)
    assert f.v.set_mode(FlightMode.OFFBOARD).accepted
    yaw0 = float(f.v.estimate.euler[0, 2])
    f.run(2.0, each=turn)
    turned = (float(f.v.estimate.euler[0, 2]) - yaw0 + math.pi) % (2 * math.pi) - math.pi
    assert turned == pytest.approx(1.0, abs=0.15)  # 0.5 rad/s for 2 s


def test_offboard_attitude_takes_off_from_the_ground_and_lands():
    from autopilot.vehicle.vehicle import OffboardSetpoint

    f = Flight(COM_DISARM_PRFLT=-1.0)
    f.run(3.0)
    thrust = {"value": 0.0}
    climb = _stream(
        lambda v: OffboardSetpoint(v.time_s, attitude=np.zeros(3), thrust=thrust["value"])
    )
    f.run(0.1, each=climb)
    assert f.v.set_mode(FlightMode.OFFBOARD).accepted and f.v.arm().accepted
    thrust["value"] = 0.7
    f.run(3.0, each=climb)
    assert f.height > 3.0
    thrust["value"] = 0.45  # below hover (0.5): it comes down
    assert f.run_until(lambda: f.height < 0.2, 30.0, each=climb)
    thrust["value"] = 0.0
    f.run(6.0, each=climb)
    assert not f.v.armed and f.height < 0.3 and f.said("Landing detected")


def test_offboard_body_velocity_with_yaw_rate():
    from autopilot.vehicle.vehicle import OffboardSetpoint

    f = Flight()
    f.hover(5.0)
    # set_velocity_body: 2 m/s forward, yaw rate 0.3 rad/s; forward is rotated by the
    # heading when each setpoint is decoded, here at heading 0: north.
    body = _stream(
        lambda v: OffboardSetpoint(v.time_s, velocity=np.array([2.0, 0.0, 0.0]), yaw_rate=0.3)
    )
    f.run(0.1, each=body)
    assert f.v.set_mode(FlightMode.OFFBOARD).accepted
    f.run(4.0, each=body)
    assert float(f.v.estimate.velocity_ned[0, 0]) == pytest.approx(2.0, abs=0.3)
    assert float(f.v.estimate.euler[0, 2]) == pytest.approx(1.2, abs=0.2)


def test_offboard_acceleration_builds_up_velocity():
    from autopilot.vehicle.vehicle import OffboardSetpoint

    f = Flight()
    f.hover(5.0)
    east = _stream(lambda v: OffboardSetpoint(v.time_s, acceleration=np.array([0.0, 1.0, 0.0])))
    f.run(0.1, each=east)
    assert f.v.set_mode(FlightMode.OFFBOARD).accepted
    f.run(3.0, each=east)
    assert float(f.v.estimate.velocity_ned[0, 1]) == pytest.approx(3.0, abs=0.6)
    assert abs(f.height - 5.0) < 0.5


def _track_error(with_velocity: bool) -> tuple[float, float]:
    """Fly a setpoint that moves north-east at 3 m/s (as position + velocity, or as the
    position alone); the largest and mean horizontal distance (m) from the vehicle to it
    once it has been moving for 4 s."""
    from autopilot.vehicle.vehicle import OffboardSetpoint

    f = Flight()
    f.hover(5.0)
    start_time, start = f.v.time_s, np.array(f.v.estimate.position_ned[0], dtype=float)
    velocity = np.array([3.0, 3.0, 0.0]) / math.sqrt(2.0)

    def moving(v):
        position = start + velocity * (v.time_s - start_time)
        return OffboardSetpoint(
            v.time_s, position=position, velocity=velocity if with_velocity else None
        )

    f.run(0.1, each=_stream(moving))
    assert f.v.set_mode(FlightMode.OFFBOARD).accepted
    f.run(4.0, each=_stream(moving))
    errors = []

    def measure(v):
        v.offboard_setpoint(moving(v))
        wanted = start + velocity * (v.time_s - start_time)
        errors.append(float(np.hypot(*(v.core.truth_position_ned[:2] - wanted[:2]))))

    f.run(6.0, each=measure)
    assert f.v.mode is FlightMode.OFFBOARD and abs(f.height - 5.0) < 0.3
    return max(errors), float(np.mean(errors))


def test_offboard_position_with_velocity_tracks_a_moving_setpoint():
    """The velocity is the position's feed-forward (as PX4 takes them): a setpoint moving at
    3 m/s is followed within 0.3 m, where the position alone trails it."""
    tracked_max, tracked_mean = _track_error(with_velocity=True)
    _, alone_mean = _track_error(with_velocity=False)
    assert tracked_max < 0.3
    assert alone_mean > 3.0 * tracked_mean


def test_geofence_terminate_cuts_the_motors():
    f = Flight(GF_ACTION=4, GF_MAX_VER_DIST=7.0)
    f.hover(5.0)
    lat, lon, alt = f.v.geodetic
    f.v.reposition(lat, lon, alt + 5.0, math.nan)
    assert f.run_until(lambda: not f.v.armed, 10.0)
    assert f.said("Geofence altitude breached: terminating flight")
    assert f.v.system_status is SystemStatus.FLIGHT_TERMINATION
    f.run(3.0)
    assert f.height < 0.3  # fell


def test_arming_refused_outside_the_fence():
    f = Flight()
    f.v.missions.replace(1, [_item(0, FENCE_CIRCLE_INCLUSION, 50.0, 0.0, 10.0)])
    f.run(3.0)
    assert f.v.fence_breach is BreachType.BOUNDARY
    outcome = f.v.arm()
    assert not outcome.accepted and "outside the geofence" in outcome.reason
    f.v.missions.replace(1, [])
    f.run(0.1)
    assert f.v.arm().accepted


def test_data_link_loss_with_nav_dll_act_0_only_warns():
    f = Flight(COM_DL_LOSS_T=5.0)  # NAV_DLL_ACT 0: disabled
    f.hover(5.0, each=lambda v: v.gcs_heartbeat())
    f.run(7.0)
    assert f.said("Data link lost") and f.v.mode is FlightMode.HOLD
    assert f.v.system_status is SystemStatus.ACTIVE


def test_land_detector_takes_no_settling_estimate_for_a_takeoff():
    from autopilot.commander.land_detector import LandDetector

    d = LandDetector()
    weight = 10.0
    d.update(0.02, True, 0.0, (0.0, 0.0, 0.0), 0.5, weight)  # armed, idle, on the ground
    # The estimate creeps up 0.5 m at 0.3 m/s while the rotors idle: still landed.
    for k in range(25):
        assert d.update(0.02, True, -0.02 * k, (0.0, 0.0, -0.3), 0.5, weight)
    # With the rotors lifting it, the same climb is a takeoff.
    assert not d.update(0.02, True, -0.5, (0.0, 0.0, -0.3), 1.1 * weight, weight)


def _true_tilt_std_deg(f: Flight, seconds: float) -> float:
    from common.rotation import euler_from_quat

    quats = []
    f.run(seconds, each=lambda v: quats.append(v.core.state.quaternion[0].copy()))
    e = euler_from_quat(np.array(quats))
    return float(np.degrees(np.std(e[:, 0]) + np.std(e[:, 1])))


def test_gyro_garbage_shakes_the_vehicle_and_ok_restores_it():
    f = Flight(SYS_FAILURE_EN=1)
    f.hover(8.0)
    healthy = _true_tilt_std_deg(f, 5.0)
    assert f.v.inject_failure(0, 3, 0).accepted  # gyro, GARBAGE
    faulty = _true_tilt_std_deg(f, 5.0)
    assert faulty > 3.0 * healthy  # the attitude loops fly on the noisy rates
    assert f.v.inject_failure(0, OK, 0).accepted
    f.run(3.0)
    # Calm again: a 5 s window still holds some of the drift the garbage left to correct.
    restored = _true_tilt_std_deg(f, 5.0)
    assert restored < faulty / 3.0 and restored < 2.5 * healthy


def _rally_point(seq: int, north: float, east: float) -> MissionItem:
    lat, lon, _ = ned_to_geodetic(np.array([north, east, 0.0]), PX4_SITL_HOME)
    return MissionItem(
        seq,
        3,
        NAV_RALLY_POINT,
        0,
        1,
        0.0,
        0.0,
        0.0,
        0.0,
        round(lat * 1e7),
        round(lon * 1e7),
        10.0,
        2,
    )


@pytest.mark.parametrize(
    ("rtl_type", "fly_to", "lands_at", "announced"),
    [
        (0, (40.0, 0.0), (30.0, 0.0), "RTL: return to rally point 2,"),
        (0, (5.0, 0.0), (0.0, 0.0), None),  # home is the closest safe point
        (1, (5.0, 0.0), (30.0, 0.0), "RTL: return to rally point 2,"),
        (2, (40.0, 0.0), (0.0, 0.0), None),  # mission-path types: straight home
    ],
)
def test_return_lands_at_the_closest_safe_point(rtl_type, fly_to, lands_at, announced):
    """RTL as PX4's multicopter: to the closest of home and the rally points (RTL_TYPE 0),
    the closest rally point (1), home (the types that follow the mission)."""
    f = Flight(RTL_TYPE=rtl_type, RTL_RETURN_ALT=12.0)
    f.v.missions.replace(2, [_rally_point(0, -30.0, 30.0), _rally_point(1, 30.0, 0.0)])
    f.hover(10.0)
    lat, lon, alt = ned_to_geodetic(np.array([*fly_to, -10.0]), PX4_SITL_HOME)
    assert f.v.reposition(float(lat), float(lon), float(alt), math.nan).accepted
    target = np.array(fly_to)
    assert f.run_until(lambda: np.hypot(*(f.v.core.truth_position_ned[:2] - target)) < 0.5, 40)
    f.run(2.0)
    assert f.v.return_to_launch().accepted
    assert f.run_until(lambda: not f.v.armed, 120.0)
    landed = f.v.core.truth_position_ned[:2]
    assert float(np.hypot(*(landed - np.array(lands_at)))) < 1.0, landed
    if announced is None:
        assert not f.said("RTL: return to rally point")
    else:
        assert f.said(announced), f.texts


def _centred_sticks(v) -> None:
    from common.records import ManualControlSetpoint

    v.manual_input(ManualControlSetpoint(v.time_s, 0.0, 0.0, 0.5, 0.0))


def test_manual_control_loss_returns_by_default_and_regain_is_announced():
    f = Flight()
    f.hover(8.0)
    f.run(1.0, each=_centred_sticks)
    assert f.v.set_mode(FlightMode.POSCTL).accepted
    f.run(2.0, each=_centred_sticks)
    assert f.v.mode is FlightMode.POSCTL and not f.said("manual control lost")
    f.run(1.0)  # sticks stop: COM_RC_LOSS_T is 0.5 s
    assert f.said("Failsafe: manual control lost: returning")
    assert f.v.mode is FlightMode.RTL and f.v.system_status is SystemStatus.CRITICAL
    f.run(0.5, each=_centred_sticks)
    assert f.said("Manual control regained")


def test_manual_control_missing_since_arming_is_no_loss():
    """PX4's rule: a vehicle armed without RC (MAVLink alone) has none to lose."""
    f = Flight()
    f.hover(5.0)
    assert f.v.set_mode(FlightMode.POSCTL).accepted
    f.run(3.0)
    assert f.v.mode is FlightMode.POSCTL and not f.said("manual control lost")


@pytest.mark.parametrize(
    ("except_bits", "mode", "acts"),
    [(2, FlightMode.HOLD, False), (0, FlightMode.HOLD, True), (4, FlightMode.HOLD, True)],
)
def test_manual_control_loss_exceptions(except_bits, mode, acts):
    f = Flight(COM_RCL_EXCEPT=except_bits, NAV_RCL_ACT=3)
    f.hover(5.0)
    f.run(1.0, each=_centred_sticks)
    assert f.v.set_mode(mode).accepted
    f.run(1.5)
    assert f.said("Failsafe: manual control lost: landing") is acts
    assert (f.v.mode is FlightMode.LAND) is acts
    if not acts:
        # Out of the excepted mode, the loss counts.
        assert f.v.set_mode(FlightMode.POSCTL).accepted
        f.run(0.5)
        assert f.said("Failsafe: manual control lost: landing")
        assert f.v.mode is FlightMode.LAND


def test_armable_agrees_with_health_through_boot_gps_loss_and_battery_threshold():
    f = Flight(SYS_FAILURE_EN=1)
    seen: list[tuple[bool, bool]] = []
    f.run(4.0, each=lambda v: seen.append((v.armable, not v.health().failures())))
    assert (False, False) in seen and (True, True) in seen  # not armable at boot, then armable
    assert all(a == h for a, h in seen)
    assert f.v.inject_failure(FAILURE_GPS, OFF, 0).accepted
    seen.clear()
    f.run(3.0, each=lambda v: seen.append((v.armable, not v.health().failures())))
    assert seen[-1] == (False, False) and all(a == h for a, h in seen)
    assert f.v.inject_failure(FAILURE_GPS, OK, 0).accepted
    f.run(3.0)
    assert f.v.armable
    f.v.battery.injected_remaining = 0.3  # as a battery failure injection sets it
    f.v.params.set("BAT_LOW_THR", 0.35)
    assert not f.v.armable and f.v.health().failures()
    f.v.params.set("BAT_LOW_THR", 0.25)
    assert f.v.armable and not f.v.health().failures()


# -- commands and inputs the vehicle refuses -------------------------------------------------


def _command(v: Vehicle, command: int, *params: float, lat=math.nan, lon=math.nan, alt=math.nan):
    """The MAV_RESULT of a COMMAND_LONG carried out at once (params 1-4, then 5-7)."""
    from autopilot.vehicle.command_handler import handle_command
    from common.records import VehicleCommand

    p = (*params, *(math.nan,) * (4 - len(params)))
    return handle_command(v, VehicleCommand(command, p, lat, lon, alt)).result


TERMINATE, ARM, SET_HOME = 185, 400, 179  # MAV_CMD_DO_FLIGHTTERMINATION, ..._ARM_DISARM, ...
ACCEPTED, TEMPORARILY_REJECTED, DENIED = 0, 1, 2


def test_flight_termination_is_latched_until_reboot():
    """PX4: termination is never cleared (failsafe framework), and every arming after it
    fails the "Flight termination active" check, answered TEMPORARILY_REJECTED."""
    f = Flight()
    f.run(3.0)
    assert _command(f.v, TERMINATE, 1.0) == DENIED  # disarmed: nothing to terminate
    f.run(0.1)
    assert not f.v.terminated and f.said("Flight termination denied: disarmed")
    f.hover(5.0)
    assert _command(f.v, TERMINATE, 1.0) == ACCEPTED
    assert not f.v.armed and f.v.system_status is SystemStatus.FLIGHT_TERMINATION
    assert _command(f.v, TERMINATE, 1.0) == ACCEPTED  # a retransmission
    f.run(4.0)
    assert f.height < 0.3  # fell
    assert _command(f.v, TERMINATE, 0.0) == DENIED  # no lifting it
    for force in (0.0, 21196.0):
        assert _command(f.v, ARM, 1.0, force) == TEMPORARILY_REJECTED
    f.run(0.1)
    assert f.said("Preflight Fail: Flight termination active")
    assert not f.v.armed and not f.v.armable
    assert f.v.system_status is SystemStatus.FLIGHT_TERMINATION


def test_set_home_refuses_a_home_out_of_reach():
    f = Flight(SYS_FAILURE_EN=1)
    f.run(3.0)
    lat0, lon0, alt0 = f.v.geodetic
    assert f.v.inject_failure(FAILURE_GPS, OFF, 0).accepted
    assert f.run_until(lambda: not f.v.core.estimate.position_valid[0], 3.0)
    assert _command(f.v, SET_HOME, 1.0) == TEMPORARILY_REJECTED  # no position estimate
    assert f.v.inject_failure(FAILURE_GPS, OK, 0).accepted
    assert f.run_until(lambda: f.v.core.estimate.position_valid[0], 5.0)
    near = (lat0 + 0.01, lon0, alt0 + 20.0)  # 1.1 km north
    assert _command(f.v, SET_HOME, 0.0, lat=near[0], lon=near[1], alt=near[2]) == ACCEPTED
    assert f.v.home.lat_deg == pytest.approx(near[0]) and f.v.home_ned[0] > 1000.0
    for lat, lon, alt in (
        (lat0 + 9.0, lon0, alt0),  # 1000 km north
        (lat0, lon0, 1e6),  # 1000 km up: an altitude MAVLink carries
        (lat0, math.nan, alt0),
        (91.0, lon0, alt0),
    ):
        assert _command(f.v, SET_HOME, 0.0, lat=lat, lon=lon, alt=alt) == DENIED, (lat, alt)
        assert f.v.home.lat_deg == pytest.approx(near[0])
    f.run(0.1)
    assert f.said("Set home denied: 1001 km from the vehicle")
    assert f.said("Set home denied: 1000 km from the vehicle")
    assert f.said("Set home denied: invalid position")


def test_follow_me_ignores_invalid_target_fixes_and_follows_the_last_valid_one():
    from autopilot.flight_tasks.follow_me import fix_problem

    f = Flight(FLW_TGT_DST=4.0, FLW_TGT_HT=8.0, FLW_TGT_FA=180.0)
    f.hover(8.0)
    assert f.v.set_mode(FlightMode.APPROACH).accepted  # no camera: follow-me
    lat0, lon0, _ = f.v.geodetic
    ground = f.v.home.alt_amsl_m
    target = (lat0 + 20.0 / 111_195.0, lon0, ground)  # standing 20 m north
    bad = (
        (*target, (1e30, 0.0, 0.0)),
        (*target, (math.nan, 0.0, 0.0)),
        (target[0], target[1], 1e5, None),
        (target[0], target[1], math.inf, None),
        (91.0, lon0, ground, None),
        (lat0 - 20.0 / 111_195.0, lon0, ground, (0.0, 200.0, 0.0)),
    )
    k = 0

    def send(v):
        nonlocal k
        k += 1
        if k % 5 == 0:
            v.follow_target_fix(*target, (0.0, 0.0, 0.0))
        else:
            v.follow_target_fix(*bad[k % len(bad)])

    f.run(15.0, each=send)
    n, e, _ = f.v.core.truth_position_ned
    assert math.hypot(n - 16.0, e) < 0.5 and abs(f.height - 8.0) < 0.5
    assert f.v.follow_me.latest.velocity_ned.tolist() == [0.0, 0.0, 0.0]
    # Said, but not 600 times: once, and again 10 s later.
    ignored = [t for t in f.texts if t.startswith("Follow-me: target fix ignored")]
    assert ignored[0] == "Follow-me: target fix ignored, velocity not finite"
    assert len(ignored) == 2
    reasons = [fix_problem(*fix) for fix in bad]
    assert reasons[0] == "velocity 1e+30 m/s" and reasons[2] == "altitude 100000 m"
    assert reasons[4] == "position off the earth" and reasons[5] == "velocity 200 m/s"
    # Only invalid fixes from now on: the last valid one times out and the vehicle holds.
    f.run(5.0, each=lambda v: v.follow_target_fix(*bad[0]))
    assert f.said("Follow-me: target lost, holding") and f.v.mode is FlightMode.APPROACH
    n, e, _ = f.v.core.truth_position_ned
    assert math.hypot(n - 16.0, e) < 0.5
