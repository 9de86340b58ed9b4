"""MAVProxy, non-interactive (commands on its stdin), connected on the vehicle's GCS port:
it downloads the parameters, changes mode, arms, takes off and lands, while a client on the
API link (where MAVSDK connects) keeps getting telemetry and its own answers.

MAVProxy is installed by the Makefile beside the venv (``.venv/mavproxy``) or found through
``PIDA_MAVPROXY_PATH``. Its ``mode NAME`` command hands pymavlink's PX4 mode tuple to
``set_mode``, which cannot send it, so modes are changed with ``long DO_SET_MODE``, as a
MAVProxy user flying PX4 does.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from groundstation.mavlink_client import MavlinkClient, mavlink
from groundstation.sitl import instance_ports

pytestmark = pytest.mark.slow

MAVPROXY_DIR = Path(os.environ.get("PIDA_MAVPROXY_PATH", Path(sys.prefix) / "mavproxy"))
MAVPROXY = MAVPROXY_DIR / "bin" / "mavproxy.py"


@pytest.mark.skipif(not MAVPROXY.exists(), reason=f"MAVProxy not installed in {MAVPROXY_DIR}")
def test_mavproxy_params_mode_arm_takeoff_land(sitl_factory, tmp_path):
    vehicle = sitl_factory(speed_factor=2.0)
    gcs_port = instance_ports(vehicle.instance)[1]
    proc = subprocess.Popen(
        [sys.executable, str(MAVPROXY), f"--master=udpout:127.0.0.1:{gcs_port}",
         "--source-system=253", "--nowait"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(MAVPROXY_DIR)},
    )  # fmt: skip
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()

    def wait_for(text: str, timeout_s: float = 30.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not any(text in line for line in lines):
            assert time.monotonic() < deadline, f"MAVProxy never printed {text!r}:\n" + "".join(
                lines[-30:]
            )
            time.sleep(0.1)

    def send(command: str) -> None:
        proc.stdin.write(command + "\n")
        proc.stdin.flush()

    try:
        wait_for("online system")
        wait_for("Received ")  # the full parameter list
        send("param set MIS_TAKEOFF_ALT 6")
        deadline = time.monotonic() + 15
        while not any(re.match(r".*MIS_TAKEOFF_ALT\s+6(\.0+)?\s*$", x) for x in lines):
            assert time.monotonic() < deadline, "".join(lines[-20:])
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
        assert not any("COMMAND_ACK: REQUEST_MESSAGE" in line for line in lines)
        status = next(line for line in lines if "GLOBAL_POSITION_INT {" in line)
        relative_alt_mm = int(status.split("relative_alt :")[1].split(",")[0])
        assert relative_alt_mm == pytest.approx(6000, abs=500)
        send("long DO_SET_MODE 1 4 6")  # AUTO.LAND
        wait_for("Mode LAND")
        wait_for("DISARMED", 60)
        params_file = next(tmp_path.glob("mav_*.parm"))
        count = len(params_file.read_text().splitlines())
        assert count > 50
    finally:
        proc.stdin.close()
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    assert vehicle.alive()
