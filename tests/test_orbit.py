"""DO_ORBIT as PX4 flies it: POSCTL.ORBIT, round a centre at a radius, speed, height and
heading asked for, ORBIT_EXECUTION_STATUS streamed; refusals; MAVSDK's ``do_orbit``."""

from __future__ import annotations

import asyncio
import itertools
import math

import numpy as np
import pytest
from gcs_runner import run_gcs
from mavlink_helpers import gcs_client, take_off
from mavsdk_helpers import SimClock, classic_system, classic_take_off
from mavsdk_helpers import first as _first

from groundstation.mavlink_client import MavlinkClient, mavlink

pytestmark = pytest.mark.slow

M_PER_DEG_LAT = 111_195.0


def _orbit(client, radius, speed, yaw_behaviour, lat_e7, lon_e7, alt_amsl):
    return client.command_int(
        mavlink.MAV_CMD_DO_ORBIT,
        mavlink.MAV_FRAME_GLOBAL,
        [radius, speed, yaw_behaviour, math.nan],
        lat_e7,
        lon_e7,
        alt_amsl,
    )


def _track(client: MavlinkClient, seconds: float, center_ne) -> list[tuple]:
    """(time s, radius m, height m, angle rad, yaw error to the centre rad or NaN, speed
    m/s) of every LOCAL_POSITION_NED (asked for at 10 Hz) over ``seconds`` of vehicle
    time."""
    client.command(
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e5
    )
    client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 1e5)
    out = []
    end = client.sim_s + seconds
    att = None
    while client.sim_s < end:
        m = client.recv(["LOCAL_POSITION_NED", "ATTITUDE"], 2.0)
        if m is None:
            continue
        if m.get_type() == "ATTITUDE":
            att = m
            continue
        # The heading of nearly the same moment (0.2 s: under 3 deg of bearing at 2 m/s
        # round 8 m), NaN if none: the two streams reach a busy client apart.
        fresh = att is not None and abs(att.time_boot_ms - m.time_boot_ms) <= 200
        dn, de = m.x - center_ne[0], m.y - center_ne[1]
        to_center = math.atan2(-de, -dn)
        yaw_err = (att.yaw - to_center + math.pi) % (2 * math.pi) - math.pi if fresh else math.nan
        out.append(
            (
                m.time_boot_ms * 1e-3,
                math.hypot(dn, de),
                -m.z,
                math.atan2(de, dn),
                yaw_err,
                math.hypot(m.vx, m.vy),
            )
        )
    return out


def _turned(track: list[tuple]) -> float:
    """Angle (rad) swept round the centre over ``track``; positive clockwise from above."""
    return sum(
        (b[3] - a[3] + math.pi) % (2 * math.pi) - math.pi for a, b in itertools.pairwise(track)
    )


def test_orbit_refused_on_the_ground_and_with_a_bad_yaw_behaviour(sitl_factory):
    vehicle = sitl_factory(speed_factor=50.0)
    client = gcs_client(vehicle)
    try:
        assert client.wait_armable(30.0) is not None
        nan = math.nan
        ack = _orbit(client, 5.0, 1.0, nan, 0, 0, nan)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        assert client.recv("STATUSTEXT", 1.0, lambda m: m.text == "Orbit denied: not flying")
        take_off(client, 5.0)
        ack = _orbit(client, 5.0, 1.0, 7.0, 0, 0, nan)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        hb = client.wait_heartbeat(lambda m: True)
        assert ((hb.custom_mode >> 16) & 0xFF, hb.custom_mode >> 24) == (4, 3)  # still Hold
    finally:
        client.close()


