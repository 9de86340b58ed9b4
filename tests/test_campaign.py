"""Campaigns: the spec's checks, reproducible sampling, hover-wind flown on a local Ray,
resuming, and the same rows wherever a chunk flies."""

from __future__ import annotations

import json

import numpy as np
import pytest

from autopilot.campaign import engine, results
from autopilot.campaign.cli import main
from autopilot.campaign.sampling import run_inputs
from autopilot.campaign.spec import SpecError, load_spec, parse_spec

WIND = """
case = "hover-wind"
runs = {runs}
seed = 7
chunk = {chunk}
[fixed]
duration_s = {duration}
[sample.wind_north_mps]
uniform = [-6.0, 6.0]
[sample.wind_east_mps]
normal = [0.0, 2.0]
[sample.gust_std_mps]
choice = [0.0, 0.5, 1.0]
"""


def _spec(runs=8, chunk=4, duration=2.0):
    import tomllib

    return parse_spec(tomllib.loads(WIND.format(runs=runs, chunk=chunk, duration=duration)))


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ('case = "loop-the-loop"\nruns = 3', "case: expected one of hover-wind"),
        ('case = "hover-wind"\nruns = 3\n[sample.wind_sideways]\nuniform = [0, 1]',
         "sample.wind_sideways: unknown parameter of hover-wind"),
        ('case = "hover-wind"\nruns = -5', "runs: expected an integer from 1"),
        ('case = "hover-wind"\nruns = 3\n[sample.gust_std_mps]\nuniform = [2, 1]',
         "sample.gust_std_mps.uniform: expected [low, high] with low <= high"),
        ('case = "hover-wind"\nruns = 3\n[fixed]\nduration_s = "long"',
         "fixed.duration_s: expected a finite number"),
        ('case = "hover-wind"\nruns = [1', "not valid TOML"),
        ('case = "hover-wind"\nruns = 3\nmetrics = ["happiness"]', "metrics: 'happiness' is not"),
    ],
)  # fmt: skip
def test_bad_specs_get_one_line_and_exit_2_before_anything_flies(tmp_path, capsys, text, says):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("pida-campaign: error: ") and says in err
    assert not out.exists()


def test_a_runs_inputs_depend_on_the_seed_and_its_index_alone():
    a, b = _spec(runs=8, chunk=4), _spec(runs=1000, chunk=250)
    assert [run_inputs(a, i) for i in range(8)] == [run_inputs(b, i) for i in range(8)]
    values = [run_inputs(b, i) for i in range(1000)]
    north = np.array([v["wind_north_mps"] for v in values])
    assert -6.0 <= north.min() < -5.5 and 5.5 < north.max() <= 6.0
    assert {v["gust_std_mps"] for v in values} == {0.0, 0.5, 1.0}
    assert values[0] != values[1]


def test_grid_parameters_are_crossed_and_cycle():
    import tomllib

    text = WIND.format(runs=12, chunk=5, duration=1.0) + "[sample.wind_down_mps]\ngrid = [0, 1]\n"
    text = text.replace("[sample.gust_std_mps]\nchoice = [0.0, 0.5, 1.0]",
                        "[sample.gust_std_mps]\ngrid = [0.0, 0.5, 1.0]")  # fmt: skip
    spec = parse_spec(tomllib.loads(text))
    points = [(run_inputs(spec, i)["gust_std_mps"], run_inputs(spec, i)["wind_down_mps"])
              for i in range(12)]  # fmt: skip
    assert points[:6] == [(g, d) for g in (0.0, 0.5, 1.0) for d in (0.0, 1.0)]
    assert points[6:] == points[:6]


def test_spec_may_not_fix_and_sample_one_parameter():
    import tomllib

    text = WIND.format(runs=2, chunk=1, duration=1.0).replace(
        "[fixed]\nduration_s = 1.0", "[fixed]\nduration_s = 1.0\nwind_north_mps = 1.0"
    )
    with pytest.raises(SpecError, match=r"sample\.wind_north_mps: also fixed"):
        parse_spec(tomllib.loads(text))


@pytest.fixture(scope="module")
def local_ray():
    ray, started = engine.start_ray(None)
    yield ray
    if started:
        ray.shutdown()


