"""The MAVLink log download protocol (LOG_*) over the instance's flight logs, as PX4's
``mavlink_log_handler``.

The logs are the ``.ulg`` files in the date folders of the instance root's ``log/``
(PX4's layout: ``log/YYYY-MM-DD/HH_MM_SS.ulg``), the one the logger is writing included,
listed with its size at the time of the list, as PX4 does. Ids are 0-based in the order of
the folder and file names, which is the order of the flights (PX4 takes the directory's
order, which a file system does not define).

- ``LOG_REQUEST_LIST`` (start, end) scans the folder again and answers one ``LOG_ENTRY``
  per log from ``start`` to ``end`` (0xFFFF: the last one): ``id``, ``num_logs``,
  ``last_log_num`` (the id of the last entry of this answer), ``size`` (bytes) and
  ``time_utc`` (the file's modification time, Unix s). With no logs it is answered by one
  entry with ``id`` 0 and ``num_logs`` 0, as the MAVLink log protocol says; a ``start``
  beyond the logs gets no answer.
- ``LOG_REQUEST_DATA`` (id, ofs, count) answers ``LOG_DATA`` of 90 bytes each (the last of
  the file shorter, its ``count`` the bytes it carries) from ``ofs`` on, until ``count``
  bytes are sent (in whole 90-byte pieces, as PX4) or the file as listed ends. A new
  request replaces the requester's one in progress: this is how MAVSDK asks for the file
  in chunks and for the pieces it missed. An id that is not listed, or an ``ofs`` at or
  beyond the end, stops the requester's download and gets no answer (PX4's). A request
  before any list lists the folder first (PX4 ignores it; the ids are the same).
- ``LOG_REQUEST_END`` stops the requester's transfer; ``LOG_ERASE`` stops every transfer
  and removes everything below ``log/`` (links are neither listed nor followed).

Replies go to the requester alone (its link and address); each requester has its own
transfer, so that two clients can download at once. The answers are streamed by ``pump``
(at once when a request comes, and on every tick of the endpoint) within a budget, because
they share the link's send queue and byte rate with telemetry: all LOG_* traffic together
takes at most ``RATE_BYTES_S`` per wall second and ``BURST`` messages at once, and is
queued only while the link's queue is shorter than ``QUEUE_SHARE`` (so a download never
makes the queue drop a telemetry message or wait behind more than one flush). MAVSDK asks
for 128 pieces at a time and the next chunk as soon as one is complete, so a burst answers
a chunk in the poll its request came in.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections import OrderedDict, deque
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink.link import LINK_RATE_BYTES_S, MAX_SENDS_PER_FLUSH, Address, UdpLink
from autopilot.mavlink.rate_budget import RateBudget

#: The logger's folder inside the instance root (PX4's ``PX4_STORAGEDIR "/log"``).
LOG_FOLDER = "log"
LOG_SUFFIX = ".ulg"
#: Bytes one LOG_DATA carries at most.
LOG_DATA_LEN = 90
#: LOG_REQUEST_LIST.end meaning "to the last log".
LAST_LOG = 0xFFFF
#: Most ids a LOG_ENTRY can carry (uint16).
MAX_LOGS = 0xFFFF
#: Bytes of a MAVLink 2 frame besides the payload (unsigned).
_FRAME_OVERHEAD = 12
_DATA_FRAME_BYTES = _FRAME_OVERHEAD + mavlink.MAVLink_log_data_message.unpacker.size
_ENTRY_FRAME_BYTES = _FRAME_OVERHEAD + mavlink.MAVLink_log_entry_message.unpacker.size
_HANDLED = frozenset({"LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_REQUEST_END", "LOG_ERASE"})


@dataclass(frozen=True)
class LogFile:
    """One log as listed: its file, size (bytes) and modification time (Unix s)."""

    path: Path
    size_bytes: int
    time_utc: int


def list_logs(log_dir: Path | None) -> list[LogFile]:
    """The ``.ulg`` files in the date folders of ``log_dir`` (PX4 lists no stray files at
    its top), by folder then file name; links and unreadable entries are left out."""
    if log_dir is None:
        return []
    logs: list[LogFile] = []
    try:
        folders = sorted(
            (e for e in os.scandir(log_dir) if e.is_dir(follow_symlinks=False)),
            key=lambda e: e.name,
        )
    except OSError:
        return []
    for folder in folders:
        try:
            files = sorted(os.scandir(folder.path), key=lambda e: e.name)
        except OSError:
            continue
        for entry in files:
            if not entry.name.endswith(LOG_SUFFIX) or not entry.is_file(follow_symlinks=False):
                continue
            try:
                st = entry.stat(follow_symlinks=False)
            except OSError:
                continue
            size = min(st.st_size, 0xFFFFFFFF)
            logs.append(LogFile(Path(entry.path), size, max(int(st.st_mtime), 0)))
            if len(logs) >= MAX_LOGS:
                return logs
    return logs


def erase_logs(log_dir: Path | None) -> None:
    """Remove everything below ``log_dir`` (kept itself), as PX4's LOG_ERASE: files, date
    folders, and links themselves (never what they point to); what cannot be removed is
    skipped."""
    if log_dir is None or not log_dir.is_dir() or log_dir.is_symlink():
        return
    for top, dirs, files in os.walk(log_dir, topdown=False):  # walk follows no links
        for name in files:
            with contextlib.suppress(OSError):
                Path(top, name).unlink()
        for name in dirs:
            path = Path(top, name)
            with contextlib.suppress(OSError):
                if path.is_symlink():
                    path.unlink()
                else:
                    path.rmdir()


@dataclass
class _Transfer:
    """One requester's entries still to list and the download in progress."""

    link: UdpLink
    addr: Address
    #: Ids of the LOG_ENTRYs still to send, and the entry that ends this answer.
    entries: deque[int] = field(default_factory=deque)
    last_entry: int = 0
    #: The log being sent (None: none), the next offset and where the request ends.
    log: LogFile | None = None
    log_id: int = 0
    offset: int = 0
    end: int = 0

    @property
    def idle(self) -> bool:
        return not self.entries and self.log is None


