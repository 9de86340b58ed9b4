"""MAVLink FTP (FILE_TRANSFER_PROTOCOL) over the instance's folder, as PX4's ``mavlink_ftp``.

The root is the instance's folder (``VehicleServices.files_root``, PX4 SITL's
``rootfs/N``): a path names a place below it whether or not it starts with ``/``
(``/log`` and ``log`` are the same folder), and PX4's virtual ``@MAV_LOG`` prefix names
its ``log/`` folder. A path with a ``..`` component, or one that leads outside the root
through a link, is refused with NAK ``FILE_PROTECTED``, as PX4 refuses traversal.

Every request (the 251-byte payload: ``Payload``) is answered with the request's header
turned round, as PX4 does it in place: the sequence number plus one, ``req_opcode`` the
request's opcode, ``opcode`` ACK or NAK; a NAK carries its ``NakCode`` in ``data[0]``
(and for ``FAIL_ERRNO`` the errno in ``data[1]``; ``EEXIST`` becomes ``FILE_EXISTS`` and
``ENOENT`` ``FILE_NOT_FOUND``). Opcodes: those of ``Opcode``, PX4's set with
``ListDirectoryWithTime``; others are NAK ``UNKNOWN_COMMAND``, a ``size`` over 239 is
``INVALID_DATA_SIZE``.

- Sessions: at most ``MAX_SESSIONS`` files open at once (PX4 main's three; NAK
  ``NO_SESSIONS_AVAILABLE`` beyond), each its opener's alone (its link, address, system
  and component): another client's read, write or terminate of it is ``INVALID_SESSION``.
  ``ResetSessions`` closes every session of every client, as the protocol says. Sessions
  idle for ``IDLE_CLOSE_S`` (wall clock; a burst in progress counts as activity) are
  closed. PX4 hands out the session id in the open's ACK; here that id is the one the
  client put in its open request unless the client has a session of that id open already
  (then the lowest free one; ids are told apart by their owner), so clients that pick
  their own (MAVProxy, as for ArduPilot) and clients that always send 0 and ignore the
  ACK's id (MAVSDK) both find their session, whoever else has files open.
- A request repeated with the sequence number of the last one answered (its reply lost)
  gets that reply again without being run again, for replies of at most 4 data bytes
  (the ones with effects: opens, writes, removes...), as PX4 keeps them; longer replies
  (reads, listings) have no effect and are run again.
- ``BurstReadFile`` streams ACKs of the file from the offset asked for, one sequence
  number each (from the request's plus one), ``size`` bytes each (0 or over 239: 239), in
  bursts of a little over 35 000 bytes (PX4's): the last packet of a burst has
  ``burst_complete`` set and the client asks for the next. The end of the file is a NAK
  ``EOF`` with ``burst_complete``. Burst packets share the link's send queue and byte
  rate with telemetry, so they are queued by ``pump`` (when a burst is asked for and on
  every tick of the endpoint) within ``RATE_BYTES_S`` per wall second for all sessions
  together, at most ``BURST`` at once and only while the link's queue is shorter than
  ``QUEUE_SHARE``: a download never makes the queue drop a telemetry message.
- ``CalcFileCRC32`` answers the CRC-32 PX4 and MAVSDK compute (``crc32``: zlib's
  polynomial without its pre- and post-inversion).

Replies go to the requester alone: its link and UDP address, with its system and
component as the target.
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from enum import IntEnum
from pathlib import Path
from typing import NamedTuple

from autopilot.mavlink.link import LINK_RATE_BYTES_S, MAX_SENDS_PER_FLUSH, Address, UdpLink
from autopilot.mavlink.rate_budget import RateBudget

#: Bytes of FILE_TRANSFER_PROTOCOL.payload.
PAYLOAD_LEN = 251
#: seq_number(u16) session opcode size req_opcode burst_complete padding (u8) offset(u32).
_HEADER = struct.Struct("<HBBBBBxI")
#: Data bytes a payload carries at most (PX4's kMaxDataLength).
MAX_DATA = PAYLOAD_LEN - _HEADER.size
#: Sessions open at once at most (PX4 main's kMaxSessions).
MAX_SESSIONS = 3
#: Sessions with no request for this long are closed (wall clock, s; PX4 main's 30 s).
IDLE_CLOSE_S = 30.0
#: A burst ends after the packet that takes it past this many bytes (PX4's 35 K chunks).
BURST_CHUNK_BYTES = 35_000
#: Where ``@MAV_LOG`` leads (PX4's ``PX4_STORAGEDIR "/log"``).
MAV_LOG_PREFIX = "@MAV_LOG"
LOG_FOLDER = "log"
#: Bytes of a MAVLink 2 frame around a full FILE_TRANSFER_PROTOCOL payload (unsigned).
_FRAME_BYTES = 12 + 3 + PAYLOAD_LEN


class Opcode(IntEnum):
    """Request and reply opcodes (PX4's ``MavlinkFTP::Opcode``)."""

    NONE = 0
    TERMINATE_SESSION = 1
    RESET_SESSIONS = 2
    LIST_DIRECTORY = 3
    OPEN_FILE_RO = 4
    READ_FILE = 5
    CREATE_FILE = 6
    WRITE_FILE = 7
    REMOVE_FILE = 8
    CREATE_DIRECTORY = 9
    REMOVE_DIRECTORY = 10
    OPEN_FILE_WO = 11
    TRUNCATE_FILE = 12
    RENAME = 13
    CALC_FILE_CRC32 = 14
    BURST_READ_FILE = 15
    LIST_DIRECTORY_WITH_TIME = 16
    ACK = 128
    NAK = 129


class NakCode(IntEnum):
    """What a NAK's ``data[0]`` says (PX4's ``MavlinkFTP::ErrorCode``)."""

    NONE = 0
    FAIL = 1
    FAIL_ERRNO = 2
    INVALID_DATA_SIZE = 3
    INVALID_SESSION = 4
    NO_SESSIONS_AVAILABLE = 5
    EOF = 6
    UNKNOWN_COMMAND = 7
    FILE_EXISTS = 8
    FILE_PROTECTED = 9
    FILE_NOT_FOUND = 10


def crc32(data: bytes, crc: int = 0) -> int:
    """The CRC-32 of MAVLink FTP (PX4's ``crc32part``, MAVSDK's ``Crc32``): zlib's
    reflected 0xEDB88320 polynomial started at 0 and not inverted at the end, continued
    from ``crc``."""
    return zlib.crc32(data, crc ^ 0xFFFFFFFF) ^ 0xFFFFFFFF


@dataclass(frozen=True)
class Payload:
    """The FILE_TRANSFER_PROTOCOL payload: header fields and ``data`` (``size`` bytes of
    it count; the rest of the 239 is padding)."""

    seq: int = 0
    session: int = 0
    opcode: int = 0
    size: int = 0
    req_opcode: int = 0
    burst_complete: int = 0
    offset: int = 0
    data: bytes = b""

    @classmethod
    def unpack(cls, raw: bytes) -> Payload:
        raw = bytes(raw).ljust(PAYLOAD_LEN, b"\0")
        seq, session, opcode, size, req_opcode, burst_complete, offset = _HEADER.unpack_from(raw)
        data = raw[_HEADER.size : PAYLOAD_LEN]
        return cls(seq, session, opcode, size, req_opcode, burst_complete, offset, data)

    def pack(self) -> bytes:
        """The 251 bytes on the wire, ``data`` cut to ``size``, zero-padded."""
        head = _HEADER.pack(
            self.seq & 0xFFFF, self.session, self.opcode, self.size, self.req_opcode,
            self.burst_complete, self.offset & 0xFFFFFFFF,
        )  # fmt: skip
        return (head + self.data[: self.size]).ljust(PAYLOAD_LEN, b"\0")

    @property
    def body(self) -> bytes:
        """The ``size`` bytes of data that count."""
        return self.data[: min(self.size, MAX_DATA)]

    def text(self) -> bytes:
        """The data as a C string: up to the first NUL within ``size`` (PX4's
        ``_data_as_cstring``)."""
        return self.body.split(b"\0", 1)[0]


class FtpError(Exception):
    """A request that fails with ``code`` (and ``errno`` for ``FAIL_ERRNO``)."""

    def __init__(self, code: NakCode, err: int = 0) -> None:
        super().__init__(code.name)
        self.code = code
        self.errno = err

    @classmethod
    def from_os(cls, exc: OSError) -> FtpError:
        err = exc.errno or errno.EIO
        if err == errno.EEXIST:
            return cls(NakCode.FILE_EXISTS)
        if err == errno.ENOENT:
            return cls(NakCode.FILE_NOT_FOUND)
        return cls(NakCode.FAIL_ERRNO, err)


class Requester(NamedTuple):
    """Who sent a request: the link's name, the UDP address, the system and component."""

    link: str
    addr: Address
    sysid: int
    compid: int


@dataclass(eq=False)
class Session:
    """One open file of one requester; while ``streaming``, a burst read in progress."""

    id: int
    owner: Requester
    fd: int
    file_size: int
    streaming: bool = False
    stream_offset: int = 0
    stream_seq: int = 0
    stream_size: int = MAX_DATA
    stream_sent: int = 0


@dataclass
class _LastReply:
    requester: Requester
    reply: Payload


class FtpServer:
    """The file operations, sessions and burst reads of MAVLink FTP over ``root`` (see
    module docstring), free of sockets: ``handle`` answers one request, ``burst`` yields
    the next burst packets. ``clock`` is the wall clock (monotonic s)."""

    def __init__(self, root: Path, clock: Callable[[], float]) -> None:
        self.root = Path(os.path.realpath(root))
        self.clock = clock
        self.sessions: list[Session] = []
        self._last: _LastReply | None = None
        self._active_at = clock()
        self._burst_turn = 0

    # -- requests -------------------------------------------------------------------------

    def handle(self, request: Payload, requester: Requester) -> Payload | None:
        """The reply to ``request`` from ``requester`` (None: a burst started, its packets
        come from ``burst``)."""
        self._active_at = self.clock()
        if request.size > MAX_DATA:
            return self._reply(request, requester, FtpError(NakCode.INVALID_DATA_SIZE))
        last = self._last
        if (
            last is not None
            and last.requester == requester
            and (request.seq + 1) & 0xFFFF == last.reply.seq
        ):
            return last.reply  # its reply was lost: the same again, not run again
        self._last = None
        try:
            reply = self._run(request, requester)
        except FtpError as exc:
            return self._reply(request, requester, exc)
        except OSError as exc:
            return self._reply(request, requester, FtpError.from_os(exc))
        if reply is None:
            return None
        return self._reply(reply, requester)

    def _run(self, req: Payload, who: Requester) -> Payload | None:
        op = req.opcode
        if op == Opcode.NONE:
            return req
        if op == Opcode.TERMINATE_SESSION:
            self._close(self._session(req, who))
            return replace(req, size=0)
        if op == Opcode.RESET_SESSIONS:
            for s in list(self.sessions):
                self._close(s)
            return replace(req, size=0)
        if op in (Opcode.LIST_DIRECTORY, Opcode.LIST_DIRECTORY_WITH_TIME):
            return self._list(req, with_time=op == Opcode.LIST_DIRECTORY_WITH_TIME)
        if op == Opcode.OPEN_FILE_RO:
            return self._open(req, who, os.O_RDONLY)
        if op == Opcode.CREATE_FILE:
            return self._open(req, who, os.O_CREAT | os.O_TRUNC | os.O_WRONLY)
        if op == Opcode.OPEN_FILE_WO:
            return self._open(req, who, os.O_CREAT | os.O_WRONLY)
        if op == Opcode.READ_FILE:
            return self._read(req, who)
        if op == Opcode.BURST_READ_FILE:
            s = self._session(req, who)
            s.streaming, s.stream_offset, s.stream_sent = True, req.offset, 0
            s.stream_seq = (req.seq + 1) & 0xFFFF
            s.stream_size = req.size if 0 < req.size <= MAX_DATA else MAX_DATA
            return None
        if op == Opcode.WRITE_FILE:
            s = self._session(req, who)
            written = os.pwrite(s.fd, req.body, req.offset)
            return replace(req, size=4, data=struct.pack("<I", written))
        if op == Opcode.REMOVE_FILE:
            os.unlink(self.resolve(req.text()))
            return replace(req, size=0)
        if op == Opcode.TRUNCATE_FILE:
            os.truncate(self.resolve(req.text()), req.offset)
            return replace(req, size=0)
        if op == Opcode.CREATE_DIRECTORY:
            os.mkdir(self.resolve(req.text()), 0o777)
            return replace(req, size=0)
        if op == Opcode.REMOVE_DIRECTORY:
            os.rmdir(self.resolve(req.text()))
            return replace(req, size=0)
        if op == Opcode.RENAME:
            old, sep, rest = req.body.partition(b"\0")
            new = rest.split(b"\0", 1)[0]
            if not sep or not old or not new:
                raise FtpError(NakCode.FAIL_ERRNO, errno.EINVAL)
            os.rename(self.resolve(old), self.resolve(new))
            return replace(req, size=0)
        if op == Opcode.CALC_FILE_CRC32:
            return replace(req, size=4, data=struct.pack("<I", self._crc(req.text())))
        raise FtpError(NakCode.UNKNOWN_COMMAND)

    def _reply(self, reply: Payload, who: Requester, error: FtpError | None = None) -> Payload:
        """``reply`` as the answer (ACK, or NAK with ``error``), kept for a repeat when it
        is short, as PX4 keeps it."""
        if error is None:
            out = replace(reply, seq=(reply.seq + 1) & 0xFFFF, req_opcode=reply.opcode,
                          opcode=Opcode.ACK)  # fmt: skip
        else:
            data = bytes([error.code, error.errno & 0xFF])
            out = replace(
                reply, seq=(reply.seq + 1) & 0xFFFF, req_opcode=reply.opcode, opcode=Opcode.NAK,
                size=2 if error.code == NakCode.FAIL_ERRNO else 1, data=data,
            )  # fmt: skip
        self._remember(out, who)
        return out

    def _remember(self, out: Payload, who: Requester) -> None:
        retry_sessions = out.opcode == Opcode.NAK and out.data[0] == NakCode.NO_SESSIONS_AVAILABLE
        if out.size <= 4 and not retry_sessions:
            self._last = _LastReply(who, out)

    # -- paths ----------------------------------------------------------------------------

    def resolve(self, raw: bytes) -> Path:
        """The place ``raw`` names below the root; FtpError FILE_PROTECTED for a ``..``
        component or a place outside the root (through a link)."""
        text = os.fsdecode(raw)
        base = self.root
        head, sep, rest = text.partition("/")
        if head == MAV_LOG_PREFIX:
            base, text = self.root / LOG_FOLDER, sep + rest
        if ".." in text.split("/"):
            raise FtpError(NakCode.FILE_PROTECTED)
        path = base / text.lstrip("/")
        real = os.path.realpath(path)
        if real != str(self.root) and not real.startswith(str(self.root) + os.sep):
            raise FtpError(NakCode.FILE_PROTECTED)
        return path

    # -- operations -----------------------------------------------------------------------

    def _list(self, req: Payload, with_time: bool) -> Payload:
        folder = self.resolve(req.text())
        try:
            entries = sorted(os.scandir(folder), key=lambda e: e.name)
        except OSError:
            raise FtpError(NakCode.FILE_NOT_FOUND) from None
        out = bytearray()
        for entry in entries[req.offset :]:
            item = _dirent(entry, with_time)
            if len(item) + 1 > MAX_DATA:
                item = b"S"  # a name no payload carries: skipped, the listing goes on
            if len(out) + len(item) + 1 > MAX_DATA:
                break
            out += item + b"\0"
        if not out:
            raise FtpError(NakCode.EOF)
        return replace(req, size=len(out), data=bytes(out))

    def _open(self, req: Payload, who: Requester, flags: int) -> Payload:
        if len(self.sessions) >= MAX_SESSIONS:
            raise FtpError(NakCode.NO_SESSIONS_AVAILABLE)
        fd, info = _open_regular(self.resolve(req.text()), flags)
        used = {s.id for s in self.sessions if s.owner == who}
        sid = req.session if req.session not in used else min(set(range(256)) - used)
        size = info.st_size & 0xFFFFFFFF
        self.sessions.append(Session(sid, who, fd, size))
        return replace(req, session=sid, size=4, data=struct.pack("<I", size))

    def _read(self, req: Payload, who: Requester) -> Payload:
        s = self._session(req, who)
        count = req.size if 0 < req.size <= MAX_DATA else MAX_DATA
        data = os.pread(s.fd, count, req.offset)
        if not data:
            raise FtpError(NakCode.EOF)
        return replace(req, size=len(data), data=data)

    def _crc(self, raw: bytes) -> int:
        fd, _info = _open_regular(self.resolve(raw), os.O_RDONLY)
        crc = 0
        with open(fd, "rb") as f:
            while chunk := f.read(65536):
                crc = crc32(chunk, crc)
        return crc

    # -- sessions -------------------------------------------------------------------------

    def _session(self, req: Payload, who: Requester) -> Session:
        for s in self.sessions:
            if s.id == req.session and s.owner == who:
                return s
        raise FtpError(NakCode.INVALID_SESSION)

    def _close(self, session: Session) -> None:
        self.sessions.remove(session)
        self._last = None
        with contextlib.suppress(OSError):
            os.close(session.fd)

    def close_all(self) -> None:
        for s in list(self.sessions):
            self._close(s)

    def close_idle(self) -> None:
        """Close every session when nothing was asked (or streamed) for ``IDLE_CLOSE_S``."""
        if self.sessions and self.clock() - self._active_at > IDLE_CLOSE_S:
            self.close_all()

    # -- bursts ---------------------------------------------------------------------------

    @property
    def streaming(self) -> bool:
        return any(s.streaming for s in self.sessions)

    def burst(self, room: Callable[[Requester], bool]) -> Iterator[tuple[Requester, Payload]]:
        """Burst packets of the sessions streaming, one each in turn, for as long as
        ``room`` (asked before each) says there is room for one more to its owner."""
        while True:
            streams = [s for s in self.sessions if s.streaming and room(s.owner)]
            if not streams:
                return
            s = streams[self._burst_turn % len(streams)]
            self._burst_turn += 1
            self._active_at = self.clock()
            yield s.owner, self._burst_packet(s)

    def _burst_packet(self, s: Session) -> Payload:
        seq, s.stream_seq = s.stream_seq, (s.stream_seq + 1) & 0xFFFF
        head = Payload(seq, s.id, Opcode.ACK, 0, Opcode.BURST_READ_FILE, 0, s.stream_offset)
        try:
            data = os.pread(s.fd, s.stream_size, s.stream_offset)
        except OSError as exc:
            err = exc.errno or errno.EIO
            s.streaming = False
            out = replace(head, opcode=Opcode.NAK, burst_complete=1, size=2,
                          data=bytes([NakCode.FAIL_ERRNO, err & 0xFF]))  # fmt: skip
        else:
            if not data:
                s.streaming = False
                out = replace(head, opcode=Opcode.NAK, burst_complete=1, size=1,
                              data=bytes([NakCode.EOF]))  # fmt: skip
            else:
                s.stream_offset += len(data)
                s.stream_sent += len(data)
                done = s.stream_sent > BURST_CHUNK_BYTES
                if done:
                    s.streaming, s.stream_sent = False, 0
                out = replace(head, size=len(data), data=data, burst_complete=int(done))
        self._remember(out, s.owner)
        return out


def _open_regular(path: Path, flags: int) -> tuple[int, os.stat_result]:
    """``path`` opened with ``flags`` (mode 666 where it is created) and its status, if it
    is a regular file; a folder is ``EISDIR`` and anything else (a FIFO, a device)
    ``EINVAL``, opened without blocking so that neither can stall the vehicle."""
    fd = os.open(path, flags | os.O_NONBLOCK | os.O_CLOEXEC, 0o666)
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            err = errno.EISDIR if stat.S_ISDIR(info.st_mode) else errno.EINVAL
            raise FtpError(NakCode.FAIL_ERRNO, err)
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd, info


def _dirent(entry: os.DirEntry, with_time: bool) -> bytes:
    """One listing entry: ``F<name>\\t<size>``, ``D<name>`` (with time: both with
    ``\\t<size>\\t<mtime>``, a folder's size 0), or ``S`` for anything else (links too,
    as PX4 lists a link by its own type)."""
    try:
        if entry.is_symlink():
            return b"S"
        if entry.is_file(follow_symlinks=False):
            kind, info = b"F", entry.stat(follow_symlinks=False)
            size = info.st_size & 0xFFFFFFFF
        elif entry.is_dir(follow_symlinks=False):
            kind, info = b"D", entry.stat(follow_symlinks=False)
            size = 0
        else:
            return b"S"
    except OSError:
        return b"S"
    name = os.fsencode(entry.name)
    if with_time:
        return kind + name + f"\t{size}\t{int(info.st_mtime) & 0xFFFFFFFF}".encode()
    if kind == b"F":
        return kind + name + f"\t{size}".encode()
    return kind + name


class FtpService:
    """MAVLink FTP of one vehicle (see module docstring) on its ``links`` (by name), over
    ``root``; ``clock`` is the wall clock (monotonic s). Without a root every request is
    NAK ``FAIL``."""

    #: Bytes of burst packets sent per wall second at most (all sessions together): half
    #: the link's rate, the other half is the telemetry's.
    RATE_BYTES_S = LINK_RATE_BYTES_S / 2
    #: Burst packets queued at once at most.
    BURST = 128
    #: Burst packets are queued only while the link's queue is shorter than this.
    QUEUE_SHARE = MAX_SENDS_PER_FLUSH // 2

    def __init__(
        self, links: dict[str, UdpLink], root: Path | None, clock: Callable[[], float]
    ) -> None:
        self.links = links
        self.clock = clock
        self.server = None if root is None else FtpServer(root, clock)
        self._budget = RateBudget(self.RATE_BYTES_S, self.BURST * _FRAME_BYTES, clock)

    def handle(self, msg, addr: Address, link: UdpLink) -> None:
        """Answer one FILE_TRANSFER_PROTOCOL request from ``addr`` on ``link``."""
        request = Payload.unpack(bytes(msg.payload))
        if request.opcode in (Opcode.ACK, Opcode.NAK):
            return  # another server's reply, not a request
        who = Requester(link.name, addr, msg.get_srcSystem(), msg.get_srcComponent())
        if self.server is None:
            reply = replace(request, seq=(request.seq + 1) & 0xFFFF, req_opcode=request.opcode,
                            opcode=Opcode.NAK, size=1, data=bytes([NakCode.FAIL]))  # fmt: skip
        else:
            reply = self.server.handle(request, who)
        if reply is not None:
            self._send(who, reply)
        if self.server is not None and self.server.streaming:
            self.pump()

    def tick(self) -> None:
        """Stream the bursts in progress; close sessions left idle."""
        if self.server is None:
            return
        self.server.close_idle()
        if self.server.streaming:
            self.pump()

    def pump(self) -> None:
        """Queue what the budget allows of the bursts in progress."""
        budget = self._budget
        budget.refill()
        queued = 0

        def room(who: Requester) -> bool:
            link = self.links.get(who.link)
            return (
                link is not None
                and queued < self.BURST
                and budget.available >= _FRAME_BYTES
                and len(link.queue) < self.QUEUE_SHARE
            )

        for who, packet in self.server.burst(room):
            self._send(who, packet)
            budget.spend(_FRAME_BYTES)
            queued += 1

    def _send(self, who: Requester, payload: Payload) -> None:
        link = self.links.get(who.link)
        if link is None:
            return
        msg = link.mav.file_transfer_protocol_encode(0, who.sysid, who.compid, payload.pack())
        link.send(msg, who.addr)

    def close(self) -> None:
        if self.server is not None:
            self.server.close_all()


__all__ = [
    "MAX_DATA",
    "MAX_SESSIONS",
    "FtpServer",
    "FtpService",
    "NakCode",
    "Opcode",
    "Payload",
    "Requester",
    "crc32",
]
