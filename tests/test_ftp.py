"""MAVLink FTP as PX4's ``mavlink_ftp``: the server alone over a folder (every opcode, the
NAKs, paths outside the root refused, sessions, a repeated request answered again, the
CRC-32, burst reads), the service on a link (replies to the requester only, bursts within
the queue's share), then a vehicle's folder listed, downloaded byte-identical, uploaded to
and guarded by MAVSDK's ``ftp`` (classic ``mavsdk_grpc`` and native ``mavsdk``), and listed
and fetched by MAVProxy's ``ftp`` module.
"""

from __future__ import annotations

import asyncio
import errno
import itertools
import os
import random
import struct
import threading
import time
import zlib
from collections import deque
from pathlib import Path

import pytest
from mavproxy_helpers import MavproxySession, needs_mavproxy
from mavsdk_helpers import classic_system, native_system
from mavsdk_helpers import wait_for as _wait
from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink.ftp import (
    MAX_DATA,
    MAX_SESSIONS,
    FtpServer,
    FtpService,
    NakCode,
    Opcode,
    Payload,
    Requester,
    crc32,
)

GCS = Requester("gcs", ("127.0.0.1", 14550), 255, 190)
OTHER = Requester("api", ("127.0.0.1", 14540), 245, 190)


class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class _Client:
    """Requests to a server with consecutive sequence numbers, as one client sends them."""

    def __init__(self, server: FtpServer, who: Requester = GCS) -> None:
        self.server = server
        self.who = who
        self.seq = 0

    def __call__(self, opcode: int, data: bytes = b"", offset: int = 0, session: int = 0,
                 size: int | None = None, seq: int | None = None) -> Payload | None:  # fmt: skip
        if seq is None:
            seq, self.seq = self.seq, self.seq + 1
        n = len(data) if size is None else size
        req = Payload(seq, session, opcode, n, 0, 0, offset, data)
        return self.server.handle(req, self.who)


def _ack(reply: Payload | None, opcode: int) -> Payload:
    assert reply is not None
    assert reply.opcode == Opcode.ACK, f"NAK {NakCode(reply.data[0]).name}"
    assert reply.req_opcode == opcode
    return reply


def _nak(reply: Payload | None) -> NakCode:
    assert reply is not None and reply.opcode == Opcode.NAK, reply
    return NakCode(reply.data[0])


def _u32(reply: Payload) -> int:
    return struct.unpack("<I", reply.body[:4])[0]


def _list(client: _Client, path: str, with_time: bool = False) -> list[str]:
    """Every entry of ``path``, page after page, until the EOF NAK."""
    opcode = Opcode.LIST_DIRECTORY_WITH_TIME if with_time else Opcode.LIST_DIRECTORY
    entries: list[str] = []
    while True:
        reply = client(opcode, path.encode(), offset=len(entries))
        if reply.opcode == Opcode.NAK:
            assert _nak(reply) == NakCode.EOF
            return entries
        _ack(reply, opcode)
        assert reply.body.endswith(b"\0")
        entries += [e.decode() for e in reply.body[:-1].split(b"\0")]


@pytest.fixture
def server(tmp_path):
    root = tmp_path / "root"
    root.mkdir()
    return FtpServer(root, _Clock())


def test_crc32_is_mavlinks_zlib_polynomial_without_inversion():
    def table_crc(data: bytes) -> int:  # PX4's crc32part / MAVSDK's Crc32, bit by bit
        crc = 0
        for byte in data:
            crc ^= byte
            for _ in range(8):
                crc = (crc >> 1) ^ (0xEDB88320 if crc & 1 else 0)
        return crc

    data = random.Random(1).randbytes(5000)
    assert crc32(data) == table_crc(data)
    assert crc32(data) == zlib.crc32(data, 0xFFFFFFFF) ^ 0xFFFFFFFF
    assert crc32(data[3000:], crc32(data[:3000])) == crc32(data)
    assert crc32(b"") == 0


def test_payload_packs_to_251_bytes_and_back():
    p = Payload(513, 7, Opcode.READ_FILE, 3, 0, 1, 70_000, b"abcdef")
    raw = p.pack()
    assert len(raw) == 251 and raw[12:15] == b"abc" and raw[15:] == bytes(236)
    back = Payload.unpack(raw)
    assert (back.seq, back.session, back.opcode, back.size, back.burst_complete, back.offset) == (
        513, 7, Opcode.READ_FILE, 3, 1, 70_000,
    )  # fmt: skip
    assert back.body == b"abc"


