"""The ``sitl`` fixture as a user's own test suite sees it (run in a separate pytest)."""

from __future__ import annotations

import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow

USER_TESTS = """
import pytest
from pymavlink import mavutil


def _connect(vehicle):
    conn = mavutil.mavlink_connection(vehicle.pymavlink_url, source_system=245)
    assert conn.wait_heartbeat(timeout=10) is not None
    return conn


@pytest.mark.sitl(count=2, speed_factor=5, params={"MIS_TAKEOFF_ALT": 7.5})
def test_two_vehicles_with_params(sitl):
    assert len(sitl) == 2 and sitl.sysid == sitl[0].sysid != sitl[1].sysid
    for vehicle in sitl:
        conn = _connect(vehicle)
        conn.mav.param_request_read_send(vehicle.sysid, 1, b"MIS_TAKEOFF_ALT", -1)
        msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
        assert msg.param_value == 7.5
        conn.close()


@pytest.mark.sitl(speed_factor=5)
def test_that_fails(sitl):
    conn = _connect(sitl)
    conn.recv_match(type="ATTITUDE", blocking=True, timeout=5)
    conn.close()
    assert False, "deliberate"
"""


def test_sitl_fixture_options_and_artifacts_of_a_failed_test(pytester):
    pytester.makepyfile(test_user=USER_TESTS)
    artifacts = pytester.path / "kept"
    result = pytester.runpytest_subprocess(
        "-p", "no:cacheprovider", f"--sitl-artifacts={artifacts}"
    )
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.fnmatch_lines(
        ["*flights of failed tests*", "*test_that_fails: tlog, ULog, plots and replay log in*"]
    )
    (folder,) = [p for p in artifacts.iterdir() if "test_that_fails" in p.name]
    kept = {p.suffix for p in (folder / "vehicle0").iterdir()}
    assert {".tlog", ".png", ".replay"} <= kept
    # The failing test's flight re-flies exactly from what was kept.
    (log,) = (folder / "vehicle0").glob("*.replay")
    again = subprocess.run(
        [sys.executable, "-m", "autopilot.vehicle.cli", "--replay", str(log)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert again.returncode == 0 and "tlog identical" in again.stdout, again.stdout
    assert not [p for p in artifacts.iterdir() if "two_vehicles" in p.name]
