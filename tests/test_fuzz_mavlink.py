"""A seeded fuzz of the vehicle's MAVLink links, after which it still answers and flies.

One vehicle runs in this process (``SitlProcess`` on a thread, ephemeral parameters), so
that what it read and anything it raised can be seen. Two loopback sockets, one per link
(API and GCS), send it every kind of frame:

- random datagrams (any length, some starting with a MAVLink magic byte);
- MAVLink 2 and 1 frames with a valid CRC for every message id of the common dialect and
  random payloads, most of them addressed to the vehicle, some truncated as MAVLink 2 allows;
- malformed frames: truncated, a wrong length byte, a bad CRC, bad magic, zero-length
  payloads, the signed flag with a junk signature, unknown flags and message ids, frames
  split across datagrams or packed several to one;
- COMMAND_LONG and COMMAND_INT with random command ids and NaN, infinite, huge parameters;
- missions: uploads of random plans (every frame, 1e30, NaN, 500 degrees, int32 limits, in
  MISSION_ITEM_INT and legacy MISSION_ITEM) each followed by a full download, which must
  return exactly the plan last accepted;
- parameters: PARAM_SET of every parameter with random and extreme values, each echo
  checked, then PARAM_REQUEST_LIST and PARAM_REQUEST_READ checked against the values set.

Each datagram is parsed beforehand by a fresh pymavlink parser, so the test knows how many
messages the vehicle must take from it and how many COMMAND_ACKs it owes. Bursts are paced
by the kernel: the next one waits until the vehicle's socket queue (``/proc/net/udp``) is
empty, so nothing is dropped for want of buffer however busy the machine is.

Afterwards the vehicle is put back as a ground station would (default parameters and
stream rates, failures cleared, disarmed, plans cleared) and must answer (heartbeat,
parameter read, a mission that uploads and downloads) and fly (arm, take off to 3 m); its
thread must still run, and its stderr hold a bounded number of lines (each kind of
contained failure is reported once).
"""

from __future__ import annotations

import io
import math
import random
import re
import socket
import struct
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager, redirect_stderr
from dataclasses import dataclass, field

import pytest
from mavlink_helpers import take_off

from autopilot.mavlink.link import MAX_DATAGRAMS_PER_PEER
from autopilot.params.registry import ParamType
from autopilot.vehicle.process import SitlProcess
from autopilot.vehicle.vehicle import vehicle_registry
from groundstation import mission_transfer
from groundstation.mavlink_client import MavlinkClient, mavlink
from groundstation.plan import PlanItem
from groundstation.sitl import free_instance, instance_ports

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="paced by the kernel's /proc/net/udp"
)

SEED = 14
#: Simulated seconds per wall second; nothing below depends on the vehicle keeping it.
SPEED_FACTOR = 5.0
#: Lines the vehicle may write on stderr (one per kind of contained failure and link).
MAX_STDERR_LINES = 20
#: Datagrams of one burst, and the bytes the kernel charges for them at most (a loopback
#: datagram costs about its length plus 1 kB of the 208 kB default receive buffer). Half
#: the vehicle's per-peer share of one read: the vehicle thread may still be in the read
#: that emptied its socket when the next burst comes, and two bursts must fit its share.
BURST_DATAGRAMS = MAX_DATAGRAMS_PER_PEER // 2
BURST_BYTES = 120_000
#: Wall seconds the vehicle may take to read a burst, or to answer, before it has stalled.
STALL_S = 5.0
#: A collection that keeps making progress ends after this many ``STALL_S`` at most.
MAX_STALLS = 6

NAN, INF = math.nan, math.inf
FLT_MAX = 3.4028234663852886e38
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
HOME_LAT, HOME_LON = 473977420, 85455940  # degE7, PX4's SITL home
GCS_ID = (255, 190)
#: The ground station that puts the vehicle back after the fuzz (no fuzzed frame uses it).
CHECK_ID = (254, 195)

MSG_IDS = sorted(mavlink.mavlink_map)
_NOT_MESSAGES = (mavlink.MAVLink_bad_data, mavlink.MAVLink_unknown)

#: Values a fuzzed float field takes besides random ones.
EXTREME_FLOATS = (
    NAN, INF, -INF, 1e30, -1e30, FLT_MAX, -FLT_MAX, 0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 3.0,
    21196.0, 1e-45, 2.0**31, -(2.0**31), 500.0, -500.0, 65535.0, 47.397742, 8.545594, 1e6,
)  # fmt: skip
EXTREME_INT32 = (0, 1, -1, INT32_MAX, INT32_MIN, HOME_LAT, HOME_LON, 900_000_001, -1_800_000_001)

#: The commands the vehicle carries out (most of a fuzz's commands are of these).
VEHICLE_COMMANDS = (
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
    mavlink.MAV_CMD_NAV_TAKEOFF,
    mavlink.MAV_CMD_NAV_LAND,
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    mavlink.MAV_CMD_DO_SET_MODE,
    mavlink.MAV_CMD_DO_REPOSITION,
    mavlink.MAV_CMD_DO_ORBIT,
    mavlink.MAV_CMD_DO_CHANGE_SPEED,
    mavlink.MAV_CMD_DO_SET_HOME,
    mavlink.MAV_CMD_DO_FLIGHTTERMINATION,
    mavlink.MAV_CMD_RUN_PREARM_CHECKS,
    mavlink.MAV_CMD_INJECT_FAILURE,
    mavlink.MAV_CMD_MISSION_START,
    mavlink.MAV_CMD_DO_SET_MISSION_CURRENT,
    mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
    mavlink.MAV_CMD_REQUEST_MESSAGE,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    mavlink.MAV_CMD_REQUEST_FLIGHT_INFORMATION,
    31010,  # the vision approach (PIDA_CMD_APPROACH)
)
MAV_CMDS = sorted(mavlink.enums["MAV_CMD"])

#: Mission items of the kinds the vehicle stores, by mission type (commands, frames).
PLAUSIBLE_ITEMS = {
    0: ((16, 3), (16, 6), (16, 0), (22, 3), (21, 3), (20, 2), (19, 6), (17, 6), (93, 2),
        (178, 2), (177, 2), (189, 2), (201, 3), (197, 2), (179, 0)),
    1: ((5003, 6), (5004, 3), (5001, 6), (5002, 0)),
    2: ((5100, 6), (5100, 3)),
}  # fmt: skip
FAILURE_UNITS = (0, 1, 2, 3, 4, 100, 101)


# -- frames ----------------------------------------------------------------------------------


def frame(
    msg_id: int,
    payload: bytes,
    src: tuple[int, int] = GCS_ID,
    seq: int = 0,
    v1: bool = False,
    incompat: int = 0,
    compat: int = 0,
    crc_extra: int | None = None,
) -> bytes:
    """A MAVLink 2 (or 1) frame of ``payload`` whose CRC includes the message's CRC_EXTRA."""
    if crc_extra is None:
        crc_extra = mavlink.mavlink_map[msg_id].crc_extra
    if v1:
        header = struct.pack("<6B", 0xFE, len(payload), seq, *src, msg_id)
    else:
        header = struct.pack(
            "<7BHB", 0xFD, len(payload), incompat, compat, seq, *src, msg_id & 0xFFFF, msg_id >> 16
        )
    crc = mavlink.x25crc(header[1:] + payload + bytes([crc_extra])).crc
    return header + payload + struct.pack("<H", crc)


