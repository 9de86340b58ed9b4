"""What the MAVLink side sees of the world outside the simulation, recorded or replayed.

The flight stack runs on simulated time, but its MAVLink side also reads the wall clock
(retry timers, wall-rate caps, peers' ages, the heartbeat a wall second) and the sockets
(datagrams, and the ICMP refusals that say whether anyone listens). ``MavlinkTimeline`` is
the one place it reads them: the endpoint opens each of its calls (``poll``, ``tick``, the
first heartbeats, the last flush at close) with ``begin``, which takes the wall time once
for the whole call, and the links pass every datagram they accept through ``received``.

Recording (``FlightRecorder``, written beside the tlog when the vehicle logs) keeps, per
call, its kind, the simulation step it ran at, the wall time, the recent speed factor and
each link's last refusal time, and every accepted datagram (the frames the parser took,
signature checks passed) after its call. ``ReplayTimeline`` serves the same from a
``FlightLog``, so that a vehicle started from the log's header re-flies the flight without
any socket traffic, bit for bit: same commands at the same steps, same replies, same tlog.

File: the line ``PIDA-SITL-REPLAY 1``, a JSON header line, then records (little endian):
``C`` kind(1) step(u64) wall(f64) speed(f64) n(u8) n x refused(f64); ``D`` link(u8)
host-length(u8) host port(u16) length(u32) frames; ``E`` step(u64). A log cut short by a
kill is read up to its last whole record.
"""

from __future__ import annotations

import json
import struct
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

MAGIC = b"PIDA-SITL-REPLAY 1\n"
LINK_NAMES = ("api", "gcs")

POLL, TICK, HEARTBEATS, CLOSE = b"p", b"t", b"h", b"c"

_CALL = struct.Struct("<cQddB")
_DATAGRAM = struct.Struct("<BB")
_STEP = struct.Struct("<Q")

Address = tuple[str, int]


class ReplayDivergedError(RuntimeError):
    """The replayed vehicle asked for something other than what the log holds next."""


@dataclass
class Call:
    """One recorded call of the endpoint."""

    kind: bytes
    step: int
    wall_s: float
    speed_factor: float
    refused_at: tuple[float, ...]
    datagrams: list[tuple[str, Address, bytes]] = field(default_factory=list)


class MavlinkTimeline:
    """The live wall clock and sockets; with a ``recorder``, everything read is logged."""

    def __init__(self, recorder: FlightRecorder | None = None) -> None:
        self.recorder = recorder
        self._held: float | None = None

    def now(self) -> float:
        """Wall time (monotonic s): the current call's, else the live clock's."""
        return self._held if self._held is not None else time.monotonic()

    def begin(self, kind: bytes, step: int, links: list, speed_factor: float = 0.0) -> float:
        """Open one call of the endpoint; its wall time."""
        now = time.monotonic()
        self._held = now
        if self.recorder is not None:
            refused = tuple(link.refused_at for link in links)
            self.recorder.call(kind, step, now, speed_factor, refused)
        return now

    def end(self) -> None:
        self._held = None

    def received(self, link: str, addr: Address, frames: bytes) -> None:
        """A link accepted ``frames`` from ``addr`` in the current call."""
        if self.recorder is not None:
            self.recorder.datagram(LINK_NAMES.index(link), addr, frames)

    def finish(self, step: int) -> None:
        if self.recorder is not None:
            self.recorder.end(step)
            self.recorder.close()
            self.recorder = None


class FlightRecorder:
    """Writes a replay log (see module docstring) to ``path``, ``header`` first."""

    def __init__(self, path: Path, header: dict) -> None:
        self.path = Path(path)
        self.file = self.path.open("wb")
        self.file.write(MAGIC)
        self.file.write(json.dumps(header).encode() + b"\n")

    def call(self, kind: bytes, step: int, wall_s: float, speed: float, refused) -> None:
        self.file.write(_CALL.pack(b"C", step, wall_s, speed, len(refused)))
        self.file.write(struct.pack(f"<{len(refused)}d", *refused))
        self.file.write(kind)

    def datagram(self, link: int, addr: Address, frames: bytes) -> None:
        host = addr[0].encode()
        self.file.write(b"D" + _DATAGRAM.pack(link, len(host)) + host)
        self.file.write(struct.pack("<HI", addr[1], len(frames)) + frames)

    def end(self, step: int) -> None:
        self.file.write(b"E" + _STEP.pack(step))

    def close(self) -> None:
        if not self.file.closed:
            self.file.close()


