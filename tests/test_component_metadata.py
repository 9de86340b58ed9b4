"""Component metadata as PX4: the parameter metadata file in PX4's ``parameters.json``
format generated from the registry, the general metadata file naming it, both served from
the instance folder's ``etc/extras`` with their CRCs, COMPONENT_METADATA and
COMPONENT_INFORMATION as the MAVLink XML defines them, and a vehicle's metadata as
MAV_CMD_REQUEST_MESSAGE and MAVSDK's ``component_metadata`` (classic and native) get it.
"""

from __future__ import annotations

import asyncio
import json
import lzma
import math
import threading

import pytest
from mavsdk_helpers import classic_system, first, native_system
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.generator.mavcrc import x25crc

from autopilot.mavlink.component_metadata import (
    EXTRAS_FOLDER,
    GENERAL_FILE,
    MAVLINK_MSG_ID_COMPONENT_INFORMATION,
    MAVLINK_MSG_ID_COMPONENT_METADATA,
    PARAMETERS_FILE,
    ComponentMetadata,
    MAVLink_component_information_message,
    MAVLink_component_metadata_message,
    component_metadata_for,
    register_messages,
)
from autopilot.mavlink.ftp import crc32
from autopilot.params.definitions import default_registry
from autopilot.params.metadata_json import NO_EFFECT_NOTE, parameters_json
from autopilot.params.registry import ParamDef, ParamRegistry, ParamType

_INT32 = (-(2**31), 2**31 - 1)
_FLOAT_MAX = 3.4028234663852886e38


def _definitions(registry: ParamRegistry) -> list[ParamDef]:
    return [registry.definition(n) for n in registry]


def assert_matches_registry(metadata: dict, registry: ParamRegistry) -> None:
    """``metadata`` (a parameters.json) describes ``registry``'s parameters: every name in
    order, PX4's type names, the defaults, the ranges (left out where the type's whole
    range applies), units, labels, and the no-effect note where a parameter does not act."""
    assert metadata["version"] == 1
    entries = metadata["parameters"]
    defs = _definitions(registry)
    assert [e["name"] for e in entries] == [d.name for d in defs]
    for e, d in zip(entries, defs, strict=True):
        assert e["type"] == ("Int32" if d.type is ParamType.INT32 else "Float"), d.name
        assert e["default"] == pytest.approx(d.default), d.name
        whole = _INT32 if d.type is ParamType.INT32 else (-_FLOAT_MAX, _FLOAT_MAX)
        assert e.get("min", whole[0]) == pytest.approx(d.min), d.name
        assert e.get("max", whole[1]) == pytest.approx(d.max), d.name
        assert e.get("units", "") == d.unit, d.name
        assert e["group"] == (d.group or "Miscellaneous") and e["shortDesc"], d.name
        assert [(v["value"], v["description"]) for v in e.get("values", [])] == list(d.values)
        assert [(b["index"], b["description"]) for b in e.get("bitmask", [])] == list(d.bitmask)
        assert e.get("rebootRequired", False) == d.reboot_required, d.name
        if not d.acts_here:
            assert "no effect" in e["shortDesc"].lower(), d.name


def test_parameters_json_is_pxs_format_of_the_registry():
    registry = default_registry()
    raw = parameters_json(registry)
    metadata = json.loads(raw)
    assert_matches_registry(metadata, registry)
    assert len(metadata["parameters"]) == len(registry) > 1000
    com = next(e for e in metadata["parameters"] if e["name"] == "COM_RC_IN_MODE")
    assert com["type"] == "Int32" and com["min"] == 0 and com["max"] == 4
    assert {v["value"] for v in com["values"]} == {0, 1, 2, 3, 4}
    json.loads(raw, parse_constant=lambda c: pytest.fail(f"{c} in the file"))


