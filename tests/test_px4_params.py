"""PX4's multicopter parameter set: the fact table, the registry built from it, and what
MAVLink clients see (a MAVSDK script setting an ordinary PX4 parameter succeeds at once, a
set outside PX4's range is refused, the full list arrives once with the right count)."""

from __future__ import annotations

import asyncio
import time

import pytest
from mavlink_helpers import gcs_client
from mavsdk_helpers import classic_system, native_system
from pymavlink.dialects.v20 import common as mavlink

from autopilot.params import px4_facts
from autopilot.params.airframe import vehicle_registry
from autopilot.params.definitions import default_registry
from autopilot.params.registry import ParamError, ParamRegistry, ParamType
from groundstation.mavlink_client import float_as_int, int_as_float

INT32, REAL32 = ParamType.INT32, ParamType.REAL32


# -- the table --------------------------------------------------------------------------------


def test_table_names_its_px4_release_and_loads():
    source = px4_facts.px4_source()
    assert source["version"].startswith("v1.")
    assert len(source["commit"]) == 40
    assert source["count"] == len(px4_facts.facts()) > 1000


def test_every_fact_is_well_formed():
    for name, f in px4_facts.facts().items():
        assert f["name"] == name and 0 < len(name) <= 16 and name.isascii(), name
        assert f["type"] in ("INT32", "FLOAT"), name
        assert f["short"], name
        number = int if f["type"] == "INT32" else float
        for key in ("default", "min", "max"):
            if key in f:
                assert type(f[key]) is number, (name, key)
        assert f.get("min", f["default"]) <= f["default"] <= f.get("max", f["default"]), name
        for value, label in [*f.get("values", ()), *f.get("bitmask", ())]:
            assert isinstance(value, int) and label, name


@pytest.mark.parametrize(
    ("name", "ptype", "default", "lo", "hi"),
    [
        # PX4's compiled default is 3; the SITL start-up sets 1 (joystick only).
        ("COM_RC_IN_MODE", "INT32", 1, 0, 4),
        ("NAV_DLL_ACT", "INT32", 2, 0, 6),  # gz_x500 airframe: return
        ("COM_DISARM_LAND", "FLOAT", 2.0, None, None),
        ("MPC_XY_VEL_MAX", "FLOAT", 12.0, 0.0, 20.0),
        ("EKF2_HGT_REF", "INT32", 1, None, None),
        ("CAL_ACC0_ID", "INT32", 0, None, None),
        ("BAT1_N_CELLS", "INT32", 4, None, None),
        ("SYS_AUTOSTART", "INT32", 4001, 0, 9999999),
        ("RTL_DESCEND_ALT", "FLOAT", 10.0, 0.0, None),  # rc.mc_defaults
        ("MIS_TAKEOFF_ALT", "FLOAT", 2.5, 0.0, None),
        ("GF_ACTION", "INT32", 2, 0, 5),
        ("MPC_THR_HOVER", "FLOAT", 0.6, 0.1, 0.8),  # gz_x500 airframe
        ("SIM_GZ_EC_FUNC1", "INT32", 101, None, None),  # Motor 1
    ],
)
def test_well_known_px4_parameters(name, ptype, default, lo, hi):
    f = px4_facts.facts()[name]
    assert (f["type"], f["default"], f.get("min"), f.get("max")) == (ptype, default, lo, hi)


def test_enum_and_bitmask_labels_are_px4s():
    facts = px4_facts.facts()
    assert dict(facts["COM_RC_IN_MODE"]["values"])[4] == "Stick input disabled"
    assert dict(facts["GF_ACTION"]["values"])[3] == "Return mode"
    assert dict(facts["SDLOG_PROFILE"]["bitmask"])[1] == "Estimator replay (EKF2)"
    assert facts["SYS_AUTOSTART"]["reboot_required"] is True


# -- the registry -----------------------------------------------------------------------------


def test_registry_has_every_px4_parameter_and_the_vehicles_own():
    r = default_registry()
    assert set(px4_facts.facts()) <= set(r)
    for own in ("PIDA_ROLL_KP", "PPN_N", "PIDA_AT_EVALS", "PIDA_D_ON_EST"):
        assert r.definition(own).acts_here
    assert len(r) == len(set(px4_facts.facts()) | {n for n in r if n not in px4_facts.facts()})


