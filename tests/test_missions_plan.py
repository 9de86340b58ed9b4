"""``groundstation.plan``: QGroundControl .plan files read into mission, fence and rally
items and written back; broken files give one-line errors naming the place."""

from __future__ import annotations

import copy
import json
import math

import pytest

from groundstation.plan import (
    FENCE_CIRCLE_EXCLUSION,
    FENCE_POLYGON_INCLUSION,
    RALLY_POINT,
    Plan,
    PlanError,
    PlanItem,
    dump_plan,
    load_plan,
    parse_plan,
    save_plan,
)

LAT, LON = 47.397742, 8.545594


def _simple(jump_id, command, frame, params, auto=True):
    return {"type": "SimpleItem", "command": command, "frame": frame, "params": params,
            "doJumpId": jump_id, "autoContinue": auto}  # fmt: skip


QGC_PLAN = {
    "fileType": "Plan",
    "groundStation": "QGroundControl",
    "version": 1,
    "mission": {
        "version": 2,
        "firmwareType": 12,
        "vehicleType": 2,
        "cruiseSpeed": 15,
        "hoverSpeed": 5,
        "plannedHomePosition": [LAT, LON, 488.0],
        "items": [
            _simple(1, 22, 3, [0, 0, 0, None, LAT, LON, 10]),
            _simple(2, 16, 3, [2, 1.5, 0, 90, LAT + 1e-4, LON, 10]),
            _simple(3, 178, 2, [1, 7, -1, 0, 0, 0, 0]),
            {
                "type": "ComplexItem",
                "complexItemType": "survey",
                "version": 5,
                "TransectStyleComplexItem": {
                    "Items": [
                        _simple(4, 16, 3, [0, 0, 0, None, LAT + 2e-4, LON, 20]),
                        _simple(5, 206, 2, [25, 0, 1, 0, 0, 0, 0]),
                        _simple(6, 16, 3, [0, 0, 0, None, LAT + 2e-4, LON + 2e-4, 20]),
                    ]
                },
            },
            _simple(7, 177, 2, [2, 3, 0, 0, 0, 0, 0]),  # jump to doJumpId 2 (item 1)
            _simple(8, 20, 2, [0, 0, 0, 0, 0, 0, 0], auto=False),
        ],
    },
    "geoFence": {
        "version": 2,
        "polygons": [
            {"inclusion": True, "version": 1,
             "polygon": [[LAT - 1e-3, LON - 1e-3], [LAT + 1e-3, LON - 1e-3],
                         [LAT + 1e-3, LON + 1e-3]]},
        ],
        "circles": [
            {"inclusion": False, "version": 1,
             "circle": {"center": [LAT + 5e-4, LON], "radius": 12.5}},
        ],
    },
    "rallyPoints": {"version": 2, "points": [[LAT - 2e-4, LON, 15.0]]},
}  # fmt: skip


@pytest.fixture
def plan_file(tmp_path):
    path = tmp_path / "qgc.plan"
    path.write_text(json.dumps(QGC_PLAN))
    return path


def test_reads_mission_survey_jump_fence_and_rally(plan_file):
    plan = load_plan(plan_file)
    assert [i.command for i in plan.mission] == [22, 16, 178, 16, 206, 16, 177, 20]
    wp = plan.mission[1]
    assert (wp.frame, wp.param1, wp.param2, wp.param4) == (3, 2.0, 1.5, 90.0)
    assert (wp.x, wp.y, wp.z) == (round((LAT + 1e-4) * 1e7), round(LON * 1e7), 10.0)
    assert math.isnan(plan.mission[0].param4)  # null is NaN
    speed = plan.mission[2]
    assert (speed.frame, speed.param2, speed.x, speed.y) == (2, 7.0, 0, 0)
    assert plan.mission[6].param1 == 1.0  # doJumpId 2 is the second item, index 1
    assert plan.mission[7].autocontinue == 0
    assert plan.home == (LAT, LON, 488.0)
    assert [i.command for i in plan.fence] == [FENCE_POLYGON_INCLUSION] * 3 + [
        FENCE_CIRCLE_EXCLUSION
    ]
    assert all(i.param1 == 3 and i.frame == 0 for i in plan.fence[:3])
    assert plan.fence[3].param1 == 12.5
    assert len(plan.rally) == 1
    rally = plan.rally[0]
    assert (rally.command, rally.frame, rally.z) == (RALLY_POINT, 3, 15.0)


