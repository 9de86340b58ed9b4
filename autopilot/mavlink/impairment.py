"""Seeded loss and delay of one link's datagrams, both ways (``pida-sitl --link-loss``).

Each direction of each link has its own random stream, seeded from the impairment's seed,
the link's name and the direction, so the two links (and the two ways) lose different
datagrams, and the same seed and the same sequence of datagrams lose the same ones (live
telemetry interleaves with a client's requests a little differently from run to run, so
two live runs differ in detail). A
datagram is dropped with probability ``loss``; one kept is held for ``delay_s`` plus a
uniform ``0..jitter_s`` (so jitter may reorder datagrams, as a real network does) in a heap
ordered by the wall time it is due. ``next_due`` tells the owner of the socket when to
come back, so held datagrams are delivered on time even when nothing new arrives.

All times are wall clock (``time.monotonic`` seconds): the impairment stands for the
network, not for the simulation.
"""

from __future__ import annotations

import hashlib
import heapq
import itertools
import random

from autopilot.mavlink.link_options import Impairment

Address = tuple[str, int]
#: (wall time due s, arrival order, datagram, address): the order keeps equal times FIFO.
_Held = tuple[float, int, bytes, Address]


def stream_seed(seed: int, link: str, direction: str) -> int:
    """The seed of one direction (``"in"``/``"out"``) of link ``link``'s random stream."""
    digest = hashlib.sha256(f"{seed}/{link}/{direction}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


class _Direction:
    """One way through the impaired network: drops, then holds what it keeps."""

    def __init__(self, impairment: Impairment, seed: int) -> None:
        self.loss = impairment.loss
        self.delay_s = impairment.delay_s
        self.jitter_s = impairment.jitter_s
        self.rng = random.Random(seed)
        self.held: list[_Held] = []
        self._order = itertools.count()
        self.dropped = 0
        self.passed = 0

    def put(self, buf: bytes, addr: Address, now: float) -> None:
        if self.loss > 0.0 and self.rng.random() < self.loss:
            self.dropped += 1
            return
        due = now + self.delay_s
        if self.jitter_s > 0.0:
            due += self.rng.uniform(0.0, self.jitter_s)
        heapq.heappush(self.held, (due, next(self._order), buf, addr))

    def due(self, now: float) -> list[tuple[bytes, Address]]:
        out: list[tuple[bytes, Address]] = []
        held = self.held
        while held and held[0][0] <= now:
            _due, _order, buf, addr = heapq.heappop(held)
            out.append((buf, addr))
        self.passed += len(out)
        return out

    def next_due(self) -> float | None:
        return self.held[0][0] if self.held else None


class ImpairedChannel:
    """The datagrams of one link as an impaired network would deliver them."""

    def __init__(self, impairment: Impairment, link: str = "") -> None:
        if not 0.0 <= impairment.loss <= 1.0:
            raise ValueError(f"link loss must be 0..1, got {impairment.loss}")
        if impairment.delay_s < 0.0 or impairment.jitter_s < 0.0:
            raise ValueError("link delay and jitter must not be negative")
        self.impairment = impairment
        self._in = _Direction(impairment, stream_seed(impairment.seed, link, "in"))
        self._out = _Direction(impairment, stream_seed(impairment.seed, link, "out"))

    def inbound(
        self, datagrams: list[tuple[bytes, Address]], now: float
    ) -> list[tuple[bytes, Address]]:
        """Of the datagrams just read (and those held back earlier), those delivered by
        ``now`` (wall clock, monotonic s)."""
        for buf, addr in datagrams:
            self._in.put(buf, addr, now)
        return self._in.due(now)

    def outbound(self, buf: bytes, addr: Address, now: float) -> None:
        """Hand a datagram to the impaired network at ``now``."""
        self._out.put(buf, addr, now)

    def outbound_due(self, now: float) -> list[tuple[bytes, Address]]:
        """The datagrams handed over that the network delivers by ``now``."""
        return self._out.due(now)

    def next_due(self) -> float | None:
        """Wall time (monotonic s) the next held datagram, either way, is due (None: none
        held)."""
        times = [t for t in (self._in.next_due(), self._out.next_due()) if t is not None]
        return min(times) if times else None

    @property
    def counts(self) -> dict[str, int]:
        """Datagrams dropped and delivered so far, each way."""
        return {
            "in_dropped": self._in.dropped,
            "in_delivered": self._in.passed,
            "out_dropped": self._out.dropped,
            "out_delivered": self._out.passed,
        }
