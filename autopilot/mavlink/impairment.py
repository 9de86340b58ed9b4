"""Seeded loss and delay of one link's datagrams, both ways (``pida-sitl --link-loss``).

Placeholder interface: ``ImpairedChannel`` passes everything through unchanged until the
impairment is built.
"""

from __future__ import annotations

from autopilot.mavlink.link_options import Impairment

Address = tuple[str, int]


class ImpairedChannel:
    """The datagrams of one link as an impaired network would deliver them."""

    def __init__(self, impairment: Impairment) -> None:
        self.impairment = impairment
        self._outbound: list[tuple[bytes, Address]] = []

    def inbound(
        self, datagrams: list[tuple[bytes, Address]], now: float
    ) -> list[tuple[bytes, Address]]:
        """Of the datagrams just read (and those held back earlier), those delivered by
        ``now`` (wall clock, monotonic s)."""
        return datagrams

    def outbound(self, buf: bytes, addr: Address, now: float) -> None:
        """Hand a datagram to the impaired network at ``now``."""
        self._outbound.append((buf, addr))

    def outbound_due(self, now: float) -> list[tuple[bytes, Address]]:
        """The datagrams handed over that the network delivers by ``now``."""
        out, self._outbound = self._outbound, []
        return out
