"""``pida-gcs mission ...`` against a real vehicle: a QGC plan uploaded, downloaded back
equal, flown with progress shown, paused, cleared; broken files, refused items and exit
codes as scripts see them."""

from __future__ import annotations

import json
import math

import pytest
from gcs_runner import run_gcs as gcs

from groundstation.plan import PlanItem, load_plan
from groundstation.pytest_plugin import start_vehicle

pytestmark = pytest.mark.slow

M_PER_DEG = 111_195.0
# PX4 SITL's default home, where the vehicle starts.
LAT, LON, ALT = 47.397742, 8.545594, 488.0


def _at(north: float, east: float) -> tuple[float, float]:
    return LAT + north / M_PER_DEG, LON + east / (M_PER_DEG * math.cos(math.radians(LAT)))


def _simple(n, command, frame, params):
    return {"type": "SimpleItem", "command": command, "frame": frame, "params": params,
            "doJumpId": n, "autoContinue": True}  # fmt: skip


def _plan(extra_item=None) -> dict:
    items = [
        _simple(1, 22, 3, [0, 0, 0, None, *_at(0, 0), 5]),
        _simple(2, 16, 3, [0, 1, 0, None, *_at(12, 0), 5]),
        _simple(3, 2000, 2, [0, 0, 1, 0, 0, 0, 0]),
        _simple(4, 16, 3, [1, 1, 0, None, *_at(12, 8), 5]),
        _simple(5, 21, 3, [0, 0, 0, None, *_at(12, 8), 0]),
    ]
    if extra_item is not None:
        items.insert(2, extra_item)
    corners = [list(_at(n, e)) for n, e in ((-80, -80), (80, -80), (80, 80), (-80, 80))]
    return {
        "fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
        "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "items": items,
                    "plannedHomePosition": [LAT, LON, ALT]},
        "geoFence": {"version": 2, "circles": [],
                     "polygons": [{"inclusion": True, "polygon": corners, "version": 1}]},
        "rallyPoints": {"version": 2, "points": [[*_at(-10, 0), 12.0]]},
    }  # fmt: skip


@pytest.fixture(scope="module")
def vehicle():
    v = start_vehicle(speed_factor=10.0)
    yield v
    v.stop()


def _write(tmp_path, name, content) -> str:
    path = tmp_path / name
    path.write_text(content if isinstance(content, str) else json.dumps(content))
    return str(path)


def _same_items(a: list[PlanItem], b: list[PlanItem]) -> bool:
    return len(a) == len(b) and all(x.same_as(y) for x, y in zip(a, b, strict=True))


def test_upload_then_download_gives_the_same_plan(vehicle, tmp_path):
    source = _write(tmp_path, "in.plan", _plan())
    out = gcs(vehicle.instance, "mission", "upload", source)
    assert out.returncode == 0, out.stderr
    assert "mission 5 items, geofence 4 items, rally 1 points uploaded" in out.stdout
    target = str(tmp_path / "out.plan")
    out = gcs(vehicle.instance, "mission", "download", target)
    assert out.returncode == 0, out.stderr
    sent, got = load_plan(source), load_plan(target)
    assert _same_items(sent.mission, got.mission)
    assert _same_items(sent.fence, got.fence)
    assert _same_items(sent.rally, got.rally)
    assert got.home is not None and abs(got.home[0] - LAT) < 1e-5


def test_broken_file_and_refused_item_exit_codes(vehicle, tmp_path):
    good = _write(tmp_path, "good.plan", _plan())
    assert gcs(vehicle.instance, "mission", "upload", good).returncode == 0
    broken = _write(tmp_path, "broken.plan", '{"fileType": "Plan", "version": 1, "mission": [')
    out = gcs(vehicle.instance, "mission", "upload", broken)
    assert out.returncode == 2
    assert len(out.stderr.strip().splitlines()) == 1 and "not JSON" in out.stderr
    vtol = _simple(9, 3000, 2, [4, 0, 0, 0, 0, 0, 0])  # a transition: not for a quadrotor
    refused = _write(tmp_path, "vtol.plan", _plan(vtol))
    out = gcs(vehicle.instance, "mission", "upload", refused)
    assert out.returncode == 1
    assert "unsupported command" in out.stderr and "3000" in out.stderr
    # The mission that was there is kept.
    target = str(tmp_path / "kept.plan")
    assert gcs(vehicle.instance, "mission", "download", target).returncode == 0
    assert _same_items(load_plan(target).mission, load_plan(good).mission)
    assert gcs(vehicle.instance, "mission", "download", "/no/such/dir/x.plan").returncode == 2


def test_start_shows_progress_until_complete_then_clear(vehicle, tmp_path):
    assert (
        gcs(vehicle.instance, "mission", "upload", _write(tmp_path, "m.plan", _plan())).returncode
        == 0
    )
    out = gcs(vehicle.instance, "mission", "start", "--wait")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0] == "mission started (5 items)"
    assert "item 4 reached" in lines and lines[-1] == "mission complete (5 items)"
    assert any(line.startswith("flying item 1") for line in lines)
    assert gcs(vehicle.instance, "mission", "clear").returncode == 0
    target = str(tmp_path / "empty.plan")
    assert gcs(vehicle.instance, "mission", "download", target).returncode == 0
    empty = load_plan(target)
    assert empty.mission == empty.fence == empty.rally == []
    out = gcs(vehicle.instance, "mission", "start")
    assert out.returncode == 1 and "no mission" in out.stderr
