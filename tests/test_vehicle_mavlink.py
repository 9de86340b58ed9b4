"""The vehicle's wire rules, checked with raw pymavlink against a real pida-sitl process."""

from __future__ import annotations

import math
import random
import socket
import time

import pytest

from groundstation.mavlink_client import (
    MAVSDK_ID,
    MavlinkClient,
    float_as_int,
    int_as_float,
    mavlink,
    mavutil,
    px4_mode,
)
from groundstation.pytest_plugin import start_vehicle

pytestmark = pytest.mark.slow

HOLD = px4_mode(4, 3)


@pytest.fixture(scope="module")
def vehicle():
    v = start_vehicle(speed_factor=5.0)
    yield v
    assert v.stop() == 0


@pytest.fixture
def client(vehicle):
    c = MavlinkClient(vehicle.pymavlink_url, vehicle.sysid)
    yield c
    c.close()


def test_heartbeat_identity(vehicle, client):
    hb = client.heartbeat
    assert hb.get_srcSystem() == vehicle.sysid
    assert hb.get_srcComponent() == 1
    assert hb.type == mavlink.MAV_TYPE_QUADROTOR
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == HOLD
    assert hb.system_status == mavlink.MAV_STATE_STANDBY
    assert hb.get_msgbuf()[0] == 0xFD, "MAVLink 2 framing"


def test_ack_targets_sender_quickly(client):
    client.drain()
    t0 = time.monotonic()
    ack = client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert time.monotonic() - t0 < 0.5
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert (ack.target_system, ack.target_component) == MAVSDK_ID
    assert ack.get_srcComponent() == 1
    version = client.recv("AUTOPILOT_VERSION")
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2


def test_ack_to_a_second_client_on_its_own_address(vehicle, client):
    """A QGC-like client sending to the vehicle port from elsewhere gets its own ACK."""
    other = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{14580 + vehicle.instance}",
        source_system=255,
        source_component=190,
        dialect="common",
    )
    try:
        other.mav.command_long_send(vehicle.sysid, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        ack = None
        deadline = time.monotonic() + 2.0
        while ack is None and time.monotonic() < deadline:
            ack = other.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.1)
        assert ack is not None
        assert (ack.target_system, ack.target_component) == (255, 190)
    finally:
        other.close()


def test_unknown_command_unsupported(client):
    ack = client.command(31999)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED


def test_duplicates_each_acked(client):
    cmd = mavlink.MAV_CMD_DO_CHANGE_SPEED
    for confirmation in (0, 0, 1):
        ack = client.command(cmd, 1, math.nan, -1, 0, confirmation=confirmation)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED


def test_request_home_position_and_message_interval(client):
    assert client.wait_armable() is not None
    ack = client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    home = client.recv("HOME_POSITION")
    assert abs(home.latitude * 1e-7 - 47.397742) < 1e-4
    # An id the vehicle cannot produce is refused.
    ack = client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 12345)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    # -1 switches a stream off, 0 restores its default rate.
    msg_id = mavlink.MAVLINK_MSG_ID_VFR_HUD
    ack = client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, -1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    time.sleep(0.3)
    client.drain()
    assert client.recv("VFR_HUD", timeout=1.0) is None
    ack = client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert client.recv("VFR_HUD", timeout=2.0) is not None
    # Ground truth is off by default and streams on request, as in PX4 SITL.
    truth = mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
    ack = client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, truth, 1e6 / 15)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    gt = client.recv("HIL_STATE_QUATERNION", timeout=2.0)
    assert gt is not None and abs(gt.lat * 1e-7 - 47.397742) < 1e-4
    ack = client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 12345, 1e5)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED


def test_health_and_telemetry_streams(client):
    status = client.wait_armable()
    assert status is not None
    need = 0x1020002F  # gyro, accel, mag, baro, GPS, AHRS, pre-arm
    assert status.onboard_control_sensors_present & need == need
    assert status.onboard_control_sensors_health & need == need
    assert status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_GEOFENCE, "no breach"
    gps = client.recv("GPS_RAW_INT")
    assert gps.fix_type >= 3 and gps.satellites_visible >= 10
    state = client.recv("EXTENDED_SYS_STATE")
    assert state.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    a = client.recv("ATTITUDE_QUATERNION")
    b = client.recv("ATTITUDE_QUATERNION", cond=lambda m: m.time_boot_ms > a.time_boot_ms)
    assert b is not None
    for kind in ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "BATTERY_STATUS", "ALTITUDE",
                 "SYSTEM_TIME", "VFR_HUD", "ATTITUDE"):  # fmt: skip
        assert client.recv(kind, timeout=4.0) is not None, kind