def test_written_plan_reads_back_the_same(plan_file, tmp_path):
    plan = load_plan(plan_file)
    out = tmp_path / "out.plan"
    save_plan(plan, out)
    again = load_plan(out)
    for part in ("mission", "fence", "rally"):
        a, b = getattr(plan, part), getattr(again, part)
        assert len(a) == len(b)
        assert all(x.same_as(y) for x, y in zip(a, b, strict=True)), part
    assert again.home == plan.home
    written = json.loads(out.read_text())
    assert written["fileType"] == "Plan" and written["version"] == 1
    assert written["mission"]["firmwareType"] == 12
    jump = written["mission"]["items"][6]
    assert jump["command"] == 177 and jump["params"][0] == 2  # doJumpId of item 1
    assert written["geoFence"]["circles"][0]["circle"]["radius"] == 12.5
    assert not list(tmp_path.glob(".*.tmp"))  # the atomic write left nothing behind


def test_plan_without_fence_or_rally_has_them_empty():
    text = json.dumps({"fileType": "Plan", "version": 1, "mission": {"version": 2, "items": []}})
    plan = parse_plan(text)
    assert plan.mission == plan.fence == plan.rally == []
    assert json.loads(dump_plan(Plan()))["rallyPoints"]["points"] == []


def test_written_nan_is_null_not_invalid_json():
    plan = Plan(mission=[PlanItem(16, 3, 0, 1, 0, math.nan, 473977420, 85455940, 10.0)])
    text = dump_plan(plan)
    assert "NaN" not in text
    assert json.loads(text)["mission"]["items"][0]["params"][3] is None


def _broken(mutate):
    plan = copy.deepcopy(QGC_PLAN)
    mutate(plan)
    return json.dumps(plan)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("{not json", "not JSON (line 1"),
        (json.dumps({"fileType": "Mission"}), "not a QGroundControl plan"),
        (_broken(lambda p: p.update(version=3)), "file: version 3 not supported"),
        (_broken(lambda p: p["mission"].update(version=1)), "mission: version 1 not supported"),
        (
            _broken(lambda p: p["mission"]["items"][1].pop("command")),
            "mission item 2: no 'command'",
        ),
        (
            _broken(lambda p: p["mission"]["items"][0]["params"].pop()),
            "mission item 1: 'params' must be a list of 7",
        ),
        (
            _broken(lambda p: p["mission"]["items"][1]["params"].__setitem__(0, "two")),
            "mission item 2 param1: not a number",
        ),
        (
            _broken(lambda p: p["mission"]["items"][1]["params"].__setitem__(4, 123.0)),
            "mission item 2: position out of range",
        ),
        (
            _broken(lambda p: p["mission"]["items"][4]["params"].__setitem__(0, 99)),
            "mission: DO_JUMP (seq 6) to unknown doJumpId 99",
        ),
        (
            _broken(lambda p: p["mission"]["items"][3]["TransectStyleComplexItem"].clear()),
            "mission item 4: complex item 'survey' has no items",
        ),
        (_broken(lambda p: p["mission"]["items"][0].update(type="Odd")), "unknown type 'Odd'"),
        (
            _broken(lambda p: p["geoFence"]["polygons"][0]["polygon"].pop()),
            "geoFence polygon 1: needs at least 3 vertices",
        ),
        (
            _broken(lambda p: p["geoFence"]["circles"][0]["circle"].update(radius=-1)),
            "geoFence circle 1: radius must be positive",
        ),
        (
            _broken(lambda p: p["rallyPoints"]["points"][0].pop()),
            "rally point 1: expected [latitude, longitude, altitude]",
        ),
    ],
)
def test_broken_plans_give_one_line_errors(text, expected):
    with pytest.raises(PlanError) as err:
        parse_plan(text, "x.plan")
    message = str(err.value)
    assert message.startswith("x.plan: ")
    assert expected in message
    assert "\n" not in message


def test_unreadable_file(tmp_path):
    with pytest.raises(PlanError, match="cannot read"):
        load_plan(tmp_path / "missing.plan")