def test_orbit_flies_round_the_centre_facing_it_then_hold_stops_it(sitl_factory):
    # Speed factor 10: each stream still reaches the client at 5 Hz of vehicle time under
    # the 50 Hz wall-clock cap, often enough to pair a heading with a position.
    vehicle = sitl_factory(speed_factor=10.0)
    client = gcs_client(vehicle)
    try:
        take_off(client, 10.0)
        gp = client.recv("GLOBAL_POSITION_INT", 5.0)
        home_alt = gp.alt * 1e-3 - gp.relative_alt * 1e-3
        # Centre 12 m north of the vehicle, radius 8 m clockwise at 2 m/s, 15 m above home,
        # altitude AMSL in a relative frame as MAVSDK sends it.
        lat_e7 = gp.lat + round(12.0 / M_PER_DEG_LAT * 1e7)
        lp = client.recv("LOCAL_POSITION_NED", 5.0)
        center = (lp.x + 12.0, lp.y)
        ack = client.command_int(
            mavlink.MAV_CMD_DO_ORBIT,
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
            [8.0, 2.0, 0.0, math.nan],
            lat_e7,
            gp.lon,
            home_alt + 15.0,
        )
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        hb = client.wait_heartbeat(lambda m: (m.custom_mode >> 16) & 0xFF == 3)
        assert hb.custom_mode >> 24 == 1  # PX4's POSCTL.ORBIT
        status = client.recv("ORBIT_EXECUTION_STATUS", 5.0)
        assert status is not None and status.radius == pytest.approx(8.0)
        assert status.z == pytest.approx(home_alt + 15.0, abs=0.01)
        assert status.x == pytest.approx(lat_e7, abs=2)
        client.wait_sim(15.0)  # out to the circle (4 m), up 5 m, up to speed
        track = _track(client, 30.0, center)  # more than one lap: 2 pi 8 / 2 = 25 s
        radii = [t[1] for t in track]
        # 7.98-8.29 m measured: the centripetal feed-forward keeps it on the circle.
        assert max(abs(r - 8.0) for r in radii) < 0.4, (min(radii), max(radii))
        assert max(abs(t[2] - 15.0) for t in track) < 0.3
        # Nose on the centre within 0.5-3 deg measured, most of it the up to 0.2 s between
        # the paired heading and position (3 deg of bearing at 0.25 rad/s).
        yaw_errors = [abs(t[4]) for t in track if math.isfinite(t[4])]
        assert len(yaw_errors) > 10 and max(yaw_errors) < math.radians(8.0)
        speeds = [t[5] for t in track]
        assert sum(speeds) / len(speeds) == pytest.approx(2.0, abs=0.2)
        # Clockwise seen from above: the angle from north grows.
        turned = _turned(track)
        assert turned > 2 * math.pi
        # Hold stops it where it is.
        assert client.set_mode(4, 3).result == mavlink.MAV_RESULT_ACCEPTED
        client.wait_sim(8.0)
        lp = client.recv("LOCAL_POSITION_NED", 2.0)
        assert math.hypot(lp.vx, lp.vy) < 0.2
        assert client.recv("ORBIT_EXECUTION_STATUS", 1.0) is None
    finally:
        client.close()


def test_orbit_anticlockwise_with_a_negative_radius_here(sitl_factory):
    vehicle = sitl_factory(speed_factor=10.0)
    client = gcs_client(vehicle)
    try:
        take_off(client, 6.0)
        lp = client.recv("LOCAL_POSITION_NED", 5.0)
        nan = math.nan
        # No centre (COMMAND_INT 0/0): round where the vehicle is, at its height.
        assert _orbit(client, -4.0, 1.5, 1.0, 0, 0, nan).result == mavlink.MAV_RESULT_ACCEPTED
        yaw0 = client.last["ATTITUDE"].yaw
        client.wait_sim(10.0)
        track = _track(client, 15.0, (lp.x, lp.y))
        assert max(abs(t[1] - 4.0) for t in track) < 0.5
        assert max(abs(t[2] - 6.0) for t in track) < 0.3
        turned = _turned(track)
        assert turned < -math.pi  # anticlockwise
        yaw = client.last["ATTITUDE"].yaw  # yaw behaviour 1: the heading it had
        assert abs((yaw - yaw0 + math.pi) % (2 * math.pi) - math.pi) < math.radians(5.0)
    finally:
        client.close()


