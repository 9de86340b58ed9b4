"""Parameters kept on disk per instance: atomic writes, kill -9, restart, GCS save/load."""

from __future__ import annotations

import os
import signal
import subprocess

import pytest
from gcs_runner import run_gcs

from autopilot.params.definitions import default_registry
from autopilot.params.persistence import ParamFile, default_param_file
from autopilot.params.registry import ParamError, read_param_file
from groundstation.mavlink_client import MavlinkClient, float_as_int, int_as_float, mavlink
from groundstation.sitl import start_vehicle

pytestmark = pytest.mark.slow


def test_only_changed_values_are_written_and_read_back(tmp_path):
    params = default_registry()
    store = ParamFile(params, tmp_path / "p.params")
    assert not store.load()
    params.set("MIS_TAKEOFF_ALT", 7.5)
    params.set("MAV_SYS_ID", 4)  # derived from the instance, never stored
    store.save()
    assert read_param_file(store.path) == {"MIS_TAKEOFF_ALT": 7.5}
    again = default_registry()
    assert ParamFile(again, store.path).load()
    assert again["MIS_TAKEOFF_ALT"] == 7.5


def test_a_failed_write_leaves_the_previous_file(tmp_path, monkeypatch):
    params = default_registry()
    store = ParamFile(params, tmp_path / "p.params")
    params.set("MIS_TAKEOFF_ALT", 7.5)
    store.save()
    before = store.path.read_bytes()
    params.set("MIS_TAKEOFF_ALT", 9.0)

    def crash(*_args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError):
        store.save()
    assert store.path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["p.params"]  # no temporary left behind


def test_corrupt_file_is_refused_whole(tmp_path):
    path = tmp_path / "p.params"
    path.write_text("MIS_TAKEOFF_ALT 7.5\nRTL_RETURN_ALT high\n")
    params = default_registry()
    with pytest.raises(ParamError, match="RTL_RETURN_ALT"):
        ParamFile(params, path).load()
    assert params["MIS_TAKEOFF_ALT"] == default_registry()["MIS_TAKEOFF_ALT"]


def test_default_location_per_instance(monkeypatch, tmp_path):
    monkeypatch.setenv("PIDA_SITL_STATE_DIR", str(tmp_path))
    assert default_param_file(3) == tmp_path / "instance-3" / "parameters.params"
    monkeypatch.delenv("PIDA_SITL_STATE_DIR")
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "state"))
    assert default_param_file(0) == tmp_path / "state" / "pida-sitl" / "instance-0" / (
        "parameters.params"
    )


def _client(vehicle) -> MavlinkClient:
    return MavlinkClient(vehicle.pymavlink_url, vehicle.sysid)


def test_parameters_survive_kill_9_and_restart(tmp_path):
    path = tmp_path / "instance.params"
    vehicle = start_vehicle(speed_factor=5.0, extra=["--params", str(path)])
    client = _client(vehicle)
    try:
        echo = client.param_set("MIS_TAKEOFF_ALT", 7.5, mavlink.MAV_PARAM_TYPE_REAL32)
        assert echo.param_value == 7.5
        echo = client.param_set("COM_DISARM_LAND", 4.0, mavlink.MAV_PARAM_TYPE_REAL32)
        assert echo.param_value == 4.0
        # Out of range: refused, the value in force and the file are kept.
        before = path.read_text()
        echo = client.param_set("MIS_TAKEOFF_ALT", -50.0, mavlink.MAV_PARAM_TYPE_REAL32)
        assert echo.param_value == 7.5
        assert path.read_text() == before
        # A burst of changes, then SIGKILL in the middle of it.
        for i in range(40):
            client.conn.mav.param_set_send(
                vehicle.sysid, 1, b"RTL_RETURN_ALT", 20.0 + i, mavlink.MAV_PARAM_TYPE_REAL32
            )
        vehicle.process.send_signal(signal.SIGKILL)
        vehicle.process.wait(10)
    finally:
        client.close()
        vehicle.stop()
    saved = read_param_file(path)  # parses: the file is whole
    assert saved["MIS_TAKEOFF_ALT"] == 7.5 and saved["COM_DISARM_LAND"] == 4.0
    assert 20.0 <= saved.get("RTL_RETURN_ALT", 20.0) <= 59.0

    again = start_vehicle(speed_factor=5.0, extra=["--params", str(path)])
    client = _client(again)
    try:
        assert client.param_get("MIS_TAKEOFF_ALT").param_value == 7.5
        assert client.param_get("COM_DISARM_LAND").param_value == 4.0
    finally:
        client.close()
        assert again.stop() == 0


def _gcs(vehicle, *args: str) -> subprocess.CompletedProcess:
    return run_gcs(vehicle.instance, *args, timeout=60)


def test_gcs_param_save_and_load_in_mavproxy_and_qgc_formats(tmp_path):
    vehicle = start_vehicle(speed_factor=5.0)
    try:
        client = _client(vehicle)
        count = client.param_get("MIS_TAKEOFF_ALT").param_count
        client.param_set("COM_RCL_EXCEPT", int_as_float(4), mavlink.MAV_PARAM_TYPE_INT32)
        client.close()
        mavproxy, qgc = tmp_path / "all.parm", tmp_path / "all.params"
        assert _gcs(vehicle, "param", "save", str(mavproxy)).returncode == 0
        assert _gcs(vehicle, "param", "save", str(qgc), "--format", "qgc").returncode == 0
        lines = [line.split() for line in mavproxy.read_text().splitlines()]
        assert len(lines) == count and all(len(f) == 2 for f in lines)
        rows = [r.split("\t") for r in qgc.read_text().splitlines() if not r.startswith("#")]
        assert len(rows) == count and all(len(r) == 5 for r in rows)
        assert next(r[2:] for r in rows if r[2] == "COM_RCL_EXCEPT") == ["COM_RCL_EXCEPT", "4", "6"]

        change = tmp_path / "change.parm"
        change.write_text("MIS_TAKEOFF_ALT 6.5\nCOM_RCL_EXCEPT 2\n")
        done = _gcs(vehicle, "param", "load", str(change))
        assert done.returncode == 0, done.stderr
        assert "2 changed" in done.stdout
        done = _gcs(vehicle, "param", "load", str(qgc))  # back to the saved values
        assert done.returncode == 0, done.stderr
        client = _client(vehicle)
        assert float_as_int(client.param_get("COM_RCL_EXCEPT").param_value) == 4
        assert client.param_get("MIS_TAKEOFF_ALT").param_value == pytest.approx(
            default_registry()["MIS_TAKEOFF_ALT"]
        )
        client.close()

        bad = tmp_path / "bad.parm"
        bad.write_text("MIS_TAKEOFF_ALT -40\nNO_SUCH_PARAM 1\n")
        done = _gcs(vehicle, "param", "load", str(bad))
        assert done.returncode == 1
        assert "NO_SUCH_PARAM" in done.stderr and "MIS_TAKEOFF_ALT" in done.stderr
        assert len(done.stderr.strip().splitlines()) == 1
    finally:
        assert vehicle.stop() == 0
