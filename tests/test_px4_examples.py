"""What PX4's MAVSDK and MAVProxy examples found, each answered as PX4 SITL answers it.

- ``telemetry.set_rate_imu(200)`` gives 200 Hz of HIGHRES_IMU in the vehicle's time (and so
  does any stream up to the MAVLink task's 250 Hz): the MAVLink task runs as fast as the
  fastest stream asked for, and a rate a client asks for is not capped on the wall clock;
  at the default rates the task stays at 50 Hz.
- ``wind`` (WIND_COV: the simulated world's wind, ground truth where PX4 estimates it),
  ``distance_sensor`` (a downward rangefinder as PX4 SITL's lidar), ``raw_imu`` (RAW_IMU,
  which PX4 does not send, in ArduPilot's units), ``gps_global_origin`` (on request) answer;
  ``actuator_control_target`` is refused at once, as by PX4 v1.14+, which no longer has
  the ACTUATOR_CONTROL_TARGET stream.
- AUTOPILOT_VERSION carries the firmware's git hash as PX4 lays it out.
- NAV_TAKEOFF to an altitude below home + MIS_TAKEOFF_ALT (MAVProxy's ``takeoff 5`` is
  5 m AMSL, far below the home at 488 m) climbs to the minimum with PX4's "Using minimum
  takeoff altitude" warning.
- Follow-me (mode AUTO.FOLLOW_TARGET without a camera) is announced as follow-me.
"""

from __future__ import annotations

import asyncio
import math
import string
import subprocess
import sys

import numpy as np
import pytest
from mavlink_helpers import gcs_client, take_off
from mavsdk_helpers import classic_system, classic_take_off, first, native_system, wait_for
from pymavlink import mavutil

from autopilot.mavlink import telemetry
from autopilot.services.vehicle_link import SoftwareVersion
from autopilot.vehicle.process import MAVLINK_HZ, PACE_EVERY, mavlink_rate_for
from autopilot.vehicle.scheduler import LockstepScheduler
from autopilot.vehicle.topics import PublishedTopics
from autopilot.vehicle.vehicle import Vehicle
from autopilot.vehicle.version import software_version
from groundstation.mavlink_client import MavlinkClient, mavlink
from groundstation.pytest_plugin import start_vehicle
from sim.disturbance import DisturbanceParams
from sim.sensors import ORIENTATION_DOWN, Rangefinder, RangefinderParams

HIGH_RATE_HZ = 200.0
#: PX4 SITL's home altitude (m AMSL) and default MIS_TAKEOFF_ALT (m).
HOME_ALT_M = 488.0
MIS_TAKEOFF_ALT_M = 2.5


class _NullFile:
    def write(self, _data: bytes) -> None:
        pass


def _mav() -> mavlink.MAVLink:
    return mavlink.MAVLink(_NullFile(), srcSystem=1, srcComponent=1)


def _rate_hz(timestamps_s: list[float]) -> float:
    """Messages per second of the vehicle's time, from their own time stamps."""
    assert len(set(timestamps_s)) == len(timestamps_s), "a sample was sent twice"
    return (len(timestamps_s) - 1) / (timestamps_s[-1] - timestamps_s[0])


# -- rates ------------------------------------------------------------------------------------


def test_a_requested_rate_above_the_tick_rate_holds_in_the_vehicles_time():
    """HIGHRES_IMU asked at 200 Hz on ticks of the fastest MAVLink rate, the vehicle at
    speed factor 10: 200 a simulated second, while a default 50 Hz stream stays capped
    at 50 a wall second."""
    table = telemetry.StreamTable(telemetry.ONBOARD_RATES)
    assert table.set_interval(mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, 1e6 / HIGH_RATE_HZ)
    tick_hz = mavlink_rate_for(table.shortest_interval_s)
    assert tick_hz == 250.0
    sent: dict[str, int] = {}
    for k in range(int(2 * tick_hz)):  # 2 s of the vehicle's time, 0.2 s of wall time
        sim_s = k / tick_hz
        for name in table.due(sim_s, sim_s / 10.0):
            sent[name] = sent.get(name, 0) + 1
    assert sent["HIGHRES_IMU"] == pytest.approx(2 * HIGH_RATE_HZ, abs=1)
    assert sent["ATTITUDE"] <= 0.2 * telemetry.WALL_RATE_CAP_HZ / 0.8 + 1
    assert table.set_interval(mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, 0)  # back to the default
    assert mavlink_rate_for(table.shortest_interval_s) == MAVLINK_HZ


