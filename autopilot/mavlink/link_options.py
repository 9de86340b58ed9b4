"""How a vehicle's MAVLink links are opened: addresses, signing, test impairment.

One record per vehicle, given to ``MavlinkEndpoint`` (and through ``SitlProcess`` and
``VehicleHost`` from ``pida-sitl``'s options), so that every link of the vehicle is opened
the same way.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Impairment:
    """A lossy, late link for testing clients (``pida-sitl --link-loss/--link-delay``).

    ``loss``: probability (0..1) that a datagram is dropped, each way; ``delay_s`` and
    ``jitter_s``: every datagram kept is delivered that late, plus a uniform 0..jitter,
    each way (wall clock, s); ``seed``: the random stream's seed, so a run is repeatable.
    """

    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    seed: int = 0


@dataclass(frozen=True)
class LinkOptions:
    """``remote_host``: where the links send before they hear anyone; ``bind_host``: the
    local address they bind (loopback unless opened with ``--bind``); ``signing_key_file``:
    a 32-byte MAVLink 2 signing key to start with; ``signing_state_dir``: where the key
    and last timestamp of each instance persist (None: in memory only); ``impairment``:
    loss and delay applied to every link (None: none)."""

    remote_host: str = "127.0.0.1"
    bind_host: str = "127.0.0.1"
    signing_key_file: Path | None = None
    signing_state_dir: Path | None = None
    impairment: Impairment | None = None