def test_list_directory_pages_sizes_types_and_eof(server):
    root = server.root
    (root / "log" / "2026-12-24").mkdir(parents=True)
    for i in range(40):  # more names than one payload carries
        (root / f"file_{i:02d}.bin").write_bytes(bytes(i))
    os.symlink(root / "file_00.bin", root / "zz_link")
    client = _Client(server)
    entries = _list(client, "/")
    names = [e[1:].split("\t")[0] for e in entries if e != "S"]
    assert names == sorted(names)  # in name order
    assert "Dlog" in entries
    files = {e[1:].split("\t")[0]: int(e.split("\t")[1]) for e in entries if e[0] == "F"}
    assert files == {f"file_{i:02d}.bin": i for i in range(40)}
    assert "S" in entries  # the link is listed by its own type, as PX4 does
    assert len(entries) == 42
    assert _list(client, "log") == ["D2026-12-24"]
    assert _list(client, "/log/2026-12-24") == []  # an empty folder: EOF at once
    timed = _list(client, "/", with_time=True)
    assert any(e.startswith("Dlog\t0\t") for e in timed)
    _name, size, mtime = next(e for e in timed if e.startswith("Ffile_05.bin")).split("\t")
    assert int(size) == 5 and int(mtime) == int((root / "file_05.bin").stat().st_mtime)
    assert _nak(client(Opcode.LIST_DIRECTORY, b"/nowhere")) == NakCode.FILE_NOT_FOUND
    assert _nak(client(Opcode.LIST_DIRECTORY, b"/file_01.bin")) == NakCode.FILE_NOT_FOUND


def test_open_read_terminate_and_the_naks_of_reads(server):
    data = random.Random(2).randbytes(1000)
    (server.root / "a.bin").write_bytes(data)
    client = _Client(server)
    opened = _ack(client(Opcode.OPEN_FILE_RO, b"/a.bin\0"), Opcode.OPEN_FILE_RO)
    assert opened.size == 4 and _u32(opened) == 1000
    sid = opened.session
    got = b""
    while len(got) < len(data):
        reply = _ack(client(Opcode.READ_FILE, offset=len(got), session=sid, size=MAX_DATA),
                     Opcode.READ_FILE)  # fmt: skip
        assert reply.offset == len(got) and reply.session == sid
        got += reply.body
    assert got == data
    small = _ack(client(Opcode.READ_FILE, offset=10, session=sid, size=5), Opcode.READ_FILE)
    assert small.body == data[10:15]
    assert _nak(client(Opcode.READ_FILE, offset=1000, session=sid, size=10)) == NakCode.EOF
    assert _nak(client(Opcode.READ_FILE, session=sid + 1, size=10)) == NakCode.INVALID_SESSION
    other = _Client(server, OTHER)  # a session is its opener's alone
    assert _nak(other(Opcode.READ_FILE, session=sid, size=10)) == NakCode.INVALID_SESSION
    assert _nak(other(Opcode.TERMINATE_SESSION, session=sid)) == NakCode.INVALID_SESSION
    _ack(client(Opcode.TERMINATE_SESSION, session=sid), Opcode.TERMINATE_SESSION)
    assert _nak(client(Opcode.READ_FILE, session=sid, size=10)) == NakCode.INVALID_SESSION
    assert _nak(client(Opcode.OPEN_FILE_RO, b"/missing")) == NakCode.FILE_NOT_FOUND
    (server.root / "folder").mkdir()
    reply = client(Opcode.OPEN_FILE_RO, b"/folder")
    assert _nak(reply) == NakCode.FAIL_ERRNO and reply.data[1] == errno.EISDIR
    assert not server.sessions