def test_a_parameter_without_effect_says_so():
    defs = [
        ParamDef("MY_GAIN", 1.0, 0.0, 2.0, "A gain", "1/s"),
        ParamDef("PX_ONLY", 3, 0, 7, "A PX4 mode", type=ParamType.INT32, acts_here=False,
                 group="Commander", bitmask=((0, "a"), (2, "c")), reboot_required=True),
        ParamDef("PX_NOTED", 0.5, 0.0, 1.0, "Some rate (PX4 parameter; no effect here)",
                 acts_here=False, decimal=2),
        ParamDef("WIDE", 0, *_INT32, "Any integer", type=ParamType.INT32),
    ]  # fmt: skip
    registry = ParamRegistry(defs)
    metadata = json.loads(parameters_json(registry))
    assert_matches_registry(metadata, registry)
    mine, px4, noted, wide = metadata["parameters"]
    assert mine == {"name": "MY_GAIN", "type": "Float", "default": 1.0, "min": 0.0, "max": 2.0,
                    "units": "1/s", "group": "Miscellaneous", "category": "Standard",
                    "shortDesc": "A gain"}  # fmt: skip
    assert px4["shortDesc"] == "A PX4 mode" + NO_EFFECT_NOTE and px4["rebootRequired"] is True
    assert px4["bitmask"] == [{"index": 0, "description": "a"}, {"index": 2, "description": "c"}]
    assert noted["shortDesc"].count("no effect") == 1 and noted["decimalPlaces"] == 2
    assert "min" not in wide and "max" not in wide


def test_files_in_etc_extras_with_pxs_uris_and_crcs(tmp_path):
    registry = default_registry()
    meta = ComponentMetadata(tmp_path, registry)
    extras = tmp_path / EXTRAS_FOLDER
    params_xz = (extras / PARAMETERS_FILE).read_bytes()
    general_json = lzma.decompress((extras / GENERAL_FILE).read_bytes())
    general = json.loads(general_json)
    assert general == {
        "version": 1,
        "metadataTypes": [
            {"type": 1, "uri": "mftp://etc/extras/parameters.json.xz", "fileCrc": crc32(params_xz)}
        ],
    }
    assert_matches_registry(json.loads(lzma.decompress(params_xz)), registry)
    msg = meta.component_metadata(12_345)
    assert msg.uri == "mftp://etc/extras/component_general.json.xz"
    assert msg.file_crc == crc32(general_json) and msg.time_boot_ms == 12_345
    info = meta.component_information(7)
    assert info.general_metadata_uri == msg.uri
    assert info.general_metadata_file_crc == msg.file_crc
    assert (info.peripherals_metadata_uri, info.peripherals_metadata_file_crc) == ("", 0)


def test_a_root_that_takes_no_files_leaves_the_vehicle_without_metadata(tmp_path, capsys):
    (tmp_path / "etc").write_text("a file where the folder would go")
    assert component_metadata_for(tmp_path, default_registry()) is None
    assert "no component metadata" in capsys.readouterr().err
    assert component_metadata_for(None, default_registry()) is None


def _crc_extra(name: str, fields: list[tuple[str, str, int]]) -> int:
    """The CRC extra of a message from its XML fields in wire order (MAVLink's rule)."""
    crc = x25crc()
    crc.accumulate_str(name + " ")
    for ftype, fname, array in fields:
        crc.accumulate_str(ftype + " ")
        crc.accumulate_str(fname + " ")
        if array:
            crc.accumulate([array])
    return (crc.crc & 0xFF) ^ (crc.crc >> 8)


def test_messages_are_the_mavlink_xmls_and_parse_back():
    assert MAVLink_component_metadata_message.crc_extra == _crc_extra(
        "COMPONENT_METADATA",
        [("uint32_t", "time_boot_ms", 0), ("uint32_t", "file_crc", 0), ("char", "uri", 100)],
    )
    assert MAVLink_component_information_message.crc_extra == _crc_extra(
        "COMPONENT_INFORMATION",
        [("uint32_t", "time_boot_ms", 0), ("uint32_t", "general_metadata_file_crc", 0),
         ("uint32_t", "peripherals_metadata_file_crc", 0),
         ("char", "general_metadata_uri", 100), ("char", "peripherals_metadata_uri", 100)],
    )  # fmt: skip
    tx = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = mavlink.MAVLink(None)
    register_messages(mavlink.mavlink_map)  # the parser's table of the dialect
    sent = MAVLink_component_metadata_message(99, 0xDEADBEEF, "mftp://etc/x.json.xz")
    got = rx.decode(bytearray(sent.pack(tx)))
    assert got.get_msgId() == MAVLINK_MSG_ID_COMPONENT_METADATA
    assert (got.time_boot_ms, got.file_crc, got.uri) == (99, 0xDEADBEEF, "mftp://etc/x.json.xz")
    sent = MAVLink_component_information_message(5, 1, "mftp://a", 2, "mftp://b")
    got = rx.decode(bytearray(sent.pack(tx)))
    assert got.get_msgId() == MAVLINK_MSG_ID_COMPONENT_INFORMATION
    assert (got.general_metadata_file_crc, got.general_metadata_uri) == (1, "mftp://a")
    assert (got.peripherals_metadata_file_crc, got.peripherals_metadata_uri) == (2, "mftp://b")


