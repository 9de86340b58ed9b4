"""Missions flown, checked with raw pymavlink: every item reported reached in order
(DO_JUMP repeats included), DO_SET_HOME moves home, camera items announced, the mission
ends COMPLETE and the vehicle disarms after its landing; Hold pauses a mission and
AUTO.MISSION resumes it at the item it was flying."""

from __future__ import annotations

import math

import pytest

from groundstation.mavlink_client import MavlinkClient, mavlink, px4_mode

pytestmark = pytest.mark.slow

SPEED_FACTOR = 10.0
M_PER_DEG_LAT = 111_195.0
MISSION = px4_mode(4, 4)


def _item(target, seq, command, frame=6, xy=(0, 0), z=5.0, params=(0, 0, 0, math.nan)):
    return mavlink.MAVLink_mission_item_int_message(
        target, 1, seq, frame, command, int(seq == 0), 1, *params, xy[0], xy[1], z, 0
    )


def _offset(home, north_m: float, east_m: float) -> tuple[int, int]:
    """degE7 of a point ``north_m``/``east_m`` from ``home`` (HOME_POSITION)."""
    lat = home.latitude * 1e-7
    dlat = north_m / M_PER_DEG_LAT
    dlon = east_m / (M_PER_DEG_LAT * math.cos(math.radians(lat)))
    return home.latitude + round(dlat * 1e7), home.longitude + round(dlon * 1e7)


def _upload(client, items) -> None:
    client.conn.mav.mission_count_send(client.target, 1, len(items), 0)
    while True:
        msg = client.recv(["MISSION_REQUEST_INT", "MISSION_ACK"], 2.0)
        assert msg is not None
        if msg.get_type() == "MISSION_ACK":
            assert msg.type == mavlink.MAV_MISSION_ACCEPTED
            return
        client.conn.mav.send(items[msg.seq])


def _connect(vehicle):
    client = MavlinkClient(vehicle.pymavlink_url, vehicle.sysid)
    assert client.wait_armable() is not None
    client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    home = client.recv("HOME_POSITION", 3.0)
    assert home is not None
    return client, home


def _arm_and_start(client) -> None:
    ack = client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert client.set_mode(4, 4).result == mavlink.MAV_RESULT_ACCEPTED


def _flat_m(home, lat_e7: int, lon_e7: int) -> tuple[float, float]:
    """North and east (m) of a degE7 point from ``home``."""
    north = (lat_e7 - home.latitude) * 1e-7 * M_PER_DEG_LAT
    east = (lon_e7 - home.longitude) * 1e-7 * M_PER_DEG_LAT
    return north, east * math.cos(math.radians(home.latitude * 1e-7))


def test_items_reached_in_order_with_jump_home_camera_and_final_landing(sitl_factory):
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    client, home = _connect(vehicle)
    try:
        t = client.target
        nan = math.nan
        wp1 = _offset(home, 10.0, 0.0)
        wp6 = _offset(home, 10.0, 10.0)
        home_alt = home.altitude * 1e-3
        items = [
            _item(t, 0, mavlink.MAV_CMD_NAV_TAKEOFF, 3, (0, 0), 5.0, (nan, nan, nan, nan)),
            _item(t, 1, mavlink.MAV_CMD_NAV_WAYPOINT, 6, wp1, 5.0, (1.0, 1.0, 0, nan)),
            _item(t, 2, mavlink.MAV_CMD_IMAGE_START_CAPTURE, 2, z=nan, params=(0, 0, 1, 0)),
            _item(t, 3, mavlink.MAV_CMD_DO_JUMP, 2, z=0, params=(1, 1, 0, 0)),
            _item(t, 4, mavlink.MAV_CMD_DO_CHANGE_SPEED, 2, z=nan, params=(1, 3.0, -1, 0)),
            _item(t, 5, mavlink.MAV_CMD_DO_SET_HOME, 2, z=0, params=(1, 0, 0, 0)),
            _item(t, 6, mavlink.MAV_CMD_NAV_WAYPOINT, 0, wp6, home_alt + 6, (0, 1.0, 0, nan)),
            _item(t, 7, mavlink.MAV_CMD_NAV_LAND, 6, (0, 0), 0.0, (nan, nan, nan, nan)),
        ]
        _upload(client, items)
        _arm_and_start(client)
        reached: list[int] = []
        new_home = None
        complete = None
        while True:
            msg = client.recv(["MISSION_ITEM_REACHED", "HOME_POSITION", "MISSION_CURRENT"], 30)
            assert msg is not None, f"mission stalled after {reached}"
            kind = msg.get_type()
            if kind == "MISSION_ITEM_REACHED":
                reached.append(msg.seq)
            elif kind == "HOME_POSITION" and msg.latitude != home.latitude:
                new_home = msg
            elif kind == "MISSION_CURRENT" and msg.mission_state == 5:
                complete = msg
                break
        assert reached == [0, 1, 2, 3, 1, 2, 3, 4, 5, 6, 7]
        assert complete.seq == 7 and complete.total == 8
        assert any("image capture" in text for text in client.texts)
        assert new_home is not None
        north, east = _flat_m(home, new_home.latitude, new_home.longitude)
        assert math.hypot(north - 10.0, east) < 1.5  # home moved to waypoint 1
        disarmed = client.wait_heartbeat(
            lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 20
        )
        assert disarmed is not None
        pos = client.recv("GLOBAL_POSITION_INT", 3.0)
        north, east = _flat_m(home, pos.lat, pos.lon)
        assert math.hypot(north - 10.0, east - 10.0) < 1.5  # landed under waypoint 6
    finally:
        client.close()