def test_param_set_get_echo(client):
    echo = client.param_set("MIS_TAKEOFF_ALT", 10.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert echo.param_value == 10.0 and echo.param_type == mavlink.MAV_PARAM_TYPE_REAL32
    assert client.param_get("MIS_TAKEOFF_ALT").param_value == 10.0
    # INT32 travels bytewise.
    echo = client.param_set("COM_RCL_EXCEPT", int_as_float(4), mavlink.MAV_PARAM_TYPE_INT32)
    assert echo.param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert float_as_int(echo.param_value) == 4
    # Wrong type: refused, the echo shows the value and type in force.
    echo = client.param_set("COM_RCL_EXCEPT", 2.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert echo.param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert float_as_int(echo.param_value) == 4
    client.param_set("MIS_TAKEOFF_ALT", 2.5, mavlink.MAV_PARAM_TYPE_REAL32)


def test_param_list_complete(client):
    client.drain()
    client.conn.mav.param_request_list_send(client.target, 1)
    seen: dict[int, str] = {}
    count = None
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and (count is None or len(seen) < count):
        msg = client.recv("PARAM_VALUE", 1.0)
        if msg is not None:
            count = msg.param_count
            seen[msg.param_index] = msg.param_id
    assert count is not None and len(seen) == count
    assert set(seen) == set(range(count))
    assert {"MIS_TAKEOFF_ALT", "RTL_RETURN_ALT", "PIDA_ROLL_KP", "SYS_FAILURE_EN"} <= set(
        seen.values()
    )


def test_mode_refused_cleanly(client):
    ack = client.set_mode(4, 4)  # AUTO.MISSION, no mission
    assert ack.result == mavlink.MAV_RESULT_DENIED
    text = client.recv("STATUSTEXT", cond=lambda m: "MISSION" in m.text)
    assert text is not None
    ack = client.set_mode(99)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    hb = client.recv("HEARTBEAT", cond=lambda m: m.get_srcComponent() == 1)
    assert hb.custom_mode == HOLD


def test_arming_refused_with_reason(client):
    assert client.set_mode(4, 6).result == mavlink.MAV_RESULT_ACCEPTED  # AUTO.LAND
    client.drain()
    ack = client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_DENIED
    assert client.recv("STATUSTEXT", cond=lambda m: "Arming denied" in m.text) is not None
    assert client.set_mode(4, 3).result == mavlink.MAV_RESULT_ACCEPTED


def test_inject_failure_denied_when_disabled(client):
    ack = client.command(mavlink.MAV_CMD_INJECT_FAILURE, 101, 1, 0)
    assert ack.result == mavlink.MAV_RESULT_DENIED


def test_garbage_ignored(vehicle, client):
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    port = 14580 + vehicle.instance
    rng = random.Random(7)
    good = mavlink.MAVLink(None, 245, 190)
    packet = mavlink.MAVLink_command_long_message(vehicle.sysid, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
    raw = bytearray(packet.pack(good))
    bad_crc = bytes(raw[:-1]) + bytes([raw[-1] ^ 0xFF])
    try:
        for payload in (
            b"",
            b"\xfd",
            bytes(raw[:7]),
            bad_crc,
            b"\xfe\x09garbage",
            bytes(rng.randrange(256) for _ in range(2000)),
            b"\xfd" * 600,
            bytes(raw) + b"trailing junk",
        ):
            sock.sendto(payload, ("127.0.0.1", port))
        for _ in range(200):
            sock.sendto(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))),
                        ("127.0.0.1", port))  # fmt: skip
    finally:
        sock.close()
    assert vehicle.alive()
    ack = client.command(31999)
    assert ack is not None and ack.result == mavlink.MAV_RESULT_UNSUPPORTED


def test_set_mode_message_ping_and_capabilities(client):
    client.conn.mav.set_mode_send(
        client.target, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4_mode(3)
    )
    ack = client.recv("COMMAND_ACK", cond=lambda m: m.command == mavlink.MAVLINK_MSG_ID_SET_MODE)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert client.wait_heartbeat(lambda m: m.custom_mode == px4_mode(3)) is not None
    assert client.set_mode(4, 3).result == mavlink.MAV_RESULT_ACCEPTED

    client.conn.mav.ping_send(123456, 42, 0, 0)
    ping = client.recv("PING", cond=lambda m: m.seq == 42)
    assert ping.time_usec == 123456 and (ping.target_system, ping.target_component) == MAVSDK_ID

    ack = client.command(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert client.recv("AUTOPILOT_VERSION") is not None


def test_gcs_link_learns_its_peer(vehicle):
    """A QGC/MAVProxy-style client talking to the GCS port first gets the streams back."""
    conn = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{18570 + vehicle.instance}",
        source_system=255,
        source_component=190,
        dialect="common",
    )
    try:
        conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = None
        deadline = time.monotonic() + 5.0
        while hb is None and time.monotonic() < deadline:
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
        assert hb is not None and hb.get_srcSystem() == vehicle.sysid
        assert conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=3) is not None
    finally:
        conn.close()


