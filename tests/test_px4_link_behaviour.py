"""Where the links once differed from PX4: heartbeat rate, 50 Hz streams, PARAM_ERROR,
blank MANUAL_CONTROL, the bounded peer table. Flown at speed factor 1: rates are counted
in wall time."""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink.link import MAX_PEERS
from groundstation.mavlink_client import MavlinkClient
from groundstation.sitl import instance_ports

pytestmark = pytest.mark.slow

RC = mavlink.MAV_SYS_STATUS_SENSOR_RC_RECEIVER


@pytest.fixture
def client(sitl_factory):
    vehicle = sitl_factory(speed_factor=1.0)
    c = MavlinkClient(
        f"udpout:127.0.0.1:{instance_ports(vehicle.instance)[1]}", vehicle.sysid, ids=(250, 190)
    )
    c.vehicle = vehicle
    try:
        yield c
    finally:
        c.close()


def _all(client: MavlinkClient, kind: str, seconds: float, cond=None) -> list:
    got = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        m = client.recv(kind, max(deadline - time.monotonic(), 0.01), cond)
        if m is not None:
            got.append(m)
    return got


def test_one_heartbeat_a_second_and_a_50_hz_stream_at_50_hz(client):
    client.drain()
    beats = _all(client, "HEARTBEAT", 4.0, lambda m: m.get_srcSystem() == client.target)
    assert 3 <= len(beats) <= 5, f"{len(beats)} heartbeats in 4 s on one link (PX4: 1 Hz)"

    client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 20_000)
    client.drain()
    attitudes = _all(client, "ATTITUDE", 2.0)
    assert len(attitudes) >= 85, f"{len(attitudes)} ATTITUDE in 2 s asked at 50 Hz"


def test_unknown_parameter_set_and_read_get_param_error(client):
    client.conn.mav.param_set_send(
        client.target, 1, b"COM_NOT_A_PARAM", 1.0, mavlink.MAV_PARAM_TYPE_REAL32
    )
    error = client.recv("PARAM_ERROR", 2.0)
    assert error is not None and error.error == mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST
    assert error.param_id == "COM_NOT_A_PARAM"
    client.conn.mav.param_request_read_send(client.target, 1, b"COM_NOT_A_PARAM", -1)
    assert client.recv("PARAM_ERROR", 2.0) is not None


def _rc_present(client: MavlinkClient) -> bool:
    client.drain()
    status = client.recv("SYS_STATUS", 3.0)
    return bool(status.onboard_control_sensors_present & RC)


def test_a_blank_manual_control_is_not_rc(client):
    blank = bytearray(client.conn.mav.manual_control_encode(0, 0, 0, 0, 0, 0).pack(client.conn.mav))
    for _ in range(30):
        client.conn.write(bytes(blank))  # target 0: PX4 ignores it
        time.sleep(0.02)
    assert not _rc_present(client)
    for _ in range(30):
        client.conn.mav.manual_control_send(client.target, 0, 0, 500, 0, 0)
        time.sleep(0.02)
    assert _rc_present(client)


def _received(socks: list[socket.socket]) -> list[bool]:
    """Per socket, whether anything waits on it (all of it read)."""
    got = []
    for s in socks:
        n = 0
        while True:
            try:
                s.recv(65535)
                n += 1
            except BlockingIOError:
                break
        got.append(n > 0)
    return got


def test_peer_table_is_bounded_and_the_first_client_keeps_its_link(client):
    port = instance_ports(client.vehicle.instance)[1]
    socks = []
    try:
        heartbeat = client.conn.mav.heartbeat_encode(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
        ).pack(client.conn.mav)
        for _ in range(200):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            s.sendto(heartbeat, ("127.0.0.1", port))
            socks.append(s)
        for s in socks:
            s.setblocking(False)
        time.sleep(0.3)
        _received(socks)  # what came before the table settled
        time.sleep(0.5)
        # At most MAX_PEERS of the 200 get telemetry now.
        assert sum(_received(socks)) <= MAX_PEERS
        # A client that keeps talking stays a peer and is answered.
        assert client.param_get("MIS_TAKEOFF_ALT") is not None
    finally:
        for s in socks:
            s.close()