def test_px4_only_parameters_say_they_have_no_effect():
    r = default_registry()
    d = r.definition("COM_RC_IN_MODE")
    assert not d.acts_here and "no effect" in d.description
    assert (d.type, d.default, d.min, d.max, d.group) == (INT32, 1, 0, 4, "Commander")
    assert dict(d.values)[1] == "Joystick only"
    assert r.definition("CAL_ACC0_ID").type is INT32  # the vehicle's own, PX4's type
    assert r.definition("SDLOG_PROFILE").bitmask


def test_the_vehicles_definition_of_a_px4_name_is_kept():
    r = default_registry()
    d = r.definition("MIS_TAKEOFF_ALT")
    assert d.acts_here and (d.default, d.min, d.max) == (2.5, 0.0, 80.0)
    assert d.group == "Mission"  # PX4's group where the vehicle gives none
    assert r.definition("NAV_DLL_ACT").default == 0  # the vehicle's, not the airframe's 2


def test_the_vehicles_px4_names_have_px4s_types():
    """MAVSDK's set_param_int / set_param_float check the type a parameter has."""
    r = default_registry()
    lines = px4_facts.conflicts(r.definition(n) for n in r)
    assert not [line for line in lines if ": type " in line]


def test_sets_outside_px4s_range_or_type_are_refused():
    r = default_registry()
    with pytest.raises(ParamError, match="outside its range"):
        r.set("COM_RC_IN_MODE", 5)
    with pytest.raises(ParamError, match="integer"):
        r.set("COM_RC_IN_MODE", 1.5)
    with pytest.raises(ParamError):
        r.set("MPC_THR_HOVER", 0.9)
    assert r["COM_RC_IN_MODE"] == 1 and r["MPC_THR_HOVER"] == 0.6
    assert r.set("COM_RC_IN_MODE", 4) == 4
    # No PX4 range: the type's; a REAL32 must still be finite.
    assert r.set("COM_DISARM_LAND", -1.0) == -1.0
    with pytest.raises(ParamError):
        r.set("CAL_ACC0_ID", 2**31)


def test_index_is_the_list_position():
    r = default_registry()
    for k, name in enumerate(r):
        assert r.index(name) == k
    with pytest.raises(ParamError):
        r.index("NOT_A_PARAM")


def test_update_checks_all_before_changing_any():
    r = ParamRegistry(default_registry().definition(n) for n in ("GF_ACTION", "MPC_THR_HOVER"))
    with pytest.raises(ParamError):
        r.update({"GF_ACTION": 3, "MPC_THR_HOVER": 2.0})
    assert r.values() == {"GF_ACTION": 2, "MPC_THR_HOVER": 0.6}
    r.update({"GF_ACTION": 3, "MPC_THR_HOVER": 0.5})
    assert r.values() == {"GF_ACTION": 3, "MPC_THR_HOVER": 0.5}


def test_the_vehicle_registry_builds_quickly():
    """The table is read once a process; a vehicle's registry (defaults, airframe file)
    costs little more than before (loose bound: a loaded 2-core machine)."""
    vehicle_registry()
    t = time.perf_counter()
    for _ in range(10):
        vehicle_registry()
    assert (time.perf_counter() - t) / 10 < 0.1


# -- over MAVLink -----------------------------------------------------------------------------


@pytest.fixture
def client(sitl_factory):
    vehicle = sitl_factory(speed_factor=1.0)
    c = gcs_client(vehicle)
    c.vehicle = vehicle
    try:
        yield c
    finally:
        c.close()


@pytest.mark.slow
def test_px4_parameter_set_read_and_out_of_range_refused(client):
    echo = client.param_set("COM_RC_IN_MODE", int_as_float(2), mavlink.MAV_PARAM_TYPE_INT32)
    assert echo is not None and echo.param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert float_as_int(echo.param_value) == 2
    # Outside PX4's range [0, 4]: refused, the echo carries the value in force, a text why.
    echo = client.param_set("COM_RC_IN_MODE", int_as_float(9), mavlink.MAV_PARAM_TYPE_INT32)
    assert echo is not None and float_as_int(echo.param_value) == 2
    text = client.recv("STATUSTEXT", 2.0, lambda m: "COM_RC_IN_MODE" in m.text)
    assert text is not None and "outside" in text.text
    read = client.param_get("MPC_THR_HOVER")
    assert read.param_type == mavlink.MAV_PARAM_TYPE_REAL32
    assert read.param_value == pytest.approx(0.6)