# -- a vehicle -----------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.sitl(speed_factor=1.0)
def test_request_message_answers_both_messages_to_the_requester(sitl):
    from groundstation.mavlink_client import MavlinkClient

    register_messages(mavlink.mavlink_map)
    client = MavlinkClient(sitl.pymavlink_url, sitl.sysid)
    try:
        general = lzma.decompress((sitl.root_dir / EXTRAS_FOLDER / GENERAL_FILE).read_bytes())
        asked = {
            MAVLINK_MSG_ID_COMPONENT_METADATA: "COMPONENT_METADATA",
            MAVLINK_MSG_ID_COMPONENT_INFORMATION: "COMPONENT_INFORMATION",
        }
        for msg_id, kind in asked.items():
            ack = client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
            msg = client.recv(kind, 5.0)
            assert msg is not None, kind
            uri = msg.uri if kind == "COMPONENT_METADATA" else msg.general_metadata_uri
            crc = msg.file_crc if kind == "COMPONENT_METADATA" else msg.general_metadata_file_crc
            assert uri == "mftp://etc/extras/component_general.json.xz"
            assert crc == crc32(general)
    finally:
        client.close()


def _registry_check(json_metadata: str) -> None:
    metadata = json.loads(json_metadata)
    assert_matches_registry(metadata, default_registry())
    assert all(math.isfinite(e["default"]) for e in metadata["parameters"])


@pytest.mark.slow
@pytest.mark.sitl(speed_factor=1.0)
def test_mavsdk_classic_component_metadata_yields_the_parameters(sitl, tmp_path, monkeypatch):
    pytest.importorskip("mavsdk_grpc")
    from mavsdk_grpc.component_metadata import MetadataType

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))  # MAVSDK's file cache: download
    monkeypatch.setenv("HOME", str(tmp_path))

    async def run() -> str:
        async with classic_system(sitl.url) as drone:
            updates = drone.component_metadata.metadata_available()
            await drone.component_metadata.request_autopilot_component()
            update = await first(updates, lambda u: u.type == MetadataType.PARAMETER, 60)
            assert update.compid == 1
            stored = await drone.component_metadata.get_metadata(1, MetadataType.PARAMETER)
            assert stored.json_metadata == update.json_metadata
            return update.json_metadata

    _registry_check(asyncio.run(run()))


@pytest.mark.slow
@pytest.mark.sitl(speed_factor=1.0)
def test_mavsdk_native_component_metadata_yields_the_parameters(sitl, tmp_path, monkeypatch):
    pytest.importorskip("mavsdk")
    from mavsdk.plugins.component_metadata import ComponentMetadata as Plugin
    from mavsdk.plugins.component_metadata import MetadataType

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setenv("HOME", str(tmp_path))
    got: list[str] = []
    done = threading.Event()

    def on_update(update, _user_data=None) -> None:
        if update.type == MetadataType.PARAMETER:
            got.append(update.json_metadata)
            done.set()

    with native_system(sitl.url) as system:
        plugin = Plugin(system)
        plugin.subscribe_metadata_available(on_update)
        plugin.request_autopilot_component()
        assert done.wait(60), "no parameter metadata"
        stored = plugin.get_metadata(1, MetadataType.PARAMETER)
        assert stored.json_metadata == got[0]
    _registry_check(got[0])