def test_a_requested_rate_is_capped_beyond_speed_factor_twenty():
    """MAVSDK asks for EXTENDED_SYS_STATE at 1 Hz on connecting: at speed factor 1000 it
    costs no more than a default stream (50 a wall second); 200 Hz asked holds at speed
    factor 20 and is capped at 20 times its rate a wall second beyond."""

    def asked() -> telemetry.StreamTable:
        table = telemetry.StreamTable(telemetry.ONBOARD_RATES)
        assert table.set_interval(mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1e6)
        assert table.set_interval(mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, 1e6 / HIGH_RATE_HZ)
        return table

    for speed, imu_hz in ((20.0, HIGH_RATE_HZ), (40.0, HIGH_RATE_HZ / 2)):
        table = asked()
        sent: dict[str, int] = {}
        for k in range(250 * 60):  # a minute of the vehicle's time, 250 ticks a second
            sim_s = 10.0 + k / 250.0
            for name in table.due(sim_s, sim_s / speed):
                sent[name] = sent.get(name, 0) + 1
        # (the first quarter wall second's burst aside)
        burst = HIGH_RATE_HZ * telemetry.REQUESTED_WALL_FACTOR * telemetry.REQUESTED_WALL_BURST_S
        assert (sent["HIGHRES_IMU"] - burst) / 60.0 <= imu_hz * 1.02
        assert sent["HIGHRES_IMU"] / 60.0 >= imu_hz * 0.98
        assert sent["EXTENDED_SYS_STATE"] / 60.0 == pytest.approx(1.0, rel=0.05)
    table, sent = asked(), 0
    for k in range(50 * 1000):  # 1000 s of the vehicle's time in one wall second
        sent += "EXTENDED_SYS_STATE" in table.due(k / 50.0, k / 50.0 / 1000.0)
    assert sent <= telemetry.WALL_RATE_CAP_HZ * (1 + telemetry.REQUESTED_WALL_BURST_S) + 1


def test_mavlink_task_rate_follows_the_fastest_stream():
    assert mavlink_rate_for(1 / 50) == 50.0
    assert mavlink_rate_for(1 / 100) == 100.0
    assert mavlink_rate_for(1 / 120) == 125.0
    assert mavlink_rate_for(1 / 200) == 250.0
    assert mavlink_rate_for(1e-6) == 250.0  # no faster than the IMU
    assert mavlink_rate_for(math.inf) == 50.0


def test_scheduler_rate_change_runs_the_task_faster_and_back():
    runs = {"fast": 0, "physics": 0}
    batched: list[int] = []

    def physics_batch(n: int) -> None:
        runs["physics"] += n
        batched.append(n)

    sched = LockstepScheduler(500.0, 1e9, wait=lambda _s: None, pace_every=PACE_EVERY)
    sched.every("mavlink", MAVLINK_HZ, lambda: runs.__setitem__("fast", runs["fast"] + 1))
    sched.every("physics", 500.0, lambda: physics_batch(1), batch=physics_batch)
    before = list(sched._runs)
    sched.run(lambda: True, until_s=1.0)
    assert runs["fast"] == 50
    sched.set_rate("mavlink", 250.0)
    assert sched.rate_hz("mavlink") == 250.0
    sched.run(lambda: True, until_s=2.0)
    assert runs["fast"] == 50 + 250
    assert runs["physics"] == 1000
    sched.set_rate("mavlink", MAVLINK_HZ)
    assert sched._runs == before  # the batching of the default rate is back
    sched.run(lambda: True, until_s=3.0)
    assert runs["fast"] == 50 + 250 + 50 and runs["physics"] == 1500