@pytest.mark.slow
def test_full_list_delivers_every_parameter_once(client):
    expected = set(vehicle_registry())
    client.drain()
    client.conn.mav.param_request_list_send(client.target, 1)
    seen: dict[int, str] = {}
    counts = set()
    repeats = 0
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and len(seen) < len(expected):
        msg = client.recv("PARAM_VALUE", 2.0)
        if msg is None:
            break
        counts.add(msg.param_count)
        repeats += msg.param_index in seen
        seen[msg.param_index] = msg.param_id
    assert counts == {len(expected)}
    assert set(seen) == set(range(len(expected)))
    assert set(seen.values()) == expected and repeats == 0
    assert {"COM_RC_IN_MODE", "CAL_ACC0_ID", "PIDA_ROLL_KP"} <= set(seen.values())


async def _classic_set_get(url: str) -> dict:
    from mavsdk_grpc.param import ParamError as MavsdkParamError

    async with classic_system(url) as drone:
        report = {}
        t = time.monotonic()
        await drone.param.set_param_int("COM_RC_IN_MODE", 2)
        report["set_wall_s"] = time.monotonic() - t
        t = time.monotonic()
        report["got"] = await drone.param.get_param_int("COM_RC_IN_MODE")
        report["get_wall_s"] = time.monotonic() - t
        await drone.param.set_param_float("MPC_THR_HOVER", 0.55)
        report["hover"] = await drone.param.get_param_float("MPC_THR_HOVER")
        for case, call in (
            ("wrong_type", drone.param.set_param_int("MPC_THR_HOVER", 1)),
            ("out_of_range", drone.param.set_param_int("COM_RC_IN_MODE", 9)),
        ):
            t = time.monotonic()
            try:
                await call
                report[case] = "accepted"
            except MavsdkParamError as exc:
                report[case] = exc._result.result.name
            report[f"{case}_wall_s"] = time.monotonic() - t
        report["after"] = await drone.param.get_param_int("COM_RC_IN_MODE")
        return report


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_mavsdk_classic_sets_a_px4_parameter_at_once(sitl_factory, record_property):
    pytest.importorskip("mavsdk_grpc")
    vehicle = sitl_factory(speed_factor=1.0)
    report = asyncio.run(_classic_set_get(vehicle.url))
    record_property("mavsdk_classic", report)
    print(f"MAVSDK classic: {report}")
    assert report["got"] == 2
    assert report["hover"] == pytest.approx(0.55)
    assert report["wrong_type"] != "accepted" and report["out_of_range"] != "accepted"
    assert report["after"] == 2


@pytest.mark.slow
def test_mavsdk_native_sets_a_px4_parameter_at_once(sitl_factory, record_property):
    pytest.importorskip("mavsdk")
    from mavsdk.plugins.param import Param, ParamResult

    vehicle = sitl_factory(speed_factor=1.0)
    with native_system(vehicle.url) as system:
        param = Param(system)
        t = time.monotonic()
        result = param.set_param_int("COM_RC_IN_MODE", 2)  # raises ParamError on a failure
        wall_s = time.monotonic() - t
        record_property("mavsdk_native_set_wall_s", wall_s)
        print(f"MAVSDK native: set in {wall_s:.3f} s")
        assert result == ParamResult.SUCCESS
        assert param.get_param_int("COM_RC_IN_MODE") == 2


