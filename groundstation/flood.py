"""A flood of MAVLink traffic at a vehicle, for checking that it keeps flying under one.

``Flood(address, sysid, kind, rate_hz)`` sends one kind of message (``KINDS``) from one UDP
socket at ``rate_hz`` datagrams per wall second on a thread, until stopped: what a
misbehaving ground station, a looping script or an attacker on the link sends. The
benchmarks and the robustness tests use it; ``VehicleWatch`` listens where the vehicle
streams to and measures what the flood costs it: its simulated time per wall second and
the longest wall gap between two heartbeats.
"""

from __future__ import annotations

import contextlib
import itertools
import random
import socket
import threading
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

Address = tuple[str, int]
#: The MAVLink 2 message-id bytes ``VehicleWatch`` parses (HEARTBEAT, ATTITUDE).
_WATCHED_IDS = {
    i.to_bytes(3, "little")
    for i in (mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_ATTITUDE)
}


class _Null:
    def write(self, _data: bytes) -> None:
        pass


def _command(mav: mavlink.MAVLink, sysid: int, command: int, *params: float) -> bytes:
    p = (list(params) + [0.0] * 7)[:7]
    return mav.command_long_encode(sysid, 1, command, 0, *p).pack(mav)


#: kind -> builder of one datagram (encoder, target system id, random source).
KINDS: dict[str, Callable[[mavlink.MAVLink, int, random.Random], bytes]] = {
    "param-list": lambda mav, s, _r: mav.param_request_list_encode(s, 1).pack(mav),
    "param-read": lambda mav, s, r: mav.param_request_read_encode(
        s, 1, b"", r.randrange(0, 80)
    ).pack(mav),
    "param-set": lambda mav, s, r: mav.param_set_encode(
        s, 1, b"MPC_XY_VEL_MAX", r.uniform(5.0, 12.0), mavlink.MAV_PARAM_TYPE_REAL32
    ).pack(mav),
    "request-message": lambda mav, s, _r: _command(
        mav, s, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
    ),
    "command": lambda mav, s, _r: _command(mav, s, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0),
    "mission-list": lambda mav, s, _r: mav.mission_request_list_encode(s, 1, 0).pack(mav),
    "mission-count": lambda mav, s, r: mav.mission_count_encode(s, 1, r.randrange(1, 50), 0).pack(
        mav
    ),
    "heartbeat": lambda mav, _s, _r: mav.heartbeat_encode(
        mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
    ).pack(mav),
    "setpoint": lambda mav, s, _r: mav.set_position_target_local_ned_encode(
        0, s, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b110111111000, 0, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0
    ).pack(mav),
    "garbage": lambda _mav, _s, r: r.randbytes(r.randrange(1, 280)),
}


class Flood:
    """``kind`` at ``rate_hz`` datagrams per wall second to ``address`` (see module
    docstring); ``sent`` counts them."""

    def __init__(
        self, address: Address, sysid: int, kind: str, rate_hz: float = 1000.0, seed: int = 0
    ) -> None:
        if kind not in KINDS:
            raise ValueError(f"unknown flood kind {kind!r}; known: {', '.join(KINDS)}")
        self.address = address
        self.sysid = sysid
        self.build = KINDS[kind]
        self.rate_hz = rate_hz
        self.random = random.Random(seed)
        self.mav = mavlink.MAVLink(_Null(), srcSystem=240, srcComponent=190)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"flood-{kind}", daemon=True)

    def __enter__(self) -> Flood:
        self._thread.start()
        return self

    def __exit__(self, *_exc) -> None:
        self.stop()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self.sock.close()

    def _run(self) -> None:
        start = time.monotonic()
        while not self._stop.is_set():
            due = int((time.monotonic() - start) * self.rate_hz)
            while self.sent < due:
                with contextlib.suppress(OSError):
                    self.sock.sendto(self.build(self.mav, self.sysid, self.random), self.address)
                self.sent += 1
            self._stop.wait(0.005)


class VehicleWatch:
    """Listens on ``port`` (where the vehicle's API link streams) on a thread: the wall
    arrival of every heartbeat of system ``sysid`` and (wall s, simulated s) pairs from
    its time-stamped messages."""

    def __init__(self, port: int, sysid: int) -> None:
        self.sysid = sysid
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.parser = mavlink.MAVLink(_Null())
        self.parser.robust_parsing = True
        self.heartbeats: list[float] = []
        self.clock: list[tuple[float, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="vehicle-watch", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.sock.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65535)
            except (TimeoutError, OSError):
                continue
            now = time.monotonic()
            if len(data) > 9 and data[0] == 0xFD and data[7:10] not in _WATCHED_IDS:
                continue  # one MAVLink 2 frame of a message not watched: not parsed
            for m in self.parser.parse_buffer(data) or []:
                if m.get_srcSystem() != self.sysid or m.get_srcComponent() != 1:
                    continue
                kind = m.get_type()
                if kind == "HEARTBEAT":
                    self.heartbeats.append(now)
                elif kind == "ATTITUDE":
                    self.clock.append((now, m.time_boot_ms * 1e-3))

    def speed_factor(self, since_wall_s: float, until_wall_s: float) -> float:
        """Simulated seconds per wall second between two wall times (monotonic s)."""
        pts = [p for p in self.clock if since_wall_s <= p[0] <= until_wall_s]
        if len(pts) < 2 or pts[-1][0] <= pts[0][0]:
            return 0.0
        return (pts[-1][1] - pts[0][1]) / (pts[-1][0] - pts[0][0])

    def longest_heartbeat_gap(self, since_wall_s: float, until_wall_s: float) -> float:
        """The longest wall gap between heartbeats in the window (wall s), counting from
        its start to the first and from the last to its end."""
        beats = [since_wall_s, *(t for t in self.heartbeats if since_wall_s < t < until_wall_s)]
        beats.append(until_wall_s)
        return max(b - a for a, b in itertools.pairwise(beats))


def main(argv: list[str] | None = None) -> int:
    """``python -m groundstation.flood HOST:PORT SYSID KIND RATE SECONDS``: one flood from
    its own process (so that it does not share a core's interpreter with a measurement)."""
    import sys

    address, sysid, kind, rate, seconds = argv if argv is not None else sys.argv[1:]
    host, port = address.rsplit(":", 1)
    with Flood((host, int(port)), int(sysid), kind, float(rate)) as flood:
        time.sleep(float(seconds))
    print(flood.sent)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