@pytest.mark.slow
def test_a_flight_with_a_high_rate_stream_replays_bit_for_bit(tmp_path):
    """The MAVLink task's rate changes at the step the request came in, in the replay too."""
    logs = tmp_path / "logs"
    vehicle = start_vehicle(speed_factor=5.0, extra=["--log-dir", str(logs)])
    client = MavlinkClient(vehicle.pymavlink_url, vehicle.sysid)
    try:
        assert client.recv("ATTITUDE", 10.0) is not None  # the vehicle's time is known
        imu = mavlink.MAVLINK_MSG_ID_HIGHRES_IMU
        for interval_us in (1e6 / HIGH_RATE_HZ, 0):
            ack = client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, imu, interval_us)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
            client.wait_sim(1.0)
    finally:
        client.close()
        assert vehicle.stop() == 0
    (log,) = logs.glob("*.replay")
    (tlog,) = logs.glob("*.tlog")
    command = [sys.executable, "-m", "autopilot.vehicle.cli", "--replay", str(log)]
    out = tmp_path / "again"
    done = subprocess.run(
        [*command, "--log-dir", str(out)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "tlog identical" in done.stdout
    stamps = np.array(
        [m.time_usec * 1e-6 for m in _messages(tlog) if m.get_type() == "HIGHRES_IMU"]
    )
    gaps = np.diff(stamps)
    assert np.sum(gaps < 0.01) >= 0.9 * HIGH_RATE_HZ  # a second of them at 200 Hz
    default_s = 1 / telemetry.ONBOARD_RATES["HIGHRES_IMU"]
    assert np.all(gaps[-5:] >= 0.9 * default_s)  # back at the default once asked to


def _messages(tlog):
    reader = mavutil.mavlink_connection(str(tlog), dialect="common")
    try:
        while (msg := reader.recv_match()) is not None:
            yield msg
    finally:
        reader.close()


# -- the new telemetry's values ----------------------------------------------------------------


def test_wind_cov_is_the_simulated_worlds_wind():
    wind = DisturbanceParams(channel=None, wind_ned=(3.0, -2.0, 0.5), gust_std=(0.4, 0.3, 0.1))
    vehicle = Vehicle(disturbance=wind)
    topics = PublishedTopics(vehicle)
    vehicle.core.advance(250)
    world = vehicle.core.world.disturbances
    truth = world.wind_mean[0] + world.gust_ned[0]
    msg = telemetry.wind_cov(_mav(), topics)
    assert (msg.wind_x, msg.wind_y, msg.wind_z) == pytest.approx(tuple(truth), abs=1e-5)
    assert msg.var_horiz == pytest.approx(0.5, abs=1e-6)  # hypot of the gusts' 0.4 and 0.3
    assert msg.var_vert == pytest.approx(0.1, abs=1e-6)
    assert msg.wind_alt == pytest.approx(HOME_ALT_M, abs=1.0)
    calm = telemetry.wind_cov(_mav(), PublishedTopics(Vehicle()))
    assert (calm.wind_x, calm.wind_y, calm.wind_z) == (0.0, 0.0, 0.0)


def test_rangefinder_measures_along_the_body_axis_within_its_range():
    params = RangefinderParams()
    sensor = Rangefinder(params, seed=3)
    level = np.array([1.0, 0.0, 0.0, 0.0])
    r = sensor.read(1.0, -5.0, level, 0.0)
    assert r.current_distance_m == pytest.approx(5.0, abs=4 * params.noise_std_m)
    assert r.orientation == ORIENTATION_DOWN and r.signal_quality == 100
    assert sensor.read(1.01, -9.0, level, 0.0) is r  # the same sample until the next one
    half = math.radians(20.0) / 2
    rolled = np.array([math.cos(half), math.sin(half), 0.0, 0.0])
    tilted = sensor.read(2.0, -5.0, rolled, 0.0).current_distance_m
    assert tilted == pytest.approx(5.0 / math.cos(math.radians(20.0)), abs=0.1)
    far = sensor.read(3.0, -40.0, level, 0.0)
    assert far.current_distance_m == params.max_distance_m and far.signal_quality == 0
    near = sensor.read(4.0, 0.0, level, 0.0)
    assert near.current_distance_m == params.min_distance_m and near.signal_quality == 0
    # The same seed reads the same at the same time, however often it was read before.
    again = Rangefinder(params, seed=3).read(1.0, -5.0, level, 0.0)
    assert again.current_distance_m == r.current_distance_m


def test_autopilot_version_carries_the_git_hash_as_px4_does():
    git_hash = "4a0e65f2331b23b9c8352656e9ccb6edeaea5d6c"
    flight, middleware, os_version = telemetry.custom_versions(SoftwareVersion(git_hash=git_hash))
    # PX4: the first 16 hex digits as a little-endian uint64, of which 5 bytes are sent.
    assert bytes(flight) == bytes.fromhex("00000033f2650e4a")
    assert middleware == flight
    # MAVSDK reads bytes 3..8 back, swapped: the hash's first 10 digits.
    assert bytes(flight[3:])[::-1].hex() == git_hash[:10]
    assert any(os_version)
    unknown = telemetry.custom_versions(SoftwareVersion(version="1.0"))
    assert any(unknown[0][3:]) and unknown[0] != flight


# -- MAVSDK ----------------------------------------------------------------------------------


async def _classic_imu_rate(url: str) -> float:
    async with classic_system(url) as drone:
        await drone.telemetry.set_rate_imu(HIGH_RATE_HZ)
        stamps: list[float] = []
        async for imu in drone.telemetry.imu():
            stamps.append(imu.timestamp_us * 1e-6)
            if stamps[-1] - stamps[0] >= 2.0:
                break
        return _rate_hz(stamps[1:])


@pytest.mark.slow
def test_mavsdk_classic_set_rate_imu_200_hz():
    vehicle = start_vehicle(speed_factor=2.0)
    try:
        rate = asyncio.run(asyncio.wait_for(_classic_imu_rate(vehicle.url), 90))
    finally:
        assert vehicle.stop() == 0
    assert rate == pytest.approx(HIGH_RATE_HZ, rel=0.03)


@pytest.mark.slow
def test_mavsdk_native_set_rate_imu_200_hz(sitl_factory):
    pytest.importorskip("mavsdk")
    from mavsdk.plugins.telemetry import Telemetry

    vehicle = sitl_factory(speed_factor=2.0)
    with native_system(vehicle.url) as system:
        tel = Telemetry(system)
        tel.set_rate_imu(HIGH_RATE_HZ)
        stamps: list[float] = []
        handle = tel.subscribe_imu(lambda imu, _user: stamps.append(imu.timestamp_us * 1e-6))
        try:
            wait_for(lambda: len(stamps) > 2 and stamps[-1] - stamps[1] >= 2.0, 60, "2 s of IMU")
        finally:
            tel.unsubscribe_imu(handle)
    assert _rate_hz(list(stamps[1:])) == pytest.approx(HIGH_RATE_HZ, rel=0.03)


async def _classic_telemetry_in_a_hover(url: str) -> dict:
    from mavsdk_grpc.telemetry import TelemetryError

    got: dict = {}
    async with classic_system(url) as drone:
        got["origin"] = await drone.telemetry.get_gps_global_origin()
        await classic_take_off(drone, 5.0)
        await asyncio.sleep(1.0)
        got["wind"] = await first(drone.telemetry.wind(), lambda m: True, 20)
        got["distance"] = await first(drone.telemetry.distance_sensor(), lambda m: True, 20)
        got["position"] = await first(drone.telemetry.position(), lambda m: True, 20)
        await drone.telemetry.set_rate_raw_imu(10.0)
        got["raw_imu"] = await first(drone.telemetry.raw_imu(), lambda m: True, 20)
        try:
            await drone.telemetry.set_rate_actuator_control_target(10.0)
            got["actuator_control_target"] = "accepted"
        except TelemetryError as exc:
            got["actuator_control_target"] = exc
    return got


@pytest.mark.slow
def test_mavsdk_wind_distance_raw_imu_origin_and_no_actuator_control_target():
    vehicle = start_vehicle(speed_factor=5.0)
    try:
        got = asyncio.run(asyncio.wait_for(_classic_telemetry_in_a_hover(vehicle.url), 120))
    finally:
        assert vehicle.stop() == 0
    wind = got["wind"]
    assert (wind.wind_x_ned_m_s, wind.wind_y_ned_m_s, wind.wind_z_ned_m_s) == (0.0, 0.0, 0.0)
    assert wind.wind_altitude_msl_m == pytest.approx(HOME_ALT_M + 5.0, abs=1.0)
    distance, position = got["distance"], got["position"]
    assert distance.orientation.pitch_deg == pytest.approx(270.0)
    assert distance.minimum_distance_m == pytest.approx(0.2)
    assert distance.maximum_distance_m == pytest.approx(15.0)
    assert distance.current_distance_m == pytest.approx(position.relative_altitude_m, abs=0.3)
    # RAW_IMU in mG, as MAVSDK hands it on: the hover's specific force is -1 g on body z.
    assert got["raw_imu"].acceleration_frd.down_m_s2 == pytest.approx(-1000.0, abs=100.0)
    origin = got["origin"]
    assert (origin.latitude_deg, origin.longitude_deg) == pytest.approx((47.397742, 8.545594))
    assert origin.altitude_m == pytest.approx(HOME_ALT_M, abs=0.01)
    assert got["actuator_control_target"] != "accepted"  # PX4 v1.14+ has no such stream


async def _classic_version(url: str):
    async with classic_system(url) as drone:
        return await drone.info.get_version()


@pytest.mark.slow
def test_mavsdk_get_version_shows_the_git_hashes():
    vehicle = start_vehicle(speed_factor=2.0)
    try:
        version = asyncio.run(asyncio.wait_for(_classic_version(vehicle.url), 60))
    finally:
        assert vehicle.stop() == 0
    assert (version.flight_sw_major, version.flight_sw_minor) == (1, 15)
    # (This MAVSDK drops each hash's last digit for a NUL, as it does with PX4.)
    for digits in (version.flight_sw_git_hash, version.os_sw_git_hash):
        digits = digits.rstrip("\x00")
        assert digits and set(digits) <= set(string.hexdigits) and set(digits) != {"0"}, digits
    commit = software_version().git_hash
    if commit:
        assert commit.startswith(version.flight_sw_git_hash.rstrip("\x00"))


# -- takeoff below the minimum, follow-me ----------------------------------------------------


@pytest.mark.slow
def test_takeoff_to_an_altitude_below_home_climbs_to_the_minimum():
    """MAVProxy's ``takeoff 5``: NAV_TAKEOFF with param7 = 5, which PX4 reads as 5 m AMSL."""
    vehicle = start_vehicle(speed_factor=5.0)
    client = gcs_client(vehicle)
    try:
        assert client.wait_armable(60.0) is not None
        request = mavlink.MAV_CMD_REQUEST_MESSAGE
        ack = client.command(request, mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        origin = client.recv("GPS_GLOBAL_ORIGIN", 5.0)
        assert (origin.latitude, origin.longitude) == (473977420, 85455940)
        assert origin.altitude == pytest.approx(HOME_ALT_M * 1000, abs=1)
        # As PX4, a message with nothing to say is DENIED: no attitude setpoint on the ground.
        ack = client.command(request, mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_DENIED
        arm = client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert arm is not None and arm.result == mavlink.MAV_RESULT_ACCEPTED
        nan = math.nan
        ack = client.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, 0, 0, nan, nan, nan, 5.0)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED, ack
        warning = client.recv(
            "STATUSTEXT", 10.0, lambda m: m.text.startswith("Using minimum takeoff altitude")
        )
        assert warning is not None, client.texts
        assert warning.text == f"Using minimum takeoff altitude: {MIS_TAKEOFF_ALT_M:.2f} m"
        assert warning.severity == mavlink.MAV_SEVERITY_CRITICAL
        done = client.recv("STATUSTEXT", 60.0, lambda m: m.text == "Takeoff complete")
        assert done is not None, client.texts
        client.wait_sim(2.0)
        position = client.recv("GLOBAL_POSITION_INT", 5.0)
        assert position.relative_alt / 1000.0 == pytest.approx(MIS_TAKEOFF_ALT_M, abs=0.3)
        assert position.alt / 1000.0 == pytest.approx(HOME_ALT_M + MIS_TAKEOFF_ALT_M, abs=0.5)
    finally:
        client.close()
        assert vehicle.stop() == 0


@pytest.mark.slow
def test_follow_me_without_a_camera_is_announced_as_follow_me():
    vehicle = start_vehicle(speed_factor=5.0)
    client = gcs_client(vehicle)
    try:
        take_off(client, 5.0)
        ack = client.set_mode(4, 8)  # AUTO.FOLLOW_TARGET
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        mode = client.recv("STATUSTEXT", 5.0, lambda m: m.text.startswith("Mode "))
        assert mode is not None and "follow-me" in mode.text, client.texts
        client.wait_sim(1.0)
        assert not any("pproach" in text for text in client.texts), client.texts
    finally:
        client.close()
        assert vehicle.stop() == 0
