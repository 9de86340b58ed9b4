"""The mission protocol on the wire, with raw pymavlink against a real pida-sitl process:
what MAVSDK's transfer client relies on (re-requests, repeated items and counts, errors
that leave the stored plan alone, timeouts) and what QGC's plans contain (every frame,
fence and rally items), plus MISSION_SET_CURRENT / MISSION_CURRENT."""

from __future__ import annotations

import math
import time

import pytest

from groundstation.mavlink_client import MAVSDK_ID, MavlinkClient, mavlink, px4_mode
from groundstation.pytest_plugin import start_vehicle

pytestmark = pytest.mark.slow

LAT0, LON0 = 473977420, 85455940


@pytest.fixture(scope="module")
def vehicle():
    v = start_vehicle(speed_factor=5.0)
    yield v
    v.stop()


@pytest.fixture
def client(vehicle):
    c = MavlinkClient(vehicle.pymavlink_url, vehicle.sysid)
    yield c
    c.close()


def _item(client, seq, command=16, frame=6, z=10.0, mission_type=0, params=(0.5, 1.0, 0, math.nan)):
    return mavlink.MAVLink_mission_item_int_message(
        client.target, 1, seq, frame, command, int(seq == 0), 1, *params,
        LAT0 + 1000 * seq, LON0, z, mission_type,
    )  # fmt: skip


def _request(client, mission_type=0, timeout=2.0):
    return client.recv("MISSION_REQUEST_INT", timeout, lambda m: m.mission_type == mission_type)


def _ack(client, mission_type=0, timeout=3.0):
    return client.recv("MISSION_ACK", timeout, lambda m: m.mission_type == mission_type)


def _upload(client, items, mission_type=0):
    """Answer the vehicle's requests with ``items``; returns the final MISSION_ACK."""
    client.conn.mav.mission_count_send(client.target, 1, len(items), mission_type)
    while True:
        msg = client.recv(["MISSION_REQUEST_INT", "MISSION_ACK"], 2.0)
        assert msg is not None, "vehicle went silent during the upload"
        if msg.get_type() == "MISSION_ACK":
            return msg
        client.conn.mav.send(items[msg.seq])


def _download(client, mission_type=0):
    mav = client.conn.mav
    mav.mission_request_list_send(client.target, 1, mission_type)
    count = client.recv("MISSION_COUNT", 2.0, lambda m: m.mission_type == mission_type)
    items = []
    for seq in range(count.count):
        mav.mission_request_int_send(client.target, 1, seq, mission_type)
        items.append(client.recv("MISSION_ITEM_INT", 2.0, lambda m, s=seq: m.seq == s))
    mav.mission_ack_send(client.target, 1, mavlink.MAV_MISSION_ACCEPTED, mission_type)
    return items


def _fields(msg) -> tuple:
    """Every field of a MISSION_ITEM_INT except the addressing, NaN made comparable."""
    return tuple(
        "nan" if isinstance(v, float) and math.isnan(v) else v
        for v in (
            msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1,
            msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z, msg.mission_type,
        )
    )  # fmt: skip


def test_missing_item_is_requested_again_and_repeats_are_ignored(client):
    mav = client.conn.mav
    items = [_item(client, s) for s in range(3)]
    mav.mission_count_send(client.target, 1, 3, 0)
    mav.mission_count_send(client.target, 1, 3, 0)  # MAVSDK repeats COUNT until requested
    assert _request(client).seq == 0
    mav.send(items[0])
    # (the repeated COUNT may have drawn a second request for item 0)
    first = client.recv("MISSION_REQUEST_INT", 2.0, lambda m: m.seq != 0)
    assert first.seq == 1
    assert (first.target_system, first.target_component) == MAVSDK_ID
    # Item 1 "lost": the vehicle asks for it again.
    again = _request(client)
    assert again is not None and again.seq == 1
    mav.send(items[1])
    mav.send(items[1])  # a client's retry arriving late
    mav.send(items[0])  # and an older one
    assert _request(client).seq == 2
    mav.send(items[2])
    ack = _ack(client)
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED
    assert [m.x for m in _download(client)] == [LAT0, LAT0 + 1000, LAT0 + 2000]


