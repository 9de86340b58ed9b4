"""The mission protocol on the wire, with raw pymavlink against a real pida-sitl process:
what MAVSDK's transfer client relies on (re-requests, repeated items and counts, errors
that leave the stored plan alone, timeouts) and what QGC's plans contain (every frame,
fence and rally items), plus MISSION_SET_CURRENT / MISSION_CURRENT; legacy MISSION_ITEMs
that MISSION_ITEM_INT could not carry back, uploads from two partners at once, and a
client on a lossy link (its own sends and the vehicle's replies dropped, deterministically)."""

from __future__ import annotations

import math
import struct
import time

import pytest

from autopilot.mavlink.mission import PROTOCOL_TIMEOUT_S, RETRY_S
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
        msg = client.recv(["MISSION_REQUEST_INT", "MISSION_ACK"], PROTOCOL_TIMEOUT_S + 2.0)
        assert msg is not None
        if msg.get_type() == "MISSION_ACK":
            break
        assert msg.seq == 1
        requests += 1
    # As PX4: asked again every RETRY_S until the client has been silent for the protocol
    # timeout (a loaded machine may skip a few of the retries, never the timeout).
    assert msg.type == mavlink.MAV_MISSION_ERROR
    assert requests >= PROTOCOL_TIMEOUT_S / RETRY_S / 2
    assert time.monotonic() - t0 >= PROTOCOL_TIMEOUT_S - 0.1
    assert [_fields(m) for m in _download(client)] == [_fields(m) for m in old]
    client.recv("__none__", 0.3)
    assert any("timed out" in t for t in client.texts), client.texts


def _connection(vehicle, port: int, ids=(255, 190)):
    """Another client: its own UDP socket (address), sending to the vehicle's ``port``."""
    from pymavlink import mavutil

    return mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{port}", source_system=ids[0], source_component=ids[1], dialect="common"
    )


def _recv(conn, kind: str, timeout: float = 2.0, cond=None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=kind, blocking=True, timeout=0.1)
        if msg is not None and (cond is None or cond(msg)):
            return msg
    return None


@pytest.mark.parametrize(
    ("who", "link"),
    [("other ids", "api"), ("same ids, other address", "api"), ("same ids, GCS link", "gcs")],
)
def test_second_partner_is_refused_while_an_upload_runs(vehicle, client, who, link):
    """As PX4: MISSION_ACK ERROR to the second partner's COUNT, its items dropped, and the
    first upload goes on to store only the first partner's items."""
    port = (14580 if link == "api" else 18570) + vehicle.instance
    ids = (255, 190) if who == "other ids" else MAVSDK_ID
    other = _connection(vehicle, port, ids)
    try:
        mine = [_item(client, s, z=40.0) for s in range(2)]
        client.conn.mav.mission_count_send(client.target, 1, 2, 0)
        assert _request(client).seq == 0
        other.mav.mission_count_send(vehicle.sysid, 1, 1, 0)
        ack = _recv(other, "MISSION_ACK")
        assert ack is not None and ack.type == mavlink.MAV_MISSION_ERROR
        # Its download request and clear are ignored while the upload runs (as PX4's).
        other.mav.mission_request_list_send(vehicle.sysid, 1, 0)
        other.mav.mission_clear_all_send(vehicle.sysid, 1, 0)
        assert _recv(other, "MISSION_COUNT", 0.3) is None
        assert _recv(other, "MISSION_ACK", 0.3) is None
        # The other partner's items (as if answering the requests) are never taken.
        theirs = _item(client, 0, z=99.0)
        other.mav.send(theirs)
        client.conn.mav.send(mine[0])
        # (the vehicle asked for item 0 again while the other partner was being refused)
        assert client.recv("MISSION_REQUEST_INT", 2.0, lambda m: m.seq == 1) is not None
        other.mav.send(_item(client, 1, z=99.0))
        client.conn.mav.send(mine[1])
        assert _ack(client).type == mavlink.MAV_MISSION_ACCEPTED
        assert [m.z for m in _download(client)] == [40.0, 40.0]
        client.recv("__none__", 0.3)
        assert any("another upload" in t for t in client.texts), client.texts
    finally:
        other.close()


def _float32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", value))[0]


def _legacy(client, seq, command, frame, x, y, z=math.nan, params=(1, 7.5, -1, 0)):
    """A float MISSION_ITEM (x, y: degrees, or plain numbers in frame 2)."""
    return mavlink.MAVLink_mission_item_message(
        client.target, 1, seq, frame, command, int(seq == 0), 1, *params, x, y, z, 0
    )


def test_legacy_items_are_stored_in_dege7_or_as_plain_numbers(client):
    items = [
        _legacy(client, 0, 16, 3, 47.397742, 8.545594, 12.0, params=(0, 1, 0, math.nan)),
        _legacy(client, 1, 178, 2, 3.0, -4.0),
    ]
    assert _upload(client, items).type == mavlink.MAV_MISSION_ACCEPTED
    got = _download(client)
    as_sent = [round(_float32(v) * 1e7) for v in (47.397742, 8.545594)]  # float32 degrees
    assert [(m.x, m.y) for m in got] == [tuple(as_sent), (3, -4)]
    assert got[1].param2 == 7.5 and math.isnan(got[1].z)


