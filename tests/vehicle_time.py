"""Streams and waits of the pymavlink-client tests, in the vehicle's time.

A vehicle at a speed factor above 1 runs its failsafe timeouts in simulated time, and a
loaded machine runs it slower than asked: a stream paced only on the wall clock, or a wait
of a fixed number of wall seconds, then no longer says what the test means. Here both are
measured in the vehicle's time as its messages tell it (``MavlinkClient.sim_s``, from every
``time_boot_ms``), with a wall-clock limit only against a vehicle that stopped.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from groundstation.mavlink_client import MavlinkClient

#: Longest any one stream or wait may take on the wall clock (s), should the vehicle stop.
WALL_LIMIT_S = 120.0
#: A stream is sent at least this often on the wall clock (s) unless told otherwise, as
#: MAVSDK streams setpoints (20 Hz).
WALL_EVERY_S = 0.05


def stream(
    client: MavlinkClient,
    send: Callable[[], None],
    sim_seconds: float,
    every_s: float = 0.1,
    every_wall_s: float = WALL_EVERY_S,
) -> None:
    """Call ``send`` every ``every_s`` of vehicle time, and at least every ``every_wall_s``
    of wall time, for ``sim_seconds`` of vehicle time, reading the vehicle's messages
    between."""
    end = client.sim_s + sim_seconds
    deadline = time.monotonic() + WALL_LIMIT_S
    next_sim, next_wall = client.sim_s, time.monotonic()
    while client.sim_s < end:
        now = time.monotonic()
        if now > deadline:
            raise TimeoutError("vehicle time did not advance")
        if client.sim_s >= next_sim or now >= next_wall:
            send()
            next_sim, next_wall = client.sim_s + every_s, now + every_wall_s
        client.recv("__never__", 0.01)


def within(client: MavlinkClient, kind: str, sim_seconds: float, cond=None):
    """The first ``kind`` message satisfying ``cond`` within ``sim_seconds`` of vehicle
    time from now, or None."""
    end = client.sim_s + sim_seconds
    deadline = time.monotonic() + WALL_LIMIT_S
    while client.sim_s < end and time.monotonic() < deadline:
        msg = client.recv(kind, 0.1, cond)
        if msg is not None:
            return msg
    return None


def heartbeat_within(client: MavlinkClient, cond, sim_seconds: float):
    """The first autopilot HEARTBEAT satisfying ``cond`` within ``sim_seconds`` of vehicle
    time, or None."""
    return within(client, "HEARTBEAT", sim_seconds, lambda m: m.get_srcComponent() == 1 and cond(m))
