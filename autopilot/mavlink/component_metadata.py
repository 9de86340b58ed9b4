"""Component metadata (COMPONENT_METADATA, and the legacy COMPONENT_INFORMATION), as PX4's.

PX4 answers MAV_CMD_REQUEST_MESSAGE for COMPONENT_METADATA with the URI of its general
metadata file, ``mftp://etc/extras/component_general.json.xz``, which a client fetches
over MAVLink FTP (``autopilot.mavlink.ftp``); that file lists the metadata types with
their own URIs, here the parameters' (``mftp://etc/extras/parameters.json.xz``, PX4's
``parameters.json`` generated from the registry by ``autopilot.params.metadata_json``).
Both files are written, xz-compressed as PX4's build compresses them, into the instance
folder's ``etc/extras`` when the vehicle starts. CRCs are MAVLink FTP's CRC-32
(``ftp.crc32``) and cover what PX4's build covers: ``fileCrc`` of a type the compressed
file its URI names, the message's ``file_crc`` the general file before compression.
QGroundControl and MAVSDK use them to cache the files.

pymavlink's dialect has neither message, so both are defined here as the MAVLink XML
defines them (crc_extra 182 and 0).
"""

from __future__ import annotations

import functools
import json
import lzma
import struct
import sys
from pathlib import Path
from typing import ClassVar

from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink.ftp import crc32
from autopilot.params.metadata_json import parameters_json
from autopilot.params.registry import ParamDef, ParamRegistry
from common.param_file import write_bytes_atomic

MAVLINK_MSG_ID_COMPONENT_INFORMATION = 395
MAVLINK_MSG_ID_COMPONENT_METADATA = 397
#: COMP_METADATA_TYPE_PARAMETER.
COMP_METADATA_TYPE_PARAMETER = 1
#: Where PX4 keeps the metadata files (its ROMFS ``etc/extras``), below the FTP root.
EXTRAS_FOLDER = "etc/extras"
GENERAL_FILE = "component_general.json.xz"
PARAMETERS_FILE = "parameters.json.xz"
URI_LEN = 100


def _uri(name: str) -> str:
    return f"mftp://{EXTRAS_FOLDER}/{name}"