def test_hold_pauses_and_mission_mode_resumes_at_the_current_item(sitl_factory):
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    client, home = _connect(vehicle)
    try:
        t = client.target
        nan = math.nan
        far = _offset(home, 40.0, 0.0)
        items = [
            _item(t, 0, mavlink.MAV_CMD_NAV_WAYPOINT, 6, _offset(home, 0, 5.0), 5.0),
            _item(t, 1, mavlink.MAV_CMD_NAV_WAYPOINT, 6, far, 5.0, (0.5, 1.0, 0, nan)),
            _item(t, 2, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, 2, z=0, params=(0, 0, 0, 0)),
        ]
        _upload(client, items)
        client.param_set("RTL_RETURN_ALT", 8.0, mavlink.MAV_PARAM_TYPE_REAL32)
        _arm_and_start(client)
        assert client.recv("MISSION_CURRENT", 30, lambda m: m.seq == 1) is not None
        client.wait_sim(2.0)
        assert client.set_mode(4, 3).result == mavlink.MAV_RESULT_ACCEPTED
        paused = client.recv("MISSION_CURRENT", 3.0, lambda m: m.mission_state == 4)
        assert paused is not None and paused.seq == 1 and paused.mission_mode == 2
        client.wait_sim(3.0)  # let it stop
        p0 = client.recv("LOCAL_POSITION_NED", 2.0)
        client.wait_sim(5.0)
        p1 = client.recv("LOCAL_POSITION_NED", 2.0)
        assert math.dist((p0.x, p0.y, p0.z), (p1.x, p1.y, p1.z)) < 0.5  # holding
        assert p1.x < 35.0  # short of the far waypoint
        assert client.set_mode(4, 4).result == mavlink.MAV_RESULT_ACCEPTED
        resumed = client.recv("MISSION_CURRENT", 3.0, lambda m: m.mission_state == 3)
        assert resumed is not None and resumed.seq == 1
        reached = client.recv("MISSION_ITEM_REACHED", 60, lambda m: m.seq == 1)
        assert reached is not None
        done = client.recv("MISSION_CURRENT", 120, lambda m: m.mission_state == 5)
        assert done is not None and done.seq == 2
        disarmed = client.wait_heartbeat(
            lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 30
        )
        assert disarmed is not None
    finally:
        client.close()


def test_armed_in_mission_mode_takes_off_and_flies_it_as_qgc_starts_one(sitl_factory):
    """QGC's "Start Mission" on a disarmed PX4: AUTO.MISSION first, then arm."""
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    client, home = _connect(vehicle)
    try:
        t = client.target
        wp = _offset(home, 8.0, 0.0)
        _upload(
            client,
            [
                _item(t, 0, mavlink.MAV_CMD_NAV_TAKEOFF, 3, (0, 0), 5.0),
                _item(t, 1, mavlink.MAV_CMD_NAV_WAYPOINT, 3, wp, 5.0, (0, 1.0, 0, math.nan)),
            ],
        )
        assert client.set_mode(4, 4).result == mavlink.MAV_RESULT_ACCEPTED
        ack = client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        reached = client.recv("MISSION_ITEM_REACHED", 60.0, lambda m: m.seq == 1)
        assert reached is not None
        pos = client.recv("GLOBAL_POSITION_INT", 5.0)
        north, _east = _flat_m(home, pos.lat, pos.lon)
        assert abs(north - 8.0) < 1.5
        assert pos.relative_alt * 1e-3 > 4.0
    finally:
        client.close()
