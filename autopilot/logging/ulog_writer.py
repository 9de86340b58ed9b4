"""The ULog file format as PX4's logger writes it (``docs.px4.io``: ULog File Format).

A file is a 16-byte header (magic ``ULog\\x01\\x12\\x35`` and version 1, then the start
time in microseconds), the flag bits message, then messages of a 3-byte header each
(little-endian uint16 payload size, one ASCII type byte). The definitions come first:
formats ``F`` (``topic:type field;type[n] field;...``, nested formats by name), infos ``I``
and multi-infos ``M`` (typed key and value), parameters ``P`` and their defaults ``Q``;
then the data section: subscriptions ``A`` (message id to topic), data ``D`` (the id and
the packed fields, ``timestamp`` first), logged strings ``L``, parameter changes ``P``,
sync ``S`` and dropout ``O`` messages. Readers parse the data per subscription, so the
data of different topics need not be in global time order.

pyulog reads ULog (and writes back a file it has read) but has no writer to build one
from live data, so the format is written here. ``ULogWriter.data`` packs a whole block of
samples of one topic at once: ``message_dtype`` is a numpy structured type holding the
message header with the fields, and ``records`` of it go out with one ``tobytes``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

#: File header magic: "ULog", 0x01 0x12 0x35, and the file format version 1.
MAGIC = b"ULog\x01\x12\x35\x01"
#: The sync message's bytes, for readers to find their way after corrupt data.
SYNC_MAGIC = bytes((0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12))
#: Compat flag 0, bit 0: the file carries default parameters ('Q' messages).
COMPAT_DEFAULT_PARAMETERS = 0x01
#: 'Q' default types: the system's default, and the airframe's (current setup's).
DEFAULT_SYSTEM, DEFAULT_SETUP = 1, 2
#: Longest logged string ('L'), bytes (PX4's ulog_message_logging_s).
MAX_LOGGED_STRING = 128

#: ULog type names and their numpy types (little-endian, packed).
ULOG_TYPES: dict[str, str] = {
    "int8_t": "i1",
    "uint8_t": "u1",
    "int16_t": "<i2",
    "uint16_t": "<u2",
    "int32_t": "<i4",
    "uint32_t": "<u4",
    "int64_t": "<i8",
    "uint64_t": "<u8",
    "float": "<f4",
    "double": "<f8",
    "bool": "u1",
    "char": "S1",
}


@dataclass(frozen=True)
class Field:
    """One field of a format: ULog ``type`` (a name of ``ULOG_TYPES`` or of another
    ``Format``), its ``name`` and its array length (``count`` 0: a scalar)."""

    type: str
    name: str
    count: int = 0

    @property
    def declaration(self) -> str:
        t = self.type if self.count == 0 else f"{self.type}[{self.count}]"
        return f"{t} {self.name}"


@dataclass(frozen=True)
class Format:
    """A message format: the topic's ``name`` and its ``fields`` in the order packed."""

    name: str
    fields: tuple[Field, ...]

    def text(self) -> str:
        """The 'F' message's payload: ``name:type field;...``."""
        return self.name + ":" + "".join(f.declaration + ";" for f in self.fields)

    def dtype(self, nested: dict[str, Format] | None = None) -> np.dtype:
        """The packed numpy type of one sample; ``nested`` names the formats of fields
        whose type is a format."""
        parts = []
        for f in self.fields:
            if f.type in ULOG_TYPES:
                base: object = ULOG_TYPES[f.type]
            else:
                base = (nested or {})[f.type].dtype(nested)
            parts.append((f.name, base, (f.count,)) if f.count else (f.name, base))
        return np.dtype(parts)


def message_dtype(sample: np.dtype) -> np.dtype:
    """A 'D' message of one ``sample``: ``msg_size``, ``msg_type``, ``msg_id`` then the
    sample's fields (``fields``), packed."""
    return np.dtype([("msg_size", "<u2"), ("msg_type", "u1"), ("msg_id", "<u2"),
                     ("fields", sample)])  # fmt: skip


def data_records(sample: np.dtype, msg_id: int, n: int) -> np.ndarray:
    """``n`` zeroed 'D' messages of subscription ``msg_id``, headers filled; the samples
    are ``records["fields"]``."""
    records = np.zeros(n, message_dtype(sample))
    records["msg_size"] = sample.itemsize + 2
    records["msg_type"] = ord("D")
    records["msg_id"] = msg_id
    return records


