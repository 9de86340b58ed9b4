"""``pida-sitl --replay LOG``: re-fly a recorded flight without any client, bit for bit.

A vehicle that logs (``--log-dir``) writes, beside its ``.tlog``, a ``.replay`` log of
everything that came to it from outside the simulation: every accepted inbound message
with the simulation step it was applied at, and what its MAVLink side read of the wall
clock and the sockets (``autopilot.mavlink.timeline``). ``replay`` starts the same vehicle
from the log's header (instance, seed, home, parameters and plans as they were at start),
feeds it the log unpaced and writes a new ``.tlog`` to ``out_dir``; the flight is the same
step for step, so the new tlog equals the original byte for byte, which ``replay``
checks when the original lies beside the log. A vehicle that does anything else than
the log says at some call stops with ``ReplayDivergedError`` naming the step.

Not replayed exactly: flights in a ``--world`` (the perception's threads), flights with
MAVLink 2 signing on (outgoing signatures carry the wall clock's timestamp), and
impaired links (``--link-loss``; inbound is replayed as received, outbound as sent).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from autopilot.mavlink.timeline import FlightLog, ReplayDivergedError
from autopilot.vehicle.process import SitlProcess
from common.geodesy import GeoPoint


@dataclass
class ReplayResult:
    """``steps`` flown (``sim_s`` simulated s) in ``wall_s``; the new tlog and the
    original's (None when it is not beside the log); ``first_difference``: the first byte
    where they differ (None: equal, or nothing to compare)."""

    steps: int
    sim_s: float
    wall_s: float
    tlog: Path | None
    original_tlog: Path | None
    first_difference: int | None


def _first_difference(a: bytes, b: bytes) -> int | None:
    if a == b:
        return None
    n = min(len(a), len(b))
    return next((i for i in range(n) if a[i] != b[i]), n)


def replay(log_path: str | Path, out_dir: str | Path) -> ReplayResult:
    """Re-fly the flight of ``log_path``, writing its tlog to ``out_dir`` (which must not
    be the log's own folder: the new tlog has the original's name)."""
    log_path = Path(log_path)
    out_dir = Path(out_dir)
    if out_dir.resolve() == log_path.parent.resolve():
        raise ValueError("the replay's tlog would overwrite the original: choose another folder")
    log = FlightLog(log_path)
    h = log.header
    if h.get("tlog"):
        (out_dir / h["tlog"]).unlink(missing_ok=True)  # the writer appends
    proc = SitlProcess(
        instance=int(h["instance"]),
        home=GeoPoint(*h["home"]),
        seed=int(h["seed"]),
        log_dir=out_dir,
        world=h.get("world"),
        replay=log,
    )
    tlog = proc.tlog.path if proc.tlog is not None else None
    start = time.perf_counter()
    proc.run()
    wall = time.perf_counter() - start
    original = log_path.parent / h["tlog"] if h.get("tlog") else None
    difference = None
    if original is not None and original.exists() and tlog is not None:
        difference = _first_difference(original.read_bytes(), Path(tlog).read_bytes())
    else:
        original = None
    steps = proc.scheduler.step_count
    return ReplayResult(steps, proc.scheduler.sim_time_s, wall, tlog, original, difference)


__all__ = ["ReplayDivergedError", "ReplayResult", "replay"]
