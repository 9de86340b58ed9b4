"""AUTO.FOLLOW_TARGET on a vehicle without a camera is PX4's follow-me: it follows the
FOLLOW_TARGET positions a ground station sends (MAVSDK's follow_me plugin), at
FLW_TGT_DST and FLW_TGT_FA from the target, FLW_TGT_HT above home, nose on the target."""

from __future__ import annotations

import asyncio
import math

import pytest
from mavlink_helpers import gcs_client, take_off
from mavsdk_helpers import SimClock, classic_system, classic_take_off
from mavsdk_helpers import first as _first
from vehicle_time import within

from groundstation.mavlink_client import mavlink

pytestmark = pytest.mark.slow

M_PER_DEG_LAT = 111_195.0


class _Target:
    """A person walking from ``start_ne`` (m from home) at ``velocity_ne`` (m/s)."""

    def __init__(self, client, home, start_ne, velocity_ne, t0):
        self.client, self.home = client, home
        self.start, self.velocity, self.t0 = start_ne, velocity_ne, t0

    def position(self, t: float) -> tuple[float, float]:
        dt = t - self.t0
        return self.start[0] + self.velocity[0] * dt, self.start[1] + self.velocity[1] * dt

    def send(self, t: float) -> None:
        n, e = self.position(t)
        lat = self.home.latitude * 1e-7 + n / M_PER_DEG_LAT
        lon = self.home.longitude * 1e-7 + e / (
            M_PER_DEG_LAT * math.cos(math.radians(self.home.latitude * 1e-7))
        )
        self.client.conn.mav.follow_target_send(
            int(t * 1e3), 1 | 2, int(lat * 1e7), int(lon * 1e7), self.home.altitude * 1e-3,
            [self.velocity[0], self.velocity[1], 0.0], [0.0] * 3, [1.0, 0, 0, 0], [0.0] * 3,
            [0.0] * 3, 0,
        )  # fmt: skip


def _fly_with(client, target: _Target, seconds: float) -> list[tuple]:
    """Send the target's position every 0.2 s of vehicle time for ``seconds``; returns
    (t, vehicle north, east, height, yaw) of each LOCAL_POSITION_NED."""
    out, next_send = [], 0.0
    end = client.sim_s + seconds
    while client.sim_s < end:
        if client.sim_s >= next_send:
            target.send(client.sim_s)
            next_send = client.sim_s + 0.2
        m = client.recv("LOCAL_POSITION_NED", 0.05)
        att = client.last.get("ATTITUDE")
        # Each position at its own time; the heading of the attitude nearest it (at a high
        # speed factor the two streams, capped in wall rate, reach the client apart).
        if m is not None and att is not None and abs(att.time_boot_ms - m.time_boot_ms) <= 1000:
            out.append((m.time_boot_ms * 1e-3, m.x, m.y, -m.z, att.yaw))
    return out


