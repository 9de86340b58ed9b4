"""The flight stack and the simulator's camera run without torch."""

from __future__ import annotations

import subprocess
import sys


def test_flight_stack_and_perception_package_do_not_import_torch():
    code = (
        "import sys\n"
        "import autopilot.vehicle, autopilot.control, sim.airframe, sim.camera\n"
        "import autopilot.vision, autopilot.vision.tracker, autopilot.vision.localisation\n"
        "assert 'torch' not in sys.modules, 'torch was imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
