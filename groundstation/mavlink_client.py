"""A small pymavlink client for scripts and tests: listen like MAVSDK, command, read params.

It listens on the vehicle's client port (``udpin``), so the vehicle's first heartbeats
reach it, and tracks the vehicle's simulated time from every ``time_boot_ms`` it sees.
Waits are in wall seconds.
"""

from __future__ import annotations

import math
import os
import struct
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from common.signing_key import now_timestamp

MAVSDK_ID = (245, 190)
#: Sends of one command before giving up. Besides a lost datagram, this covers an ACK
#: dropped because the socket's receive buffer filled while the caller was not reading.
COMMAND_TRIES = 3


def px4_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT.custom_mode of a PX4 main/sub mode."""
    return (main << 16) | (sub << 24)


def int_as_float(value: int) -> float:
    """An INT32 parameter value as PX4 puts it on the wire (bytewise)."""
    return struct.unpack("<f", struct.pack("<i", value))[0]


def float_as_int(value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", value))[0]


class MavlinkClient:
    """``url`` is a pymavlink URL: ``udpin:0.0.0.0:14540`` listens (the vehicle talks
    first), ``udpout:127.0.0.1:18570`` sends (this client then heartbeats once a second,
    as a ground station does, so that the vehicle learns where to reply). With a
    ``signing_key`` (32 bytes) every frame sent is MAVLink 2 signed."""

    def __init__(
        self,
        url: str,
        target_system: int,
        ids: tuple[int, int] = MAVSDK_ID,
        connect_timeout: float = 10.0,
        signing_key: bytes | None = None,
    ) -> None:
        self.conn = mavutil.mavlink_connection(
            url, source_system=ids[0], source_component=ids[1], dialect="common"
        )
        if signing_key is not None:
            # Sign everything sent; accept only the vehicle's signed frames.
            self.conn.setup_signing(
                signing_key, sign_outgoing=True, initial_timestamp=now_timestamp()
            )
        self.target = target_system
        self.sim_ms = 0
        self.last: dict[str, object] = {}
        self.texts: list[str] = []  # every STATUSTEXT seen
        self._heartbeats = url.startswith("udpout")
        self._last_heartbeat = -1e9
        self.heartbeat = self.recv(
            "HEARTBEAT",
            connect_timeout,
            lambda m: m.get_srcComponent() == 1 and m.get_srcSystem() == target_system,
        )
        if self.heartbeat is None:
            self.conn.close()
            raise TimeoutError(f"no heartbeat from system {target_system} on {url}")

    def _maybe_heartbeat(self) -> None:
        now = time.monotonic()
        if self._heartbeats and now - self._last_heartbeat >= 1.0:
            self._last_heartbeat = now
            self.conn.mav.heartbeat_send(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
            )

    def close(self) -> None:
        self.conn.close()

    @property
    def sim_s(self) -> float:
        return self.sim_ms * 1e-3

    def _note(self, msg) -> None:
        self.last[msg.get_type()] = msg
        if msg.get_type() == "STATUSTEXT":
            self.texts.append(msg.text)
        t = getattr(msg, "time_boot_ms", None)
        if t is not None and t > self.sim_ms:
            self.sim_ms = t

    def drain(self) -> None:
        while (msg := self.conn.recv_match(blocking=False)) is not None:
            self._note(msg)

    def recv(self, kind, timeout: float = 3.0, cond=None):
        """The next message of ``kind`` (a name or list) satisfying ``cond``, or None."""
        kinds = {kind} if isinstance(kind, str) else set(kind)
        deadline = time.monotonic() + timeout
        while True:
            self._maybe_heartbeat()
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is None:
                if time.monotonic() >= deadline:
                    return None
                continue
            self._note(msg)
            if msg.get_type() in kinds and (cond is None or cond(msg)):
                return msg
            if time.monotonic() >= deadline:
                return None

    def command(self, cmd: int, *params: float, confirmation: int = 0, timeout: float = 2.0):
        """COMMAND_LONG, sent up to ``COMMAND_TRIES`` times within ``timeout`` (wall s) with
        the confirmation counter raised on each resend, as MAVSDK does; the ACK or None."""
        p = list(params) + [0.0] * (7 - len(params))
        self.drain()
        for attempt in range(COMMAND_TRIES):
            self.conn.mav.command_long_send(self.target, 1, cmd, confirmation + attempt, *p)
            ack = self.recv("COMMAND_ACK", timeout / COMMAND_TRIES, lambda m: m.command == cmd)
            if ack is not None:
                return ack
        return None

    def command_int(self, cmd: int, frame: int, params, x: int, y: int, z: float, timeout=2.0):
        """COMMAND_INT, resent as ``command`` does; the ACK or None."""
        self.drain()
        for _ in range(COMMAND_TRIES):
            self.conn.mav.command_int_send(self.target, 1, frame, cmd, 0, 0, *params, x, y, z)
            ack = self.recv("COMMAND_ACK", timeout / COMMAND_TRIES, lambda m: m.command == cmd)
            if ack is not None:
                return ack
        return None

    def set_mode(self, main: int, sub: int = 0):
        nan = math.nan
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, 1, main, sub, nan, nan, nan, nan)

    def param_set(self, name: str, value: float, ptype: int):
        self.drain()
        self.conn.mav.param_set_send(self.target, 1, name.encode(), value, ptype)
        return self.recv("PARAM_VALUE", 2.0, lambda m: m.param_id == name)

    def param_get(self, name: str):
        self.drain()
        self.conn.mav.param_request_read_send(self.target, 1, name.encode(), -1)
        return self.recv("PARAM_VALUE", 2.0, lambda m: m.param_id == name)

    def wait_armable(self, timeout: float = 20.0):
        flag = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        return self.recv("SYS_STATUS", timeout, lambda m: m.onboard_control_sensors_health & flag)

    def wait_heartbeat(self, cond, timeout: float = 10.0):
        return self.recv("HEARTBEAT", timeout, lambda m: m.get_srcComponent() == 1 and cond(m))

    def wait_sim(self, seconds: float, timeout: float = 30.0) -> None:
        """Let ``seconds`` of vehicle time pass."""
        end = self.sim_s + seconds
        self.recv("__never__", 0.0)
        deadline = time.monotonic() + timeout
        while self.sim_s < end:
            if time.monotonic() > deadline:
                raise TimeoutError("vehicle time did not advance")
            self.recv("__never__", 0.05)