def test_follow_me_follows_a_walking_target_and_holds_when_it_is_lost(sitl_factory):
    vehicle = sitl_factory(speed_factor=20.0)
    client = gcs_client(vehicle)
    try:
        assert client.wait_armable(30.0) is not None
        assert client.set_mode(4, 8).result == mavlink.MAV_RESULT_DENIED  # on the ground
        assert client.recv("STATUSTEXT", 1.0, lambda m: m.text == "Follow-me denied: not flying")
        for name, value in (("FLW_TGT_DST", 4.0), ("FLW_TGT_HT", 10.0), ("FLW_TGT_FA", 180.0)):
            client.param_set(name, value, mavlink.MAV_PARAM_TYPE_REAL32)
        take_off(client, 5.0)
        home = client.recv("HOME_POSITION", 10.0)
        if home is None:
            client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
            home = client.recv("HOME_POSITION", 5.0)
        assert client.set_mode(4, 8).result == mavlink.MAV_RESULT_ACCEPTED
        hb = client.wait_heartbeat(lambda m: (m.custom_mode >> 24) == 8)
        assert hb is not None
        # A target standing 20 m north: the vehicle stops 4 m short, on its own side,
        # 10 m above home, facing north.
        standing = _Target(client, home, (20.0, 0.0), (0.0, 0.0), client.sim_s)
        track = _fly_with(client, standing, 20.0)
        _, n, e, h, yaw = track[-1]
        assert math.hypot(n - 16.0, e) < 0.5, track[-1]
        assert h == pytest.approx(10.0, abs=0.3)
        assert abs(yaw) < math.radians(10.0)
        # It walks east at 1.5 m/s: the vehicle keeps 4 m behind it (FLW_TGT_FA 180).
        walking = _Target(client, home, (20.0, 0.0), (0.0, 1.5), client.sim_s)
        track = _fly_with(client, walking, 20.0)
        t, n, e, h, yaw = track[-1]
        tn, te = walking.position(t)
        assert math.hypot(n - tn, e - (te - 4.0)) < 1.0, (track[-1], (tn, te))
        assert abs((yaw - math.pi / 2 + math.pi) % (2 * math.pi) - math.pi) < math.radians(15)
        # It stops sending: TARGET_TIMEOUT_S of wall clock (60 s of vehicle time) later,
        # the vehicle says so and holds.
        lost = within(client, "STATUSTEXT", 80.0, lambda m: "target lost" in m.text)
        assert lost is not None and lost.text == "Follow-me: target lost, holding"
        client.wait_sim(6.0)
        lp = client.recv("LOCAL_POSITION_NED", 2.0)
        assert math.hypot(lp.vx, lp.vy) < 0.3
        hb = client.wait_heartbeat(lambda m: True)
        assert (hb.custom_mode >> 24) == 8  # still in follow-me, as PX4
    finally:
        client.close()


mavsdk_grpc = pytest.importorskip("mavsdk_grpc")


async def _mavsdk_follow_me(url: str) -> dict:
    from mavsdk_grpc.follow_me import Config, TargetLocation

    report = {}
    async with classic_system(url) as drone:
        clock = SimClock(drone)
        try:
            await drone.follow_me.set_config(
                Config(8.0, 3.0, 0.1, Config.FollowAltitudeMode.CONSTANT, 5.0, 180.0)
            )
            await classic_take_off(drone, 2.5)
            hold = mavsdk_grpc.telemetry.FlightMode.HOLD
            home = await _first(drone.telemetry.home(), lambda h: True, 10)
            await drone.follow_me.start()
            report["mode"] = await _first(drone.telemetry.flight_mode(), lambda m: m != hold, 10)
            lat = home.latitude_deg + 15.0 / M_PER_DEG_LAT
            target = TargetLocation(lat, home.longitude_deg, home.absolute_altitude_m, 0, 0, 0)
            start = clock.now_s
            async for p in drone.telemetry.position():
                await drone.follow_me.set_target_location(target)
                report["north_m"] = (p.latitude_deg - home.latitude_deg) * M_PER_DEG_LAT
                report["height_m"] = p.relative_altitude_m
                if clock.now_s - start > 25.0:
                    break
            await drone.follow_me.stop()
            report["mode_after"] = await _first(
                drone.telemetry.flight_mode(), lambda m: m == hold, 10
            )
            return report
        finally:
            clock.cancel()


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_mavsdk_classic_follow_me_without_a_camera(sitl_factory):
    vehicle = sitl_factory(speed_factor=10.0)
    report = asyncio.run(asyncio.wait_for(_mavsdk_follow_me(vehicle.url), 120))
    print(report)
    assert report["mode"] == mavsdk_grpc.telemetry.FlightMode.FOLLOW_ME
    assert report["north_m"] == pytest.approx(12.0, abs=0.5)  # 3 m short of the target
    assert report["height_m"] == pytest.approx(8.0, abs=0.3)
    assert report["mode_after"] == mavsdk_grpc.telemetry.FlightMode.HOLD