def test_sessions_are_limited_and_reset_closes_every_clients(server):
    (server.root / "f").write_bytes(b"x")
    client, other = _Client(server), _Client(server, OTHER)
    ids = [_ack(client(Opcode.OPEN_FILE_RO, b"f", session=0), Opcode.OPEN_FILE_RO).session]
    ids += [_ack(other(Opcode.OPEN_FILE_RO, b"f", session=0), Opcode.OPEN_FILE_RO).session]
    ids += [_ack(other(Opcode.OPEN_FILE_RO, b"f", session=0), Opcode.OPEN_FILE_RO).session]
    # the id asked for unless the client has it already (MAVSDK always asks for 0)
    assert ids == [0, 0, 1]
    assert _ack(client(Opcode.READ_FILE, session=0, size=1), Opcode.READ_FILE).body == b"x"
    assert _ack(other(Opcode.READ_FILE, session=1, size=1), Opcode.READ_FILE).body == b"x"
    assert len(ids) == MAX_SESSIONS
    assert _nak(client(Opcode.OPEN_FILE_RO, b"f")) == NakCode.NO_SESSIONS_AVAILABLE
    assert _nak(client(Opcode.CREATE_FILE, b"g")) == NakCode.NO_SESSIONS_AVAILABLE
    _ack(client(Opcode.RESET_SESSIONS), Opcode.RESET_SESSIONS)
    assert not server.sessions
    assert _nak(other(Opcode.READ_FILE, session=0, size=1)) == NakCode.INVALID_SESSION
    # MAVProxy picks its own id
    assert _ack(client(Opcode.OPEN_FILE_RO, b"f", session=137), Opcode.OPEN_FILE_RO).session == 137


def test_idle_sessions_are_closed_after_30_s(server):
    (server.root / "f").write_bytes(b"x")
    client = _Client(server)
    sid = _ack(client(Opcode.OPEN_FILE_RO, b"f"), Opcode.OPEN_FILE_RO).session
    server.clock.now += 29.0
    server.close_idle()
    _ack(client(Opcode.READ_FILE, session=sid, size=1), Opcode.READ_FILE)  # activity
    server.clock.now += 29.0
    server.close_idle()
    assert server.sessions
    server.clock.now += 1.5
    server.close_idle()
    assert not server.sessions


def test_create_write_truncate_and_crc32(server):
    data = random.Random(3).randbytes(3000)
    client = _Client(server)
    (server.root / "up.bin").write_bytes(b"old contents that are longer than nothing")
    sid = _ack(client(Opcode.CREATE_FILE, b"/up.bin"), Opcode.CREATE_FILE).session
    assert (server.root / "up.bin").read_bytes() == b""  # CreateFile truncates
    for at in range(0, len(data), MAX_DATA):
        chunk = data[at : at + MAX_DATA]
        reply = _ack(client(Opcode.WRITE_FILE, chunk, offset=at, session=sid), Opcode.WRITE_FILE)
        assert _u32(reply) == len(chunk)
    _ack(client(Opcode.TERMINATE_SESSION, session=sid), Opcode.TERMINATE_SESSION)
    assert (server.root / "up.bin").read_bytes() == data
    crc = _ack(client(Opcode.CALC_FILE_CRC32, b"up.bin"), Opcode.CALC_FILE_CRC32)
    assert _u32(crc) == crc32(data) == zlib.crc32(data, 0xFFFFFFFF) ^ 0xFFFFFFFF
    # OpenFileWO keeps what is there and writes over it at the offset
    sid = _ack(client(Opcode.OPEN_FILE_WO, b"up.bin"), Opcode.OPEN_FILE_WO).session
    _ack(client(Opcode.WRITE_FILE, b"XY", offset=10, session=sid), Opcode.WRITE_FILE)
    ro = _ack(client(Opcode.OPEN_FILE_RO, b"up.bin"), Opcode.OPEN_FILE_RO).session
    reply = client(Opcode.WRITE_FILE, b"no", session=ro)  # a read-only session
    assert _nak(reply) == NakCode.FAIL_ERRNO and reply.data[1] == errno.EBADF
    client(Opcode.RESET_SESSIONS)
    assert (server.root / "up.bin").read_bytes() == data[:10] + b"XY" + data[12:]
    _ack(client(Opcode.TRUNCATE_FILE, b"up.bin", offset=100), Opcode.TRUNCATE_FILE)
    assert (server.root / "up.bin").read_bytes() == data[:10] + b"XY" + data[12:100]
    _ack(client(Opcode.TRUNCATE_FILE, b"up.bin", offset=150), Opcode.TRUNCATE_FILE)
    assert (server.root / "up.bin").stat().st_size == 150
    assert _nak(client(Opcode.CALC_FILE_CRC32, b"nothing")) == NakCode.FILE_NOT_FOUND
    assert _nak(client(Opcode.TRUNCATE_FILE, b"nothing", offset=1)) == NakCode.FILE_NOT_FOUND


