"""Failure injection, geofence and low battery through MAVSDK, as PX4's
``test_multicopter_failure_injection`` / ``_failsafe`` / ``_rtl_with_geofence`` use them.

- Failure injection is refused while SYS_FAILURE_EN is 0 (MAVSDK reads the parameter and
  answers ``Disabled``); with it set, a motor switched off brings the vehicle down, and the
  GPS switched off makes it land by itself (PX4's "Land on GPS lost").
- A geofence uploaded with the Geofence plugin (an inclusion polygon), GF_ACTION 3: flying
  out of it makes the vehicle return and land at home.
- A battery failure at the critical level with COM_LOW_BAT_ACT 3 makes it return.

The classic API (``mavsdk_grpc``) flies all of them; the native v4 binding (``mavsdk``)
flies the failure injection case. MAVSDK's failure plugin reads SYS_FAILURE_EN once, when it
starts, and (in the versions here) does not hear a later change, so the vehicles that are to
accept failures start with it set in their parameter file, as a SITL user would do.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time

import pytest
from mavsdk_helpers import classic_system, classic_take_off, native_system
from mavsdk_helpers import first as _first
from mavsdk_helpers import wait_for as _wait

pytestmark = pytest.mark.slow

SPEED_FACTOR = 10.0
M_PER_DEG = 111_195.0


@contextlib.asynccontextmanager
async def _classic(url: str):
    """A connected classic-API ``System`` and the status texts it receives."""
    texts: list[str] = []
    async with classic_system(url) as drone:

        async def collect():
            async for t in drone.telemetry.status_text():
                texts.append(t.text)

        task = asyncio.ensure_future(collect())
        try:
            yield drone, texts
        finally:
            task.cancel()


def _params_file(tmp_path, **values) -> list[str]:
    """``--params`` arguments for a vehicle started with these parameter values."""
    path = tmp_path / "safety.params"
    path.write_text("".join(f"{name} {value}\n" for name, value in values.items()))
    return ["--params", str(path)]


async def _refused_when_disabled(url: str) -> dict:
    from mavsdk_grpc.failure import FailureError, FailureType, FailureUnit

    report: dict = {}
    async with _classic(url) as (drone, texts):
        await classic_take_off(drone, 10.0)
        try:
            await drone.failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 1)
            report["result"] = "SUCCESS"
        except FailureError as e:
            report["result"] = e._result.result.name
        await drone.action.return_to_launch()
        await _first(drone.telemetry.armed(), lambda a: not a, 120)
        report["landed_normally"] = True
        report["texts"] = list(texts)
    return report


def test_mavsdk_classic_failure_injection_refused_when_disabled(sitl_factory):
    """PX4's "Failure Injection - Reject mid-air when it is disabled"."""
    pytest.importorskip("mavsdk_grpc")
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    report = asyncio.run(asyncio.wait_for(_refused_when_disabled(vehicle.url), 180))
    print(report)
    # DISABLED: MAVSDK read SYS_FAILURE_EN = 0 and refused itself; DENIED: it had not read
    # the parameter yet (it then tries anyway, as PX4's MAVSDK does) and the vehicle refused.
    assert report["result"] in ("DISABLED", "DENIED")
    assert report["landed_normally"]
    assert not any("Failure injected" in t for t in report["texts"])


async def _motor_off(url: str) -> dict:
    from mavsdk_grpc.failure import FailureType, FailureUnit

    report: dict = {}
    async with _classic(url) as (drone, texts):
        await classic_take_off(drone, 10.0)
        await drone.failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 1)
        down = await _first(drone.telemetry.position(), lambda p: p.relative_altitude_m < 1.0, 30)
        report["fell"] = down is not None
        await asyncio.sleep(0.5)
        report["texts"] = list(texts)
    return report


def test_mavsdk_classic_motor_off_brings_it_down(sitl_factory, tmp_path):
    pytest.importorskip("mavsdk_grpc")
    extra = _params_file(tmp_path, SYS_FAILURE_EN=1)
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR, extra=extra)
    report = asyncio.run(asyncio.wait_for(_motor_off(vehicle.url), 180))
    print(report)
    assert report["fell"]
    assert any("Failure injected: motor 1 off" in t for t in report["texts"])
    assert any("Attitude failure detected" in t for t in report["texts"])


async def _gps_lost(url: str) -> dict:
    from mavsdk_grpc.failure import FailureType, FailureUnit
    from mavsdk_grpc.telemetry import FlightMode

    report: dict = {}
    async with _classic(url) as (drone, texts):
        await classic_take_off(drone, 8.0)
        await drone.failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
        mode = await _first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.LAND, 20)
        report["mode"] = mode.name if mode else None
        await _first(drone.telemetry.in_air(), lambda a: not a, 90)
        await _first(drone.telemetry.armed(), lambda a: not a, 30)
        report["disarmed"] = True
        report["texts"] = list(texts)
    return report


def test_mavsdk_classic_gps_off_lands(sitl_factory, tmp_path):
    """PX4's "Land on GPS lost"."""
    pytest.importorskip("mavsdk_grpc")
    extra = _params_file(tmp_path, SYS_FAILURE_EN=1)
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR, extra=extra)
    report = asyncio.run(asyncio.wait_for(_gps_lost(vehicle.url), 180))
    print(report)
    assert report["mode"] == "LAND" and report["disarmed"]
    assert any("Position estimate lost" in t for t in report["texts"])