def _field_offsets(msg_class) -> dict[str, int]:
    """Byte offset of each field in the payload (pymavlink's wire order)."""
    tokens = re.findall(r"(\d*)([a-zA-Z?])", msg_class.unpacker.format.lstrip("<"))
    assert len(tokens) == len(msg_class.ordered_fieldnames), msg_class.msgname
    offsets, at = {}, 0
    for name, (count, code) in zip(msg_class.ordered_fieldnames, tokens, strict=True):
        offsets[name] = at
        at += struct.calcsize(f"<{count}{code}")
    return offsets


#: Offsets of target_system / target_component in each message's payload.
TARGET_OFFSETS = {
    i: tuple(o for n, o in _field_offsets(c).items() if n in ("target_system", "target_component"))
    for i, c in mavlink.mavlink_map.items()
}


def messages_in(data: bytes) -> list:
    """The messages a fresh pymavlink parser finds in one datagram, as the vehicle takes
    them: messages of the dialect from a system other than 0."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    try:
        msgs = parser.parse_buffer(data) or []
    except Exception:
        return []
    return [m for m in msgs if not isinstance(m, _NOT_MESSAGES) and m.get_srcSystem() != 0]


def for_vehicle(msg, sysid: int) -> bool:
    ts = getattr(msg, "target_system", 0)
    tc = getattr(msg, "target_component", 0)
    return ts in (0, sysid) and tc in (0, mavlink.MAV_COMP_ID_AUTOPILOT1)


def owes_ack(msg, sysid: int) -> bool:
    """The vehicle answers ``msg`` with exactly one COMMAND_ACK."""
    kind = msg.get_type()
    return kind in ("COMMAND_LONG", "COMMAND_INT", "SET_MODE") and for_vehicle(msg, sysid)


def held_back(msg, sysid: int) -> str | None:
    """Why the fuzz does not send ``msg``: a flight termination (latched until the vehicle
    restarts, as PX4 does, so the vehicle could not fly afterwards)."""
    if msg.get_type() not in ("COMMAND_LONG", "COMMAND_INT") or not for_vehicle(msg, sysid):
        return None
    if msg.command == mavlink.MAV_CMD_DO_FLIGHTTERMINATION and msg.param1 > 0.5:
        return "flight termination"
    return None


def msg_id_of(datagram: bytes) -> int | None:
    """The message id of a frame the vehicle sent (one frame per datagram)."""
    if len(datagram) >= 10 and datagram[0] == 0xFD:
        return datagram[7] | datagram[8] << 8 | datagram[9] << 16
    if len(datagram) >= 6 and datagram[0] == 0xFE:
        return datagram[5]
    return None


def same_float(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


# -- what was sent ---------------------------------------------------------------------------


@dataclass
class Datagram:
    link: str
    data: bytes
    kind: str
    frames: int
    messages: int = 0
    acks: int = 0


@dataclass
class KindCount:
    frames: int = 0
    datagrams: int = 0
    messages: int = 0
    acks: int = 0


@dataclass
class Tally:
    """What the fuzz sent, by kind, and what went wrong."""

    kinds: dict[str, KindCount] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    #: Datagrams not sent, by why (``held_back``).
    held_back: Counter[str] = field(default_factory=Counter)

    def add(self, kind: str, frames: int, datagrams: int = 1, messages: int = 0, acks: int = 0):
        k = self.kinds.setdefault(kind, KindCount())
        k.frames += frames
        k.datagrams += datagrams
        k.messages += messages
        k.acks += acks

    def problem(self, text: str) -> None:
        if len(self.problems) < 50:
            self.problems.append(text)

    @property
    def frames(self) -> int:
        return sum(k.frames for k in self.kinds.values())

    @property
    def fuzz_frames(self) -> int:
        """The frames of the fuzz (not those that put the vehicle back after it)."""
        return self.frames - self.kinds.get("put back", KindCount()).frames

    def table(self) -> str:
        rows = [f"{'kind':<16}{'frames':>9}{'datagrams':>11}{'messages':>10}{'acks':>8}"]
        for name, k in self.kinds.items():
            rows.append(f"{name:<16}{k.frames:>9}{k.datagrams:>11}{k.messages:>10}{k.acks:>8}")
        rows.append(f"{'total':<16}{self.frames:>9}")
        return "\n".join(rows)


# -- the wire --------------------------------------------------------------------------------


def udp_queue(port: int) -> tuple[int, int]:
    """(bytes queued, datagrams dropped) of the loopback UDP socket bound to ``port``."""
    local = f"0100007F:{port:04X}"
    with open("/proc/net/udp") as table:
        for line in table:
            fields = line.split()
            if len(fields) > 12 and fields[1] == local:
                return int(fields[4].split(":")[1], 16), int(fields[-1])
    raise LookupError(f"no UDP socket on 127.0.0.1:{port}")


class Wire:
    """The fuzz's two sockets, one per vehicle link, sending in paced bursts and keeping
    every datagram the vehicle sends back."""

    def __init__(self, vehicle: RunningVehicle, tally: Tally) -> None:
        instance = vehicle.proc.instance
        vehicle_ports = {"api": instance_ports(instance)[0], "gcs": instance_ports(instance)[1]}
        self.vehicle = vehicle
        self.ports = vehicle_ports
        self.tally = tally
        self.socks: dict[str, socket.socket] = {}
        for name in vehicle_ports:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
            self.socks[name] = s
        self.replies: dict[str, list[bytes]] = {name: [] for name in vehicle_ports}
        self.dropped_at_start = {name: udp_queue(p)[1] for name, p in vehicle_ports.items()}

    def close(self) -> None:
        for s in self.socks.values():
            s.close()

    def dropped(self) -> dict[str, int]:
        """Datagrams the kernel dropped at each vehicle link since the fuzz began."""
        return {n: udp_queue(p)[1] - self.dropped_at_start[n] for n, p in self.ports.items()}

    def drain(self) -> None:
        for name, s in self.socks.items():
            while True:
                try:
                    self.replies[name].append(s.recv(65535))
                except (BlockingIOError, InterruptedError):
                    break

    def wait_acks(self, before: dict[str, int], owed: int) -> None:
        """Until ``owed`` COMMAND_ACKs more than ``before`` have come (the flight stack
        answers at its next navigation tick), or ``STALL_S`` passed."""
        deadline = time.monotonic() + STALL_S
        while time.monotonic() < deadline:
            self.drain()
            if sum(_acks(self.replies[n]) - before[n] for n in self.ports) >= owed:
                break
            time.sleep(0.01)
        time.sleep(0.1)  # and any ACK beyond them
        self.drain()

    def wait_read(self) -> None:
        """Until the vehicle has read everything sent to it."""
        deadline = time.monotonic() + STALL_S
        for name, port in self.ports.items():
            while True:
                if not self.vehicle.thread.is_alive():
                    raise AssertionError(f"the vehicle died: {self.vehicle.errors!r}")
                if udp_queue(port)[0] == 0:
                    break
                if time.monotonic() > deadline:
                    self.tally.problem(f"the vehicle stopped reading its {name} link")
                    return
                time.sleep(0.0002)

    def send(self, datagrams: list[tuple[str, bytes]]) -> None:
        """Send ``datagrams`` (link, bytes) in bursts the vehicle's socket can hold."""
        burst_count, burst_bytes = 0, 0
        for link, data in datagrams:
            if burst_count >= BURST_DATAGRAMS or burst_bytes + len(data) + 1024 > BURST_BYTES:
                self.wait_read()
                self.drain()
                burst_count, burst_bytes = 0, 0
            self.socks[link].sendto(data, ("127.0.0.1", self.ports[link]))
            burst_count += 1
            burst_bytes += len(data) + 1024
        self.wait_read()
        self.drain()


