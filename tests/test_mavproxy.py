"""MAVProxy, non-interactive (commands on its stdin), connected on the vehicle's GCS port:
it downloads the parameters, changes mode, arms, takes off and lands, while a client on the
API link (where MAVSDK connects) keeps getting telemetry and its own answers.

MAVProxy runs as ``tests/mavproxy_helpers.py`` starts it. Its ``mode NAME`` command hands
pymavlink's PX4 mode tuple to ``set_mode``, which cannot send it, so modes are changed with
``long DO_SET_MODE``, as a MAVProxy user flying PX4 does.
"""

from __future__ import annotations

import re
import time

import pytest
from mavproxy_helpers import MavproxySession, needs_mavproxy

from autopilot.vehicle.vehicle import vehicle_registry
from groundstation.mavlink_client import MavlinkClient, mavlink
from groundstation.sitl import instance_ports

pytestmark = pytest.mark.slow


@needs_mavproxy
def test_mavproxy_params_mode_arm_takeoff_land(sitl_factory, tmp_path):
    vehicle = sitl_factory(speed_factor=2.0)
    gcs_port = instance_ports(vehicle.instance)[1]
    with MavproxySession(gcs_port, tmp_path) as mavproxy:
        _fly(mavproxy, vehicle, tmp_path)
    assert vehicle.alive()


def _fly(mavproxy: MavproxySession, vehicle, tmp_path) -> None:
    """Parameters, Position mode, arm, take off to MIS_TAKEOFF_ALT set to 6 m, land."""
    wait_for, send = mavproxy.wait_for, mavproxy.send
    wait_for("online system")
    wait_for("Received ")  # the full parameter list
    send("param set MIS_TAKEOFF_ALT 6")
    deadline = time.monotonic() + 15
    while not any(re.match(r".*MIS_TAKEOFF_ALT\s+6(\.0+)?\s*$", x) for x in mavproxy.lines):
        assert time.monotonic() < deadline, mavproxy.output[-2000:]
        send("param show MIS_TAKEOFF_ALT")
        time.sleep(1.0)
    send("long DO_SET_MODE 1 3")  # POSCTL
    wait_for("Mode POSCTL")
    send("arm throttle")
    wait_for("ARMED")
    send("long DO_SET_MODE 1 4 2")  # AUTO.TAKEOFF
    wait_for("Mode TAKEOFF")
    wait_for("Takeoff complete")
    send("status GLOBAL_POSITION_INT")
    wait_for("relative_alt")
    api = MavlinkClient(vehicle.pymavlink_url, vehicle.sysid)
    try:
        ack = api.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert api.recv("HOME_POSITION", 5.0) is not None
        hb = api.wait_heartbeat(lambda m: True)
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    finally:
        api.close()
    assert "COMMAND_ACK: REQUEST_MESSAGE" not in mavproxy.output
    status = next(line for line in mavproxy.lines if "GLOBAL_POSITION_INT {" in line)
    relative_alt_mm = int(status.split("relative_alt :")[1].split(",")[0])
    assert relative_alt_mm == pytest.approx(6000, abs=500)
    send("long DO_SET_MODE 1 4 6")  # AUTO.LAND
    wait_for("Mode LAND")
    wait_for("DISARMED", 60)
    params_file = next(tmp_path.glob("mav_*.parm"))
    count = len(params_file.read_text().splitlines())
    assert count == len(vehicle_registry())  # every parameter, PX4's set included
