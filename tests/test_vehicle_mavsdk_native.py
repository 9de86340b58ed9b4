"""MAVSDK v4's native binding (``mavsdk``, the C++ core through ctypes) flies the vehicle:
connect with ``udpin://``, wait until healthy and armable, set and read back
MIS_TAKEOFF_ALT, arm, take off to 10 m, hold 60 s of simulated time, land and disarm.

The binding's calls block and its getters return the latest value, so the test polls;
simulated time comes from ATTITUDE_QUATERNION, as in PX4's test harness.
"""

from __future__ import annotations

import time

import pytest
from mavsdk_helpers import native_system
from mavsdk_helpers import wait_for as _wait

pytestmark = pytest.mark.slow

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, Telemetry  # noqa: E402

SPEED_FACTOR = 10.0
TAKEOFF_ALT_M = 10.0


def test_mavsdk_native_takeoff_hold_land(sitl_factory):
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    with native_system(vehicle.url) as system:
        assert system is not None and system.has_autopilot()
        telemetry = Telemetry(system)
        action = Action(system)

        def sim_s() -> float:
            return telemetry.attitude_quaternion().timestamp_us * 1e-6

        def ready() -> bool:
            h = telemetry.health()
            return h.is_armable and telemetry.health_all_ok()

        _wait(ready, 30, "health ok and armable")
        action.set_takeoff_altitude(TAKEOFF_ALT_M)
        assert action.get_takeoff_altitude() == pytest.approx(TAKEOFF_ALT_M)

        action.arm()
        _wait(telemetry.armed, 10, "armed")
        action.takeoff()
        _wait(
            lambda: abs(telemetry.position().relative_altitude_m - TAKEOFF_ALT_M) <= 0.35,
            60 / SPEED_FACTOR + 20,
            "takeoff altitude",
        )
        _wait(lambda: telemetry.flight_mode() == FlightMode.HOLD, 20, "Hold after takeoff")
        start = sim_s()
        worst = 0.0
        while sim_s() - start < 60.0:
            worst = max(worst, abs(telemetry.position().relative_altitude_m - TAKEOFF_ALT_M))
            time.sleep(0.005)
        assert worst <= 0.25

        action.land()
        _wait(lambda: not telemetry.in_air(), 60 / SPEED_FACTOR + 20, "landed")
        _wait(lambda: not telemetry.armed(), 10 / SPEED_FACTOR + 10, "auto-disarm")
        assert vehicle.alive()


def test_mavsdk_native_goto_and_rtl(sitl_factory):
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    with native_system(vehicle.url) as system:
        telemetry, action = Telemetry(system), Action(system)
        _wait(lambda: telemetry.health().is_armable and telemetry.health_all_ok(), 30, "ready")
        home = telemetry.home()
        action.set_takeoff_altitude(5.0)
        action.set_return_to_launch_altitude(12.0)
        action.arm()
        action.takeoff()
        _wait(lambda: telemetry.flight_mode() == FlightMode.HOLD, 30, "Hold after takeoff")

        action.set_current_speed(3.0)
        lat = home.latitude_deg - 25.0 / 111_195.0  # 25 m south
        action.goto_location(lat, home.longitude_deg, home.absolute_altitude_m + 7.0, float("nan"))

        def arrived() -> bool:
            p = telemetry.position_velocity_ned().position
            return abs(p.north_m + 25.0) < 1.0 and abs(p.down_m + 7.0) < 0.5

        _wait(arrived, 60, "goto target")
        assert telemetry.flight_mode() == FlightMode.HOLD

        action.return_to_launch()
        _wait(lambda: telemetry.flight_mode() == FlightMode.RETURN_TO_LAUNCH, 5, "RTL mode")
        _wait(lambda: not telemetry.armed(), 60, "landed at home and disarmed")
        p = telemetry.position_velocity_ned().position
        assert (p.north_m**2 + p.east_m**2) ** 0.5 < 1.5