class Peer:
    """One socket of the wire as a MAVLink peer: messages encoded with pymavlink, replies
    parsed and waited for."""

    def __init__(self, wire: Wire, link: str, sysid: int, src: tuple[int, int] = GCS_ID) -> None:
        self.wire = wire
        self.link = link
        self.sysid = sysid
        self.src = src
        self.mav = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._read = len(wire.replies[link])  # what came before this peer is not its
        self._pings = 0

    def to_me(self, msg) -> bool:
        """``msg`` is addressed to this peer."""
        return (msg.target_system, msg.target_component) == self.src

    def pack(self, msg, v1: bool = False) -> bytes:
        data = msg.pack(self.mav, force_mavlink1=v1)
        self.mav.seq = (self.mav.seq + 1) % 256
        return data

    def send(self, msgs: list, kind: str, v1: bool = False) -> None:
        self.send_raw([self.pack(m, v1) for m in msgs], kind)

    def send_raw(self, datagrams: list[bytes], kind: str) -> None:
        for _ in datagrams:
            self.wire.tally.add(kind, 1, messages=1)
        self.wire.send([(self.link, d) for d in datagrams])

    def messages(self) -> Iterator:
        """The vehicle's messages to this socket not read yet."""
        self.wire.drain()
        replies = self.wire.replies[self.link]
        while self._read < len(replies):
            data = replies[self._read]
            self._read += 1
            for m in self._parser.parse_buffer(data) or []:
                if not isinstance(m, _NOT_MESSAGES) and m.get_srcSystem() == self.sysid:
                    yield m

    def collect(self, want, timeout: float = STALL_S) -> list:
        """Messages for which ``want(msg)`` is true, until it returns "done" for one or
        ``timeout`` (wall s) passes with no message wanted; ``MAX_STALLS`` timeouts in all
        at most. (A reply of PX4's whole parameter set takes a loaded machine longer than
        a few seconds, but never stalls.)"""
        got = []
        start = time.monotonic()
        deadline = start + timeout
        while time.monotonic() < deadline:
            for m in self.messages():
                verdict = want(m)
                if verdict:
                    got.append(m)
                    deadline = min(time.monotonic() + timeout, start + MAX_STALLS * timeout)
                if verdict == "done":
                    return got
            time.sleep(0.001)
        return got

    def sync(self, kind: str) -> list | None:
        """Every message the vehicle sent this peer until it answered a PING sent now
        (it answers the link's own requests in the order they come), or None if it did
        not answer."""
        self._pings += 1
        token = self._pings
        self.send([mavlink.MAVLink_ping_message(token, token, 0, 0)], kind)
        got = self.collect(
            lambda m: "done" if m.get_type() == "PING" and m.time_usec == token else True
        )
        if not got or got[-1].get_type() != "PING":
            self.wire.tally.problem(f"{self.link} link: no answer to a PING")
            return None
        return got[:-1]

    def quiet(self, kind: str, seconds: float = 0.3, timeout: float = STALL_S) -> None:
        """Until no ``kind`` has come for ``seconds`` (a list transfer has ended)."""
        deadline = time.monotonic() + timeout
        last = time.monotonic()
        while time.monotonic() - last < seconds and time.monotonic() < deadline:
            if any(m.get_type() == kind for m in self.messages()):
                last = time.monotonic()
            time.sleep(0.005)

    def first(self, kind: str, cond=lambda m: True, timeout: float = STALL_S):
        got = self.collect(lambda m: "done" if m.get_type() == kind and cond(m) else False, timeout)
        return got[0] if got else None


# -- the vehicle -----------------------------------------------------------------------------


@dataclass
class RunningVehicle:
    proc: SitlProcess
    thread: threading.Thread
    errors: list[BaseException]
    stderr: io.StringIO

    @property
    def sysid(self) -> int:
        return self.proc.instance + 1

    def stderr_lines(self) -> list[str]:
        return self.stderr.getvalue().splitlines()

    def packets_received(self) -> dict[str, int]:
        return {name: link.packets_received for name, link in self.proc.endpoint.links.items()}


@contextmanager
def running_vehicle() -> Iterator[RunningVehicle]:
    """A vehicle on a free SITL instance, run on a thread of this process with its stderr
    captured; ephemeral parameters (no parameter file)."""
    stderr = io.StringIO()
    with redirect_stderr(stderr):
        for attempt in range(3):
            try:
                proc = SitlProcess(instance=free_instance(), speed_factor=SPEED_FACTOR)
                break
            except OSError:  # another run took the instance's port first
                if attempt == 2:
                    raise
        errors: list[BaseException] = []

        def run() -> None:
            try:
                proc.run()
            except BaseException as exc:  # kept for the test to report
                errors.append(exc)

        thread = threading.Thread(target=run, name="fuzzed vehicle", daemon=True)
        thread.start()
        try:
            yield RunningVehicle(proc, thread, errors, stderr)
        finally:
            proc.stop()
            thread.join(10.0)
    if stderr.getvalue():
        print("vehicle stderr:", stderr.getvalue(), sep="\n")  # shown if the test fails


# -- random frames ---------------------------------------------------------------------------