class MAVLink_component_metadata_message(mavlink.MAVLink_message):  # noqa: N801 (pymavlink's)
    """COMPONENT_METADATA (397): time_boot_ms (ms), file_crc, uri (char[100])."""

    id = MAVLINK_MSG_ID_COMPONENT_METADATA
    msgname = "COMPONENT_METADATA"
    fieldnames = ("time_boot_ms", "file_crc", "uri")
    ordered_fieldnames = ("time_boot_ms", "file_crc", "uri")
    fieldtypes = ("uint32_t", "uint32_t", "char")
    fielddisplays_by_name: ClassVar[dict[str, str]] = {}
    fieldenums_by_name: ClassVar[dict[str, str]] = {}
    fieldunits_by_name: ClassVar[dict[str, str]] = {"time_boot_ms": "ms"}
    native_format = bytearray(b"<IIc")
    orders = (0, 1, 2)
    lengths = (1, 1, 1)
    array_lengths = (0, 0, URI_LEN)
    crc_extra = 182
    unpacker = struct.Struct("<II100s")
    instance_field = None
    instance_offset = -1

    def __init__(self, time_boot_ms: int, file_crc: int, uri: bytes | str) -> None:
        super().__init__(self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = self.instance_field
        self._instance_offset = self.instance_offset
        self.time_boot_ms = time_boot_ms
        self.file_crc = file_crc
        self._uri_raw = uri.encode("ascii") if isinstance(uri, str) else bytes(uri)
        self.uri = self._uri_raw.split(b"\0", 1)[0].decode("ascii", "replace")

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        body = self.unpacker.pack(self.time_boot_ms, self.file_crc, self._uri_raw)
        return self._pack(mav, self.crc_extra, body, force_mavlink1=force_mavlink1)


class MAVLink_component_information_message(mavlink.MAVLink_message):  # noqa: N801
    """COMPONENT_INFORMATION (395, deprecated): time_boot_ms (ms), the general and the
    peripherals metadata files' CRCs and URIs (char[100] each)."""

    id = MAVLINK_MSG_ID_COMPONENT_INFORMATION
    msgname = "COMPONENT_INFORMATION"
    fieldnames = (
        "time_boot_ms", "general_metadata_file_crc", "general_metadata_uri",
        "peripherals_metadata_file_crc", "peripherals_metadata_uri",
    )  # fmt: skip
    ordered_fieldnames = (
        "time_boot_ms", "general_metadata_file_crc", "peripherals_metadata_file_crc",
        "general_metadata_uri", "peripherals_metadata_uri",
    )  # fmt: skip
    fieldtypes = ("uint32_t", "uint32_t", "char", "uint32_t", "char")
    fielddisplays_by_name: ClassVar[dict[str, str]] = {}
    fieldenums_by_name: ClassVar[dict[str, str]] = {}
    fieldunits_by_name: ClassVar[dict[str, str]] = {"time_boot_ms": "ms"}
    native_format = bytearray(b"<IIIcc")
    orders = (0, 1, 3, 2, 4)
    lengths = (1, 1, 1, 1, 1)
    array_lengths = (0, 0, 0, URI_LEN, URI_LEN)
    crc_extra = 0
    unpacker = struct.Struct("<III100s100s")
    instance_field = None
    instance_offset = -1

    def __init__(
        self,
        time_boot_ms: int,
        general_metadata_file_crc: int,
        general_metadata_uri: bytes | str,
        peripherals_metadata_file_crc: int,
        peripherals_metadata_uri: bytes | str,
    ) -> None:
        super().__init__(self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = self.instance_field
        self._instance_offset = self.instance_offset
        self.time_boot_ms = time_boot_ms
        self.general_metadata_file_crc = general_metadata_file_crc
        self.peripherals_metadata_file_crc = peripherals_metadata_file_crc
        self._general_raw = _raw(general_metadata_uri)
        self._peripherals_raw = _raw(peripherals_metadata_uri)
        self.general_metadata_uri = _text(self._general_raw)
        self.peripherals_metadata_uri = _text(self._peripherals_raw)

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        body = self.unpacker.pack(
            self.time_boot_ms, self.general_metadata_file_crc, self.peripherals_metadata_file_crc,
            self._general_raw, self._peripherals_raw,
        )  # fmt: skip
        return self._pack(mav, self.crc_extra, body, force_mavlink1=force_mavlink1)


def _raw(text: bytes | str) -> bytes:
    return text.encode("ascii") if isinstance(text, str) else bytes(text)


def _text(raw: bytes) -> str:
    return raw.split(b"\0", 1)[0].decode("ascii", "replace")


def register_messages(mavlink_map: dict) -> None:
    """Teach a pymavlink dialect's ``mavlink_map`` both messages, so that its parser
    decodes them (for clients and tests; the vehicle only sends them)."""
    mavlink_map[MAVLINK_MSG_ID_COMPONENT_METADATA] = MAVLink_component_metadata_message
    mavlink_map[MAVLINK_MSG_ID_COMPONENT_INFORMATION] = MAVLink_component_information_message


@functools.lru_cache(maxsize=4)
def _files(definitions: tuple[ParamDef, ...]) -> tuple[bytes, bytes, int]:
    """The compressed parameters and general files and the general file's CRC (one
    vehicle of a swarm computes them for all). xz preset 1: 8 ms for ~1700 parameters at
    start where 9 takes 70 ms, for a file 8 % larger."""
    params_xz = lzma.compress(parameters_json(definitions), format=lzma.FORMAT_XZ, preset=1)
    general = {
        "version": 1,
        "metadataTypes": [
            {
                "type": COMP_METADATA_TYPE_PARAMETER,
                "uri": _uri(PARAMETERS_FILE),
                "fileCrc": crc32(params_xz),
            }
        ],
    }
    general_json = json.dumps(general).encode("utf-8")
    general_xz = lzma.compress(general_json, format=lzma.FORMAT_XZ, preset=1)
    return params_xz, general_xz, crc32(general_json)


def component_metadata_for(
    files_root: Path | None, registry: ParamRegistry
) -> ComponentMetadata | None:
    """The metadata of a vehicle with ``files_root`` (None: it has no folder, or the files
    could not be written there, which is said in one line on stderr and leaves the
    vehicle without component metadata rather than stopping it)."""
    if files_root is None:
        return None
    try:
        return ComponentMetadata(files_root, registry)
    except OSError as exc:
        print(f"pida-sitl: no component metadata: {exc}", file=sys.stderr)
        return None


class ComponentMetadata:
    """The metadata files of one vehicle, written below ``files_root`` (its FTP root) for
    the definitions of ``registry``, and the messages that name them."""

    def __init__(self, files_root: Path, registry: ParamRegistry) -> None:
        definitions = tuple(registry.definition(n) for n in registry)
        params_xz, general_xz, self.general_crc = _files(definitions)
        folder = Path(files_root) / EXTRAS_FOLDER
        folder.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(folder / PARAMETERS_FILE, params_xz)
        write_bytes_atomic(folder / GENERAL_FILE, general_xz)
        self.general_uri = _uri(GENERAL_FILE)

    def component_metadata(self, time_boot_ms: int) -> MAVLink_component_metadata_message:
        return MAVLink_component_metadata_message(
            time_boot_ms & 0xFFFFFFFF, self.general_crc, self.general_uri
        )

    def component_information(self, time_boot_ms: int) -> MAVLink_component_information_message:
        return MAVLink_component_information_message(
            time_boot_ms & 0xFFFFFFFF, self.general_crc, self.general_uri, 0, ""
        )


__all__ = [
    "MAVLINK_MSG_ID_COMPONENT_INFORMATION",
    "MAVLINK_MSG_ID_COMPONENT_METADATA",
    "ComponentMetadata",
    "MAVLink_component_information_message",
    "MAVLink_component_metadata_message",
    "component_metadata_for",
    "register_messages",
]
