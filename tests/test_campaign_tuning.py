"""pida-tune on Ray: the candidates flown by the engine's workers give the tuner the
results it reaches in-process for the same seed."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from autopilot.campaign import engine
from autopilot.campaign.tuning import EngineFlightObjective
from autopilot.control.attitude_altitude import gains_from_params
from autopilot.params.airframe import vehicle_registry
from autopilot.tuning.objective import FlightObjective, form_of

pytestmark = pytest.mark.slow


def test_the_engines_objective_equals_the_in_process_objective():
    ray, started = engine.start_ray(None, 2)
    try:
        start = gains_from_params(vehicle_registry()).as_matrix()[0]
        g = start[None] * np.random.default_rng(4).uniform(0.8, 1.2, (5, 4, 5))
        here = FlightObjective(vehicle_registry(), form_of(0), seeds=(1, 2)).evaluate(g)
        there = EngineFlightObjective(vehicle_registry(), form_of(0), seeds=(1, 2), parts=3)
        ev = there.evaluate(g)
        np.testing.assert_array_equal(ev.total, here.total)
        assert ev.terms.keys() == here.terms.keys()
        for name in here.raw:
            np.testing.assert_array_equal(ev.raw[name], here.raw[name])
    finally:
        if started:
            ray.shutdown()


def test_pida_tune_on_a_local_ray_writes_the_gains_of_the_in_process_tune(tmp_path):
    def tune(out, *extra):
        proc = subprocess.run(
            [sys.executable, "-m", "autopilot.tuning.cli", "--budget", "6", "--seeds", "1",
             "--channels", "yaw", "--form", "setpoint-weighted", "--json", "--out", str(out),
             *extra],
            capture_output=True, text=True, timeout=600,
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        return json.loads(proc.stdout)

    here = tune(tmp_path / "here.params")
    there = tune(tmp_path / "there.params", "--address", "local")
    assert there["yaw"] == here["yaw"] and there["evaluations"] == here["evaluations"]
    lines = [p.read_text().splitlines()[1:] for p in (tmp_path / "here.params",
                                                      tmp_path / "there.params")]  # fmt: skip
    assert lines[0] == lines[1]