async def _geofence_breach(url: str) -> dict:
    from mavsdk_grpc.geofence import FenceType, GeofenceData, Point, Polygon
    from mavsdk_grpc.telemetry import FlightMode

    report: dict = {}
    async with _classic(url) as (drone, texts):
        await _first(drone.telemetry.health(), lambda h: h.is_armable, 30)
        home = await _first(drone.telemetry.home(), lambda h: True, 10)
        lat0, lon0 = home.latitude_deg, home.longitude_deg
        m_lon = M_PER_DEG * math.cos(math.radians(lat0))
        corners = [(-15, -15), (-15, 15), (15, 15), (15, -15)]  # a 30 m square about home
        fence = Polygon(
            [Point(lat0 + n / M_PER_DEG, lon0 + e / m_lon) for n, e in corners],
            FenceType.INCLUSION,
        )
        await drone.geofence.upload_geofence(GeofenceData([fence], []))
        await drone.param.set_param_int("GF_ACTION", 3)
        await drone.action.set_return_to_launch_altitude(10.0)
        await classic_take_off(drone, 6.0)
        await drone.action.goto_location(
            lat0 + 40 / M_PER_DEG, lon0, home.absolute_altitude_m + 6, 0
        )
        rtl = FlightMode.RETURN_TO_LAUNCH
        report["rtl"] = await _first(drone.telemetry.flight_mode(), lambda m: m == rtl, 30)
        pv = await _first(drone.telemetry.position_velocity_ned(), lambda pv: True, 5)
        report["north_at_breach_m"] = pv.position.north_m
        await _first(drone.telemetry.armed(), lambda a: not a, 120)
        pv = await _first(drone.telemetry.position_velocity_ned(), lambda pv: True, 5)
        report["landed_from_home_m"] = math.hypot(pv.position.north_m, pv.position.east_m)
        report["texts"] = list(texts)
    return report


def test_mavsdk_classic_geofence_breach_returns(sitl_factory):
    pytest.importorskip("mavsdk_grpc")
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    report = asyncio.run(asyncio.wait_for(_geofence_breach(vehicle.url), 240))
    print(report)
    assert report["rtl"] is not None
    assert 14.0 < report["north_at_breach_m"] < 25.0  # turned back near the fence, not at 40 m
    assert any("Geofence boundary breached: returning" in t for t in report["texts"])
    assert report["landed_from_home_m"] < 1.5


async def _low_battery(url: str) -> dict:
    from mavsdk_grpc.failure import FailureType, FailureUnit
    from mavsdk_grpc.telemetry import FlightMode

    report: dict = {}
    async with _classic(url) as (drone, texts):
        await drone.param.set_param_int("COM_LOW_BAT_ACT", 3)
        await drone.action.set_return_to_launch_altitude(8.0)
        await classic_take_off(drone, 5.0)
        await drone.failure.inject(FailureUnit.SYSTEM_BATTERY, FailureType.WRONG, 0)
        rtl = FlightMode.RETURN_TO_LAUNCH
        report["rtl"] = await _first(drone.telemetry.flight_mode(), lambda m: m == rtl, 20)
        battery = await _first(drone.telemetry.battery(), lambda b: True, 10)
        report["remaining_pct"] = battery.remaining_percent
        await _first(drone.telemetry.armed(), lambda a: not a, 90)
        report["texts"] = list(texts)
    return report


def test_mavsdk_classic_critical_battery_returns(sitl_factory, tmp_path):
    pytest.importorskip("mavsdk_grpc")
    extra = _params_file(tmp_path, SYS_FAILURE_EN=1)
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR, extra=extra)
    report = asyncio.run(asyncio.wait_for(_low_battery(vehicle.url), 180))
    print(report)
    assert report["rtl"] is not None
    assert report["remaining_pct"] <= 7.0  # BAT_CRIT_THR 0.07
    assert any("battery critical" in t for t in report["texts"])


def test_mavsdk_native_failure_injection(sitl_factory):
    pytest.importorskip("mavsdk")
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.failure import (
        Failure,
        FailureError,
        FailureResult,
        FailureType,
        FailureUnit,
    )
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import FlightMode, Telemetry

    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    with native_system(vehicle.url) as system:
        telemetry, action = Telemetry(system), Action(system)
        failure, param = Failure(system), Param(system)
        _wait(lambda: telemetry.health().is_armable and telemetry.health_all_ok(), 30, "ready")
        with pytest.raises(FailureError) as refused:
            failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
        assert refused.value.result == FailureResult.DISABLED

        # Enabled: a failure plugin started from now on reads the new value.
        param.set_param_int("SYS_FAILURE_EN", 1)
        failure = Failure(system)
        action.set_takeoff_altitude(6.0)
        action.arm()
        action.takeoff()
        _wait(lambda: telemetry.flight_mode() == FlightMode.HOLD, 60, "Hold after takeoff")
        _wait(lambda: telemetry.position().relative_altitude_m > 5.5, 30, "6 m")
        time.sleep(0.3)
        assert failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0) == FailureResult.SUCCESS
        _wait(lambda: telemetry.flight_mode() == FlightMode.LAND, 20, "failsafe land")
        _wait(lambda: not telemetry.armed(), 90, "landed and disarmed")
        assert failure.inject(FailureUnit.SENSOR_GPS, FailureType.OK, 0) == FailureResult.SUCCESS
        _wait(lambda: telemetry.gps_info().fix_type.value >= 3, 10, "GPS back")