class Generator:
    """Seeded random frames for a vehicle of system id ``sysid``."""

    def __init__(self, seed: int, sysid: int) -> None:
        self.rng = random.Random(seed)
        self.sysid = sysid
        self.mav = mavlink.MAVLink(None, srcSystem=GCS_ID[0], srcComponent=GCS_ID[1])
        self.seq = 0

    def _seq(self) -> int:
        self.seq = (self.seq + 1) % 256
        return self.seq

    def float_value(self) -> float:
        r = self.rng
        if r.random() < 0.6:
            return r.choice(EXTREME_FLOATS)
        return r.gauss(0.0, 10.0 ** r.randint(0, 7))

    def int32_value(self) -> int:
        r = self.rng
        return r.choice(EXTREME_INT32) if r.random() < 0.6 else r.randint(INT32_MIN, INT32_MAX)

    def target(self) -> tuple[int, int]:
        r = self.rng.random()
        if r < 0.8:
            return self.sysid, 1
        if r < 0.9:
            return 0, 0
        if r < 0.95:
            return self.sysid, 0
        return self.rng.randrange(256), self.rng.randrange(256)

    def src(self) -> tuple[int, int]:
        r = self.rng
        return GCS_ID if r.random() < 0.7 else (r.randrange(254), r.randrange(256))

    # (a) random datagrams
    def random_datagram(self) -> bytes:
        r = self.rng
        u = r.random()
        n = r.randint(1, 64) if u < 0.5 else r.randint(64, 300) if u < 0.8 else r.randint(300, 2048)
        if r.random() < 0.03:
            return b""
        if r.random() < 0.1:  # noise made of magic bytes and zeros: the parser's worst case
            return bytes(r.choice((0xFD, 0xFE, 0x00, 0x01)) for _ in range(n))
        data = bytearray(r.randbytes(n))
        first = r.random()
        if first < 0.3:
            data[0] = 0xFD
        elif first < 0.4:
            data[0] = 0xFE
        return bytes(data)

    # (b) valid frames with random payloads
    def random_payload_frame(self, msg_id: int | None = None, allow_v1: bool = True) -> bytes:
        r = self.rng
        if msg_id is None:
            msg_id = r.choice(MSG_IDS)
        msg_class = mavlink.mavlink_map[msg_id]
        payload = bytearray(r.randbytes(msg_class.unpacker.size))
        # SETUP_SIGNING addressed to the vehicle would provision a key (trust on first use,
        # as PX4), after which this fuzz, unsigned, could no longer talk to it.
        if msg_id != mavlink.MAVLINK_MSG_ID_SETUP_SIGNING and r.random() < 0.7:
            for offset, value in zip(TARGET_OFFSETS[msg_id], self.target(), strict=False):
                payload[offset] = value
        v1 = allow_v1 and msg_id < 256 and r.random() < 0.2
        if r.random() < 0.25:
            payload = payload[: r.randint(0, len(payload))]
        elif not v1:
            payload = payload.rstrip(b"\x00") or payload[:1]  # MAVLink 2 trims trailing zeros
        return frame(msg_id, bytes(payload), self.src(), self._seq(), v1=v1)

    # (c) malformed frames
    def malformed(self) -> tuple[bytes, int]:
        """A malformed datagram and the frames it is made of."""
        r = self.rng
        how = r.randrange(16)
        if how in (6, 7):  # MAVLink 2 flags
            good = self.random_payload_frame(allow_v1=False)
        else:
            good = self.random_payload_frame() if r.random() < 0.7 else self.command_frame()
        data = bytearray(good)
        if how == 0:  # truncated
            return bytes(data[: r.randint(1, len(data) - 1)]), 1
        if how == 1:  # a wrong length byte
            data[1] = (data[1] + r.randint(1, 255)) % 256
            return bytes(data), 1
        if how == 2:  # a bad CRC
            data[-1 - r.randrange(2)] ^= 1 << r.randrange(8)
            return bytes(data), 1
        if how == 3:  # a payload byte changed under a good CRC
            start = 10 if data[0] == 0xFD else 6
            if len(data) > start + 2:
                data[r.randrange(start, len(data) - 2)] ^= 1 << r.randrange(8)
            return bytes(data), 1
        if how == 4:  # bad magic
            data[0] = r.choice([b for b in range(256) if b not in (0xFD, 0xFE)])
            return bytes(data), 1
        if how == 5:  # a zero-length payload, with a right or a wrong CRC
            msg_id = r.choice(MSG_IDS)
            extra = None if r.random() < 0.5 else r.randrange(256)
            v1 = msg_id < 256 and r.random() < 0.3
            return frame(msg_id, b"", self.src(), self._seq(), v1=v1, crc_extra=extra), 1
        if how == 6:  # the signed flag with a junk signature (or none)
            msg_id = data[7] | data[8] << 8 | data[9] << 16
            src = (data[5], data[6])
            payload = bytes(data[10:-2])
            signed = frame(msg_id, payload, src, data[4], incompat=0x01)
            junk = r.randbytes(13) if r.random() < 0.8 else r.randbytes(r.randint(0, 12))
            return signed + junk, 1
        if how == 7:  # incompatibility and compatibility flags nobody knows
            msg_id = data[7] | data[8] << 8 | data[9] << 16
            flags = r.randrange(2, 256) & ~1
            return frame(
                msg_id,
                bytes(data[10:-2]),
                (data[5], data[6]),
                data[4],
                incompat=flags,
                compat=r.randrange(256),
            ), 1
        if how == 8:  # a message id not in the dialect, with a CRC
            msg_id = r.choice((r.randrange(1 << 24), 255, 65535, 1 << 23))
            return frame(msg_id, r.randbytes(r.randint(0, 60)), self.src(), 0, crc_extra=0), 1
        if how == 9:  # a frame split across two datagrams: this is its second half
            return bytes(data[r.randint(1, len(data) - 1) :]), 1
        if how == 10:  # several frames in one datagram
            n = r.randint(2, 8)
            frames = [good] + [self.random_payload_frame() for _ in range(n - 1)]
            return b"".join(frames), n
        if how == 11:  # a good frame behind garbage, or garbage behind it
            noise = r.randbytes(r.randint(1, 40))
            return (noise + bytes(data)) if r.random() < 0.5 else (bytes(data) + noise), 1
        if how == 12:  # MAVLink 1 framing of a MAVLink 2 id (the id's low byte only)
            msg_id = r.choice([i for i in MSG_IDS if i >= 256])
            payload = r.randbytes(mavlink.mavlink_map[msg_id].unpacker.size)
            return frame(
                msg_id & 0xFF,
                payload,
                self.src(),
                0,
                v1=True,
                crc_extra=mavlink.mavlink_map[msg_id].crc_extra,
            ), 1
        if how == 13:  # an over-long payload (the length byte says so, the CRC agrees)
            msg_id = r.choice(MSG_IDS)
            size = mavlink.mavlink_map[msg_id].unpacker.size
            payload = r.randbytes(min(255, size + r.randint(1, 100)))
            return frame(msg_id, payload, self.src(), self._seq()), 1
        if how == 14:  # a header only
            return bytes(data[: 10 if data[0] == 0xFD else 6]), 1
        # the same frame many times over in one datagram
        n = r.randint(2, 20)
        return bytes(data) * n, n

    # (d) commands
    def command_frame(self) -> bytes:
        r = self.rng
        u = r.random()
        if u < 0.5:
            command = r.choice(VEHICLE_COMMANDS)
        elif u < 0.75:
            command = r.choice(MAV_CMDS)
        else:
            command = r.randrange(65536)
        params = [self.float_value() for _ in range(7)]
        ts, tc = self.target()
        if r.random() < 0.6:
            msg = mavlink.MAVLink_command_long_message(ts, tc, command, r.randrange(256), *params)
        else:
            frame_id = r.randrange(22) if r.random() < 0.8 else r.randrange(256)
            msg = mavlink.MAVLink_command_int_message(
                ts,
                tc,
                frame_id,
                command,
                r.randrange(256),
                r.randrange(256),
                *params[:4],
                self.int32_value(),
                self.int32_value(),
                params[6],
            )
        src = self.src()
        self.mav.srcSystem, self.mav.srcComponent = src
        self.mav.seq = self._seq()
        return msg.pack(self.mav, force_mavlink1=r.random() < 0.15)