def _message(kind: str, payload: bytes) -> bytes:
    if len(payload) > 0xFFFF:
        raise ValueError(f"ULog message {kind!r} too long: {len(payload)} bytes")
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def _typed_value(value: str | int | float, type_name: str | None) -> tuple[str, bytes]:
    """The type declaration and bytes of an info or parameter value."""
    if isinstance(value, str):
        raw = value.encode("utf-8")
        return f"char[{len(raw)}]", raw
    if type_name is None:
        type_name = "int32_t" if isinstance(value, int) else "float"
    return type_name, np.array(value, ULOG_TYPES[type_name]).tobytes()


class ULogWriter:
    """Writes one ULog file (see module docstring): the header at once, then messages in
    the order called. ``bytes_written`` counts the file's bytes so far."""

    def __init__(self, path: Path, start_us: int) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: BinaryIO | None = open(self.path, "wb")  # noqa: SIM115 - held open
        self.bytes_written = 0
        self._write(MAGIC + struct.pack("<Q", start_us))
        # Flag bits: compat (default parameters present), incompat (none), no appended data.
        flags = bytes([COMPAT_DEFAULT_PARAMETERS]) + bytes(7) + bytes(8) + bytes(24)
        self._write(_message("B", flags))

    @property
    def closed(self) -> bool:
        return self._file is None

    def _write(self, raw: bytes) -> None:
        if self._file is None:
            raise ValueError(f"{self.path} is closed")
        self._file.write(raw)
        self.bytes_written += len(raw)

    # -- definitions ------------------------------------------------------------------------

    def format(self, fmt: Format) -> None:
        self._write(_message("F", fmt.text().encode("ascii")))

    def info(self, key: str, value: str | int | float, type_name: str | None = None) -> None:
        """An 'I' message; ``type_name`` (a ULog type) for a number, default ``int32_t``
        for an int and ``float`` for a float."""
        decl, raw = _typed_value(value, type_name)
        k = f"{decl} {key}".encode("ascii")
        self._write(_message("I", bytes([len(k)]) + k + raw))

    def info_multiple(self, key: str, value: str, continued: bool = False) -> None:
        """An 'M' message: one part of a long string value (``continued``: a later part
        of the same key)."""
        decl, raw = _typed_value(value, None)
        k = f"{decl} {key}".encode("ascii")
        self._write(_message("M", bytes([int(continued), len(k)]) + k + raw))

    def parameter(self, name: str, value: int | float, is_int: bool) -> None:
        """A 'P' message: in the definitions the value at the start, in the data section
        a change."""
        decl, raw = _typed_value(int(value) if is_int else float(value),
                                 "int32_t" if is_int else "float")  # fmt: skip
        k = f"{decl} {name}".encode("ascii")
        self._write(_message("P", bytes([len(k)]) + k + raw))

    def parameter_default(
        self, name: str, value: int | float, is_int: bool, types: int = DEFAULT_SYSTEM
    ) -> None:
        """A 'Q' message: the default of ``name`` (``types``: ``DEFAULT_SYSTEM`` and/or
        ``DEFAULT_SETUP`` bits)."""
        decl, raw = _typed_value(int(value) if is_int else float(value),
                                 "int32_t" if is_int else "float")  # fmt: skip
        k = f"{decl} {name}".encode("ascii")
        self._write(_message("Q", bytes([types, len(k)]) + k + raw))

    # -- data -------------------------------------------------------------------------------

    def add_subscription(self, msg_id: int, name: str, multi_id: int = 0) -> None:
        """An 'A' message: 'D' messages of ``msg_id`` are samples of format ``name``."""
        self._write(_message("A", struct.pack("<BH", multi_id, msg_id) + name.encode("ascii")))

    def data(self, records: np.ndarray) -> None:
        """'D' messages, as many as ``records`` (of ``data_records``) holds, in one write."""
        if len(records):
            self._write(records.tobytes())

    def data_bytes(self, raw: bytes) -> None:
        """Messages already packed (the bytes of ``data_records`` arrays), in one write."""
        if raw:
            self._write(raw)

    def logged_string(self, level: int, timestamp_us: int, text: str) -> None:
        """An 'L' message: ``level`` 0 (emergency) .. 7 (debug), as syslog's and MAVLink's
        severities, written as PX4 does as the ASCII digit; the text cut at 128 bytes."""
        raw = text.encode("utf-8")[:MAX_LOGGED_STRING]
        self._write(_message("L", struct.pack("<BQ", ord("0") + int(level), timestamp_us) + raw))

    def sync(self) -> None:
        self._write(_message("S", SYNC_MAGIC))

    def dropout(self, duration_ms: int) -> None:
        """An 'O' message: data was lost for ``duration_ms``."""
        self._write(_message("O", struct.pack("<H", min(int(duration_ms), 0xFFFF))))

    def flush(self) -> None:
        if self._file is not None:
            self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