def test_directories_remove_and_rename(server):
    client = _Client(server)
    _ack(client(Opcode.CREATE_DIRECTORY, b"/plans"), Opcode.CREATE_DIRECTORY)
    assert (server.root / "plans").is_dir()
    assert _nak(client(Opcode.CREATE_DIRECTORY, b"plans")) == NakCode.FILE_EXISTS
    (server.root / "plans" / "a.txt").write_text("a")
    reply = client(Opcode.REMOVE_DIRECTORY, b"plans")
    assert _nak(reply) == NakCode.FAIL_ERRNO and reply.data[1] == errno.ENOTEMPTY
    _ack(client(Opcode.RENAME, b"plans/a.txt\0plans/b.txt\0"), Opcode.RENAME)
    assert (server.root / "plans" / "b.txt").read_text() == "a"
    reply = client(Opcode.RENAME, b"plans/b.txt")  # no new name
    assert _nak(reply) == NakCode.FAIL_ERRNO and reply.data[1] == errno.EINVAL
    assert _nak(client(Opcode.RENAME, b"gone\0there\0")) == NakCode.FILE_NOT_FOUND
    reply = client(Opcode.REMOVE_FILE, b"plans")
    assert _nak(reply) == NakCode.FAIL_ERRNO and reply.data[1] == errno.EISDIR
    _ack(client(Opcode.REMOVE_FILE, b"/plans/b.txt"), Opcode.REMOVE_FILE)
    assert _nak(client(Opcode.REMOVE_FILE, b"/plans/b.txt")) == NakCode.FILE_NOT_FOUND
    _ack(client(Opcode.REMOVE_DIRECTORY, b"plans"), Opcode.REMOVE_DIRECTORY)
    assert not (server.root / "plans").exists()
    assert _nak(client(Opcode.REMOVE_DIRECTORY, b"plans")) == NakCode.FILE_NOT_FOUND


#: Every opcode that takes one path.
PATH_OPCODES = (
    Opcode.LIST_DIRECTORY, Opcode.LIST_DIRECTORY_WITH_TIME, Opcode.OPEN_FILE_RO,
    Opcode.CREATE_FILE, Opcode.OPEN_FILE_WO, Opcode.REMOVE_FILE, Opcode.CREATE_DIRECTORY,
    Opcode.REMOVE_DIRECTORY, Opcode.TRUNCATE_FILE, Opcode.CALC_FILE_CRC32,
)  # fmt: skip


@pytest.mark.parametrize(
    "path", ["..", "../", "/..", "/../x", "log/../../x", "a/..", "@MAV_LOG/../..", "out/x"]
)
def test_paths_outside_the_root_are_refused(server, tmp_path, path):
    secret = tmp_path / "x"
    secret.write_text("outside")
    os.symlink(tmp_path, server.root / "out")  # a link out of the root
    client = _Client(server)
    raw = path.encode()
    for opcode in PATH_OPCODES:
        assert _nak(client(opcode, raw)) == NakCode.FILE_PROTECTED, opcode.name
    assert _nak(client(Opcode.RENAME, raw + b"\0inside\0")) == NakCode.FILE_PROTECTED
    (server.root / "inside").write_text("in")
    assert _nak(client(Opcode.RENAME, b"inside\0" + raw + b"\0")) == NakCode.FILE_PROTECTED
    assert secret.read_text() == "outside" and (server.root / "inside").exists()
    assert not server.sessions


def test_a_fifo_or_folder_is_refused_without_blocking(server):
    os.mkfifo(server.root / "pipe")  # opening it for reading would wait for a writer
    (server.root / "folder").mkdir()
    client = _Client(server)
    for opcode in (Opcode.OPEN_FILE_RO, Opcode.OPEN_FILE_WO, Opcode.CALC_FILE_CRC32):
        reply = client(opcode, b"pipe")  # write-only with no reader: ENXIO at once
        assert _nak(reply) == NakCode.FAIL_ERRNO and reply.data[1] in (errno.EINVAL, errno.ENXIO)
        reply = client(opcode, b"folder")
        assert _nak(reply) == NakCode.FAIL_ERRNO and reply.data[1] == errno.EISDIR
    assert not server.sessions