class LogTransferService:
    """Answers the LOG_* messages of one vehicle (see module docstring) from the logs in
    ``files_root / "log"``; ``clock`` is the wall clock (monotonic s)."""

    #: Bytes of LOG_* messages sent per wall second at most (all requesters together):
    #: half the link's rate, the other half is the telemetry's.
    RATE_BYTES_S = LINK_RATE_BYTES_S / 2
    #: LOG_* messages queued at once at most (one MAVSDK chunk of LOG_DATA).
    BURST = 128
    #: Bursts the byte budget saves up at most: a chunk asked for after a pause goes at
    #: once, in the poll its request came in, without raising the rate over a second.
    SAVED_BURSTS = 4
    #: LOG_* messages are queued only while the link's queue is shorter than this.
    QUEUE_SHARE = MAX_SENDS_PER_FLUSH // 2
    #: Requesters with a transfer kept at most (a new one beyond ends the oldest's).
    MAX_REQUESTERS = 4

    def __init__(self, files_root: Path | None, clock: Callable[[], float]) -> None:
        self.log_dir = None if files_root is None else Path(files_root) / LOG_FOLDER
        self.clock = clock
        #: The logs as last listed: what the ids of LOG_REQUEST_DATA refer to.
        self.logs: list[LogFile] | None = None
        self._transfers: OrderedDict[Hashable, _Transfer] = OrderedDict()
        self._budget = RateBudget(
            self.RATE_BYTES_S, self.SAVED_BURSTS * self.BURST * _DATA_FRAME_BYTES, clock
        )

    def handle(self, msg, addr: Address, link: UdpLink) -> None:
        """Take one LOG_* message from ``addr`` on ``link`` and send what it asks for (a
        LOG_ENTRY or LOG_DATA, a vehicle's messages, are ignored)."""
        kind = msg.get_type()
        if kind not in _HANDLED:
            return
        if kind == "LOG_ERASE":
            self._transfers.clear()
            erase_logs(self.log_dir)
            self.logs = []
            return
        requester = (link.name, addr)
        if kind == "LOG_REQUEST_END":
            self._transfers.pop(requester, None)
            return
        transfer = self._transfer(requester, link, addr)
        if kind == "LOG_REQUEST_LIST":
            self._request_list(transfer, int(msg.start), int(msg.end))
        elif kind == "LOG_REQUEST_DATA":
            self._request_data(transfer, int(msg.id), int(msg.ofs), int(msg.count))
        if transfer.idle:
            self._transfers.pop(requester, None)
        self.pump()

    def _transfer(self, requester: Hashable, link: UdpLink, addr: Address) -> _Transfer:
        transfer = self._transfers.get(requester)
        if transfer is None:
            if len(self._transfers) >= self.MAX_REQUESTERS:
                self._transfers.popitem(last=False)
            transfer = self._transfers[requester] = _Transfer(link, addr)
        return transfer

    def _request_list(self, transfer: _Transfer, start: int, end: int) -> None:
        logs = self.logs = list_logs(self.log_dir)
        transfer.entries.clear()
        if not logs:
            transfer.entries.append(0)  # the one "no logs" entry (num_logs 0)
            transfer.last_entry = 0
            return
        last = min(end, len(logs) - 1)
        if start <= last:
            transfer.entries.extend(range(start, last + 1))
            transfer.last_entry = last

    def _request_data(self, transfer: _Transfer, log_id: int, ofs: int, count: int) -> None:
        transfer.log = None
        if self.logs is None:
            self.logs = list_logs(self.log_dir)  # not listed yet: the ids a list would give
        if log_id >= len(self.logs):
            return
        log = self.logs[log_id]
        if ofs >= log.size_bytes or count <= 0:
            return
        pieces = math.ceil(count / LOG_DATA_LEN)
        transfer.log, transfer.log_id, transfer.offset = log, log_id, ofs
        transfer.end = min(log.size_bytes, ofs + pieces * LOG_DATA_LEN)

    def tick(self) -> None:
        """Send the next LOG_* messages of the transfers in progress."""
        if self._transfers:
            self.pump()

    def pump(self) -> None:
        """Queue what the budget allows of each transfer in progress, in turn."""
        self._budget.refill()
        transfers = self._transfers
        for requester, transfer in list(transfers.items()):
            if self._budget.available < _ENTRY_FRAME_BYTES:
                break
            self._send_entries(transfer)
            self._send_data(transfer)
            if transfer.idle:
                del transfers[requester]
        if len(transfers) > 1:
            transfers.move_to_end(next(iter(transfers)))  # the next pump starts with another

    def _room(self, transfer: _Transfer, frame_bytes: int) -> int:
        """Messages of ``frame_bytes`` that may be queued for ``transfer`` now."""
        by_queue = self.QUEUE_SHARE - len(transfer.link.queue)
        return max(min(by_queue, int(self._budget.available // frame_bytes), self.BURST), 0)

    def _send_entries(self, transfer: _Transfer) -> None:
        logs = self.logs or []
        n = min(self._room(transfer, _ENTRY_FRAME_BYTES), len(transfer.entries))
        mav = transfer.link.mav
        for _ in range(n):
            log_id = transfer.entries.popleft()
            if log_id < len(logs):
                log = logs[log_id]
                msg = mav.log_entry_encode(
                    log_id, len(logs), transfer.last_entry, log.time_utc, log.size_bytes
                )
            else:
                msg = mav.log_entry_encode(0, 0, 0, 0, 0)
            transfer.link.send(msg, transfer.addr)
            self._budget.spend(_ENTRY_FRAME_BYTES)

    def _send_data(self, transfer: _Transfer) -> None:
        log = transfer.log
        if log is None:
            return
        remaining = math.ceil((transfer.end - transfer.offset) / LOG_DATA_LEN)
        n = min(self._room(transfer, _DATA_FRAME_BYTES), remaining)
        if n <= 0:
            return
        try:
            with log.path.open("rb") as f:
                f.seek(transfer.offset)
                data = f.read(min(n * LOG_DATA_LEN, transfer.end - transfer.offset))
        except OSError:
            data = b""
        if not data:  # removed or cut short since it was listed
            transfer.log = None
            return
        mav = transfer.link.mav
        for at in range(0, len(data), LOG_DATA_LEN):
            piece = data[at : at + LOG_DATA_LEN]
            msg = mav.log_data_encode(
                transfer.log_id, transfer.offset + at, len(piece), piece.ljust(LOG_DATA_LEN, b"\0")
            )
            transfer.link.send(msg, transfer.addr)
            self._budget.spend(_DATA_FRAME_BYTES)
        transfer.offset += len(data)
        if transfer.offset >= transfer.end or len(data) < n * LOG_DATA_LEN:
            transfer.log = None