def raw_datagrams(
    gen: Generator, counts: dict[str, int], sysid: int, tally: Tally
) -> list[Datagram]:
    """The random, random-payload, malformed and command datagrams, shuffled together, each
    with the messages and COMMAND_ACKs it is worth."""
    out: list[Datagram] = []
    r = gen.rng
    links = ("api", "gcs")
    for _ in range(counts["random bytes"]):
        out.append(Datagram(r.choice(links), gen.random_datagram(), "random bytes", 1))
    for k in range(counts["random payloads"]):
        msg_id = MSG_IDS[k % len(MSG_IDS)]  # every message id, in turn
        out.append(
            Datagram(r.choice(links), gen.random_payload_frame(msg_id), "random payloads", 1)
        )
    for _ in range(counts["malformed"]):
        data, frames = gen.malformed()
        out.append(Datagram(r.choice(links), data, "malformed", frames))
    for _ in range(counts["commands"]):
        out.append(Datagram(r.choice(links), gen.command_frame(), "commands", 1))
    r.shuffle(out)
    kept = []
    for d in out:
        msgs = messages_in(d.data)
        why = next((w for m in msgs if (w := held_back(m, sysid)) is not None), None)
        if why is not None:
            tally.held_back[why] += 1
            continue
        d.messages = len(msgs)
        d.acks = sum(owes_ack(m, sysid) for m in msgs)
        kept.append(d)
    return kept


# -- (e) parameters --------------------------------------------------------------------------


def _param_set_frame(name: bytes, value_bits: bytes, ptype: int, target: tuple[int, int]):
    payload = struct.pack("<4sBB16sB", value_bits, *target, name, ptype)
    return frame(mavlink.MAVLINK_MSG_ID_PARAM_SET, payload)


def _real32(x: float) -> float:
    """``x`` as the nearest REAL32 (a bound beyond REAL32's range: infinite)."""
    try:
        return struct.unpack("<f", struct.pack("<f", x))[0]
    except OverflowError:
        return math.copysign(math.inf, x)


def _value_bits(msg) -> bytes:
    """PARAM_VALUE.param_value as the four bytes on the wire (an INT32 value's bytes may
    spell a NaN that a Python float would not keep)."""
    buf = bytes(msg.get_msgbuf())
    start = 10 if buf[0] == 0xFD else 6
    return (buf[start : start + buf[1]] + bytes(4))[:4]


class ParamFuzz:
    """PARAM_SET of every parameter with random and extreme values, each echo compared with
    what the registry's rules allow; then the whole list and reads of each checked."""

    def __init__(self, peer: Peer, other: Peer, rng: random.Random) -> None:
        self.peer = peer
        self.other = other
        self.rng = rng
        registry = vehicle_registry(None)
        self.defs = {name: registry.definition(name) for name in registry}
        self.values: dict[str, bytes] = {}  # name -> value bytes in force
        self.types: dict[str, int] = {}  # name -> MAV_PARAM_TYPE

    def download_list(self, peer: Peer, what: str) -> dict[str, bytes] | None:
        peer.sync("parameters")  # what came before (echoes of sets to all) is not the list
        peer.send([mavlink.MAVLink_param_request_list_message(peer.sysid, 1)], "parameters")
        seen: dict[int, object] = {}

        def want(m):
            if m.get_type() != "PARAM_VALUE":
                return False
            seen[m.param_index] = m
            return "done" if len(seen) >= m.param_count else True

        got = peer.collect(want)
        if not got or len(seen) != got[-1].param_count:
            self.peer.wire.tally.problem(f"{what}: {len(seen)} PARAM_VALUEs of the list came")
            return None
        values = {}
        for m in seen.values():
            values[m.param_id] = _value_bits(m)
            self.types[m.param_id] = m.param_type
        return values

    def candidates(self, name: str) -> list[bytes]:
        d, r = self.defs[name], self.rng
        if d.type is ParamType.INT32:
            ints = [
                0x7F800001,  # bytes of a signalling NaN: carried bytewise all the same
                0x7FA00000,
                INT32_MIN,
                INT32_MAX,
                0,
                -1,
                int(d.min),
                int(d.max),
                int(d.default),
                int(d.min) - 1,
                int(d.max) + 1,
                r.randint(int(d.min), int(d.max)),
                r.randint(int(d.min), int(d.max)),
            ]
            raw = [struct.pack("<i", i) for i in ints if INT32_MIN <= i <= INT32_MAX]
            return [*raw, struct.pack("<f", r.choice((NAN, INF, 1e30, 1.0)))]
        floats = [
            NAN,
            INF,
            -INF,
            1e30,
            -1e30,
            FLT_MAX,
            -0.0,
            1e-45,
            d.min,
            d.max,
            d.default,
            d.min - 1.0,
            d.max + 1.0,
            r.uniform(d.min, d.max),
            r.uniform(d.min, d.max),
        ]
        return [struct.pack("<f", v) for v in floats]

    def expected(self, name: str, bits: bytes, ptype: int) -> bytes:
        """The value in force after a PARAM_SET of ``bits`` with type ``ptype``."""
        d = self.defs[name]
        if ptype != d.type.value:
            return self.values[name]
        if d.type is ParamType.INT32:
            v = struct.unpack("<i", bits)[0]
            ok = d.min <= v <= d.max
        else:
            # bounds compared as REAL32s: a bound read from the wire may be written back
            v = struct.unpack("<f", bits)[0]
            ok = math.isfinite(v) and _real32(d.min) <= v <= _real32(d.max)
        return bits if ok else self.values[name]

    def round(self) -> None:
        r, peer = self.rng, self.peer
        names = list(self.values)
        r.shuffle(names)
        datagrams, expect = [], {}
        for name in names:
            bits = r.choice(self.candidates(name))
            ptype = self.types[name] if r.random() < 0.9 else r.randint(1, 10)
            expect[name] = self.expected(name, bits, ptype)
            datagrams.append(_param_set_frame(name.encode(), bits, ptype, (peer.sysid, 1)))
        for _ in range(12):  # names it does not have, and sets for another vehicle
            if r.random() < 0.5:
                bad = bytes(
                    r.choice(b"ABCDEFGHIJKLMNOPQRSTUVWXYZ_0123456789\xff")
                    for _ in range(r.randint(1, 16))
                )
                if bad.decode("ascii", "replace") in self.values:
                    continue
                datagrams.append(_param_set_frame(bad, struct.pack("<f", 1.0), 9, (peer.sysid, 1)))
            else:
                name = r.choice(names).encode()
                junk = struct.pack("<f", r.choice(EXTREME_FLOATS))
                datagrams.append(_param_set_frame(name, junk, 9, (peer.sysid + 1, 1)))
        r.shuffle(datagrams)
        peer.sync("parameters")
        peer.send_raw(datagrams, "parameters")
        echoes: dict[str, bytes] = {}

        def want(m):
            if m.get_type() != "PARAM_VALUE" or m.param_id not in expect:
                return False
            echoes[m.param_id] = _value_bits(m)
            return "done" if len(echoes) == len(expect) else True

        peer.collect(want)
        for name, bits in expect.items():
            if name not in echoes:
                peer.wire.tally.problem(f"PARAM_SET {name}: no PARAM_VALUE echo")
            elif echoes[name] != bits:
                peer.wire.tally.problem(
                    f"PARAM_SET {name}: echo {echoes[name].hex()}, expected {bits.hex()}"
                )
            self.values[name] = echoes.get(name, bits)

    def check_list(self, peer: Peer) -> None:
        values = self.download_list(peer, "PARAM_REQUEST_LIST")
        if values is not None and values != self.values:
            wrong = {
                n: (values.get(n, b"").hex(), v.hex())
                for n, v in self.values.items()
                if values.get(n) != v
            }
            peer.wire.tally.problem(f"PARAM_REQUEST_LIST differs (got, expected): {wrong}")

    def check_reads(self, peer: Peer) -> None:
        r = self.rng
        names = list(self.values)
        reads = [
            mavlink.MAVLink_param_request_read_message(peer.sysid, 1, b"", i)
            for i in range(len(names))
        ]
        reads += [
            mavlink.MAVLink_param_request_read_message(peer.sysid, 1, n.encode(), -1) for n in names
        ]
        # Not answered with a value: an index beyond the list, names it does not have.
        reads += [
            mavlink.MAVLink_param_request_read_message(peer.sysid, 1, b"", i)
            for i in (len(names), 32767)
        ]
        reads += [
            mavlink.MAVLink_param_request_read_message(
                peer.sysid, 1, b"NOPE_" + bytes([r.randrange(65, 91)]), r.choice((-1, -2, -32768))
            )
            for _ in range(8)
        ]
        r.shuffle(reads)
        peer.sync("parameters")
        peer.send(reads, "parameters")
        answers: Counter[str] = Counter()

        def want(m):
            if m.get_type() != "PARAM_VALUE":
                return False
            if m.param_id in self.values and _value_bits(m) != self.values[m.param_id]:
                peer.wire.tally.problem(f"PARAM_REQUEST_READ {m.param_id}: {_value_bits(m).hex()}")
            answers[m.param_id] += 1
            return "done" if answers.total() >= 2 * len(names) else True

        peer.collect(want)
        missing = [n for n in names if answers[n] < 2]
        if missing or answers.total() != 2 * len(names):
            peer.wire.tally.problem(
                f"PARAM_REQUEST_READ: {answers.total()} answers, missing {missing}"
            )

    def restore(self, values: dict[str, bytes]) -> None:
        """Set every parameter back to ``values`` (checked like any other set)."""
        peer = self.peer
        datagrams, expect = [], {}
        for name, bits in values.items():
            expect[name] = bits
            datagrams.append(
                _param_set_frame(name.encode(), bits, self.types[name], (peer.sysid, 1))
            )
        peer.sync("parameters")
        peer.send_raw(datagrams, "parameters")
        echoes = {}

        def want(m):
            if m.get_type() == "PARAM_VALUE" and m.param_id in expect:
                echoes[m.param_id] = _value_bits(m)
                return "done" if len(echoes) == len(expect) else True
            return False

        peer.collect(want)
        wrong = [n for n, b in expect.items() if echoes.get(n) != b]
        if wrong:
            peer.wire.tally.problem(f"parameters not restored: {wrong}")
        self.values = dict(values)


