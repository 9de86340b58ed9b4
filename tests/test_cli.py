"""The command-line tools as a user runs them: pida-scenario and pida-tune."""

import json
import subprocess
import sys

import numpy as np
import pytest

from autopilot.params.airframe import vehicle_registry
from autopilot.params.definitions import CHANNELS, GAIN_TERMS, gain_param_name
from autopilot.scenarios import paper_steps
from autopilot.tuning.step_metrics import step_metrics

pytestmark = pytest.mark.slow

KEYS = {"overshoot_pct", "settling_time_s", "rise_time_s", "steady_state_error"}


def _run(*args, check=True):
    proc = subprocess.run(
        [sys.executable, "-m", *args], capture_output=True, text=True, timeout=600
    )
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


@pytest.fixture(scope="module")
def scenario_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper-steps")
    proc = _run("autopilot.scenarios.cli", "paper-steps", "--json", "--out", str(out))
    return out, json.loads(proc.stdout)


def test_scenario_json_has_every_channel_and_key(scenario_run):
    _, result = scenario_run
    for ch in CHANNELS:
        assert set(result[ch]) >= KEYS
    assert result["stability"]["stable"] in (True, False)


def test_scenario_meets_its_own_printed_metrics(scenario_run):
    out, result = scenario_run
    assert json.loads((out / "metrics.json").read_text()) == result
    flight = np.load(out / "flight.npz")
    t = flight["time_s"]
    responses = [*np.moveaxis(flight["euler"], -1, 0), -flight["position"][:, 2]]
    for c, ch in enumerate(CHANNELS):
        m = step_metrics(t, responses[c], paper_steps.STEP_TIME_S, paper_steps.STEP_COMMAND[c])
        assert m.overshoot_pct == pytest.approx(result[ch]["overshoot_pct"])
        assert m.settling_time_s == pytest.approx(result[ch]["settling_time_s"])
        assert m.rise_time_s == pytest.approx(result[ch]["rise_time_s"])
        sse = np.degrees(m.steady_state_error) if c < 3 else m.steady_state_error
        assert sse == pytest.approx(result[ch]["steady_state_error"])
        claim = m.settled and m.overshoot_pct <= 5.0 and m.settling_time_s <= 2.0
        assert result[ch]["meets_paper_claim"] == claim
    for png in ("angles.png", "rates.png", "altitude.png"):
        assert (out / png).stat().st_size > 10_000


def test_scenario_text_output_and_bad_params_file(tmp_path):
    proc = _run(
        "autopilot.scenarios.cli", "paper-steps", "--out", str(tmp_path / "o"), "--no-plots"
    )
    for ch in CHANNELS:
        assert ch in proc.stdout
    bad = tmp_path / "bad.params"
    bad.write_text("PIDA_ROLL_KP -4\n")
    proc = _run("autopilot.scenarios.cli", "paper-steps", "--params", str(bad), check=False)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "PIDA_ROLL_KP" in proc.stderr


def _gain_lines(path) -> set[str]:
    return {line.split()[0] for line in path.read_text().splitlines() if not line.startswith("#")}


GAIN_PARAMS = {gain_param_name(ch, t) for ch in CHANNELS for t in GAIN_TERMS} | {"PIDA_D_ON_EST"}


def test_tune_smoke_run_writes_a_parameter_file_the_vehicle_loads(tmp_path):
    out = tmp_path / "gains.params"
    proc = _run(
        "autopilot.tuning.cli", "--budget", "6", "--seeds", "1", "--channels", "yaw",
        "--form", "setpoint-weighted", "--json", "--out", str(out),
    )  # fmt: skip
    result = json.loads(proc.stdout)
    for ch in CHANNELS:
        assert set(result[ch]) >= KEYS
    assert result["evaluations"] == {"yaw": 6}
    # The comparison scores the start and the tuned gains on every term of the objective.
    comparison = json.loads(out.with_suffix(".comparison.json").read_text())
    assert set(comparison) == {"hand-design", "setpoint-weighted"}
    tuned = comparison["setpoint-weighted"]
    assert tuned["total"] <= comparison["hand-design"]["total"]
    assert {"paper-steps/eq22", "motor-noise", "saturation", "leg-60m/tracking"} <= set(
        tuned["terms"]
    )
    assert result["flies"] == 7
    vehicle_registry(out)  # loads
    assert _gain_lines(out) == GAIN_PARAMS


def test_tune_on_the_paper_steps_alone_runs_two_passes(tmp_path):
    out = tmp_path / "gains.params"
    proc = _run(
        "autopilot.tuning.cli", "--objective", "paper-steps", "--budget", "12", "--channels",
        "yaw", "--json", "--out", str(out),
    )  # fmt: skip
    result = json.loads(proc.stdout)
    assert result["evaluations"] == {"yaw": 24}  # 12 in each of the two passes
    assert _gain_lines(out) == GAIN_PARAMS


def test_tune_refuses_bad_options_with_one_line():
    proc = _run("autopilot.tuning.cli", "--channels", "thrust", check=False)
    assert proc.returncode == 2 and "unknown channel" in proc.stderr
    assert proc.stderr.count("\n") == 1
