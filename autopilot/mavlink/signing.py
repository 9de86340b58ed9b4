"""MAVLink 2 message signing for one vehicle, as PX4 does it (v1.17 on, spec-aligned).

No key (the default): every frame is accepted, signed or not, and nothing is signed.
``SETUP_SIGNING`` then provisions a key (trust on first use, any link). With a key:
every outgoing frame is signed; an inbound frame must carry a valid signature with a
timestamp newer than the last of its stream (link id, system, component) - a replayed or
an old frame is refused - except PX4's unsigned allowlist (HEARTBEAT, RADIO_STATUS,
ADSB_VEHICLE, COLLISION); a signed ``SETUP_SIGNING`` with a new key replaces it, one with
an all-zero key and timestamp disables signing; an unsigned one is refused like any other
frame. The key is not changed while the vehicle is armed.

The key and the last timestamp persist per instance (32 key bytes then the 64-bit
little-endian timestamp, PX4's layout), written atomically on every change and
checkpointed every ``CHECKPOINT_S``, so that after a restart the vehicle's timestamps
never go back and frames recorded before it stay refused. Timestamps count 10 us since
2015-01-01 UTC (the MAVLink signing epoch).

Verification itself is pymavlink's (``MAVLink.check_signature``): every link's encoder and
parser share one ``MAVLinkSigning`` state, as PX4's links share one key.
"""

from __future__ import annotations

import hashlib
import struct
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from common.param_file import write_bytes_atomic
from common.signing_key import KEY_BYTES, TICKS_PER_S, now_timestamp

#: Wall seconds between two writes of the last timestamp while signing is on.
CHECKPOINT_S = 10.0
#: Accepted unsigned while signing is on (PX4's allowlist).
UNSIGNED_ALLOWED = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_HEARTBEAT,
        mavlink.MAVLINK_MSG_ID_RADIO_STATUS,
        mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE,
        mavlink.MAVLINK_MSG_ID_COLLISION,
    }
)


class VehicleSigning:
    """The signing state of one vehicle's links (see module docstring).

    ``state_file``: where key and timestamp persist (None: in memory only); ``key``: a
    key to start with, replacing a stored one (``pida-sitl --signing-key``).
    """

    def __init__(
        self, state_file: Path | None = None, key: bytes | None = None, link_id: int = 0
    ) -> None:
        self.state_file = state_file
        self.state = mavlink.MAVLinkSigning()
        self.state.link_id = link_id
        self.state.allow_unsigned_callback = self._allow_unsigned
        self.refused = 0
        self._checkpoint_at = time.monotonic()
        stored_key, stored_ts = self._load()
        if key is not None:
            self._set(key, max(stored_ts if key == stored_key else 0, now_timestamp()))
        elif stored_key is not None and (any(stored_key) or stored_ts):
            self._set(stored_key, max(stored_ts, now_timestamp()), persist=False)

    @property
    def active(self) -> bool:
        return self.state.secret_key is not None

    def attach(self, *mavs: mavlink.MAVLink) -> None:
        """Make encoders and parsers use this state."""
        for mav in mavs:
            mav.signing = self.state

    # -- inbound --------------------------------------------------------------------------

    def _allow_unsigned(self, _mav, msg_id: int) -> bool:
        if msg_id in UNSIGNED_ALLOWED:
            return True
        self.refused += 1
        return False

    def setup(self, msg, armed: bool) -> str | None:
        """Apply a SETUP_SIGNING addressed to this vehicle; what changed, for a status
        text (None: nothing)."""
        if self.active and not msg.get_signed():
            return None  # only reached through a key-less parser: never replace unsigned
        if armed:
            return "Signing key not changed while armed"
        key = bytes(msg.secret_key)
        if not any(key) and int(msg.initial_timestamp) == 0:
            self._disable()
            return "MAVLink signing disabled"
        was_active = self.active
        self._set(key, max(int(msg.initial_timestamp), now_timestamp(), self.state.timestamp))
        return "MAVLink signing key replaced" if was_active else "MAVLink signing enabled"

    # -- state ----------------------------------------------------------------------------

    def _set(self, key: bytes, timestamp: int, persist: bool = True) -> None:
        self.state.secret_key = key
        self.state.timestamp = timestamp
        self.state.sign_outgoing = True
        self.state.stream_timestamps.clear()
        if persist:
            self._save()

    def _disable(self) -> None:
        self.state.secret_key = None
        self.state.sign_outgoing = False
        self.state.stream_timestamps.clear()
        self._save(b"\0" * KEY_BYTES, 0)

    def checkpoint(self) -> None:
        """Persist the last timestamp now and then while signing is on."""
        now = time.monotonic()
        if self.active and now - self._checkpoint_at >= CHECKPOINT_S:
            self._checkpoint_at = now
            self._save()

    def close(self) -> None:
        if self.active:
            self._save()

    def _load(self) -> tuple[bytes | None, int]:
        if self.state_file is None or not self.state_file.exists():
            return None, 0
        try:
            data = self.state_file.read_bytes()
        except OSError:
            data = b""
        if len(data) != KEY_BYTES + 8:
            print(
                f"pida-sitl: signing state {self.state_file} unreadable, starting unsigned",
                file=sys.stderr,
            )
            return None, 0
        return data[:KEY_BYTES], struct.unpack("<Q", data[KEY_BYTES:])[0]

    def _save(self, key: bytes | None = None, timestamp: int | None = None) -> None:
        if self.state_file is None:
            return
        key = self.state.secret_key if key is None else key
        timestamp = self.state.timestamp if timestamp is None else timestamp
        path = self.state_file
        try:
            write_bytes_atomic(path, key + struct.pack("<Q", timestamp))
        except OSError as exc:
            print(f"pida-sitl: signing state not saved to {path}: {exc}", file=sys.stderr)


class SignedFrameParser(mavlink.MAVLink):
    """pymavlink's parser, checking a frame's signature before its timestamp.

    pymavlink records a stream's timestamp before it compares the signature, so one forged
    frame with a far-future timestamp would make every genuine frame of that stream look
    replayed; here the timestamp counts only once the signature is good.
    """

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        signing = self.signing
        digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
        if digest != bytes(msgbuf[-6:]):
            return False
        tlow, thigh = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
        timestamp = tlow + (thigh << 32)
        stream = (msgbuf[-13], srcSystem, srcComponent)
        last = signing.stream_timestamps.get(stream)
        if last is not None:
            if timestamp <= last:
                return False  # replayed, or older than what this stream already sent
        elif timestamp + 60 * TICKS_PER_S < signing.timestamp:
            return False  # a new stream more than a minute behind this vehicle's clock
        signing.stream_timestamps[stream] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True
