"""MAVLink 2 signing keys and timestamps, as the vehicle and the ground station read them.

A key file holds the 32-byte secret key, raw or as 64 hexadecimal digits. Signing
timestamps count 10 us since 2015-01-01 UTC (the MAVLink signing epoch).
"""

from __future__ import annotations

import time
from pathlib import Path

KEY_BYTES = 32
#: Seconds between 1970-01-01 and 2015-01-01 UTC, the signing timestamps' epoch.
SIGNING_EPOCH_UNIX_S = 1420070400
#: Timestamp units per second (10 us).
TICKS_PER_S = 100_000


class SigningKeyError(ValueError):
    """A key file that holds no usable key."""


def now_timestamp(unix_s: float | None = None) -> int:
    """The signing timestamp of ``unix_s`` (default: now), in 10 us since 2015."""
    unix_s = time.time() if unix_s is None else unix_s
    return max(int((unix_s - SIGNING_EPOCH_UNIX_S) * TICKS_PER_S), 0)


def read_key_file(path: str | Path) -> bytes:
    """A 32-byte key from ``path``: 32 raw bytes, or 64 hexadecimal digits (a line)."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"cannot read signing key {path}: {exc.strerror}") from None
    if len(data) == KEY_BYTES:
        return data
    text = data.decode("ascii", errors="replace").strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != KEY_BYTES:
        raise SigningKeyError(
            f"signing key {path}: expected 32 bytes or 64 hex digits, got {len(data)} bytes"
        )
    return key
