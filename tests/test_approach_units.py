"""The approach's glue without a vehicle process: lazy vision imports, parameters, the
ground station's reading of status texts, refusals of an in-process vehicle."""

from __future__ import annotations

import math
import subprocess
import sys

from autopilot.guidance.approach import config_from_params
from autopilot.vehicle.command_handler import PIDA_CMD_APPROACH
from autopilot.vehicle.vehicle import Vehicle, vehicle_registry
from common.flight_mode import FlightMode
from common.records import Result
from groundstation import approach_cli


def test_the_flight_stack_starts_without_vision_or_torch() -> None:
    code = (
        "import sys, autopilot.vehicle.process, autopilot.vehicle.cli;"
        "print(any(m in sys.modules for m in ('torch', 'sim.camera', 'autopilot.vision')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "False", out.stderr


def test_config_from_parameters_and_overrides() -> None:
    params = vehicle_registry()
    c = config_from_params(params)
    assert (c.n, c.safe_distance, c.law.speed_max) == (1.0, 2.0, 3.0)
    assert c.scan_rate == math.radians(30.0)
    c = config_from_params(params, safe_distance=3.5, n=math.nan)
    assert (c.n, c.safe_distance) == (1.0, 3.5)


def test_the_mode_and_command_numbers_agree_with_the_ground_station() -> None:
    assert FlightMode.APPROACH.value == approach_cli.APPROACH_MODE == (4, 8)
    assert approach_cli.PIDA_CMD_APPROACH == PIDA_CMD_APPROACH
    assert 31000 <= PIDA_CMD_APPROACH <= 31999


def test_status_texts_read_as_states() -> None:
    read = approach_cli.state_of
    assert read("Approach: started, searching for the target") == "searching"
    assert read("Approach: target found at 7.6 m") == "closing"
    assert read("Approach: holding 2.0 m from the target") == "holding"
    assert read("Approach: target lost, searching") == "searching"
    assert read("Approach: target not found, holding") == "failed"
    assert read("Takeoff complete") is None


def test_refused_on_the_ground_and_without_a_camera() -> None:
    v = Vehicle()
    out = v.start_approach()
    assert out.result is Result.DENIED and v.mode is not FlightMode.APPROACH
    assert list(v.messages)[-1][1] == "Approach denied: not flying"
    # Without a camera the mode is PX4's follow-me, refused on the ground too.
    out = v.set_mode(FlightMode.APPROACH)
    assert out.result is Result.DENIED and v.mode is not FlightMode.APPROACH
    assert list(v.messages)[-1][1] == "Follow-me denied: not flying"
