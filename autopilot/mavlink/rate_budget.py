"""What a sender may send now at a steady rate: an amount per wall second (bytes or
messages), saved up to a cap while it sends less (a token bucket).

The link's send queue (``UdpLink.flush``), the parameter lists, the log download and the
MAVLink FTP bursts each pace themselves with one.
"""

from __future__ import annotations

from collections.abc import Callable


class RateBudget:
    """``rate_per_s`` per wall second, at most ``cap`` saved up; it starts full. ``clock``
    is the wall clock (monotonic s)."""

    def __init__(self, rate_per_s: float, cap: float, clock: Callable[[], float]) -> None:
        self.rate_per_s = rate_per_s
        self.cap = cap
        self.clock = clock
        #: What may be sent now (may go below zero by the last message's overshoot).
        self.available = float(cap)
        self._at = clock()

    def refill(self) -> float:
        """Add what the time since the last refill earned (up to ``cap``); what is
        available now."""
        now = self.clock()
        self.available = min(self.available + (now - self._at) * self.rate_per_s, self.cap)
        self._at = now
        return self.available

    def spend(self, amount: float) -> None:
        self.available -= amount