def test_absolute_paths_and_mav_log_stay_below_the_root(server):
    (server.root / "log").mkdir()
    (server.root / "log" / "flight.ulg").write_bytes(b"ULog")
    client = _Client(server)
    # /etc/passwd is the root's etc/passwd, not the host's
    assert _nak(client(Opcode.OPEN_FILE_RO, b"/etc/passwd")) == NakCode.FILE_NOT_FOUND
    assert _list(client, "@MAV_LOG") == ["Fflight.ulg\t4"]
    assert _list(client, "@MAV_LOG/") == _list(client, "/log")
    sid = _ack(client(Opcode.OPEN_FILE_RO, b"@MAV_LOG/flight.ulg"), Opcode.OPEN_FILE_RO).session
    assert _ack(client(Opcode.READ_FILE, session=sid, size=4), Opcode.READ_FILE).body == b"ULog"


def test_repeated_request_gets_its_last_reply_again(server):
    client = _Client(server)
    first = _ack(client(Opcode.CREATE_DIRECTORY, b"d", seq=40), Opcode.CREATE_DIRECTORY)
    assert first.seq == 41
    again = client(Opcode.CREATE_DIRECTORY, b"d", seq=40)  # its reply was lost
    assert again == first  # the same ACK, not FILE_EXISTS
    assert _nak(client(Opcode.CREATE_DIRECTORY, b"d", seq=41)) == NakCode.FILE_EXISTS
    # another requester with the same sequence number is served, not answered from the cache
    assert (
        _nak(_Client(server, OTHER)(Opcode.CREATE_DIRECTORY, b"d", seq=41)) == NakCode.FILE_EXISTS
    )
    sid = _ack(client(Opcode.CREATE_FILE, b"d/f", seq=50), Opcode.CREATE_FILE).session
    w = _ack(client(Opcode.WRITE_FILE, b"abcdefgh", session=sid, seq=51), Opcode.WRITE_FILE)
    assert client(Opcode.WRITE_FILE, b"abcdefgh", session=sid, seq=51) == w
    # a longer reply (a read of more than 4 bytes) has no effect and is run again
    ro = _ack(client(Opcode.OPEN_FILE_RO, b"d/f", seq=52), Opcode.OPEN_FILE_RO).session
    r1 = client(Opcode.READ_FILE, session=ro, size=8, seq=53)
    (server.root / "d" / "f").write_bytes(b"12345678")
    r2 = client(Opcode.READ_FILE, session=ro, size=8, seq=53)
    assert (r1.body, r2.body) == (b"abcdefgh", b"12345678")


def test_bad_sizes_unknown_opcodes_and_none(server):
    client = _Client(server)
    assert _nak(client(Opcode.LIST_DIRECTORY, b"/", size=MAX_DATA + 1)) == NakCode.INVALID_DATA_SIZE
    assert _nak(client(77)) == NakCode.UNKNOWN_COMMAND
    _ack(client(Opcode.NONE), Opcode.NONE)
    garbage = Payload.unpack(b"\xff" * 5)
    assert server.handle(garbage, GCS).opcode == Opcode.NAK


def _burst_all(server: FtpServer, client: _Client, sid: int, size: int = MAX_DATA) -> list:
    """Burst-read a whole file as MAVSDK does: a new burst after each one completes."""
    packets: list[Payload] = []
    offset = 0
    while True:
        assert client(Opcode.BURST_READ_FILE, offset=offset, session=sid, size=size) is None
        burst = [p for _, p in server.burst(lambda who: True)]
        assert burst and all(p.session == sid for p in burst)
        assert [p.seq for p in burst] == list(range(burst[0].seq, burst[0].seq + len(burst)))
        assert burst[-1].burst_complete == 1 and not any(p.burst_complete for p in burst[:-1])
        packets += burst
        if burst[-1].opcode == Opcode.NAK:
            assert _nak(burst[-1]) == NakCode.EOF
            return packets
        offset = burst[-1].offset + burst[-1].size


