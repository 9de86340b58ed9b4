"""``pida-gcs offboard``: streamed position and velocity setpoints fly the vehicle.

The command streams in the vehicle's time (20 Hz of it, at least 5 Hz of wall time), so a
loaded machine, which runs the vehicle slower than its speed factor, changes only the wall
time."""

from __future__ import annotations

import subprocess

import pytest
from gcs_runner import run_gcs

from groundstation.mavlink_client import MavlinkClient

pytestmark = pytest.mark.slow


def _gcs(vehicle, *args: str) -> subprocess.CompletedProcess:
    return run_gcs(vehicle.instance, *args, timeout=120)


def test_offboard_goto_and_velocity_then_hold(sitl_factory):
    vehicle = sitl_factory(speed_factor=5.0)
    refused = _gcs(vehicle, "offboard", "goto", "0", "0", "3")
    assert refused.returncode == 1 and "not armed" in refused.stderr
    assert _gcs(vehicle, "takeoff", "--arm", "--wait").returncode == 0
    done = _gcs(vehicle, "offboard", "goto", "4", "-3", "6", "--yaw", "90")
    assert done.returncode == 0, done.stderr
    client = MavlinkClient(vehicle.pymavlink_url, vehicle.sysid)
    try:
        pos = client.recv("LOCAL_POSITION_NED", 3.0)
        assert abs(pos.x - 4) < 0.6 and abs(pos.y + 3) < 0.6 and abs(-pos.z - 6) < 0.6
        hb = client.wait_heartbeat(lambda m: True)
        assert (hb.custom_mode >> 16) & 0xFF == 4  # back in an AUTO mode (Hold)
    finally:
        client.close()
    done = _gcs(vehicle, "offboard", "velocity", "0", "0", "-1", "--for", "2")
    assert done.returncode == 0, done.stderr
    client = MavlinkClient(vehicle.pymavlink_url, vehicle.sysid)
    try:
        pos = client.recv("LOCAL_POSITION_NED", 3.0)
        assert -pos.z < 5.0  # descended about 2 m at 1 m/s
    finally:
        client.close()
