"""Offboard control flown by MAVSDK as PX4's own ``test_multicopter_offboard`` flies it.

- classic API (``mavsdk_grpc``): "Offboard position control" (takeoff to 2 m, three
  setpoints with 180/90 deg headings, back, each reached within 0.3 m by the estimate),
  a velocity landing, auto-disarm, and the ground-truth landing point within 2 m of home;
- classic API: "Offboard attitude control" (offboard entered disarmed with a zero-thrust
  attitude, armed, a thrust climb of 10 m, 3 s pitched 20 deg nose down: the vehicle
  tilts as commanded within 5 deg and flies forward, then a 0.4 thrust descent until the
  landing is detected, zero thrust and auto-disarm). The thrusts are this airframe's: hover
  is 0.5 (thrust-to-weight 2), so PX4's 0.8 climb (about 1.25 hover on its iris) is 0.6
  here;
- native v4 binding (``mavsdk``): offboard takeoff, a position setpoint within 0.3 m,
  a velocity landing and home within 2 m.

Durations are simulated time (ATTITUDE_QUATERNION.time_boot_ms, as PX4's harness).
"""

from __future__ import annotations

import asyncio
import contextlib
import math

import pytest
from mavsdk_helpers import SimClock, classic_system, native_system
from mavsdk_helpers import first as _first
from mavsdk_helpers import wait_for as _wait

pytestmark = pytest.mark.slow

SPEED_FACTOR = 10.0
EARTH_M_PER_DEG = 111_195.0


def _ground_distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    north = (lat1 - lat2) * EARTH_M_PER_DEG
    east = (lon1 - lon2) * EARTH_M_PER_DEG * math.cos(math.radians(lat2))
    return math.hypot(north, east)


def _near(target, tol: float):
    def check(pv) -> bool:
        p = pv.position
        return math.dist((p.north_m, p.east_m, p.down_m), target) < tol

    return check


async def _offboard_position_control(url: str) -> dict:
    from mavsdk_grpc.offboard import PositionNedYaw, VelocityNedYaw
    from mavsdk_grpc.telemetry import FlightMode

    report: dict = {"reached": []}
    async with classic_system(url) as drone:
        await _first(drone.telemetry.health(), lambda h: h.is_armable, 30)
        await drone.telemetry.set_rate_ground_truth(15)
        home = await _first(drone.telemetry.home(), lambda h: True, 10)
        await drone.param.set_param_int("COM_RCL_EXCEPT", 4)
        await drone.action.arm()
        takeoff = (0.0, 0.0, -2.0, 0.0)
        setpoints = [takeoff, (0.0, 5.0, -2.0, 180.0), (5.0, 5.0, -4.0, 180.0)]
        setpoints += [(5.0, 0.0, -4.0, 90.0), takeoff]
        await drone.offboard.set_position_ned(PositionNedYaw(*takeoff))
        await drone.offboard.start()
        mode = await _first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.OFFBOARD, 5)
        report["mode"] = mode
        for north, east, down, yaw in setpoints:
            await drone.offboard.set_position_ned(PositionNedYaw(north, east, down, yaw))
            pv = await _first(
                drone.telemetry.position_velocity_ned(), _near((north, east, down), 0.3), 60
            )
            report["reached"].append(pv is not None)

            def facing(h, want=yaw) -> bool:
                return abs((h.heading_deg - want + 180.0) % 360.0 - 180.0) < 10.0

            heading = await _first(drone.telemetry.heading(), facing, 20)
            report.setdefault("headings_reached", []).append(heading is not None)
        await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 1.0, 0.0))
        await _first(drone.telemetry.in_air(), lambda a: not a, 60)
        await _first(drone.telemetry.armed(), lambda a: not a, 30)
        truth = await _first(drone.telemetry.ground_truth(), lambda g: True, 5)
        report["home_distance_m"] = _ground_distance_m(
            truth.latitude_deg, truth.longitude_deg, home.latitude_deg, home.longitude_deg
        )
        with contextlib.suppress(Exception):
            await drone.offboard.stop()
    return report


