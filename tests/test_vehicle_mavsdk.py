"""MAVSDK's classic gRPC API (``mavsdk_grpc``, what every ``mavsdk<4`` script uses) flies
the vehicle as it would fly PX4 SITL: the "takeoff and hold" case of PX4's own
``test_multicopter_basics``, then a land that ends with the vehicle disarming itself.

Timing is simulated time, read from ATTITUDE_QUATERNION.time_boot_ms as PX4's test harness
does; the vehicle runs at speed factor 10, so 60 s of hover take about 6 s of wall time.
"""

from __future__ import annotations

import asyncio
import math

import pytest
from mavsdk_helpers import SimClock, classic_system
from mavsdk_helpers import first as _first

mavsdk_grpc = pytest.importorskip("mavsdk_grpc")
# mavsdk_grpc locates its bundled mavsdk_server with a deprecated importlib call.
pytestmark = [pytest.mark.slow, pytest.mark.filterwarnings("ignore::DeprecationWarning")]

SPEED_FACTOR = 10.0
TAKEOFF_ALT_M = 10.0


async def _horizontal_distance_from_home(drone) -> float:
    """Metres between the vehicle and the local origin (home), in the horizontal plane."""
    pv = await _first(drone.telemetry.position_velocity_ned(), lambda pv: True, 5)
    return (pv.position.north_m**2 + pv.position.east_m**2) ** 0.5


def _ready_to_fly(h) -> bool:
    return (
        h.is_armable
        and h.is_global_position_ok
        and h.is_home_position_ok
        and h.is_local_position_ok
    )


async def _takeoff_hold_land(url: str) -> dict:
    async with classic_system(url) as drone:
        clock = SimClock(drone)
        report = {}
        try:
            await _first(drone.telemetry.health(), _ready_to_fly, 30)
            await _first(drone.telemetry.health_all_ok(), bool, 30)

            await drone.action.set_takeoff_altitude(TAKEOFF_ALT_M)
            assert await drone.action.get_takeoff_altitude() == pytest.approx(TAKEOFF_ALT_M)

            await drone.action.arm()
            await _first(drone.telemetry.armed(), bool, 10)
            await drone.action.takeoff()
            t0 = clock.now_s
            await _first(
                drone.telemetry.position(),
                lambda p: abs(p.relative_altitude_m - TAKEOFF_ALT_M) <= 0.35,
                60 / SPEED_FACTOR + 20,
            )
            report["reached_after_sim_s"] = clock.now_s - t0
            # Takeoff done: PX4 switches to Hold, then the altitude must stay within 0.25 m.
            hold = mavsdk_grpc.telemetry.FlightMode.HOLD
            await _first(drone.telemetry.flight_mode(), lambda m: m == hold, 20)
            start = clock.now_s
            worst = 0.0
            async for p in drone.telemetry.position():
                worst = max(worst, abs(p.relative_altitude_m - TAKEOFF_ALT_M))
                if clock.now_s - start >= 60.0:
                    break
            report["hold_worst_error_m"] = worst
            report["hold_sim_s"] = clock.now_s - start

            await drone.action.land()
            await _first(drone.telemetry.in_air(), lambda a: not a, 60 / SPEED_FACTOR + 20)
            await _first(drone.telemetry.armed(), lambda a: not a, 10 / SPEED_FACTOR + 10)
            report["landed"] = True
            return report
        finally:
            clock.cancel()


def test_mavsdk_classic_takeoff_hold_land(sitl_factory):
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    report = asyncio.run(asyncio.wait_for(_takeoff_hold_land(vehicle.url), 120))
    print(report)
    assert report["hold_sim_s"] >= 60.0
    assert report["hold_worst_error_m"] <= 0.25
    assert report["landed"]
    assert vehicle.alive()


async def _goto_and_return(url: str) -> dict:
    report = {}
    async with classic_system(url) as drone:
        await _first(drone.telemetry.health(), lambda h: h.is_armable, 30)
        home = await _first(drone.telemetry.home(), lambda h: True, 10)
        await drone.action.set_takeoff_altitude(5.0)
        await drone.action.set_return_to_launch_altitude(15.0)
        assert await drone.action.get_return_to_launch_altitude() == pytest.approx(15.0)
        await drone.action.arm()
        await drone.action.takeoff()
        hold = mavsdk_grpc.telemetry.FlightMode.HOLD
        await _first(drone.telemetry.flight_mode(), lambda m: m == hold, 30)

        # 30 m north at 8 m above home, at 4 m/s.
        await drone.action.set_current_speed(4.0)
        lat = home.latitude_deg + 30.0 / 111_195.0
        await drone.action.goto_location(lat, home.longitude_deg, home.absolute_altitude_m + 8, 0)
        arrived = await _first(
            drone.telemetry.position_velocity_ned(),
            lambda pv: abs(pv.position.north_m - 30) < 1 and abs(pv.position.down_m + 8) < 0.5,
            60,
        )
        report["goto_reached"] = arrived is not None
        report["mode_after_goto"] = await _first(drone.telemetry.flight_mode(), lambda m: True, 5)

        await drone.action.return_to_launch()
        await _first(drone.telemetry.in_air(), lambda a: not a, 60)
        await _first(drone.telemetry.armed(), lambda a: not a, 20)
        report["landed_from_home_m"] = await _horizontal_distance_from_home(drone)
        return report


