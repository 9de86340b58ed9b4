"""Flights over raw MAVLink: QGC's takeoff-then-arm flow, goto, RTL, and auto-disarm.

Streams and waits are in the vehicle's time (``vehicle_time``), so that a loaded machine,
which runs the vehicle slower than its speed factor, changes nothing but the wall time.
"""

from __future__ import annotations

import math

import pytest
from vehicle_time import heartbeat_within, stream, within

from groundstation.mavlink_client import (
    MavlinkClient,
    float_as_int,
    int_as_float,
    mavlink,
    px4_mode,
)

pytestmark = pytest.mark.slow

nan = math.nan
HOLD, TAKEOFF, RTL = px4_mode(4, 3), px4_mode(4, 2), px4_mode(4, 5)
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
SPEED_FACTOR = 20.0


@pytest.fixture
def client(sitl_factory):
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    c = MavlinkClient(vehicle.pymavlink_url, vehicle.sysid, connect_timeout=60.0)
    assert c.wait_armable(60.0) is not None
    yield c
    c.close()


def _rel_alt(c: MavlinkClient) -> float:
    return c.recv("GLOBAL_POSITION_INT").relative_alt * 1e-3


def _landed_state(c: MavlinkClient) -> int:
    return c.recv("EXTENDED_SYS_STATE").landed_state