# -- (e) missions ----------------------------------------------------------------------------


@dataclass(frozen=True)
class StoredItem:
    """What a download must return for an item: MISSION_ITEM_INT's fields."""

    frame: int
    command: int
    current: int
    autocontinue: int
    params: tuple[float, float, float, float]
    x: float  # degE7 (or the plain number in frame 2); a legacy item's value as sent
    y: float
    z: float
    legacy: bool

    def matches(self, m) -> bool:
        if (m.frame, m.command, m.current, m.autocontinue) != (
            self.frame,
            self.command,
            self.current,
            self.autocontinue,
        ):
            return False
        params = (m.param1, m.param2, m.param3, m.param4)
        if not all(same_float(a, b) for a, b in zip(params, self.params, strict=True)):
            return False
        if not same_float(m.z, self.z):
            return False
        if self.legacy:  # degrees made degE7 (rounded or cut) by the vehicle
            return abs(m.x - self.x) < 1.0 and abs(m.y - self.y) < 1.0
        return (m.x, m.y) == (self.x, self.y)


class MissionFuzz:
    """Uploads of random plans, each followed by a full download that must return the plan
    last accepted for its type, field by field."""

    def __init__(self, peer: Peer, rng: random.Random) -> None:
        self.peer = peer
        self.rng = rng
        self.plans: dict[int, list[StoredItem]] = {0: [], 1: [], 2: []}
        self.results: Counter[int] = Counter()

    def _float(self, plausible: float, hostile: float) -> float:
        r = self.rng
        return r.choice(EXTREME_FLOATS) if r.random() < hostile else plausible

    def item(self, seq: int, mtype: int, hostile: float, legacy: bool):
        """A MISSION_ITEM(_INT) message and what a download returns if it is accepted."""
        r = self.rng
        command, frame_id = r.choice(PLAUSIBLE_ITEMS.get(mtype, PLAUSIBLE_ITEMS[0]))
        if r.random() < hostile:
            command = r.choice((r.randrange(65536), r.choice(MAV_CMDS)))
        if r.random() < hostile:
            frame_id = r.randrange(22) if r.random() < 0.8 else r.randrange(256)
        p1 = {5001: 4.0, 5002: 4.0, 5003: 100.0, 5004: 20.0, 177: 0.0, 19: 5.0, 93: 1.0}.get(
            command, 0.0
        )
        params = tuple(
            f32(self._float(v, hostile)) for v in (p1, r.choice((0.0, 2.0, NAN)), 0.0, NAN)
        )
        z = f32(self._float(r.choice((10.0, 20.0, 50.0)), hostile))
        current = int(seq == 0) if r.random() > hostile else r.randrange(256)
        autocontinue = 1 if r.random() > hostile else r.randrange(256)
        ts, tc = self.peer.sysid, 1
        if legacy:
            scale = 1.0 if frame_id == 2 else 1e7
            x = f32(self._float((HOME_LAT + r.randint(-5000, 5000)) / 1e7, hostile))
            y = f32(self._float((HOME_LON + r.randint(-5000, 5000)) / 1e7, hostile))
            if frame_id == 2:
                x, y = f32(self._float(float(r.randint(0, 5)), hostile)), 0.0
            msg = mavlink.MAVLink_mission_item_message(
                ts, tc, seq, frame_id, command, current, autocontinue, *params, x, y, z, mtype
            )
            stored = StoredItem(
                frame_id,
                command,
                current,
                autocontinue,
                params,
                x * scale,
                y * scale,
                z,
                legacy=True,
            )
        else:
            x, y = HOME_LAT + r.randint(-5000, 5000), HOME_LON + r.randint(-5000, 5000)
            if frame_id == 2:
                x, y = r.randint(0, 5), 0
            if r.random() < hostile:
                x = r.choice(EXTREME_INT32)
            if r.random() < hostile:
                y = r.choice(EXTREME_INT32)
            msg = mavlink.MAVLink_mission_item_int_message(
                ts, tc, seq, frame_id, command, current, autocontinue, *params, x, y, z, mtype
            )
            stored = StoredItem(
                frame_id, command, current, autocontinue, params, x, y, z, legacy=False
            )
        return msg, stored

    def round(self) -> None:
        r, peer = self.rng, self.peer
        tally = peer.wire.tally
        mtype = r.choice((0, 0, 0, 1, 2, 2, 3, 255, r.randrange(256)))
        count = r.choice((0, 1, 2, r.randint(1, 10), r.randint(1, 40), 1000, 1001, 65535))
        hostile = r.choice((0.0, 0.0, 0.02, 0.1, 0.3))
        legacy = r.random() < 0.3
        sent = min(count, 40)
        items = [self.item(seq, mtype, hostile, legacy) for seq in range(sent)]
        msgs = [mavlink.MAVLink_mission_count_message(peer.sysid, 1, count, mtype)]
        for k, (msg, _stored) in enumerate(items):
            msgs.append(msg)
            if r.random() < 0.05:
                msgs.append(items[k][0])  # a client's repeat: ignored
        complete = sent == count
        if not complete and count <= 1000 and mtype in self.plans:
            msgs.append(mavlink.MAVLink_mission_ack_message(peer.sysid, 1, 15, mtype))  # cancel
        peer.send(msgs, "missions", v1=r.random() < 0.1)
        answered = complete or count > 1000 or mtype not in self.plans
        replies = peer.sync("missions") or []
        acks = [m for m in replies if m.get_type() == "MISSION_ACK" and m.mission_type == mtype]
        ack = acks[0] if acks else None
        if answered and ack is None:
            tally.problem(f"upload of {count} items of type {mtype}: no MISSION_ACK")
        if ack is not None:
            self.results[ack.type] += 1
            if ack.type == mavlink.MAV_MISSION_ACCEPTED:
                if not complete or mtype not in self.plans:
                    tally.problem(f"incomplete upload of type {mtype} accepted")
                self.plans[mtype] = [stored for _msg, stored in items]
        self.download(mtype)

    def download(self, mtype: int) -> None:
        peer, tally = self.peer, self.peer.wire.tally
        peer.send([mavlink.MAVLink_mission_request_list_message(peer.sysid, 1, mtype)], "missions")
        kind = "MISSION_COUNT" if mtype in self.plans else "MISSION_ACK"
        replies = peer.sync("missions") or []
        answers = [m for m in replies if m.get_type() == kind and m.mission_type == mtype]
        if len(answers) != 1:
            tally.problem(f"MISSION_REQUEST_LIST of type {mtype}: {len(answers)} {kind}s")
            return
        answer = answers[0]
        if mtype not in self.plans:
            if answer.type != mavlink.MAV_MISSION_UNSUPPORTED:
                tally.problem(f"MISSION_REQUEST_LIST of type {mtype}: {answer}")
            return
        plan = self.plans[mtype]
        if answer.count != len(plan):
            tally.problem(f"type {mtype}: {answer.count} items downloaded, {len(plan)} accepted")
            return
        requests = []
        for seq in range(len(plan) + 1):  # and one beyond: INVALID_SEQUENCE
            legacy = self.rng.random() < 0.3
            request = mavlink.MAVLink_mission_request_int_message
            if legacy:
                request = mavlink.MAVLink_mission_request_message
            requests.append(request(peer.sysid, 1, seq, mtype))
        peer.send(requests, "missions")
        replies = peer.sync("missions") or []
        got = {m.seq: m for m in replies if m.get_type() == "MISSION_ITEM_INT"}
        beyond = [m for m in replies if m.get_type() == "MISSION_ACK"]
        if [m.type for m in beyond] != [mavlink.MAV_MISSION_INVALID_SEQUENCE]:
            tally.problem(f"type {mtype}: item {len(plan)} of {len(plan)} requested: {beyond}")
        for seq, stored in enumerate(plan):
            m = got.get(seq)
            if m is None:
                tally.problem(f"type {mtype} item {seq} of {len(plan)}: not downloaded")
            elif not stored.matches(m):
                tally.problem(f"type {mtype} item {seq}: downloaded {m}, uploaded {stored}")
        peer.send([mavlink.MAVLink_mission_ack_message(peer.sysid, 1, 0, mtype)], "missions")