@pytest.mark.parametrize(
    ("frame", "x", "y", "expected"),
    [
        (2, 1e30, 0.0, mavlink.MAV_MISSION_INVALID_PARAM5_X),  # plain number beyond int32
        (3, 500.0, 8.5, mavlink.MAV_MISSION_INVALID_PARAM5_X),  # 500 deg: 5e9 degE7
        (3, 47.4, -300.0, mavlink.MAV_MISSION_INVALID_PARAM6_Y),
        (2, 0.0, math.nan, mavlink.MAV_MISSION_INVALID_PARAM6_Y),
        (2, math.inf, 0.0, mavlink.MAV_MISSION_INVALID_PARAM5_X),
    ],
)
def test_legacy_item_that_mission_item_int_cannot_carry_is_refused(client, frame, x, y, expected):
    old = [_item(client, s) for s in range(2)]
    assert _upload(client, old).type == mavlink.MAV_MISSION_ACCEPTED
    new = [_item(client, 0), _legacy(client, 1, 178, frame, x, y)]  # DO_CHANGE_SPEED
    client.texts.clear()
    assert _upload(client, new).type == expected
    # The vehicle still answers, and a download returns the plan that was there.
    assert [_fields(m) for m in _download(client)] == [_fields(m) for m in old]
    assert client.recv("HEARTBEAT", 2.0) is not None
    client.recv("__none__", 0.3)
    assert any("rejected" in t for t in client.texts), client.texts


class _LossyClient:
    """A pymavlink client on a lossy link: the sends and the replies named in ``drop`` as
    (message type, seq or None, occurrence) are lost; the rest pass. Like MAVProxy, it
    sends its last message again when nothing comes for ``step_s``."""

    def __init__(self, client, drop: set[tuple[str, int | None, int]], step_s: float = 0.6):
        self.client = client
        self.drop = set(drop)
        self.step_s = step_s
        self.seen: dict[tuple[str, int | None], int] = {}
        self.dropped: list[tuple[str, int | None, int]] = []
        self.sent: list[tuple[str, int | None]] = []

    def _lost(self, msg) -> bool:
        key = (msg.get_type(), getattr(msg, "seq", None))
        self.seen[key] = n = self.seen.get(key, 0) + 1
        if (*key, n) in self.drop:
            self.dropped.append((*key, n))
            return True
        return False

    def send(self, msg) -> None:
        self.sent.append((msg.get_type(), getattr(msg, "seq", None)))
        if not self._lost(msg):
            self.client.conn.mav.send(msg)

    def recv(self, kinds, cond=None):
        deadline = time.monotonic() + self.step_s
        while (left := deadline - time.monotonic()) > 0:
            msg = self.client.recv(kinds, left, cond)
            if msg is not None and not self._lost(msg):
                return msg
        return None

    def upload(self, items, mission_type=0, tries=5):
        c = self.client
        last = mavlink.MAVLink_mission_count_message(c.target, 1, len(items), mission_type)
        self.send(last)
        silent = 0
        while silent <= tries:
            kinds = ["MISSION_REQUEST_INT", "MISSION_ACK"]
            msg = self.recv(kinds, lambda m: m.mission_type == mission_type)
            if msg is None:
                silent += 1
                self.send(last)
            elif msg.get_type() == "MISSION_ACK":
                return msg
            else:
                last = items[msg.seq]
                self.send(last)
        return None

    def download(self, mission_type=0, tries=10):
        c = self.client

        def ask(request, kind, cond):
            for _ in range(tries):
                self.send(request)
                msg = self.recv(kind, cond)
                if msg is not None:
                    return msg
            raise AssertionError(f"no {kind} through the lossy link")

        listing = mavlink.MAVLink_mission_request_list_message(c.target, 1, mission_type)
        count = ask(listing, "MISSION_COUNT", lambda m: m.mission_type == mission_type)
        items = []
        for seq in range(count.count):
            request = mavlink.MAVLink_mission_request_int_message(c.target, 1, seq, mission_type)
            items.append(ask(request, "MISSION_ITEM_INT", lambda m, s=seq: m.seq == s))
        self.send(mavlink.MAVLink_mission_ack_message(c.target, 1, 0, mission_type))
        return items


def test_upload_and_download_over_a_lossy_link(client):
    items = [_item(client, s, z=20.0 + s) for s in range(5)]
    lossy = _LossyClient(
        client,
        {
            ("MISSION_COUNT", None, 1),  # the vehicle never hears the first COUNT
            ("MISSION_REQUEST_INT", 1, 1),  # the vehicle's first request for item 1 is lost
            ("MISSION_ITEM_INT", 3, 1),  # the client's first item 3 is lost
            ("MISSION_ACK", None, 1),  # and the vehicle's ACK: the client sends item 4 again
        },
    )
    ack = lossy.upload(items)
    assert ack is not None and ack.type == mavlink.MAV_MISSION_ACCEPTED
    assert len(lossy.dropped) == 4, lossy.dropped
    assert lossy.sent.count(("MISSION_ITEM_INT", 4)) >= 2  # the ACK came for a repeat
    # A repeat of any other item once the upload is over is an error, as on PX4.
    client.conn.mav.send(items[2])
    ack = client.recv("MISSION_ACK", 3.0, lambda m: m.type != mavlink.MAV_MISSION_ACCEPTED)
    assert ack is not None and ack.type == mavlink.MAV_MISSION_ERROR

    lossy = _LossyClient(
        client,
        {("MISSION_REQUEST_LIST", None, 1), ("MISSION_COUNT", None, 1), ("MISSION_ITEM_INT", 2, 1)},
    )
    got = lossy.download()
    assert [_fields(m) for m in got] == [_fields(m) for m in items]
    assert len(lossy.dropped) == 3, lossy.dropped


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