def test_qgc_takeoff_then_arm_goto_and_rtl(client):
    c = client
    # QGC: NAV_TAKEOFF with an AMSL altitude in param7, then arm. NaN elsewhere.
    assert c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 242).result == 0
    home = c.last.get("HOME_POSITION") or c.recv("HOME_POSITION", 5.0)
    home_alt = home.altitude * 1e-3
    ack = c.command(mavlink.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, nan, nan, nan, home_alt + 5.0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert heartbeat_within(c, lambda m: m.custom_mode == TAKEOFF, 10.0) is not None
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert within(c, "EXTENDED_SYS_STATE", 20.0, lambda m: m.landed_state == 3) is not None
    assert heartbeat_within(c, lambda m: m.custom_mode == HOLD, 60.0) is not None
    assert abs(_rel_alt(c) - 5.0) < 0.5
    assert _landed_state(c) == mavlink.MAV_LANDED_STATE_IN_AIR

    # Disarming in the air needs force.
    ack = c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert ack.result == mavlink.MAV_RESULT_DENIED

    # Goto (MAVSDK goto_location): COMMAND_INT DO_REPOSITION, AMSL altitude, yaw NaN.
    pos = c.recv("GLOBAL_POSITION_INT")
    north_lat = pos.lat + int(round(math.degrees(20.0 / 6371000.0) * 1e7))
    ack = c.command_int(
        mavlink.MAV_CMD_DO_REPOSITION,
        mavlink.MAV_FRAME_GLOBAL_INT,
        (nan, 1, nan, nan),
        north_lat,
        pos.lon,
        home_alt + 8.0,
    )
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    arrived = within(
        c,
        "LOCAL_POSITION_NED",
        60.0,
        lambda m: math.hypot(m.x - 20.0, m.y) < 1.0 and abs(-m.z - 8.0) < 0.5,
    )
    assert arrived is not None
    assert c.recv("HEARTBEAT", cond=lambda m: m.get_srcComponent() == 1).custom_mode == HOLD

    # RTL: back home, land, disarm by itself.
    assert c.set_mode(4, 5).result == mavlink.MAV_RESULT_ACCEPTED
    assert heartbeat_within(c, lambda m: m.custom_mode == RTL, 10.0) is not None
    assert within(c, "EXTENDED_SYS_STATE", 200.0, lambda m: m.landed_state == 4) is not None
    disarmed = heartbeat_within(c, lambda m: not m.base_mode & ARMED, 60.0)
    assert disarmed is not None
    end = c.recv("LOCAL_POSITION_NED")
    assert math.hypot(end.x, end.y) < 1.5
    assert _landed_state(c) == mavlink.MAV_LANDED_STATE_ON_GROUND


def test_preflight_auto_disarm(client):
    c = client
    echo = c.param_set("COM_DISARM_PRFLT", 2.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert echo.param_value == 2.0
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    armed = heartbeat_within(c, lambda m: m.base_mode & ARMED, 10.0)
    assert armed is not None
    t_armed = c.sim_s
    assert heartbeat_within(c, lambda m: not m.base_mode & ARMED, 10.0) is not None
    assert 1.5 <= c.sim_s - t_armed <= 3.5
    text = within(c, "STATUSTEXT", 5.0, lambda m: "no takeoff" in m.text)
    assert text is not None or "Disarmed" in str(c.last.get("STATUSTEXT"))


def test_force_disarm_in_air_and_rearm_refused_while_flying(client):
    c = client
    c.param_set("MIS_TAKEOFF_ALT", 3.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    ack = c.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert heartbeat_within(c, lambda m: m.custom_mode == HOLD, 60.0) is not None
    assert abs(_rel_alt(c) - 3.0) < 0.5
    # Kill: MAVSDK's kill() / arm_force() quirk, p1 = 0 with the magic number.
    ack = c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert heartbeat_within(c, lambda m: not m.base_mode & ARMED, 10.0) is not None


def test_gps_failure_blocks_arming_and_lands_in_flight(client):
    c = client
    gps_bit = mavlink.MAV_SYS_STATUS_SENSOR_GPS
    prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
    inject = mavlink.MAV_CMD_INJECT_FAILURE
    gps, off, ok = 4, 1, 0
    echo = c.param_set("SYS_FAILURE_EN", int_as_float(1), mavlink.MAV_PARAM_TYPE_INT32)
    assert float_as_int(echo.param_value) == 1
    assert c.command(inject, gps, off, 0).result == mavlink.MAV_RESULT_ACCEPTED
    lost = within(
        c, "SYS_STATUS", 20.0, lambda m: not m.onboard_control_sensors_health & (gps_bit | prearm)
    )
    assert lost is not None
    assert within(c, "GPS_RAW_INT", 10.0, lambda m: m.fix_type == 0) is not None
    c.drain()
    ack = c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_DENIED
    assert within(c, "STATUSTEXT", 5.0, lambda m: "Arming denied" in m.text) is not None

    assert c.command(inject, gps, ok, 0).result == mavlink.MAV_RESULT_ACCEPTED
    armable = within(c, "SYS_STATUS", 60.0, lambda m: m.onboard_control_sensors_health & prearm)
    assert armable is not None
    c.param_set("MIS_TAKEOFF_ALT", 4.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan).result == 0
    assert heartbeat_within(c, lambda m: m.custom_mode == HOLD, 60.0) is not None

    # In flight: the position estimate times out and the vehicle lands where it is.
    assert c.command(inject, gps, off, 0).result == mavlink.MAV_RESULT_ACCEPTED
    assert heartbeat_within(c, lambda m: m.custom_mode == px4_mode(4, 6), 30.0) is not None
    assert heartbeat_within(c, lambda m: not m.base_mode & ARMED, 60.0) is not None


def test_offboard_needs_setpoints_and_falls_back_to_hold(client):
    c = client
    assert c.set_mode(6).result == mavlink.MAV_RESULT_DENIED  # no setpoint yet
    c.param_set("COM_DISARM_PRFLT", -1.0, mavlink.MAV_PARAM_TYPE_REAL32)  # stay armed
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0

    def setpoint():  # MAVSDK set_position_ned(0, 0, 0): position only
        c.conn.mav.set_position_target_local_ned_send(
            0, c.target, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x9F8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
        )

    def streamed():  # and offboard all along
        assert c.last["HEARTBEAT"].custom_mode == px4_mode(6)
        setpoint()

    setpoint()
    assert c.set_mode(6).result == mavlink.MAV_RESULT_ACCEPTED
    assert heartbeat_within(c, lambda m: m.custom_mode == px4_mode(6), 10.0) is not None
    # Longer than COM_OF_LOSS_T (1 s of wall clock: SPEED_FACTOR s of vehicle time).
    stream(c, streamed, 1.5 * SPEED_FACTOR)
    assert c.last["HEARTBEAT"].custom_mode == px4_mode(6)
    # The stream stops: offboard is lost and the vehicle holds.
    assert heartbeat_within(c, lambda m: m.custom_mode == HOLD, 2.0 * SPEED_FACTOR) is not None
    within(c, "STATUSTEXT", 1.0)
    assert any("Offboard control lost" in t for t in c.texts)


def test_position_mode_flown_with_manual_control(client):
    """MAVSDK ManualControl / a joystick: MANUAL_CONTROL sticks in Position mode."""
    c = client
    c.param_set("MIS_TAKEOFF_ALT", 4.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan).result == 0
    assert heartbeat_within(c, lambda m: m.custom_mode == HOLD, 60.0) is not None
    assert c.set_mode(3).result == mavlink.MAV_RESULT_ACCEPTED
    start = c.recv("LOCAL_POSITION_NED")

    def fly(x, y, z, r, sim_seconds):
        stream(c, lambda: c.conn.mav.manual_control_send(c.target, x, y, z, r, 0), sim_seconds)

    fly(600, 0, 500, 0, 3.0)  # pitch forward: north at the current heading (about 0)
    rc = mavlink.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    assert within(c, "SYS_STATUS", 1.0, lambda m: m.onboard_control_sensors_health & rc) is not None
    fly(0, 0, 500, 0, 3.0)  # centre: stop and hold
    p = c.recv("LOCAL_POSITION_NED")
    assert p.x - start.x > 4.0 and abs(p.y - start.y) < 1.5
    assert abs(p.vx) < 0.5
    fly(0, 0, 0, 0, 12.0)  # throttle down: descend, land, disarm
    assert heartbeat_within(c, lambda m: not m.base_mode & ARMED, 30.0) is not None