# -- after the fuzz --------------------------------------------------------------------------


def put_back(wire: Wire, params: ParamFuzz, defaults: dict[str, bytes]) -> None:
    """Undo what the fuzz did, as a ground station would: parameters as they were, default
    stream rates on both links, failures cleared, disarmed and on the ground. The peers
    have a system id of their own, so that no answer to the fuzz passes for theirs."""
    tally = wire.tally
    sysid = wire.vehicle.sysid
    wire.drain()
    gcs, api = (Peer(wire, link, sysid, CHECK_ID) for link in ("gcs", "api"))
    gcs.quiet("PARAM_VALUE")  # lists the fuzz asked for have ended
    params.peer = gcs
    params.restore({**defaults, "SYS_FAILURE_EN": struct.pack("<i", 1)})

    def command(cmd: int, *p: float) -> None:
        p = [*p] + [0.0] * (7 - len(p))
        gcs.send([mavlink.MAVLink_command_long_message(sysid, 1, cmd, 0, *p)], "put back")
        ack = gcs.first("COMMAND_ACK", lambda m: m.command == cmd and gcs.to_me(m))
        if ack is None or ack.result != mavlink.MAV_RESULT_ACCEPTED:
            tally.problem(f"after the fuzz, command {cmd} {p}: {ack}")

    for unit in FAILURE_UNITS:
        command(mavlink.MAV_CMD_INJECT_FAILURE, unit, 0, 0)
    params.restore(defaults)
    command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
    command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, -1)
    interval = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    for peer in (gcs, api):
        msgs = [
            mavlink.MAVLink_command_long_message(sysid, 1, interval, 0, i, 0, 0, 0, 0, 0, 0)
            for i in MSG_IDS
        ]
        peer.send(msgs, "put back")
        acks = [
            m
            for m in peer.sync("put back") or []
            if m.get_type() == "COMMAND_ACK" and m.command == interval and peer.to_me(m)
        ]
        if len(acks) != len(msgs):
            tally.problem(f"SET_MESSAGE_INTERVAL: {len(acks)} of {len(msgs)} answered")
    landed = gcs.first(
        "EXTENDED_SYS_STATE",
        lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND,
        timeout=60.0,
    )
    if landed is None:
        tally.problem("after the fuzz, the disarmed vehicle did not come to the ground")


def check_answers_and_flies(vehicle: RunningVehicle) -> None:
    """Heartbeats, a parameter read, a mission upload and download, a takeoff to 3 m."""
    api_remote = instance_ports(vehicle.proc.instance)[2]
    client = MavlinkClient(f"udpin:127.0.0.1:{api_remote}", vehicle.sysid)  # a heartbeat came
    try:
        value = client.param_get("MIS_TAKEOFF_ALT")
        default = vehicle_registry(None).definition("MIS_TAKEOFF_ALT").default
        assert value is not None and value.param_value == pytest.approx(default)
        # A mission after the fuzz packs and comes back (an upload another partner of the
        # fuzz left running is abandoned within the protocol timeout, 5 s).
        plan = [PlanItem(22, 3, z=3.0, x=HOME_LAT, y=HOME_LON)] + [
            PlanItem(16, 3, 0.0, 1.0, 0.0, NAN, HOME_LAT + 100 * k, HOME_LON, 3.0)
            for k in range(1, 4)
        ]
        deadline = time.monotonic() + 8.0
        while True:
            try:
                mission_transfer.clear(client)
                mission_transfer.upload(client, plan, 0)
                back = mission_transfer.download(client, 0)
                break
            except mission_transfer.TransferError:
                if time.monotonic() > deadline:
                    raise
        assert len(back) == len(plan) and all(a.same_as(b) for a, b in zip(back, plan, strict=True))
        mission_transfer.clear(client)
        take_off(client, 3.0)
        client.wait_sim(2.0)
        lp = client.recv("LOCAL_POSITION_NED", 5.0)
        assert lp is not None and -lp.z == pytest.approx(3.0, abs=0.5)
    finally:
        client.close()


# -- the fuzz --------------------------------------------------------------------------------