class FlightLog:
    """A replay log read whole: its ``header``, its ``calls`` in order and the step the
    flight ended at (``end_step``; None when the log was cut short)."""

    def __init__(self, path: str | Path) -> None:
        data = Path(path).read_bytes()
        if not data.startswith(MAGIC):
            raise ValueError(f"{path}: not a pida-sitl replay log")
        line_end = data.index(b"\n", len(MAGIC))
        self.header: dict = json.loads(data[len(MAGIC) : line_end])
        self.calls: list[Call] = []
        self.end_step: int | None = None
        self._parse(memoryview(data), line_end + 1)

    def _parse(self, data: memoryview, at: int) -> None:
        try:
            while at < len(data):
                tag = bytes(data[at : at + 1])
                if tag == b"C":
                    _c, step, wall, speed, n = _CALL.unpack_from(data, at)
                    at += _CALL.size
                    refused = struct.unpack_from(f"<{n}d", data, at)
                    at += 8 * n
                    kind = bytes(data[at : at + 1])
                    if len(kind) != 1:
                        return
                    at += 1
                    self.calls.append(Call(kind, step, wall, speed, refused))
                elif tag == b"D":
                    link, host_len = _DATAGRAM.unpack_from(data, at + 1)
                    at += 1 + _DATAGRAM.size
                    host = bytes(data[at : at + host_len]).decode()
                    at += host_len
                    port, length = struct.unpack_from("<HI", data, at)
                    at += 6
                    frames = bytes(data[at : at + length])
                    if len(frames) != length or not self.calls:
                        return
                    at += length
                    self.calls[-1].datagrams.append((LINK_NAMES[link], (host, port), frames))
                elif tag == b"E":
                    (self.end_step,) = _STEP.unpack_from(data, at + 1)
                    return
                else:
                    return
        except struct.error:
            return  # a record cut short: the log ends before it


class ReplayTimeline(MavlinkTimeline):
    """The recorded timeline of ``log``, served call by call (see module docstring)."""

    def __init__(self, log: FlightLog) -> None:
        super().__init__()
        self.log = log
        self._calls: Iterator[Call] = iter(log.calls)
        self._next: Call | None = next(self._calls, None)
        self._last_wall = log.calls[0].wall_s if log.calls else 0.0
        #: Datagrams of the current call not yet taken, by link name.
        self.pending: dict[str, list[tuple[bytes, Address]]] = {}

    def peek(self) -> Call | None:
        return self._next

    def now(self) -> float:
        return self._held if self._held is not None else self._last_wall

    def begin(self, kind: bytes, step: int, links: list, speed_factor: float = 0.0) -> float:
        call = self._next
        if call is None and kind == CLOSE:
            self._held = self._last_wall  # a log cut short (a kill): nothing recorded after
            return self._last_wall
        if call is None or call.kind != kind or call.step != step:
            got = "the end" if call is None else f"{call.kind.decode()} at step {call.step}"
            raise ReplayDivergedError(
                f"replay diverged: the vehicle made call {kind.decode()} at step {step}, "
                f"the log has {got}"
            )
        self._next = next(self._calls, None)
        for link, refused in zip(links, call.refused_at, strict=False):
            link.refused_at = refused
        self.pending = {}
        for link, addr, frames in call.datagrams:
            self.pending.setdefault(link, []).append((frames, addr))
        self._held = self._last_wall = call.wall_s
        return call.wall_s

    def datagrams(self, link: str) -> list[tuple[bytes, Address]]:
        """The datagrams the current call read on ``link``."""
        return self.pending.pop(link, [])

    def received(self, link: str, addr: Address, frames: bytes) -> None:
        pass

    def finish(self, step: int) -> None:
        pass