@pytest.mark.slow
def test_a_thousand_run_hover_wind_campaign_on_the_local_default(tmp_path):
    path = tmp_path / "wind.toml"
    path.write_text(WIND.format(runs=1000, chunk=250, duration=6.0))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 0
    import pyarrow.parquet as pq

    table = pq.read_table(out / "runs.parquet").to_pydict()
    spec = _spec(runs=1000, chunk=250, duration=6.0)
    assert table["run"] == list(range(1000))
    for i in (0, 1, 499, 999):
        for name, value in run_inputs(spec, i).items():
            assert table[name][i] == value
    rms = np.array(table["rms_horizontal_error_m"])
    assert np.isfinite(rms).all() and (rms > 0).all()
    # The harder the wind, the larger the error: the campaign measures the controller.
    wind = np.hypot(table["wind_north_mps"], table["wind_east_mps"])
    assert np.corrcoef(wind, rms)[0, 1] > 0.5
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 1000 and summary["success_rate"] == 1.0
    assert (out / "plots" / "hist_rms_horizontal_error_m.png").exists()
    assert (out / "plots" / "by_wind_north_mps.png").exists()
    assert (out / "plots" / "worst_runs.png").exists()


@pytest.mark.slow
def test_a_resumed_campaign_flies_only_what_was_missing_and_gives_the_same_rows(
    tmp_path, local_ray
):
    spec = _spec(runs=10, chunk=3)
    out = tmp_path / "out"
    assert sorted(engine.run_campaign(spec, out)) == [0, 1, 2, 3]
    whole = results.join_chunks(spec, out).to_pydict()
    for chunk in (1, 3):
        engine.chunk_path(out, chunk).unlink()
    with pytest.raises(SpecError, match="--resume"):
        engine.run_campaign(spec, out)
    assert sorted(engine.run_campaign(spec, out, resume=True)) == [1, 3]
    again = results.join_chunks(spec, out).to_pydict()
    assert again == whole
    # A chunk flown outside Ray gives the rows Ray's worker gave.
    local = engine.fly_chunk(spec, 2)
    got = [{k: again[k][i] for k in again} for i in range(6, 9)]
    assert [{**r, "node": None} for r in local] == [{**r, "node": None} for r in got]


