"""A MAVSDK mission flight re-flown from its replay log without any client, bit for bit."""

from __future__ import annotations

import asyncio
import subprocess
import sys

import pytest
from mavsdk_helpers import classic_system
from mavsdk_helpers import first as _first

from autopilot.mavlink.timeline import FlightLog
from groundstation.flight_log import read_tlog

mavsdk_grpc = pytest.importorskip("mavsdk_grpc")
from mavsdk_grpc.mission import MissionItem, MissionPlan  # noqa: E402

pytestmark = [pytest.mark.slow, pytest.mark.filterwarnings("ignore::DeprecationWarning")]

NAN = float("nan")


def _waypoint(lat: float, lon: float, alt: float) -> MissionItem:
    return MissionItem(
        lat, lon, alt, NAN, True, NAN, NAN, MissionItem.CameraAction.NONE, NAN, 1.0, NAN, NAN,
        NAN, MissionItem.VehicleAction.NONE,
    )  # fmt: skip


async def _fly_mission(url: str) -> None:
    async with classic_system(url) as drone:
        await _first(drone.telemetry.health(), lambda h: h.is_armable, 30)
        home = await _first(drone.telemetry.home(), lambda h: True, 10)
        lat, lon = home.latitude_deg, home.longitude_deg
        plan = MissionPlan(
            [_waypoint(lat + 1e-4, lon, 8.0), _waypoint(lat + 1e-4, lon + 1.5e-4, 8.0)]
        )
        await drone.mission.set_return_to_launch_after_mission(True)
        await drone.mission.upload_mission(plan)
        await drone.action.arm()
        await drone.mission.start_mission()
        await _first(drone.telemetry.in_air(), bool, 30)
        await _first(drone.telemetry.armed(), lambda a: not a, 120)


def test_mavsdk_mission_flight_replays_bit_for_bit(sitl_factory, tmp_path):
    logs = tmp_path / "logs"
    vehicle = sitl_factory(speed_factor=10.0, extra=["--log-dir", str(logs)])
    asyncio.run(asyncio.wait_for(_fly_mission(vehicle.url), 180))
    assert vehicle.stop() == 0
    (log,) = logs.glob("*.replay")
    (tlog,) = logs.glob("*.tlog")
    recorded = FlightLog(log)
    assert recorded.end_step is not None
    assert sum(len(c.datagrams) for c in recorded.calls) > 10  # MAVSDK's traffic, stepped

    out = tmp_path / "again"
    command = [sys.executable, "-m", "autopilot.vehicle.cli", "--replay", str(log)]
    done = subprocess.run(
        [*command, "--log-dir", str(out)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "tlog identical" in done.stdout
    replayed = out / tlog.name
    assert replayed.read_bytes() == tlog.read_bytes()
    flight = read_tlog(replayed, sysid=vehicle.sysid)
    assert max(-p[2] for p in flight.position_ned) > 6.0, "the mission flew, at 8 m"
