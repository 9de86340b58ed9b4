"""Helpers the MAVSDK classic-API (``mavsdk_grpc``) tests share."""

from __future__ import annotations

import asyncio
import contextlib
import socket
import time

import pytest


def free_tcp_port() -> int:
    """A free local TCP port, for a test's own mavsdk_server."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def first(stream, predicate, timeout_s: float):
    """The first item of ``stream`` that satisfies ``predicate``, within ``timeout_s``."""

    async def scan():
        async for item in stream:
            if predicate(item):
                return item
        return None

    return await asyncio.wait_for(scan(), timeout_s)


class SimClock:
    """Vehicle time in seconds, from the attitude stream (ATTITUDE_QUATERNION.time_boot_ms,
    as PX4's test harness keeps time)."""

    def __init__(self, drone) -> None:
        self.now_s = 0.0
        self._task = asyncio.ensure_future(self._follow(drone))

    async def _follow(self, drone) -> None:
        async for q in drone.telemetry.attitude_quaternion():
            self.now_s = q.timestamp_us * 1e-6

    async def wait_until(self, t_s: float) -> None:
        while self.now_s < t_s:
            await asyncio.sleep(0.01)

    async def sleep(self, sim_s: float) -> None:
        await self.wait_until(self.now_s + sim_s)

    def cancel(self) -> None:
        self._task.cancel()


def wait_for(predicate, wall_timeout_s: float, what: str, poll_s: float = 0.01):
    """Poll ``predicate`` (for the native binding's blocking API) until it returns a true
    value, which is returned; AssertionError naming ``what`` after ``wall_timeout_s``."""
    deadline = time.monotonic() + wall_timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(poll_s)
    raise AssertionError(f"timed out waiting for {what}")


@contextlib.asynccontextmanager
async def classic_system(url: str):
    """A classic-API (``mavsdk_grpc``) ``System`` with its own mavsdk_server, connected to
    the vehicle at ``url``; the server stops on exit (the test is skipped without
    mavsdk_grpc)."""
    mavsdk_grpc = pytest.importorskip("mavsdk_grpc")

    drone = mavsdk_grpc.System(port=free_tcp_port())
    try:
        await drone.connect(system_address=url)
        await first(drone.core.connection_state(), lambda s: s.is_connected, 30)
        yield drone
    finally:
        drone._stop_mavsdk_server()


@contextlib.contextmanager
def native_system(url: str):
    """The autopilot at ``url`` through MAVSDK's native binding (``mavsdk``), connected
    as a ground station; the core is destroyed on exit (skipped without ``mavsdk``)."""
    mavsdk = pytest.importorskip("mavsdk")
    config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    sdk = mavsdk.Mavsdk(config)
    try:
        assert sdk.add_any_connection(url) == mavsdk.ConnectionResult.SUCCESS
        system = sdk.first_autopilot(20.0)
        assert system is not None, f"no autopilot at {url}"
        yield system
    finally:
        sdk.destroy()


async def classic_take_off(drone, height: float) -> None:
    """Classic API: wait until armable, take off to ``height`` (m above home), and wait
    for Hold and the height (within 0.5 m)."""
    from mavsdk_grpc.telemetry import FlightMode

    await first(drone.telemetry.health(), lambda h: h.is_armable, 30)
    await drone.action.set_takeoff_altitude(height)
    await drone.action.arm()
    await drone.action.takeoff()
    await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.HOLD, 60)
    await first(drone.telemetry.position(), lambda p: p.relative_altitude_m > height - 0.5, 30)