def test_the_vehicle_and_the_campaign_command_start_without_ray():
    import subprocess
    import sys

    code = (
        "import sys\n"
        "import autopilot.vehicle.cli, autopilot.vehicle.process, autopilot.closed_loop\n"
        "import autopilot.campaign.cli, autopilot.campaign.engine, autopilot.campaign.results\n"
        "assert 'ray' not in sys.modules and 'pyarrow' not in sys.modules, 'imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


@pytest.mark.slow
def test_a_run_is_the_same_flight_in_any_chunk():
    small, large = _spec(runs=6, chunk=2), _spec(runs=6, chunk=5)
    a = [row for c in range(3) for row in engine.fly_chunk(small, c)]
    b = [row for c in range(2) for row in engine.fly_chunk(large, c)]
    assert [{**r, "chunk": 0} for r in a] == [{**r, "chunk": 0} for r in b]


@pytest.mark.slow
def test_a_stopped_motor_brings_the_hover_down_and_only_that_run():
    spec = parse_spec({
        "case": "hover-wind", "runs": 4, "chunk": 4,
        "fixed": {"duration_s": 6.0, "failure_at_s": 2.0},
        "sample": {"failed_motor": {"grid": [-1, 0, 2, -1]}},
    })  # fmt: skip
    rows = engine.fly_chunk(spec, 0)
    assert [r["failed_motor"] for r in rows] == [-1.0, 0.0, 2.0, -1.0]
    assert [r["crashed"] for r in rows] == [0.0, 1.0, 1.0, 0.0]
    assert rows[0]["max_altitude_error_m"] < 0.5


@pytest.mark.slow
def test_paper_steps_with_sampled_gains_within_the_registry_ranges():
    spec = parse_spec({
        "case": "paper-steps", "runs": 3, "chunk": 3, "fixed": {"duration_s": 5.0},
        "sample": {"PIDA_ROLL_KP": {"grid": [0.5, 1.5, 3.0]}},
    })  # fmt: skip
    rows = engine.fly_chunk(spec, 0)
    assert [r["PIDA_ROLL_KP"] for r in rows] == [0.5, 1.5, 3.0]
    overshoot = [r["roll_overshoot_pct"] for r in rows]
    assert overshoot == sorted(overshoot) and overshoot[0] < overshoot[-1]  # stiffer, more
    with pytest.raises(SpecError, match=r"PIDA_ROLL_KP\.uniform: expected values within"):
        parse_spec({"case": "paper-steps", "runs": 1,
                    "sample": {"PIDA_ROLL_KP": {"uniform": [0.5, 300.0]}}})  # fmt: skip


@pytest.mark.slow
def test_mass_inertia_and_sensor_noise_scale_per_run():
    spec = parse_spec({
        "case": "hover-wind", "runs": 4, "chunk": 4, "seed": 2, "fixed": {"duration_s": 6.0},
        "sample": {"sensor_noise_scale": {"grid": [0.0, 4.0]},
                   "mass_scale": {"grid": [1.0, 1.6]}},
    })  # fmt: skip
    rows = {(r["sensor_noise_scale"], r["mass_scale"]): r for r in engine.fly_chunk(spec, 0)}
    assert len(rows) == 4 and not any(r["crashed"] for r in rows.values())
    quiet, noisy = rows[(0.0, 1.0)], rows[(4.0, 1.0)]
    assert quiet["rms_horizontal_error_m"] < noisy["rms_horizontal_error_m"]
    # A heavier vehicle than the controller's model sags until the integrator catches up.
    assert rows[(0.0, 1.6)]["max_altitude_error_m"] > 2 * quiet["max_altitude_error_m"]


@pytest.mark.slow
def test_the_worst_runs_flown_again_give_the_metrics_of_the_table(tmp_path, local_ray):
    spec = _spec(runs=12, chunk=4, duration=3.0)
    out = tmp_path / "out"
    engine.run_campaign(spec, out)
    table = results.join_chunks(spec, out)
    runs, _, again = results.reflown_worst(spec, table, k=3)
    columns = table.to_pydict()
    worst = sorted(columns["rms_horizontal_error_m"], reverse=True)[:3]
    assert [r["rms_horizontal_error_m"] for r in again] == worst
    for run, row in zip(runs, again, strict=True):
        for name in spec.metrics:
            assert row[name] == columns[name][run]
    assert results.plot_worst(spec, table, out, k=3)[0].exists()


@pytest.mark.slow
def test_ctrl_c_keeps_the_finished_chunks_and_resume_flies_the_rest(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    path = tmp_path / "long.toml"
    path.write_text(WIND.format(runs=160, chunk=4, duration=60.0))
    out = tmp_path / "out"
    # As from a terminal: Ctrl-C raises KeyboardInterrupt even where this test runs with
    # SIGINT ignored (a background job), which a child would inherit.
    start = (
        "import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler);"
        " sys.argv = ['pida-campaign', *sys.argv[1:]];"
        " runpy.run_module('autopilot.campaign.cli', run_name='__main__')"
    )
    command = [sys.executable, "-c", start, "run", str(path), "--out", str(out), "--quiet",
               "--workers", "1", "--no-plots"]  # fmt: skip
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    chunks = out / "chunks"
    deadline = time.monotonic() + 120
    while not (chunks.exists() and len(list(chunks.glob("*.parquet"))) >= 2):
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "finished chunks kept" in err, err[:3000]
    kept = {p.name for p in chunks.glob("*.parquet")}
    assert 2 <= len(kept) < 40
    spec = load_spec(path)
    flown = engine.run_campaign(spec, out, resume=True, num_cpus=2)
    assert sorted(flown) == sorted(set(range(40)) - {int(name[:5]) for name in kept})
    table = results.join_chunks(spec, out).to_pydict()
    assert table["run"] == list(range(160))


@pytest.mark.slow
def test_sensor_failures_at_a_time_and_the_ones_the_world_cannot_simulate():
    spec = parse_spec({
        "case": "hover-wind", "runs": 3, "chunk": 3,
        "fixed": {"duration_s": 6.0, "sensor_failure_at_s": 2.0, "failed_sensor": 1},
        "sample": {"sensor_failure": {"grid": [1, 2, 3]}},  # gyro off, stuck, garbage
    })  # fmt: skip
    off, stuck, garbage = engine.fly_chunk(spec, 0)
    assert off["sensor_failure_injected"] == 0.0  # an IMU is not switched off alone
    assert stuck["sensor_failure_injected"] == garbage["sensor_failure_injected"] == 1.0
    assert garbage["rms_horizontal_error_m"] > 2 * off["rms_horizontal_error_m"]


@pytest.mark.slow
def test_position_steps_reach_their_targets_and_larger_steps_take_longer():
    spec = parse_spec({
        "case": "position-steps", "runs": 3, "chunk": 3, "fixed": {"duration_s": 14.0},
        "sample": {"step_north_m": {"grid": [1.0, 5.0, 20.0]}},
    })  # fmt: skip
    rows = engine.fly_chunk(spec, 0)
    assert all(r["final_error_m"] < 0.3 and not r["crashed"] for r in rows)
    assert rows[0]["settling_s"] < rows[2]["settling_s"]


def _square_plan(path):
    """Take off to 10 m, a 20 m square's three corners, return (QGroundControl .plan)."""
    import math

    from common.geodesy import PX4_SITL_HOME, ned_to_geodetic
    from groundstation.plan import Plan, PlanItem, save_plan

    def at(north, east):
        lat, lon, _ = ned_to_geodetic(np.array([north, east, 0.0]), PX4_SITL_HOME)
        return round(float(lat) * 1e7), round(float(lon) * 1e7)

    nan = math.nan
    items = [PlanItem(22, 3, 0, nan, nan, nan, 0, 0, 10.0)]
    for north, east in ((20, 0), (20, 20), (0, 20)):
        items.append(PlanItem(16, 3, 0, 1.0, 0, nan, *at(north, east), 10.0))
    items.append(PlanItem(20, 2, 0, 0, 0, 0, 0, 0, 0))
    home = (PX4_SITL_HOME.lat_deg, PX4_SITL_HOME.lon_deg, PX4_SITL_HOME.alt_amsl_m)
    save_plan(Plan(mission=items, home=home), path)


@pytest.mark.slow
def test_a_plan_mission_flown_by_the_flight_stack_in_each_runs_world(tmp_path):
    _square_plan(tmp_path / "square.plan")
    spec = parse_spec({
        "case": "plan-mission", "runs": 3, "chunk": 3, "plan": "square.plan",
        "fixed": {"failure_at_s": 30.0, "wind_east_mps": 3.0},
        "sample": {"failed_motor": {"grid": [-1, 2]}, "gust_std_mps": {"uniform": [0, 1]}},
    }, tmp_path)  # fmt: skip
    calm, failed, windy = engine.fly_chunk(spec, 0)
    assert (calm["failed_motor"], failed["failed_motor"], windy["failed_motor"]) == (-1, 2, -1)
    for run in (calm, windy):
        assert run["mission_complete"] == run["landed_disarmed"] == 1.0
        assert run["items_reached"] == 5.0 and not run["failsafe"]
        assert 60.0 < run["flight_time_s"] < 200.0
    assert failed["mission_complete"] == 0.0 and failed["failsafe"] == 1.0


def test_a_bad_plan_is_refused_before_anything_flies(tmp_path, capsys):
    (tmp_path / "broken.plan").write_text('{"fileType": "Plan", "version": 1, "mission": 3}')
    spec = tmp_path / "spec.toml"
    spec.write_text('case = "plan-mission"\nruns = 2\nplan = "broken.plan"\n')
    assert main(["run", str(spec), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pida-campaign: error: plan: ") and err.count("\n") == 1
    spec.write_text('case = "plan-mission"\nruns = 2\n')
    assert main(["run", str(spec), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    assert "plan: missing" in capsys.readouterr().err


@pytest.mark.slow
def test_held_flights_and_plan_missions_take_the_runs_own_vehicle_parameters(tmp_path):
    hover = parse_spec({
        "case": "hover-wind", "runs": 2, "chunk": 2,
        "fixed": {"duration_s": 6.0, "mass_scale": 1.5},  # it sags until the loop catches up
        "sample": {"PIDA_ALT_KP": {"grid": [0.8, 4.28]}},
    })  # fmt: skip
    soft, stiff = engine.fly_chunk(hover, 0)
    assert soft["max_altitude_error_m"] > 1.5 * stiff["max_altitude_error_m"]
    _square_plan(tmp_path / "square.plan")
    plan = parse_spec({
        "case": "plan-mission", "runs": 2, "chunk": 2, "plan": "square.plan",
        "sample": {"MPC_XY_CRUISE": {"grid": [3.0, 10.0]}},
    }, tmp_path)  # fmt: skip
    slow, fast = engine.fly_chunk(plan, 0)
    assert slow["mission_complete"] == fast["mission_complete"] == 1.0
    assert fast["flight_time_s"] < slow["flight_time_s"] - 5.0