def test_gcs_orbit_command(sitl_factory):
    vehicle = sitl_factory(speed_factor=50.0)
    client = gcs_client(vehicle)
    try:
        assert client.wait_armable(30.0) is not None
        out = run_gcs(vehicle.instance, "orbit", "5")
        assert out.returncode == 1 and "not flying" in out.stderr, out.stderr
        take_off(client, 5.0)
        out = run_gcs(
            vehicle.instance, "orbit", "5", "--speed", "1.5", "--direction", "ccw",
            "--center", "10", "0", "--up", "8",
        )  # fmt: skip
        assert out.returncode == 0, out.stderr
        status = client.recv("ORBIT_EXECUTION_STATUS", 5.0)
        assert status is not None and status.radius == pytest.approx(-5.0)
        client.wait_sim(20.0)
        lp = client.recv("LOCAL_POSITION_NED", 2.0)
        assert math.hypot(lp.x - 10.0, lp.y) == pytest.approx(5.0, abs=0.6)
        assert -lp.z == pytest.approx(8.0, abs=0.3)
    finally:
        client.close()


mavsdk_grpc = pytest.importorskip("mavsdk_grpc")


async def _mavsdk_orbit(url: str) -> dict:
    from mavsdk_grpc.action import OrbitYawBehavior

    report = {}
    async with classic_system(url) as drone:
        clock = SimClock(drone)
        try:
            await classic_take_off(drone, 5.0)
            hold = mavsdk_grpc.telemetry.FlightMode.HOLD
            here = await _first(drone.telemetry.position(), lambda p: True, 5)
            # What MAVSDK-Python's examples/do_orbit.py sends: an AMSL altitude.
            await drone.action.do_orbit(
                radius_m=5.0,
                velocity_ms=1.5,
                yaw_behavior=OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER,
                latitude_deg=here.latitude_deg + 10.0 / M_PER_DEG_LAT,
                longitude_deg=here.longitude_deg,
                absolute_altitude_m=here.absolute_altitude_m + 3.0,
            )
            report["mode"] = await _first(drone.telemetry.flight_mode(), lambda m: m != hold, 10)
            start = clock.now_s
            worst = 0.0
            async for p in drone.telemetry.position():
                if clock.now_s - start < 15.0:
                    continue
                north = (p.latitude_deg - here.latitude_deg) * M_PER_DEG_LAT - 10.0
                east = (
                    (p.longitude_deg - here.longitude_deg)
                    * M_PER_DEG_LAT
                    * math.cos(math.radians(here.latitude_deg))
                )
                worst = max(worst, abs(math.hypot(north, east) - 5.0))
                report["height_m"] = p.relative_altitude_m
                if clock.now_s - start > 35.0:
                    break
            report["worst_radius_error_m"] = worst
            await drone.action.return_to_launch()
            return report
        finally:
            clock.cancel()


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_mavsdk_classic_do_orbit_as_its_example_sends_it(sitl_factory):
    vehicle = sitl_factory(speed_factor=10.0)
    report = asyncio.run(asyncio.wait_for(_mavsdk_orbit(vehicle.url), 120))
    print(report)
    assert report["mode"] == mavsdk_grpc.telemetry.FlightMode.POSCTL  # MAVSDK's name for it
    assert report["worst_radius_error_m"] < 0.6
    assert report["height_m"] == pytest.approx(8.0, abs=0.3)


def test_orbit_parameters_resolved_as_px4_limits_them():
    from autopilot.flight_tasks.orbit import known_yaw_behaviour, resolve_orbit
    from autopilot.params.definitions import default_registry

    params = default_registry()
    nan, here = math.nan, np.zeros(2)
    plan = resolve_orbit(params, None, 0.5, 5.0, nan, None, None, 0.3, -10.0, here)
    assert plan.radius == 1.0  # the smallest radius
    assert plan.speed == pytest.approx(math.sqrt(2.0))  # 2 m/s^2 round 1 m
    assert plan.down == -10.0 and plan.yaw == 0 and plan.initial_heading == 0.3
    wide = resolve_orbit(params, None, -100.0, 30.0, 3.0, here + 5, -8.0, 0.0, -10.0, here)
    assert wide.speed == pytest.approx(-12.0)  # MPC_XY_VEL_MAX, anticlockwise
    assert list(wide.center_ne) == [5.0, 5.0] and wide.yaw == 3
    # NaN radius and speed keep the orbit under way's; its direction too.
    kept = resolve_orbit(params, wide, nan, nan, nan, None, None, 0.0, -3.0, here)
    assert (kept.radius, kept.speed, kept.down) == (100.0, wide.speed, -8.0)
    assert known_yaw_behaviour(nan) and known_yaw_behaviour(4.0)
    assert not known_yaw_behaviour(5.0)