def test_a_burst_of_sets_releases_at_most_max_held_echoes_at_once():
    """A parameter file of the whole set, sent at once: echoes are held for one write per
    ``SAVE_INTERVAL_S``, but never more than a link can queue."""
    from autopilot.mavlink.params import ParamService

    registry = default_registry()
    writes, echoes = [], []
    service = ParamService(registry, save=lambda: writes.append(len(echoes)), clock=lambda: 5.0)
    mav = mavlink.MAVLink(None)
    defs = [registry.definition(n) for n in registry]
    names = [d.name for d in defs if d.type is REAL32 and d.default + 1.0 <= d.max][:600]
    for name in names:
        value = registry.definition(name).default + 1.0  # a change: written before its echo
        msg = mav.param_set_encode(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
        service.set(msg, echoes.append)
    service.tick()  # the same instant: the rest wait for SAVE_INTERVAL_S
    held = ParamService.MAX_HELD_ECHOES
    # The first change is written at once, then one write per ``held`` changes.
    assert writes == [0] + [1 + k * held for k in range(len(writes) - 1)]
    assert len(echoes) == writes[-1] + held and len(names) - len(echoes) < held
    before = len(writes)
    service.clock = lambda: 5.0 + 2 * ParamService.SAVE_INTERVAL_S
    service.tick()
    assert sorted(echoes) == sorted(names) and len(writes) == before + 1


def test_a_real32_bound_read_back_from_the_wire_is_accepted():
    """LPE_VIS_DELAY's default is its maximum, 0.1: a client writes back 0.1 as the REAL32
    it read (0.100000001), as PX4 takes it; past the bound as a REAL32 is still refused."""
    import struct

    r = default_registry()
    as_read = struct.unpack("<f", struct.pack("<f", 0.1))[0]
    assert as_read > 0.1 == r.definition("LPE_VIS_DELAY").max
    assert r.set("LPE_VIS_DELAY", as_read) == as_read
    with pytest.raises(ParamError):
        r.set("LPE_VIS_DELAY", 0.1000001)


# -- the table's builder, on a small PX4-like tree -------------------------------------------


def _px4_tree(root):
    """The files px4_facts_build reads, in PX4's layout, for a few made-up modules."""
    files = {
        "boards/px4/sitl/default.px4board": (
            "CONFIG_MODULES_FOO=y\nCONFIG_MODULES_FW_ATT_CONTROL=y\nCONFIG_COMMON_SIMULATION=y\n"
        ),
        "src/modules/foo/Kconfig": 'menuconfig MODULES_FOO\n\tbool "foo"\n',
        "src/modules/foo/foo_params.c": (
            "/**\n * Foo gain.\n *\n * A longer text\n * over two lines.\n *\n"
            " * @min 0.5\n * @max 2\n * @unit m/s\n * @decimal 2\n * @group Foo\n */\n"
            "PARAM_DEFINE_FLOAT(FOO_GAIN, 1.5f);\n\n"
            "/**\n * Foo mode\n *\n * @value 0 Off\n * @value 1 On\n * @reboot_required true\n"
            " * @group Foo\n */\nPARAM_DEFINE_INT32(FOO_MODE, 0);\n\n"
            "/**\n * Foo enabled\n *\n * @boolean\n * @group Foo\n */\n"
            "PARAM_DEFINE_INT32(FOO_EN, 1);\n"
        ),
        "src/modules/foo/module.yaml": (
            "module_name: FOO\n"
            "actuator_output:\n  output_groups:\n    - param_prefix: FOO_OUT\n"
            "      channel_label: Channel\n      num_channels: 2\n"
            "parameters:\n  - group: Foo Sensors\n    definitions:\n"
            "      FOO_S${i}_ID:\n        description:\n          short: Sensor ${i} id\n"
            "        type: int32\n        num_instances: 2\n        instance_start: 1\n"
            "        default: [7, 8]\n"
            "      FOO_BITS:\n        description:\n          short: Foo bits\n"
            "        type: bitmask\n        bit:\n          0: first\n          2: third\n"
            "        default: 5\n"
        ),
        "src/modules/bar/Kconfig": "menuconfig MODULES_BAR\n",
        "src/modules/bar/bar_params.c": "/**\n * Bar.\n */\nPARAM_DEFINE_INT32(BAR_X, 1);\n",
        "src/modules/fw_att_control/Kconfig": "menuconfig MODULES_FW_ATT_CONTROL\n",
        "src/modules/fw_att_control/fw_params.c": (
            "/**\n * Fixed-wing only.\n */\nPARAM_DEFINE_FLOAT(FW_X, 1.0f);\n"
        ),
        "src/modules/simulation/Kconfig": (
            "menuconfig COMMON_SIMULATION\n\tselect MODULES_SIMULATION_BAZ\n"
        ),
        "src/modules/simulation/baz/Kconfig": "menuconfig MODULES_SIMULATION_BAZ\n",
        "src/modules/simulation/baz/parameters.c": (
            "/**\n * Baz rate\n */\nPARAM_DEFINE_INT32(SIM_BAZ_RATE, 200);\n"
        ),
        "src/lib/mylib/params.c": "/**\n * Library value\n */\nPARAM_DEFINE_FLOAT(LIB_V, 0.0f);\n",
        "src/lib/mixer_module/output_functions.yaml": (
            "functions:\n  common:\n    Disabled: 0\n    Motor:\n      start: 101\n      count: 2\n"
        ),
        "ROMFS/px4fmu_common/init.d-posix/rcS": (
            "param set-default FOO_MODE 1\n"
            'if [ -n "$X" ]; then\n  param set-default LIB_V 9\nfi\n'
            "param set-default NOT_A_PARAM 3\n"
        ),
        "ROMFS/px4fmu_common/init.d-posix/airframes/4001_gz_x500": (
            ". ${R}etc/init.d/rc.mc_defaults\nparam set-default FOO_OUT_FUNC1 101\n"
        ),
        "ROMFS/px4fmu_common/init.d/rc.mc_defaults": (
            "if param compare SIM_BAZ_RATE 200\nthen\n  param set-default SIM_BAZ_RATE 400\nfi\n"
            "if param compare FOO_GAIN 9\nthen\n  param set-default FOO_GAIN 2\nfi\n"
        ),
        "ROMFS/px4fmu_common/init.d-posix/px4-rc.simulator": "param set-default FOO_GAIN 0.75\n",
        "ROMFS/px4fmu_common/init.d-posix/px4-rc.gzsim": "",
    }
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def test_the_builder_reads_px4s_definitions_for_the_sitl_build(tmp_path):
    pytest.importorskip("yaml")
    import json

    from autopilot.params import px4_facts_build

    _px4_tree(tmp_path / "px4")
    out = tmp_path / "facts.json"
    args = [str(tmp_path / "px4"), "--version", "v0.0.1", "--commit", "0" * 40, "--out", str(out)]
    assert px4_facts_build.main(args) == 0
    table = json.loads(out.read_text())
    assert table["px4"]["version"] == "v0.0.1" and table["px4"]["count"] == 11
    facts = {f["name"]: f for f in table["parameters"]}
    # enabled modules, the simulation module it selects and libraries; not a module the
    # board leaves out, nor a fixed-wing one
    assert set(facts) == {
        "FOO_GAIN", "FOO_MODE", "FOO_EN", "FOO_S1_ID", "FOO_S2_ID", "FOO_BITS",
        "FOO_OUT_FUNC1", "FOO_OUT_FUNC2", "FOO_OUT_REV", "SIM_BAZ_RATE", "LIB_V",
    }  # fmt: skip
    gain = facts["FOO_GAIN"]
    assert (gain["type"], gain["min"], gain["max"], gain["unit"]) == ("FLOAT", 0.5, 2.0, "m/s")
    assert (gain["short"], gain["group"], gain["decimal"]) == ("Foo gain.", "Foo", 2)
    # start-up defaults in PX4's order, the compiled default kept beside
    assert (gain["default"], gain["px4_default"]) == (0.75, 1.5)
    assert facts["FOO_MODE"]["default"] == 1 and facts["FOO_MODE"]["reboot_required"]
    assert facts["FOO_MODE"]["values"] == [[0, "Off"], [1, "On"]]
    assert facts["SIM_BAZ_RATE"]["default"] == 400  # "if param compare" held
    assert facts["LIB_V"]["default"] == 0.0  # inside a shell test: skipped
    assert facts["FOO_EN"]["values"] == [[0, "Disabled"], [1, "Enabled"]]
    assert (facts["FOO_EN"]["min"], facts["FOO_EN"]["max"]) == (0, 1)
    assert [facts[n]["default"] for n in ("FOO_S1_ID", "FOO_S2_ID")] == [7, 8]
    assert facts["FOO_S2_ID"]["short"] == "Sensor 2 id"
    bits = facts["FOO_BITS"]
    assert (bits["bitmask"], bits["min"], bits["max"]) == ([[0, "first"], [2, "third"]], 0, 7)
    func = facts["FOO_OUT_FUNC1"]
    assert func["default"] == 101 and [101, "Motor 1"] in func["values"]
    assert facts["FOO_OUT_REV"]["bitmask"] == [[0, "FOO Channel 1"], [1, "FOO Channel 2"]]