def test_pymavlink_px4_mode_helpers(client):
    """What MAVProxy uses: mavutil's PX4 mode table both ways."""
    conn = client.conn
    conn.target_system, conn.target_component = client.target, 1
    for name in ("POSCTL", "ALTCTL", "LOITER"):
        conn.set_mode(name)
        ack = client.recv("COMMAND_ACK", cond=lambda m: m.command == mavlink.MAV_CMD_DO_SET_MODE)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED, name
        client.wait_heartbeat(lambda m: True)
        assert client.wait_heartbeat(lambda m, n=name: conn.flightmode == n) is not None, name


def _mission_item(client, seq, command=16, frame=6, z=10.0, mission_type=0):
    return mavlink.MAVLink_mission_item_int_message(
        client.target, 1, seq, frame, command, int(seq == 0), 1, 0.5, 1.0, 0, math.nan,
        473977420 + 1000 * seq, 85455940, z, mission_type,
    )  # fmt: skip


def test_mission_protocol_upload_download_clear_set_current(client):
    mav = client.conn.mav
    for mission_type in (0, 2):
        mav.mission_count_send(client.target, 1, 3, mission_type)
        for expected in range(3):
            req = client.recv(
                "MISSION_REQUEST_INT", 2.0, lambda m, t=mission_type: m.mission_type == t
            )
            assert req is not None and req.seq == expected
            assert (req.target_system, req.target_component) == MAVSDK_ID
            if expected == 1:
                # Say nothing: the vehicle asks again for the same item.
                again = client.recv("MISSION_REQUEST_INT", 2.0)
                assert again is not None and again.seq == 1
            command = 16 if mission_type == 0 else 5100  # waypoints, rally points
            item = _mission_item(client, expected, command, mission_type=mission_type)
            client.conn.mav.send(item)
        ack = client.recv("MISSION_ACK", 2.0)
        assert ack.type == mavlink.MAV_MISSION_ACCEPTED and ack.mission_type == mission_type

    mav.mission_request_list_send(client.target, 1, 0)
    count = client.recv("MISSION_COUNT", 2.0)
    assert count.count == 3
    for seq in range(3):
        mav.mission_request_int_send(client.target, 1, seq, 0)
        item = client.recv("MISSION_ITEM_INT", 2.0, lambda m, s=seq: m.seq == s)
        assert item.x == 473977420 + 1000 * seq and item.frame == 6 and item.z == 10.0
    mav.mission_ack_send(client.target, 1, mavlink.MAV_MISSION_ACCEPTED, 0)

    mav.mission_set_current_send(client.target, 1, 2)
    assert client.recv("MISSION_CURRENT", 2.0, lambda m: m.seq == 2) is not None

    for mission_type in (0, 2):
        mav.mission_clear_all_send(client.target, 1, mission_type)
        ack = client.recv("MISSION_ACK", 2.0, lambda m, t=mission_type: m.mission_type == t)
        assert ack.type == mavlink.MAV_MISSION_ACCEPTED
    mav.mission_request_list_send(client.target, 1, 0)
    assert client.recv("MISSION_COUNT", 2.0).count == 0
    assert client.set_mode(4, 4).result == mavlink.MAV_RESULT_DENIED  # nothing to fly


def test_legacy_request_data_stream_accepted_and_streams_stay_on(vehicle, client):
    """MAVProxy asks for streams with REQUEST_DATA_STREAM; PX4's default streams keep going,
    whatever it asks (start or stop), and the vehicle keeps answering commands."""
    for start_stop in (1, 0):
        client.conn.mav.request_data_stream_send(
            vehicle.sysid, 1, mavlink.MAV_DATA_STREAM_ALL, 4, start_stop
        )
        client.drain()
        for kind in ("ATTITUDE", "GLOBAL_POSITION_INT", "SYS_STATUS"):
            assert client.recv(kind, timeout=3.0) is not None, kind
    assert vehicle.alive()
    ack = client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