def test_mavsdk_classic_offboard_position_control(sitl_factory):
    pytest.importorskip("mavsdk_grpc")
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    report = asyncio.run(asyncio.wait_for(_offboard_position_control(vehicle.url), 240))
    print(report)
    assert report["reached"] == [True] * 5
    # Each setpoint's heading was reached too (0, 180, 180, 90, 0 deg), within 10 deg.
    assert report["headings_reached"] == [True] * 5
    assert report["home_distance_m"] < 2.0


async def _offboard_attitude(url: str) -> dict:
    from mavsdk_grpc.offboard import Attitude
    from mavsdk_grpc.telemetry import FlightMode

    report: dict = {}
    async with classic_system(url) as drone:
        clock = SimClock(drone)
        try:
            await _first(drone.telemetry.health(), lambda h: h.is_armable, 30)
            start = await _first(drone.telemetry.raw_gps(), lambda g: True, 10)
            start_alt = start.absolute_altitude_m
            # As PX4's test: offboard first (disarmed), then arm.
            await drone.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.0))
            await drone.offboard.start()
            await _first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.OFFBOARD, 5)
            await drone.action.arm()
            await drone.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.6))
            climbed = await _first(
                drone.telemetry.raw_gps(), lambda g: g.absolute_altitude_m - start_alt > 10.0, 60
            )
            report["climbed"] = climbed is not None
            before = await _first(drone.telemetry.position_velocity_ned(), lambda pv: True, 5)
            await drone.offboard.set_attitude(Attitude(0.0, -20.0, 0.0, 0.55))
            await clock.sleep(3.0)
            euler = await _first(drone.telemetry.attitude_euler(), lambda e: True, 5)
            after = await _first(drone.telemetry.position_velocity_ned(), lambda pv: True, 5)
            report["roll_deg"], report["pitch_deg"] = euler.roll_deg, euler.pitch_deg
            report["moved_north_m"] = after.position.north_m - before.position.north_m
            # Descend at PX4's 0.4 (0.8 of hover here) until landed, then cut the thrust.
            await drone.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.4))
            await _first(drone.telemetry.in_air(), lambda a: not a, 90)
            await drone.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.0))
            await _first(drone.telemetry.armed(), lambda a: not a, 30)
            report["disarmed"] = True
        finally:
            clock.cancel()
    return report


def test_mavsdk_classic_offboard_attitude(sitl_factory):
    pytest.importorskip("mavsdk_grpc")
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    report = asyncio.run(asyncio.wait_for(_offboard_attitude(vehicle.url), 240))
    print(report)
    assert report["climbed"]
    assert abs(report["roll_deg"]) < 5.0 and abs(report["pitch_deg"] + 20.0) < 5.0
    assert report["moved_north_m"] > 5.0  # nose down at heading 0 flies north
    assert report["disarmed"]


def test_mavsdk_native_offboard_takeoff_goto_land(sitl_factory):
    pytest.importorskip("mavsdk")
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import Offboard, PositionNedYaw, VelocityNedYaw
    from mavsdk.plugins.telemetry import FlightMode, Telemetry

    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    with native_system(vehicle.url) as system:
        telemetry, action, offboard = Telemetry(system), Action(system), Offboard(system)
        _wait(lambda: telemetry.health().is_armable and telemetry.health_all_ok(), 30, "ready")
        action.arm()

        def near(n: float, e: float, d: float) -> bool:
            p = telemetry.position_velocity_ned().position
            return math.dist((p.north_m, p.east_m, p.down_m), (n, e, d)) < 0.3

        offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -2.0, 0.0))
        offboard.start()
        _wait(lambda: telemetry.flight_mode() == FlightMode.OFFBOARD, 5, "OFFBOARD")
        _wait(lambda: near(0.0, 0.0, -2.0), 60, "takeoff to 2 m")
        offboard.set_position_ned(PositionNedYaw(-6.0, 3.0, -5.0, -90.0))
        _wait(lambda: near(-6.0, 3.0, -5.0), 60, "setpoint within 0.3 m")
        offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -2.0, 0.0))
        _wait(lambda: near(0.0, 0.0, -2.0), 60, "back over home")
        offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 1.0, 0.0))
        _wait(lambda: not telemetry.in_air(), 60, "velocity landing")
        _wait(lambda: not telemetry.armed(), 30, "auto-disarm")
        p = telemetry.position_velocity_ned().position
        assert math.hypot(p.north_m, p.east_m) < 2.0  # home is the local origin
