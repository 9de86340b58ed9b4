"""``pida-sitl`` as a user runs it: ready line, clean stop, one-line errors, .tlog."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil

from groundstation.pytest_plugin import start_vehicle

pytestmark = pytest.mark.slow


def _run(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "autopilot.vehicle.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.parametrize(
    "args",
    [
        ["--speed-factor", "-1"],
        ["--speed-factor", "fast"],
        ["--home", "47.3,8.5"],
        ["--home", "95,8.5,400"],
        ["--instance", "x"],
        ["--no-such-option"],
    ],
)
def test_bad_options_one_line(args):
    proc = _run(*args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pida-sitl: error:")
    assert proc.stdout == ""


def test_ready_line_and_clean_stop_on_sigint_and_sigterm():
    for sig in (signal.SIGINT, signal.SIGTERM):
        vehicle = start_vehicle(speed_factor=2.0)
        assert f"instance {vehicle.instance}" in vehicle.ready_line
        assert vehicle.url in vehicle.ready_line
        time.sleep(0.3)
        vehicle.process.send_signal(sig)
        assert vehicle.process.wait(10) == 0
        vehicle.stop()
        assert any("achieved speed factor" in line for line in vehicle.stderr_lines)


def test_port_in_use_is_one_line_error():
    vehicle = start_vehicle(speed_factor=1.0)
    try:
        proc = _run("--instance", str(vehicle.instance))
        assert proc.returncode == 2
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "in use" in lines[0]
    finally:
        assert vehicle.stop() == 0


def test_tlog_readable_by_pymavlink(tmp_path):
    vehicle = start_vehicle(speed_factor=5.0, extra=["--log-dir", str(tmp_path)])
    conn = mavutil.mavlink_connection(vehicle.pymavlink_url, source_system=245)
    try:
        assert conn.wait_heartbeat(timeout=10) is not None
        conn.mav.command_long_send(vehicle.sysid, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        assert conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=5) is not None
    finally:
        conn.close()
        assert vehicle.stop() == 0
    (log,) = tmp_path.glob("*.tlog")
    reader = mavutil.mavlink_connection(str(log))
    kinds = set()
    last_t = 0.0
    while (msg := reader.recv_match()) is not None:
        kinds.add(msg.get_type())
        assert msg._timestamp >= last_t - 1e-6
        last_t = msg._timestamp
    assert {"HEARTBEAT", "ATTITUDE", "COMMAND_LONG", "COMMAND_ACK"} <= kinds


def test_params_file_applied_and_bad_file_refused(tmp_path):
    bad = tmp_path / "bad.params"
    bad.write_text("MIS_TAKEOFF_ALT lots\n")
    proc = _run("--params", str(bad))
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "MIS_TAKEOFF_ALT" in proc.stderr
    good = tmp_path / "good.params"
    good.write_text("# a trial\nMIS_TAKEOFF_ALT 7.5\n")
    vehicle = start_vehicle(speed_factor=2.0, extra=["--params", str(good)])
    conn = mavutil.mavlink_connection(vehicle.pymavlink_url, source_system=245)
    try:
        assert conn.wait_heartbeat(timeout=10) is not None
        conn.mav.param_request_read_send(vehicle.sysid, 1, b"MIS_TAKEOFF_ALT", -1)
        msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
        assert msg is not None and msg.param_value == 7.5
    finally:
        conn.close()
        assert vehicle.stop() == 0


def test_wall_clock_cap_at_high_speed_keeps_commands_answered():
    """At speed factor 1000 each stream is capped at 50 Hz of wall time; ACKs are not."""
    from groundstation.mavlink_client import MavlinkClient, mavlink

    vehicle = start_vehicle(speed_factor=1000.0)
    client = MavlinkClient(vehicle.pymavlink_url, vehicle.sysid)
    try:
        client.drain()
        counts: dict[str, int] = {}
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.0:
            msg = client.conn.recv_match(blocking=True, timeout=0.05)
            if msg is not None:
                counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
        assert 10 <= counts.get("ATTITUDE", 0) <= 60
        assert counts.get("HEARTBEAT", 0) <= 60
        for _ in range(20):
            t = time.monotonic()
            ack = client.command(31999)
            assert ack is not None and time.monotonic() - t < 0.5
            assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    finally:
        client.close()
        assert vehicle.stop() == 0
