"""Plans kept on disk as PX4's dataman keeps them: mission, geofence and rally points beside
the parameter file, written atomically, read back unchanged after ``kill -9``; a corrupt
file starts the vehicle with empty plans and one line on stderr."""

from __future__ import annotations

import math
import os
import signal

import pytest

from autopilot.services.dataman import PlanFile, plans_file_for
from autopilot.services.mission_store import MissionItem, MissionStore
from autopilot.vehicle.host import VehicleHost
from groundstation.mavlink_client import MavlinkClient, mavlink
from groundstation.sitl import free_instance, start_vehicle

LAT0, LON0 = 473977420, 85455940
NAN = math.nan


def _plans() -> dict[int, list[MissionItem]]:
    mission = [
        MissionItem(0, 3, 22, 1, 1, NAN, NAN, NAN, NAN, LAT0, LON0, 12.0),
        MissionItem(1, 6, 16, 0, 1, 0.5, 1.0, 0.0, NAN, LAT0 + 900, LON0 - 7, 15.25),
        MissionItem(2, 2, 178, 0, 1, 1.0, 7.5, -1.0, 0.0, 0, 0, NAN),
        MissionItem(3, 2, 177, 0, 1, 1.0, 2.0, NAN, NAN, 0, 0, NAN),
        MissionItem(4, 6, 21, 0, 0, 0.0, 0.0, 0.0, NAN, LAT0, LON0, 0.0),
    ]
    fence = [
        MissionItem(s, 0, 5001, 0, 1, 4.0, 0.0, 0.0, 0.0, LAT0 + d, LON0 + e, 0.0, 1)
        for s, (d, e) in enumerate([(-9000, -9000), (-9000, 9000), (9000, 9000), (9000, -9000)])
    ] + [MissionItem(4, 0, 5004, 0, 1, 30.0, 0.0, 0.0, 0.0, LAT0, LON0, 0.0, 1)]
    rally = [
        MissionItem(s, 3, 5100, 0, 1, 0.0, 0.0, 0.0, 0.0, LAT0 + 500 * s, LON0, 20.0, 2)
        for s in (0, 1)
    ]
    return {0: mission, 1: fence, 2: rally}


def _same(a: list[MissionItem], b: list[MissionItem]) -> bool:
    def key(item: MissionItem) -> tuple:
        return tuple("nan" if v != v else v for v in vars(item).values())

    return [key(i) for i in a] == [key(i) for i in b]


def test_plans_round_trip_unchanged_and_versions_move_on(tmp_path):
    store = MissionStore()
    for mission_type, items in _plans().items():
        store.replace(mission_type, items)
    plans = PlanFile(tmp_path / "p.dataman")
    plans.save(store)
    again = MissionStore()
    assert plans.load(again)
    for mission_type, items in _plans().items():
        assert _same(again.items(mission_type), items)
    # The mission executor and the geofence see a new plan, as after an upload.
    assert again.version == 1 and again.versions == {0: 1, 1: 1, 2: 1}
    assert [p.name for p in tmp_path.iterdir()] == ["p.dataman"]  # no temporary left


def test_plans_file_beside_the_parameter_file(tmp_path):
    assert plans_file_for(tmp_path / "instance-3" / "parameters.params") == (
        tmp_path / "instance-3" / "parameters.dataman"
    )
    assert plans_file_for(tmp_path / "x.dataman") == tmp_path / "x.dataman.dataman"


@pytest.mark.parametrize(
    "text",
    [
        '{"format": "pida-sitl plans 1", "plans": {"0": [[0, 3, 16',  # torn
        "\x00\x01binary",
        '{"format": "pida-sitl plans 1", "plans": {"0": [[0, 3, 16, 1, 1, 0.0, 0.0, 0.0, 0.0,'
        ' 9999999999, 0, 10.0]], "1": [], "2": []}}',  # x beyond int32
        '{"format": "pida-sitl plans 1", "plans": {"0": [], "1": [[0, 0, 5001, 0, 1, 4.0, 0.0,'
        ' 0.0, 0.0, 0, 0, 0.0]], "2": []}}',  # a polygon of one vertex of four
        '{"format": "other", "plans": {}}',
    ],
)
def test_corrupt_plans_start_empty_with_one_line_on_stderr(tmp_path, capfd, text):
    params = tmp_path / "instance.params"
    path = plans_file_for(params)
    path.write_text(text)
    host = VehicleHost(instance=free_instance(), params_file=params)
    try:
        assert all(host.vehicle.missions.items(t) == [] for t in (0, 1, 2))
        err = capfd.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(path) in err[0], err
        assert path.read_text() == text  # kept until a plan changes
        host.vehicle.missions.replace(2, _plans()[2])
    finally:
        host.close()
    store = MissionStore()
    assert PlanFile(path).load(store) and _same(store.items(2), _plans()[2])


