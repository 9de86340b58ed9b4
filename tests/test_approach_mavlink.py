"""The vision approach flown through MAVLink: paper-room, 2 m held, the target in view;
refusals when the vehicle is not flying or has no camera; pida-gcs approach exit codes."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from gcs_runner import run_gcs
from mavlink_helpers import gcs_client, take_off

from groundstation import approach_cli
from groundstation.mavlink_client import MavlinkClient, mavlink
from groundstation.paper_approach import fly, metrics, text_times
from groundstation.sitl import start_vehicle

pytestmark = pytest.mark.slow


def _gcs(vehicle, *args: str) -> subprocess.CompletedProcess:
    return run_gcs(vehicle.instance, *args, timeout=60)


def _refusal(client: MavlinkClient, *params: float) -> tuple[int, str]:
    ack = client.command(approach_cli.PIDA_CMD_APPROACH, *params)
    text = client.recv("STATUSTEXT", 1.0, lambda m: m.text.startswith("Approach denied"))
    return ack.result, text.text if text is not None else ""


def test_approach_refused_when_not_flying_or_without_a_camera(sitl_factory):
    vehicle = sitl_factory(speed_factor=50.0)
    client = gcs_client(vehicle)
    try:
        assert client.wait_armable(30.0) is not None
        result, text = _refusal(client, 1.0)
        assert result == mavlink.MAV_RESULT_DENIED
        assert text == "Approach denied: not flying"
        # The same through the flight mode (PX4's AUTO.FOLLOW_TARGET, as MAVSDK's follow_me).
        assert client.set_mode(4, 8).result == mavlink.MAV_RESULT_DENIED
        out = _gcs(vehicle, "approach", "start")
        assert out.returncode == 1 and "not flying" in out.stderr
        # Stopping an approach that is not under way is a no-op.
        assert client.command(approach_cli.PIDA_CMD_APPROACH, 0.0).result == 0
        take_off(client, 3.0)
        result, text = _refusal(client, 1.0)
        assert result == mavlink.MAV_RESULT_DENIED
        assert text == "Approach denied: no camera (pida-sitl --world)"
    finally:
        client.close()


def test_approach_holds_two_metres_from_the_target_in_paper_room(tmp_path):
    log_dir = tmp_path / "log"
    # Started here rather than by the fixture: it must stop (and write its vision log)
    # before the checks.
    vehicle = start_vehicle(1000.0, ["--world", "paper-room", "--log-dir", str(log_dir)])
    lines: list[str] = []
    try:
        client = gcs_client(vehicle)
        try:
            state = fly(client, say=lines.append)
            target_msg = client.last.get("LANDING_TARGET")
        finally:
            client.close()
    finally:
        vehicle.stop()
    assert state == "holding", "\n".join(lines)
    vision = dict(np.load(next(log_dir.glob("*-vision.npz"))))
    texts = text_times(next(log_dir.glob("*.tlog")), vehicle.sysid)
    m = metrics(vision, texts, 2.0)
    assert m["final_distance_m"] == pytest.approx(2.0, abs=0.2), m
    assert abs(m["height_error_m"]) < 0.2, m
    # The face never leaves the camera's view for more than a second (ground truth); and
    # perception, once it has the target, never goes longer than 1.5 s without a fix (up
    # to 1.0 s seen: the 8-px face at 7 m while the vehicle pitches to accelerate).
    assert m["max_target_out_of_view_s"] <= 1.0, m
    assert m["max_target_lost_after_found_s"] <= 1.5, m
    assert m["min_distance_m"] > 1.7, m
    # The ground station saw what the vehicle saw: the target in local NED.
    assert target_msg is not None and target_msg.position_valid == 1
    seen = np.array([target_msg.x, target_msg.y, target_msg.z])
    assert np.linalg.norm(seen - vision["target_ned"]) < 0.5
    assert any("Approach: holding" in line for line in lines)


def test_gcs_approach_start_wait_shows_it_live_and_watch_joins_late(sitl_factory):
    vehicle = sitl_factory(speed_factor=1000.0, extra=["--world", "paper-room"])
    client = gcs_client(vehicle)
    try:
        take_off(client, 5.0)
        out = run_gcs(vehicle.instance, "--timeout", "240", "approach", "start", "--wait")
        assert out.returncode == 0, out.stdout + out.stderr
        lines = out.stdout.splitlines()
        assert lines[0] == "approach started"
        assert any("Approach: target found" in line for line in lines), out.stdout
        live = [line for line in lines if "range" in line and "horizontal" in line]
        assert len(live) >= 3, out.stdout
        assert any("Approach: holding" in line for line in lines), out.stdout
        # A watcher that starts after the announcement learns the state from the stream.
        late = _gcs(vehicle, "approach", "watch")
        assert late.returncode == 0, late.stdout + late.stderr
        assert "approach holding" in late.stdout
        stop = _gcs(vehicle, "approach", "stop")
        assert stop.returncode == 0 and "holding" in stop.stdout
        assert client.wait_heartbeat(lambda m: (m.custom_mode >> 24) == 3, 10.0) is not None
        ended = _gcs(vehicle, "approach", "watch")
        assert ended.returncode == 1 and "mode changed" in ended.stdout, ended.stdout
    finally:
        client.close()