def test_mavsdk_classic_goto_and_rtl(sitl_factory):
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    report = asyncio.run(asyncio.wait_for(_goto_and_return(vehicle.url), 120))
    print(report)
    assert report["goto_reached"]
    assert report["mode_after_goto"] == mavsdk_grpc.telemetry.FlightMode.HOLD
    assert report["landed_from_home_m"] < 1.5


async def _square_mission(url: str) -> dict:
    from mavsdk_grpc.mission import MissionItem, MissionPlan

    report = {}
    async with classic_system(url) as drone:
        await _first(drone.telemetry.health(), lambda h: h.is_armable, 30)
        home = await _first(drone.telemetry.home(), lambda h: True, 10)
        await drone.action.set_return_to_launch_altitude(15.0)
        nan = float("nan")
        items = []
        for north, east in ((20, 0), (20, 20), (0, 20)):
            items.append(
                MissionItem(
                    home.latitude_deg + north / 111_195.0,
                    home.longitude_deg + east / (111_195.0 * 0.6771),
                    10.0,
                    5.0,
                    False,
                    nan,
                    nan,
                    MissionItem.CameraAction.NONE,
                    nan,
                    nan,
                    1.0,
                    nan,
                    nan,
                    MissionItem.VehicleAction.NONE,
                )
            )
        await drone.mission.set_return_to_launch_after_mission(True)
        await drone.mission.upload_mission(MissionPlan(items))
        downloaded = await drone.mission.download_mission()
        report["downloaded_items"] = len(downloaded.mission_items)
        await drone.action.arm()
        await drone.mission.start_mission()
        done = False
        async for progress in drone.mission.mission_progress():
            report["progress"] = (progress.current, progress.total)
            if await drone.mission.is_mission_finished():
                done = True
                break
        report["finished"] = done
        await _first(drone.telemetry.armed(), lambda a: not a, 60)
        report["landed_from_home_m"] = await _horizontal_distance_from_home(drone)
        return report


def test_mavsdk_classic_mission_with_rtl(sitl_factory):
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    report = asyncio.run(asyncio.wait_for(_square_mission(vehicle.url), 150))
    print(report)
    assert report["downloaded_items"] == 3
    assert report["finished"]
    assert report["landed_from_home_m"] < 1.5


async def _offboard_flight(url: str) -> dict:
    from mavsdk_grpc.offboard import PositionNedYaw, VelocityNedYaw

    report = {}

    def near(target, tol):
        def check(pv):
            p = pv.position
            return math.dist((p.north_m, p.east_m, p.down_m), target) < tol

        return check

    async with classic_system(url) as drone:
        await _first(drone.telemetry.health(), lambda h: h.is_armable, 30)
        await drone.action.arm()
        # As PX4's "Offboard takeoff and land": position setpoints, then a velocity land.
        await drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -3.0, 0.0))
        await drone.offboard.start()
        offboard = mavsdk_grpc.telemetry.FlightMode.OFFBOARD
        report["mode"] = await _first(drone.telemetry.flight_mode(), lambda m: m == offboard, 5)
        await _first(drone.telemetry.position_velocity_ned(), near((0, 0, -3), 0.3), 60)
        await drone.offboard.set_position_ned(PositionNedYaw(8.0, -4.0, -6.0, 90.0))
        await _first(drone.telemetry.position_velocity_ned(), near((8, -4, -6), 0.3), 60)
        report["reached"] = True
        await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 1.0, 90.0))
        await _first(drone.telemetry.in_air(), lambda a: not a, 60)
        await _first(drone.telemetry.armed(), lambda a: not a, 30)
        report["disarmed"] = True
        await drone.offboard.stop()
        return report


def test_mavsdk_classic_offboard_takeoff_goto_land(sitl_factory):
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    report = asyncio.run(asyncio.wait_for(_offboard_flight(vehicle.url), 150))
    print(report)
    assert report["reached"] and report["disarmed"]