def test_no_plans_file_without_a_parameter_file(tmp_path):
    host = VehicleHost(instance=free_instance(), params_file=None)
    try:
        assert host.plan_file is None
        host.vehicle.missions.replace(0, _plans()[0])  # nothing to write, nothing raised
    finally:
        host.close()


def test_a_failed_write_keeps_the_previous_file(tmp_path, monkeypatch):
    store = MissionStore()
    store.replace(0, _plans()[0])
    plans = PlanFile(tmp_path / "p.dataman")
    plans.save(store)
    before = plans.path.read_bytes()
    store.replace(0, [])

    def crash(*_args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError):
        plans.save(store)
    assert plans.path.read_bytes() == before


# -- the process: upload, kill -9, restart, download ----------------------------------------


def _message(client, item: MissionItem):
    return mavlink.MAVLink_mission_item_int_message(
        client.target, 1, item.seq, item.frame, item.command, item.current, item.autocontinue,
        item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z,
        item.mission_type,
    )  # fmt: skip


def _upload(client, items: list[MissionItem], mission_type: int) -> int:
    client.conn.mav.mission_count_send(client.target, 1, len(items), mission_type)
    while True:
        msg = client.recv(["MISSION_REQUEST_INT", "MISSION_ACK"], 2.0)
        assert msg is not None, "vehicle went silent during the upload"
        if msg.get_type() == "MISSION_ACK":
            return msg.type
        client.conn.mav.send(_message(client, items[msg.seq]))


def _item_of(m) -> MissionItem:
    return MissionItem(
        m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1, m.param2, m.param3,
        m.param4, m.x, m.y, m.z, m.mission_type,
    )  # fmt: skip


def _download(client, mission_type: int) -> list[MissionItem]:
    mav = client.conn.mav
    mav.mission_request_list_send(client.target, 1, mission_type)
    count = client.recv("MISSION_COUNT", 2.0, lambda m: m.mission_type == mission_type)
    items = []
    for seq in range(count.count):
        mav.mission_request_int_send(client.target, 1, seq, mission_type)
        m = client.recv("MISSION_ITEM_INT", 2.0, lambda m, s=seq: m.seq == s)
        items.append(_item_of(m))
    mav.mission_ack_send(client.target, 1, mavlink.MAV_MISSION_ACCEPTED, mission_type)
    return items


@pytest.mark.slow
def test_plans_survive_kill_9_and_restart(tmp_path):
    params = tmp_path / "instance.params"
    extra = ["--params", str(params)]
    vehicle = start_vehicle(speed_factor=5.0, extra=extra)
    client = MavlinkClient(vehicle.pymavlink_url, vehicle.sysid)
    try:
        for mission_type, items in _plans().items():
            assert _upload(client, items, mission_type) == mavlink.MAV_MISSION_ACCEPTED
        vehicle.process.send_signal(signal.SIGKILL)
        vehicle.process.wait(10)
    finally:
        client.close()
        vehicle.stop()
    assert plans_file_for(params).exists()

    again = start_vehicle(speed_factor=5.0, extra=extra, instance=vehicle.instance)
    client = MavlinkClient(again.pymavlink_url, again.sysid)
    try:
        for mission_type, items in _plans().items():
            assert _same(_download(client, mission_type), items), mission_type
        # The flight stack flies the loaded mission: MISSION_CURRENT counts its items.
        current = client.recv("MISSION_CURRENT", 3.0, lambda m: m.total == len(_plans()[0]))
        assert current is not None
        assert current.mission_state == mavlink.MISSION_STATE_NOT_STARTED
    finally:
        client.close()
        assert again.stop() == 0
