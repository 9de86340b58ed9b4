"""The demo flight: a vehicle flown by ``pida-gcs`` commands, read back from its tlog."""

from __future__ import annotations

import json

import pytest

from groundstation.demo_flight import GOTOS, main
from groundstation.flight_log import read_tlog

pytestmark = pytest.mark.slow


def test_demo_flies_gotos_and_rtl_and_plots_from_the_log(tmp_path, capsys):
    assert main(["--out", str(tmp_path), "--speed-factor", "40"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["ok"]
    assert [g["arrived"] for g in summary["gotos"]] == [True] * len(GOTOS)
    assert all(g["closest_m"] < 0.5 for g in summary["gotos"])
    assert summary["landed_from_home_m"] < 2.0
    assert summary["disarmed_at_s"] > summary["armed_at_s"]
    assert "Return" in summary["modes"]
    for name in ("trajectory.png", "attitude.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    (tlog,) = (tmp_path / "tlog").glob("*.tlog")
    record = read_tlog(tlog)
    assert record.home_ned is not None
    assert len(record.attitude_time_s) > 100
    assert "landed" in capsys.readouterr().out


def test_stopping_a_vehicle_twice_returns_its_status():
    from groundstation.sitl import start_vehicle

    vehicle = start_vehicle(speed_factor=2.0)
    assert vehicle.stop() == 0
    assert vehicle.stop() == 0