def test_burst_read_streams_the_file_in_35k_bursts(server):
    data = random.Random(4).randbytes(100_000)
    (server.root / "big.bin").write_bytes(data)
    client = _Client(server)
    sid = _ack(client(Opcode.OPEN_FILE_RO, b"big.bin"), Opcode.OPEN_FILE_RO).session
    packets = _burst_all(server, client, sid)
    acks = [p for p in packets if p.opcode == Opcode.ACK]
    assert all(p.req_opcode == Opcode.BURST_READ_FILE for p in packets)
    assert b"".join(p.body for p in acks) == data
    assert [p.offset for p in acks] == [i * MAX_DATA for i in range(len(acks))]
    bursts = [p for p in acks if p.burst_complete]
    ends = [0] + [p.offset + p.size for p in bursts]
    assert len(bursts) == 2  # then the EOF NAK ends the third
    assert all(35_000 < b - a <= 35_000 + MAX_DATA for a, b in itertools.pairwise(ends))
    # a burst of smaller packets, as a client behind a radio asks
    small = _burst_all(server, client, sid, size=100)
    assert b"".join(p.body for p in small if p.opcode == Opcode.ACK) == data
    assert max(p.size for p in small if p.opcode == Opcode.ACK) == 100
    # a burst on no session is refused at once
    assert _nak(client(Opcode.BURST_READ_FILE, session=sid + 9)) == NakCode.INVALID_SESSION


def test_burst_stops_where_room_says_and_goes_on(server):
    (server.root / "f").write_bytes(bytes(10_000))
    client = _Client(server)
    sid = _ack(client(Opcode.OPEN_FILE_RO, b"f"), Opcode.OPEN_FILE_RO).session
    client(Opcode.BURST_READ_FILE, session=sid)
    budget = iter(range(5))
    first = list(server.burst(lambda who: next(budget, None) is not None))
    assert len(first) == 5 and server.streaming
    rest = list(server.burst(lambda who: True))
    assert rest[0][1].offset == 5 * MAX_DATA
    assert rest[-1][1].opcode == Opcode.NAK and not server.streaming


# -- the service on a link -----------------------------------------------------------------


