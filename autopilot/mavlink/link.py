"""A UDP MAVLink link the way PX4 SITL runs one: bound locally, talking first.

The link binds its local port (PX4: 14580+N for the API link, 18570+N for the GCS link)
and sends to a default remote (127.0.0.1:14540+N or :14550) before it has heard anyone,
because a listening client (MAVSDK ``udpin://``, QGC) stays silent until it hears a
vehicle. Every address a valid MAVLink packet comes from becomes a peer; telemetry goes to
the default remote and to every peer heard within ``PEER_TIMEOUT_S`` (so QGC on 14550
keeps its stream while a script talks to the same link from elsewhere), and replies go to
the address the request came from. Sending from the bound socket means
the client sees the vehicle's replies come from the port it sends to.

Streams go only where someone receives them: on Linux the socket asks for the ICMP
errors of what it sends (``IP_RECVERR``), so a default remote with no socket bound to its
port (nothing listening on 14540+N, no QGC on 14550) is known at once as refusing, and
``has_receiver`` is False until a heartbeat sent there (the endpoint's probe, twice a
wall second) no longer bounces or a peer is heard. Heartbeats and replies are always sent.

Datagrams are parsed one at a time with pymavlink's robust parser; garbage, truncated or
corrupted packets are dropped and the parser is cleared after each datagram, so a bad
datagram never spoils the next good one.
"""

from __future__ import annotations

import socket
import struct
import sys
from collections import deque
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink.impairment import ImpairedChannel
from autopilot.mavlink.link_options import Impairment
from autopilot.mavlink.rate_budget import RateBudget
from autopilot.mavlink.signing import SignedFrameParser, VehicleSigning
from autopilot.mavlink.timeline import MavlinkTimeline

#: A peer not heard from for this long (wall clock) gets no more telemetry, s.
PEER_TIMEOUT_S = 10.0
#: Datagrams read per ``receive`` call at most, so a flood cannot stall the simulation.
MAX_DATAGRAMS_PER_POLL = 256
#: Datagrams of one address handled per ``receive`` call at most; the rest of a burst is
#: dropped unparsed, so one flooding peer cannot crowd the others out.
MAX_DATAGRAMS_PER_PEER = 64
#: Peers kept at most; a new one replaces the one heard least recently.
MAX_PEERS = 8
#: Bytes per wall second the link sends at most: PX4 SITL starts its UDP links with
#: ``mavlink start -r 4000000``.
LINK_RATE_BYTES_S = 4_000_000
#: Messages waiting to be sent at most; beyond it the oldest are dropped.
MAX_QUEUED = 1024
#: Messages sent per ``flush`` at most (the rest waits for the next one).
MAX_SENDS_PER_FLUSH = 256

#: A default remote that refused a datagram counts as not listening for this long (wall
#: clock), s; it is probed again before that ends.
REFUSED_HOLD_S = 0.6
#: How often a refusing default remote is probed with a heartbeat (wall clock), s.
PROBE_INTERVAL_S = 0.5
#: Wall seconds between two reads of the error queue after sends to the default remote:
#: a refusal is noticed that much later at most, and a link streaming to a listener reads
#: the queue a few times a second instead of after every datagram.
REFUSALS_READ_S = 0.02
#: Linux's ``IP_RECVERR`` and ``MSG_ERRQUEUE`` (not exported by Python's socket module).
_IP_RECVERR = 11
_MSG_ERRQUEUE = 0x2000

Address = tuple[str, int]
#: What pymavlink's parser returns for what is not a message of the dialect.
_NOT_MESSAGES = (mavlink.MAVLink_bad_data, mavlink.MAVLink_unknown)


class _NullFile:
    def write(self, _data: bytes) -> None:
        pass