def test_download_returns_items_unchanged_in_every_frame(client):
    nan = math.nan
    items = [
        _item(client, 0, 22, 3, 12.0, params=(nan, nan, nan, nan)),
        _item(client, 1, 16, 0, 500.0, params=(0, 3.0, 0, 90.0)),
        _item(client, 2, 16, 10, 15.0),
        _item(client, 3, 16, 5, 501.5),
        _item(client, 4, 178, 2, nan, params=(1, 7.5, -1, 0)),
        _item(client, 5, 206, 2, nan, params=(5.0, 0, 1, nan)),
        _item(client, 6, 19, 11, 8.0, params=(4.0, 0, 0, nan)),
        _item(client, 7, 21, 6, 0.0, params=(nan, nan, nan, nan)),
    ]
    items[0].x, items[0].y = 0, 0
    items[4].x, items[4].y = 0, 0
    items[5].x, items[5].y = 0, 0
    assert _upload(client, items).type == mavlink.MAV_MISSION_ACCEPTED
    assert [_fields(m) for m in _download(client)] == [_fields(m) for m in items]


def test_fence_and_rally_plans_stored_apart_from_the_mission(client):
    fence = [_item(client, s, 5001, 0, 0.0, 1, (4, 0, 0, 0)) for s in range(4)] + [
        _item(client, 4, 5004, 0, 0.0, 1, (30.0, 0, 0, 0))
    ]
    rally = [_item(client, s, 5100, 3, 20.0, 2, (0, 0, 0, 0)) for s in range(2)]
    assert _upload(client, fence, 1).type == mavlink.MAV_MISSION_ACCEPTED
    assert _upload(client, rally, 2).type == mavlink.MAV_MISSION_ACCEPTED
    assert [_fields(m) for m in _download(client, 1)] == [_fields(m) for m in fence]
    assert [_fields(m) for m in _download(client, 2)] == [_fields(m) for m in rally]
    # A polygon that says it has 4 vertices but has 3 is refused.
    assert _upload(client, fence[:3], 1).type == mavlink.MAV_MISSION_INVALID_PARAM1
    assert len(_download(client, 1)) == 5
    # A waypoint is no rally point.
    bad = [_item(client, 0, 16, 3, 20.0, 2)]
    assert _upload(client, bad, 2).type == mavlink.MAV_MISSION_UNSUPPORTED


@pytest.mark.parametrize(
    ("command", "frame", "params", "expected"),
    [
        (3000, 2, (4, 0, 0, 0), mavlink.MAV_MISSION_UNSUPPORTED),  # VTOL transition
        (16, 1, (0, 1, 0, 0), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),  # local NED
        (16, 6, (0, -2.0, 0, 0), mavlink.MAV_MISSION_INVALID_PARAM2),  # radius < 0
        (93, 2, (-5.0, -1, -1, -1), mavlink.MAV_MISSION_INVALID_PARAM1),  # delay < 0
        (177, 2, (40, 1, 0, 0), mavlink.MAV_MISSION_INVALID_PARAM1),  # jump target missing
    ],
)
def test_item_that_cannot_be_flown_fails_the_upload_and_keeps_the_old_mission(
    client, command, frame, params, expected
):
    old = [_item(client, s) for s in range(2)]
    assert _upload(client, old).type == mavlink.MAV_MISSION_ACCEPTED
    new = [_item(client, s, z=20.0) for s in range(3)]
    new[1] = _item(client, 1, command, frame, 20.0, params=params)
    client.texts.clear()
    ack = _upload(client, new)
    assert ack.type == expected
    assert [_fields(m) for m in _download(client)] == [_fields(m) for m in old]
    client.recv("__none__", 0.5)
    assert any("rejected" in t for t in client.texts), client.texts