class _Link:
    """What the service uses of a UdpLink: a name, a packer, a send queue."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.mav = mavlink.MAVLink(None, srcSystem=2, srcComponent=1)
        self.queue: deque = deque()

    def send(self, msg, to=None, addresses=None) -> None:
        self.queue.append((msg, to))


def _wire(payload: Payload, sysid: int, compid: int, target=(2, 1)):
    """A FILE_TRANSFER_PROTOCOL request as it arrives: packed by a client, parsed back."""
    client = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    msg = client.file_transfer_protocol_encode(0, *target, payload.pack())
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(client)))


def test_service_answers_the_requester_alone_and_bursts_within_the_queue_share(tmp_path):
    data = random.Random(5).randbytes(200_000)
    (tmp_path / "big.bin").write_bytes(data)
    clock = _Clock()
    links = {"api": _Link("api"), "gcs": _Link("gcs")}
    service = FtpService(links, tmp_path, clock)
    addr = ("127.0.0.1", 40000)
    service.handle(_wire(Payload(0, 0, Opcode.OPEN_FILE_RO, 7, 0, 0, 0, b"big.bin"), 245, 190),
                   addr, links["api"])  # fmt: skip
    assert not links["gcs"].queue
    ((msg, to),) = links["api"].queue
    assert to == addr and (msg.target_system, msg.target_component) == (245, 190)
    reply = Payload.unpack(bytes(msg.payload))
    assert reply.opcode == Opcode.ACK and _u32(reply) == len(data)
    links["api"].queue.clear()
    links["api"].queue.extend([("telemetry", None)] * (FtpService.QUEUE_SHARE - 10))
    service.handle(_wire(Payload(1, reply.session, Opcode.BURST_READ_FILE, 0, 0, 0, 0), 245, 190),
                   addr, links["api"])  # fmt: skip
    assert len(links["api"].queue) == FtpService.QUEUE_SHARE  # ten fitted in the share
    got = bytearray()
    for _ in range(10_000):
        queued = [m for m, _ in links["api"].queue if m != "telemetry"]
        links["api"].queue.clear()
        assert len(queued) <= FtpService.BURST
        for m in queued:
            p = Payload.unpack(bytes(m.payload))
            if p.opcode == Opcode.NAK:
                assert _nak(p) == NakCode.EOF
                assert bytes(got) == data
                return
            assert p.offset == len(got)
            got += p.body
            if p.burst_complete:
                service.handle(_wire(Payload(9, p.session, Opcode.BURST_READ_FILE, 0, 0, 0,
                                             len(got)), 245, 190), addr, links["api"])  # fmt: skip
        clock.now += 0.02
        service.tick()
    raise AssertionError("the burst never finished")


def test_service_without_a_root_naks_every_request():
    links = {"api": _Link("api")}
    service = FtpService(links, None, _Clock())
    service.handle(_wire(Payload(3, 0, Opcode.LIST_DIRECTORY, 1, 0, 0, 0, b"/"), 245, 190),
                   ("127.0.0.1", 1), links["api"])  # fmt: skip
    ((msg, _),) = links["api"].queue
    reply = Payload.unpack(bytes(msg.payload))
    assert reply.opcode == Opcode.NAK and reply.data[0] == NakCode.FAIL and reply.seq == 4


# -- clients on a vehicle ------------------------------------------------------------------

#: The size of the file the clients download (about a megabyte, not a multiple of 239).
BIG_BYTES = 1_000_003


def _vehicle_files(root: Path) -> bytes:
    data = random.Random(6).randbytes(BIG_BYTES)
    (root / "log" / "2026-12-24").mkdir(parents=True, exist_ok=True)
    (root / "big.bin").write_bytes(data)
    (root / "hello.txt").write_text("hello from the vehicle\n")
    return data


@pytest.mark.slow
@pytest.mark.sitl(speed_factor=1.0)
def test_mavsdk_classic_ftp_lists_downloads_uploads_and_refuses_dotdot(sitl, tmp_path):
    pytest.importorskip("mavsdk_grpc")
    from mavsdk_grpc.ftp import FtpError, FtpResult

    data = _vehicle_files(sitl.root_dir)

    async def run() -> float:
        async with classic_system(sitl.url) as drone:
            listing = await drone.ftp.list_directory("/")
            names = {e.name: e for e in listing.entries}
            assert {"big.bin", "hello.txt", "log", "etc"} <= set(names)
            assert names["big.bin"].size_bytes == BIG_BYTES
            assert str(names["log"].entry_type) == "DIRECTORY"
            start = time.monotonic()
            async for _progress in drone.ftp.download("/big.bin", str(tmp_path), True):
                pass
            elapsed = time.monotonic() - start
            assert (tmp_path / "big.bin").read_bytes() == data
            async for _progress in drone.ftp.download("/hello.txt", str(tmp_path), False):
                pass
            assert (tmp_path / "hello.txt").read_text() == "hello from the vehicle\n"
            up = tmp_path / "upload.bin"
            up.write_bytes(random.Random(7).randbytes(10_000))
            async for _progress in drone.ftp.upload(str(up), "/log"):
                pass
            assert (sitl.root_dir / "log" / "upload.bin").read_bytes() == up.read_bytes()
            assert await drone.ftp.are_files_identical(str(up), "/log/upload.bin")
            await drone.ftp.rename("/log/upload.bin", "/log/renamed.bin")
            await drone.ftp.remove_file("/log/renamed.bin")
            assert not (sitl.root_dir / "log" / "renamed.bin").exists()
            with pytest.raises(FtpError) as refused:
                await drone.ftp.list_directory("/log/../..")
            assert refused.value._result.result == FtpResult.Result.FILE_PROTECTED
            with pytest.raises(FtpError) as refused:
                async for _progress in drone.ftp.download("/../etc/passwd", str(tmp_path), True):
                    pass
            assert refused.value._result.result == FtpResult.Result.FILE_PROTECTED
            return elapsed

    elapsed = asyncio.run(run())
    print(f"MAVSDK classic burst download: {BIG_BYTES / elapsed / 1e6:.2f} MB/s ({elapsed:.2f} s)")
    assert sitl.alive()


@pytest.mark.slow
@pytest.mark.sitl(speed_factor=1.0)
def test_mavsdk_native_ftp_lists_downloads_uploads_and_refuses_dotdot(sitl, tmp_path):
    pytest.importorskip("mavsdk")
    from mavsdk.plugins.ftp import Ftp, FtpError, FtpResult
    from mavsdk.plugins.telemetry import Telemetry

    data = _vehicle_files(sitl.root_dir)
    with native_system(sitl.url) as system:
        ftp = Ftp(system)
        names = {e.name: e for e in ftp.list_directory("/").entries}
        assert {"big.bin", "hello.txt", "log", "etc"} <= set(names)
        assert names["big.bin"].size_bytes == BIG_BYTES
        done = threading.Event()
        results = []

        def on_download(result, progress, _user_data=None) -> None:
            if result != FtpResult.NEXT:
                results.append(result)
                done.set()

        stamps: list[int] = []
        telemetry = Telemetry(system)
        telemetry.subscribe_attitude_quaternion(lambda q, _ud: stamps.append(q.timestamp_us))
        _wait(lambda: len(stamps) > 5, 10, "attitude")
        start = time.monotonic()
        first_stamp = len(stamps)
        ftp.download_async("/big.bin", str(tmp_path), True, on_download)
        assert done.wait(60), "download never ended"
        elapsed = time.monotonic() - start
        during = stamps[first_stamp:]
        assert results == [FtpResult.SUCCESS]
        assert (tmp_path / "big.bin").read_bytes() == data
        # Telemetry kept flowing: ATTITUDE_QUATERNION at 50 Hz of vehicle time, no gap of
        # more than a few periods while the megabyte came.
        assert len(during) >= 10
        gaps = [(b - a) * 1e-6 for a, b in itertools.pairwise(during)]
        assert max(gaps) < 0.2, f"telemetry stalled {max(gaps):.2f} s"
        assert len(during) >= 0.8 * 50 * (during[-1] - during[0]) * 1e-6
        up = tmp_path / "upload.bin"
        up.write_bytes(random.Random(8).randbytes(5_000))
        done.clear()
        results.clear()
        ftp.upload_async(str(up), "/log", on_download)
        assert done.wait(60), "upload never ended"
        assert results == [FtpResult.SUCCESS]
        assert (sitl.root_dir / "log" / "upload.bin").read_bytes() == up.read_bytes()
        assert ftp.are_files_identical(str(up), "/log/upload.bin")
        with pytest.raises(FtpError) as refused:
            ftp.list_directory("/log/../../")
        assert refused.value.result == FtpResult.FILE_PROTECTED
        done.clear()
        results.clear()
        ftp.download_async("/../etc/passwd", str(tmp_path), True, on_download)
        assert done.wait(60), "download never ended"
        assert results == [FtpResult.FILE_PROTECTED]
    print(f"MAVSDK native burst download: {BIG_BYTES / elapsed / 1e6:.2f} MB/s ({elapsed:.2f} s)")
    assert sitl.alive()


@pytest.mark.slow
@needs_mavproxy
@pytest.mark.sitl(speed_factor=1.0)
def test_mavproxy_ftp_lists_fetches_and_refuses_dotdot(sitl, tmp_path):
    from groundstation.sitl import instance_ports

    _vehicle_files(sitl.root_dir)
    with MavproxySession(instance_ports(sitl.instance)[1], tmp_path) as mavproxy:
        mavproxy.wait_for("online system")
        mavproxy.send("ftp list /")
        mavproxy.wait_for("Total size")
        listing = mavproxy.output
        assert " D log" in listing and " D etc" in listing
        assert f"big.bin\t{BIG_BYTES}" in listing and "hello.txt\t23" in listing
        mavproxy.send("ftp get hello.txt got.txt")
        mavproxy.wait_for("Wrote 23 bytes to got.txt")
        assert (tmp_path / "got.txt").read_text() == "hello from the vehicle\n"
        mavproxy.send("ftp list /../")
        mavproxy.wait_for("LIST: OP")
        refused = next(line for line in mavproxy.lines if "LIST: OP" in line)
        assert "opcode:129" in refused and f"[{NakCode.FILE_PROTECTED}]" in refused
    assert sitl.alive()