def fuzz(counts: dict[str, int], param_rounds: int, mission_rounds: int) -> Tally:
    """Run every kind of fuzz at a new vehicle, check it afterwards; the tally of the run."""
    tally = Tally()
    started = time.monotonic()
    with running_vehicle() as vehicle:
        sysid = vehicle.sysid
        raw = raw_datagrams(Generator(SEED, sysid), counts, sysid, tally)
        wire = Wire(vehicle, tally)
        try:
            gcs, api = Peer(wire, "gcs", sysid), Peer(wire, "api", sysid)
            # Parameters first, while the vehicle sits disarmed: any value in range is
            # harmless there, and the defaults are back before anything flies.
            params = ParamFuzz(gcs, api, random.Random(SEED + 1))
            defaults = params.download_list(gcs, "first PARAM_REQUEST_LIST")
            assert defaults is not None, tally.problems
            params.values = dict(defaults)
            for k in range(param_rounds):
                params.round()
                if k % 5 == 4:
                    params.check_list(api if k % 2 else gcs)
            params.check_list(gcs)
            params.check_reads(api)
            params.restore({**defaults, "SYS_FAILURE_EN": struct.pack("<i", 1)})

            missions = MissionFuzz(gcs, random.Random(SEED + 2))
            for k in range(mission_rounds):
                missions.peer = gcs if k % 2 else api
                missions.round()
            missions.peer = gcs
            for mtype in (0, 1, 2):
                missions.download(mtype)

            received = vehicle.packets_received()
            acks_before = {n: _acks(wire.replies[n]) for n in wire.ports}
            wire.send([(d.link, d.data) for d in raw])
            wire.wait_acks(acks_before, sum(d.acks for d in raw))
            for d in raw:
                tally.add(d.kind, d.frames, 1, d.messages, d.acks)
            _check_read(vehicle, wire, raw, received, acks_before, tally)
            accepted = _accepted_commands(wire, acks_before)
            assert vehicle.thread.is_alive() and not vehicle.errors, vehicle.errors

            put_back(wire, params, defaults)
        finally:
            wire.close()
        assert not tally.problems, "\n".join(tally.problems)
        check_answers_and_flies(vehicle)
        assert vehicle.thread.is_alive() and not vehicle.errors, vehicle.errors
        lines = vehicle.stderr_lines()
    print(f"\nfuzz of {tally.fuzz_frames} frames in {time.monotonic() - started:.1f} s")
    print(tally.table())
    print("held back:", dict(tally.held_back))
    print("commands accepted in the fuzz, by id:", dict(sorted(accepted.items())))
    print("mission upload results:", dict(missions.results))
    assert not tally.problems, "\n".join(tally.problems)
    assert len(lines) <= MAX_STDERR_LINES, lines
    return tally


def _accepted_commands(wire: Wire, acks_before: dict[str, int]) -> Counter[int]:
    """The commands of the fuzz the vehicle carried out, by id (what the fuzz made it do)."""
    accepted: Counter[int] = Counter()
    for link, replies in wire.replies.items():
        acks = [d for d in replies if msg_id_of(d) == mavlink.MAVLINK_MSG_ID_COMMAND_ACK]
        for data in acks[acks_before[link] :]:
            for m in messages_in(data):
                if m.result == mavlink.MAV_RESULT_ACCEPTED:
                    accepted[m.command] += 1
    return accepted


def _acks(replies: list[bytes]) -> int:
    return sum(msg_id_of(d) == mavlink.MAVLINK_MSG_ID_COMMAND_ACK for d in replies)


def _check_read(vehicle, wire: Wire, raw: list[Datagram], received, acks_before, tally) -> None:
    """The vehicle read (nearly) every datagram, took exactly the messages in what it read
    and answered every command with one COMMAND_ACK."""
    dropped = wire.dropped()
    for link in ("api", "gcs"):
        sent = [d for d in raw if d.link == link]
        expected = sum(d.messages for d in sent)
        least = expected - dropped[link] * max(d.messages for d in sent)
        took = vehicle.packets_received()[link] - received[link]
        owed = sum(d.acks for d in sent)
        acks = _acks(wire.replies[link]) - acks_before[link]
        print(
            f"{link} link: {len(sent)} datagrams sent, {dropped[link]} dropped by the kernel, "
            f"{took} of {expected} messages taken, {acks} COMMAND_ACKs for {owed} commands"
        )
        if dropped[link] > len(sent) // 100:
            tally.problem(f"{link}: the kernel dropped {dropped[link]} of {len(sent)} datagrams")
        if not least <= took <= expected:
            tally.problem(f"{link}: the vehicle took {took} messages of {expected} sent")
        if dropped[link] == 0 and acks != owed:
            tally.problem(f"{link}: {acks} COMMAND_ACKs for {owed} commands")


QUICK = {"random bytes": 1500, "random payloads": 2700, "malformed": 1500, "commands": 1500}
FULL = {"random bytes": 22000, "random payloads": 32000, "malformed": 22000, "commands": 16000}


def test_fuzz_quick():
    """Ten thousand frames of every kind; the vehicle still answers and flies."""
    tally = fuzz(QUICK, param_rounds=3, mission_rounds=25)
    assert tally.fuzz_frames >= 8000


@pytest.mark.slow
def test_fuzz_hundred_thousand_frames():
    """The acceptance fuzz of issue 14: at least 1e5 frames, every kind represented."""
    tally = fuzz(FULL, param_rounds=30, mission_rounds=250)
    assert tally.fuzz_frames >= 100_000
    assert set(tally.kinds) >= {*FULL, "missions", "parameters"}


def test_set_mode_with_an_infinite_sub_mode():
    """DO_SET_MODE with the custom-mode flag, a main mode PX4 does not have and a sub mode
    of inf or NaN is answered UNSUPPORTED; the vehicle goes on."""
    with running_vehicle() as vehicle:
        wire = Wire(vehicle, Tally())
        try:
            peer = Peer(wire, "gcs", vehicle.sysid)
            for sub in (INF, NAN):
                cmd = mavlink.MAV_CMD_DO_SET_MODE
                msg = mavlink.MAVLink_command_long_message(
                    vehicle.sysid, 1, cmd, 0, 1, 99, sub, 0, 0, 0, 0
                )
                peer.send([msg], "commands")
                ack = peer.first("COMMAND_ACK", lambda m, c=cmd: m.command == c, timeout=2.0)
                assert ack is not None and ack.result == mavlink.MAV_RESULT_UNSUPPORTED, ack
            assert vehicle.thread.is_alive(), vehicle.errors
        finally:
            wire.close()


def test_int32_parameter_spelling_a_signalling_nan():
    """An INT32 parameter takes any value in its range, bytewise (PX4's encoding), also
    one whose four bytes read as a float would be a signalling NaN."""
    with running_vehicle() as vehicle:
        wire = Wire(vehicle, Tally())
        try:
            peer = Peer(wire, "gcs", vehicle.sysid)
            for value in (0x7F800001, 0x7FA00000):
                bits = struct.pack("<i", value)
                peer.send_raw(
                    [_param_set_frame(b"CAL_GYRO0_ID", bits, 6, (vehicle.sysid, 1))], "parameters"
                )
                echo = peer.first("PARAM_VALUE", lambda m: m.param_id == "CAL_GYRO0_ID")
                assert echo is not None and _value_bits(echo) == bits, (value, echo)
        finally:
            wire.close()