def test_partial_upload_times_out_and_keeps_the_old_mission(client):
    old = [_item(client, s) for s in range(2)]
    assert _upload(client, old).type == mavlink.MAV_MISSION_ACCEPTED
    mav = client.conn.mav
    mav.mission_count_send(client.target, 1, 4, 0)
    assert _request(client).seq == 0
    mav.send(_item(client, 0, z=30.0))
    requests = 0
    t0 = time.monotonic()
    while True:
        msg = client.recv(["MISSION_REQUEST_INT", "MISSION_ACK"], 5.0)
        assert msg is not None
        if msg.get_type() == "MISSION_ACK":
            break
        assert msg.seq == 1
        requests += 1
    assert msg.type == mavlink.MAV_MISSION_ERROR
    assert requests == 6  # the first request and five retries
    assert time.monotonic() - t0 >= 2.0
    assert [_fields(m) for m in _download(client)] == [_fields(m) for m in old]


def test_second_client_is_denied_while_an_upload_runs(vehicle, client):
    from pymavlink import mavutil

    other = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{14580 + vehicle.instance}",
        source_system=255,
        source_component=190,
        dialect="common",
    )
    try:
        client.conn.mav.mission_count_send(client.target, 1, 2, 0)
        assert _request(client).seq == 0
        other.mav.mission_count_send(vehicle.sysid, 1, 1, 0)
        deadline = time.monotonic() + 2.0
        ack = None
        while ack is None and time.monotonic() < deadline:
            ack = other.recv_match(type="MISSION_ACK", blocking=True, timeout=0.1)
        assert ack is not None and ack.type == mavlink.MAV_MISSION_DENIED
    finally:
        other.close()
    client.conn.mav.mission_ack_send(client.target, 1, mavlink.MAV_MISSION_OPERATION_CANCELLED, 0)


def test_set_current_echoes_mission_current_with_total_and_state(client):
    items = [_item(client, s) for s in range(4)]
    assert _upload(client, items).type == mavlink.MAV_MISSION_ACCEPTED
    mav = client.conn.mav
    mav.mission_set_current_send(client.target, 1, 2)
    cur = client.recv("MISSION_CURRENT", 2.0, lambda m: m.seq == 2)
    assert cur is not None
    assert cur.total == 4
    assert cur.mission_state == mavlink.MISSION_STATE_NOT_STARTED
    assert cur.mission_mode == 2  # not in a mission mode
    # Out of range: refused, MISSION_CURRENT stays where it was.
    mav.mission_set_current_send(client.target, 1, 9)
    cur = client.recv("MISSION_CURRENT", 2.0)
    assert cur.seq == 2
    mav.mission_clear_all_send(client.target, 1, mavlink.MAV_MISSION_TYPE_ALL)
    ack = client.recv("MISSION_ACK", 2.0, lambda m: m.mission_type == 255)
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED
    cur = client.recv("MISSION_CURRENT", 2.0, lambda m: m.total == 0)
    assert cur.mission_state == mavlink.MISSION_STATE_NO_MISSION
    for mission_type in (0, 1, 2):
        assert _download(client, mission_type) == []


def test_mission_commands_set_current_and_start(client):
    items = [_item(client, s) for s in range(3)]
    assert _upload(client, items).type == mavlink.MAV_MISSION_ACCEPTED
    ack = client.command(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 1, 0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert client.recv("MISSION_CURRENT", 2.0, lambda m: m.seq == 1) is not None
    ack = client.command(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 7, 0)
    assert ack.result == mavlink.MAV_RESULT_DENIED
    # MISSION_START switches to AUTO.MISSION (from item param1).
    ack = client.command(mavlink.MAV_CMD_MISSION_START, 2, 0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    cur = client.recv("MISSION_CURRENT", 2.0, lambda m: m.mission_mode == 1)
    assert cur is not None and cur.seq == 2
    hb = client.wait_heartbeat(lambda m: m.custom_mode == px4_mode(4, 4), 3.0)
    assert hb is not None
    assert client.set_mode(4, 3).result == mavlink.MAV_RESULT_ACCEPTED  # back to Hold