class UdpLink:
    """One bound UDP socket with its own MAVLink sequence numbers and parser."""

    def __init__(
        self,
        name: str,
        local_port: int,
        remote: Address,
        sysid: int,
        compid: int = mavlink.MAV_COMP_ID_AUTOPILOT1,
        bind_host: str = "127.0.0.1",
        on_packet: Callable[[bytes, bool], None] | None = None,
        impairment: Impairment | None = None,
        signing: VehicleSigning | None = None,
        timeline: MavlinkTimeline | None = None,
    ) -> None:
        self.name = name
        self.remote = remote
        self.sysid = sysid
        self.compid = compid
        self.on_packet = on_packet  # (raw bytes, sent?) for the telemetry log
        #: The wall clock and where accepted datagrams are recorded (``timeline``).
        self.timeline = MavlinkTimeline() if timeline is None else timeline
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((bind_host, local_port))
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)
        try:
            self.sock.setsockopt(socket.IPPROTO_IP, _IP_RECVERR, 1)
            self._bounces = True
        except OSError:  # not Linux: every destination counts as listening
            self._bounces = False
        #: Wall time (monotonic s) the default remote last refused a datagram.
        self.refused_at = -float("inf")
        self.probed_at = -float("inf")
        self._refusals_read_at = -float("inf")
        self.local_port = local_port
        self.mav = mavlink.MAVLink(_NullFile(), srcSystem=sysid, srcComponent=compid)
        self._parser = SignedFrameParser(_NullFile(), srcSystem=sysid, srcComponent=compid)
        self._parser.robust_parsing = True
        if signing is not None:
            signing.attach(self.mav, self._parser)
        self.peers: dict[Address, float] = {}
        #: What waits to be sent, first in first out: (message, addresses) or, for a
        #: message to every destination, (message, None).
        self.queue: deque[tuple[mavlink.MAVLink_message, list[Address] | None]] = deque()
        #: The link's byte rate, at most a tenth of a second's worth at once.
        self._budget = RateBudget(LINK_RATE_BYTES_S, LINK_RATE_BYTES_S / 10, self.timeline.now)
        self.packets_sent = 0
        self.packets_received = 0
        #: Datagrams dropped unread by the per-peer bound, and queued messages dropped.
        self.datagrams_dropped = 0
        self.queue_dropped = 0
        self.send_errors = 0
        #: Loss and delay applied to this link's datagrams both ways (None: none).
        self.impaired = ImpairedChannel(impairment, name) if impairment is not None else None
        #: What has been reported on stderr already (one line per kind of failure).
        self._reported: set[str] = set()

    def report_once(self, what: str, exc: BaseException) -> None:
        """One line on stderr the first time ``what`` fails on this link."""
        if what not in self._reported:
            self._reported.add(what)
            print(f"pida-sitl: {self.name} link: {what}: {exc!r}", file=sys.stderr)

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        try:
            self.flush()
        finally:
            self.sock.close()

    # -- receiving ------------------------------------------------------------------------

    def receive(self) -> list[tuple[mavlink.MAVLink_message, Address]]:
        """Every valid message waiting on the socket, with the address it came from."""
        out: list[tuple[mavlink.MAVLink_message, Address]] = []
        now = self.timeline.now()
        per_peer: dict[Address, int] = {}
        for data, addr in self._datagrams(now):
            n = per_peer.get(addr, 0) + 1
            per_peer[addr] = n
            if n > MAX_DATAGRAMS_PER_PEER:
                self.datagrams_dropped += 1
                continue
            accepted = [m for m in self._parse(data) if m.get_srcSystem() != 0]
            if not accepted:
                continue
            self.timeline.received(self.name, addr, b"".join(m.get_msgbuf() for m in accepted))
            self._heard(addr, now)
            for msg in accepted:
                self.packets_received += 1
                if self.on_packet is not None:
                    self.on_packet(msg.get_msgbuf(), False)
                out.append((msg, addr))
        return out

    def _heard(self, addr: Address, now: float) -> None:
        peers = self.peers
        if addr not in peers and len(peers) >= MAX_PEERS:
            del peers[min(peers, key=peers.__getitem__)]
        peers[addr] = now

    def _datagrams(self, now: float) -> list[tuple[bytes, Address]]:
        """The datagrams waiting on the socket (at most ``MAX_DATAGRAMS_PER_POLL``), as the
        impairment (if any) lets them through by ``now``."""
        if self.impaired is not None:
            self._flush_impaired(now)
        got: list[tuple[bytes, Address]] = []
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                got.append(self.sock.recvfrom(65535))
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                # A refusal reported for an earlier datagram: nothing to read.
                self._read_refusals()
            except OSError:
                continue
        if self.impaired is None:
            return got
        return self.impaired.inbound(got, now)

    def _flush_impaired(self, now: float) -> None:
        """Send the delayed datagrams now due."""
        for buf, addr in self.impaired.outbound_due(now):
            self._sendto(buf, addr)

    def _parse(self, data: bytes) -> list[mavlink.MAVLink_message]:
        # The parser walks a byte at a time in Python: skip to the first frame marker.
        starts = [i for i in (data.find(0xFD), data.find(0xFE)) if i >= 0]
        if not starts:
            return []
        data = data[min(starts) :]
        parser = self._parser
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:
            msgs = []
        parser.buf = bytearray()
        parser.buf_index = 0
        parser.expected_length = mavlink.HEADER_LEN_V1 + 2
        parser.have_prefix_error = False
        # An unknown message id has no CRC extra to check its frame against: noise.
        return [m for m in msgs if not isinstance(m, _NOT_MESSAGES)]

    # -- sending --------------------------------------------------------------------------

    def destinations(self) -> list[Address]:
        """The default remote and every peer heard recently."""
        now = self.timeline.now()
        for addr, heard in list(self.peers.items()):
            if now - heard > PEER_TIMEOUT_S:
                del self.peers[addr]
        return [self.remote, *(a for a in self.peers if a != self.remote)]

    def remote_refusing(self, now: float | None = None) -> bool:
        """The default remote refused a datagram lately and is not a peer heard lately."""
        now = self.timeline.now() if now is None else now
        if now - self.refused_at > REFUSED_HOLD_S:
            return False
        heard = self.peers.get(self.remote)
        return heard is None or now - heard > PEER_TIMEOUT_S

    def has_receiver(self) -> bool:
        """Someone receives what this link streams: a peer heard lately, or a default
        remote that does not refuse."""
        now = self.timeline.now()
        if not self.remote_refusing(now):
            return True
        return any(now - heard <= PEER_TIMEOUT_S for heard in self.peers.values())

    def stream_destinations(self) -> list[Address]:
        """Where streamed telemetry goes: ``destinations`` less a refusing default remote."""
        if self.remote_refusing():
            return [a for a in self.destinations() if a != self.remote]
        return self.destinations()

    def probe_due(self) -> bool:
        """The default remote refuses and is due a heartbeat to learn whether it still
        does; True marks it probed."""
        now = self.timeline.now()
        if not self.remote_refusing(now) or now - self.probed_at < PROBE_INTERVAL_S:
            return False
        self.probed_at = now
        return True

    def send(
        self,
        msg: mavlink.MAVLink_message,
        to: Address | None = None,
        addresses: list[Address] | None = None,
    ) -> None:
        """Queue ``msg`` for ``to``, for ``addresses``, or for all destinations (resolved
        when sent); ``flush`` packs and sends it (MAVLink 2, next sequence number, signed
        when signing is on)."""
        if to is not None:
            addresses = [to]
        queue = self.queue
        if len(queue) >= MAX_QUEUED:
            queue.popleft()
            self.queue_dropped += 1
        queue.append((msg, addresses))

    def flush(self) -> None:
        """Send what is queued, within the link's byte rate and ``MAX_SENDS_PER_FLUSH``."""
        queue = self.queue
        if not queue:
            return
        budget = self._budget
        budget.refill()
        sent = 0
        while queue and budget.available > 0 and sent < MAX_SENDS_PER_FLUSH:
            msg, addresses = queue.popleft()
            budget.spend(self._send_now(msg, addresses))
            sent += 1

    def _send_now(self, msg: mavlink.MAVLink_message, addresses: list[Address] | None) -> int:
        """Pack and send ``msg``; the bytes sent."""
        try:
            buf = msg.pack(self.mav)
        except (struct.error, OverflowError, ValueError, TypeError) as exc:
            # A value its field cannot carry: this message is dropped, never the vehicle.
            self.report_once(f"{msg.get_type()} not sent", exc)
            return 0
        self.mav.seq = (self.mav.seq + 1) % 256
        if addresses is None:
            addresses = self.destinations()
        for addr in addresses:
            self._send_to(buf, addr)
        if self.on_packet is not None:
            self.on_packet(buf, True)
        return len(buf) * len(addresses)

    def _send_to(self, buf: bytes, addr: Address) -> None:
        if self.impaired is not None:
            now = self.timeline.now()
            self.impaired.outbound(buf, addr, now)
            self._flush_impaired(now)
            return
        self._sendto(buf, addr)

    def _sendto(self, buf: bytes, addr: Address) -> None:
        for _attempt in range(2):
            try:
                self.sock.sendto(buf, addr)
                self.packets_sent += 1
                break
            except ConnectionRefusedError:
                # A refusal of an earlier datagram, reported on this send: note it, retry.
                self._read_refusals()
            except OSError:
                self.send_errors += 1
                break
        if self._bounces and addr == self.remote:
            # Loopback answers at once: a closed port's refusal is queued by now.
            now = self.timeline.now()
            if now - self._refusals_read_at >= REFUSALS_READ_S or self.remote_refusing(now):
                self._refusals_read_at = now
                self._read_refusals()

    def _read_refusals(self) -> None:
        """Note the default remote's refusals from the socket's error queue."""
        if not self._bounces:
            return
        while True:
            try:
                _data, _anc, _flags, addr = self.sock.recvmsg(1, 512, _MSG_ERRQUEUE)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if addr == self.remote:
                self.refused_at = self.timeline.now()


class ReplayLink(UdpLink):
    """A link that reads the datagrams of a replay log and sends nowhere: bound to a free
    loopback port, never read or written (``autopilot.mavlink.timeline``)."""

    def __init__(self, name: str, remote: Address, sysid: int, timeline, **kwargs) -> None:
        super().__init__(name, 0, remote, sysid, timeline=timeline, **kwargs)

    def _datagrams(self, now: float) -> list[tuple[bytes, Address]]:
        return self.timeline.datagrams(self.name)

    def _sendto(self, buf: bytes, addr: Address) -> None:
        self.packets_sent += 1

    def _read_refusals(self) -> None:
        pass  # the log sets each call's refusal times
