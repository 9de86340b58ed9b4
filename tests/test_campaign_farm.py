"""A test farm: a MAVSDK takeoff-and-land script run against 4 vehicles at once, each run
with its own vehicle, exit code, output, tlog and plots."""

from __future__ import annotations

import json

import pytest

from autopilot.campaign.cli import main

pytestmark = [pytest.mark.slow, pytest.mark.filterwarnings("ignore::DeprecationWarning")]

TAKEOFF_AND_LAND = '''
"""Take off to 5 m and land, on the vehicle PIDA_SITL_URL names (MAVSDK native binding)."""
import os
import sys
import time

import mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.telemetry import Telemetry


def wait(predicate, timeout_s):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            sys.exit("timed out")
        time.sleep(0.01)


config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
sdk = mavsdk.Mavsdk(config)
sdk.add_any_connection(os.environ["PIDA_SITL_URL"])
system = sdk.first_autopilot(30.0)
telemetry, action = Telemetry(system), Action(system)
wait(lambda: telemetry.health().is_armable, 60)
action.set_takeoff_altitude(5.0)
action.arm()
action.takeoff()
wait(lambda: telemetry.position().relative_altitude_m > 4.5, 120)
print("reached", round(telemetry.position().relative_altitude_m, 1), "m; tag", sys.argv[1])
action.land()
wait(lambda: not telemetry.armed(), 120)
print("landed and disarmed")
sdk.destroy()
'''


def test_a_farm_of_four_vehicles_runs_a_mavsdk_takeoff_and_land_script(tmp_path, capsys):
    script = tmp_path / "takeoff_and_land.py"
    script.write_text(TAKEOFF_AND_LAND)
    out = tmp_path / "farm"
    code = main(["farm", str(script), "--vehicles", "4", "--out", str(out),
                 "--speed-factor", "10", "--timeout", "240", "--", "sysid-{sysid}"])  # fmt: skip
    printed = capsys.readouterr().out
    assert code == 0, printed
    runs = json.loads((out / "farm.json").read_text())
    assert sorted(r["vehicle"] for r in runs) == [0, 1, 2, 3]
    assert len({r["instance"] for r in runs}) == 4 and len({r["sysid"] for r in runs}) == 4
    for r in runs:
        assert r["exit_code"] == 0
        stdout = (out / f"vehicle-{r['vehicle']}" / "stdout.txt").read_text()
        assert "landed and disarmed" in stdout and f"tag sysid-{r['sysid']}" in stdout
        assert r["tlog"] is not None and r["tlog"].endswith(".tlog")
        assert r["plots"], "no plots of the flight"
    assert "4/4 passed" in printed


def test_a_failing_script_fails_the_farm_with_its_exit_code(tmp_path, capsys):
    script = tmp_path / "fails.py"
    script.write_text("import sys\nprint('checking')\nsys.exit(3)\n")
    out = tmp_path / "farm"
    assert main(["farm", str(script), "--vehicles", "2", "--out", str(out)]) == 1
    runs = json.loads((out / "farm.json").read_text())
    assert [r["exit_code"] for r in runs] == [3, 3]
    assert "0/2 passed" in capsys.readouterr().out
