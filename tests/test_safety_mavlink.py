"""Failsafes and failure injection at the MAVLink level (pymavlink): the messages a ground
station sees when the vehicle fails safe.

- offboard loss: setpoints stop, COM_OBL_RC_ACT 4 lands; STATUSTEXT says so and HEARTBEAT
  system_status goes CRITICAL;
- ground-station link loss: GCS heartbeats stop for COM_DL_LOSS_T, NAV_DLL_ACT 2 returns;
- geofence: GF_MAX_HOR_DIST breached with GF_ACTION 1 (warn): SYS_STATUS reports the fence
  present and unhealthy, FENCE_STATUS the breach, until the vehicle is back inside;
- MAV_CMD_INJECT_FAILURE: DENIED while SYS_FAILURE_EN is 0, ACCEPTED once it is 1,
  UNSUPPORTED for a failure the vehicle does not simulate; restoring with FAILURE_TYPE_OK;
- SET_ATTITUDE_TARGET with body rates (type_mask 0x80, as MAVSDK's set_attitude_rate):
  the vehicle turns at the commanded yaw rate.

Streams and waits are in the vehicle's time (``vehicle_time``), so that a loaded machine,
which runs the vehicle slower than its speed factor, changes nothing but the wall time.
"""

from __future__ import annotations

import math

import pytest
from vehicle_time import heartbeat_within, stream, within

from groundstation.mavlink_client import MavlinkClient, int_as_float, mavlink, px4_mode

pytestmark = pytest.mark.slow

nan = math.nan
HOLD, LAND, RTL, OFFBOARD = px4_mode(4, 3), px4_mode(4, 6), px4_mode(4, 5), px4_mode(6)
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
SPEED_FACTOR = 10.0
INT32, REAL32 = mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_REAL32


@pytest.fixture
def client(sitl_factory):
    vehicle = sitl_factory(speed_factor=SPEED_FACTOR)
    c = MavlinkClient(vehicle.pymavlink_url, vehicle.sysid, connect_timeout=60.0)
    assert c.wait_armable(60.0) is not None
    yield c
    c.close()


def _take_off(c: MavlinkClient, height: float) -> None:
    c.param_set("MIS_TAKEOFF_ALT", height, REAL32)
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan).result == 0
    assert heartbeat_within(c, lambda m: m.custom_mode == HOLD, 60.0) is not None


def test_offboard_loss_lands_and_reports_critical(client):
    c = client
    c.param_set("COM_OBL_RC_ACT", int_as_float(4), INT32)
    _take_off(c, 5.0)

    def setpoint():  # MAVSDK set_position_ned(0, 0, -5, yaw 0)
        c.conn.mav.set_position_target_local_ned_send(
            0, c.target, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x9F8, 0, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0
        )

    setpoint()
    assert c.set_mode(6).result == mavlink.MAV_RESULT_ACCEPTED
    stream(c, setpoint, 3.0)
    assert c.last["HEARTBEAT"].custom_mode == OFFBOARD
    assert c.last["HEARTBEAT"].system_status == mavlink.MAV_STATE_ACTIVE
    # The stream stops: COM_OF_LOSS_T (1 s of wall clock, 10 s of vehicle time) later, the
    # vehicle lands.
    landing = heartbeat_within(c, lambda m: m.custom_mode == LAND, 2.0 * SPEED_FACTOR)
    assert landing is not None and landing.system_status == mavlink.MAV_STATE_CRITICAL
    within(c, "STATUSTEXT", 1.0)
    assert any("Offboard control lost: landing" in t for t in c.texts)
    assert heartbeat_within(c, lambda m: not m.base_mode & ARMED, 60.0) is not None


def test_data_link_loss_returns(client):
    c = client
    c.param_set("NAV_DLL_ACT", int_as_float(2), INT32)
    c.param_set("COM_DL_LOSS_T", int_as_float(5), INT32)  # an INT32, as PX4's
    c.param_set("RTL_RETURN_ALT", 8.0, REAL32)

    def gcs_heartbeat():
        c.conn.mav.heartbeat_send(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
        )

    gcs_heartbeat()
    _take_off(c, 5.0)
    # Connected for a while: 1 Hz, as ground stations, of vehicle time and of wall time.
    stream(c, gcs_heartbeat, 20.0, every_s=1.0, every_wall_s=1.0)
    assert c.last["HEARTBEAT"].custom_mode == HOLD
    # Heartbeats stop: after COM_DL_LOSS_T (wall-clock seconds, as they arrive: 50 s of
    # vehicle time) it returns.
    rtl = heartbeat_within(c, lambda m: m.custom_mode == RTL, 5.0 * SPEED_FACTOR + 10.0)
    assert rtl is not None and rtl.system_status == mavlink.MAV_STATE_CRITICAL
    within(c, "STATUSTEXT", 1.0)
    assert any("Failsafe: data link lost: returning" in t for t in c.texts)


def test_geofence_breach_in_sys_status_and_fence_status(client):
    c = client
    fence = mavlink.MAV_SYS_STATUS_GEOFENCE
    before = c.recv("SYS_STATUS")
    assert not before.onboard_control_sensors_present & fence  # no fence yet
    assert before.onboard_control_sensors_health & fence
    c.param_set("GF_ACTION", int_as_float(1), INT32)  # warn only
    c.param_set("GF_MAX_HOR_DIST", 10.0, REAL32)
    _take_off(c, 4.0)
    inside = within(c, "SYS_STATUS", 3.0, lambda m: m.onboard_control_sensors_present & fence)
    assert inside is not None and inside.onboard_control_sensors_health & fence

    pos = c.recv("GLOBAL_POSITION_INT")
    north = pos.lat + int(round(math.degrees(20.0 / 6371000.0) * 1e7))
    ack = c.command_int(
        mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL_INT, (nan, 1, nan, nan),
        north, pos.lon, pos.alt * 1e-3,
    )  # fmt: skip
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    breached = within(c, "SYS_STATUS", 20.0, lambda m: not m.onboard_control_sensors_health & fence)
    assert breached is not None
    status = within(c, "FENCE_STATUS", 5.0, lambda m: m.breach_status == 1)
    assert status is not None
    assert status.breach_type == mavlink.FENCE_BREACH_BOUNDARY and status.breach_count == 1
    within(c, "STATUSTEXT", 1.0)
    assert any("Geofence boundary breached" in t for t in c.texts)
    # Warn only: the vehicle flies on to its target, then is brought back inside.
    assert within(c, "LOCAL_POSITION_NED", 20.0, lambda m: m.x > 19.0) is not None
    ack = c.command_int(
        mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL_INT, (nan, 1, nan, nan),
        pos.lat, pos.lon, pos.alt * 1e-3,
    )  # fmt: skip
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    back = within(c, "SYS_STATUS", 20.0, lambda m: m.onboard_control_sensors_health & fence)
    assert back is not None
    assert (
        c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_FENCE_STATUS).result == 0
    )
    cleared = c.recv("FENCE_STATUS", 3)
    assert cleared.breach_status == 0 and cleared.breach_count == 1


def test_inject_failure_gated_and_restored(client):
    c = client
    inject = mavlink.MAV_CMD_INJECT_FAILURE
    mag, stuck, ok, slow = 2, 2, 0, 5
    assert c.command(inject, mag, stuck, 0).result == mavlink.MAV_RESULT_DENIED
    c.param_set("SYS_FAILURE_EN", int_as_float(1), INT32)
    assert c.command(inject, mag, slow, 0).result == mavlink.MAV_RESULT_UNSUPPORTED
    assert c.command(inject, 101, 1, 7).result == mavlink.MAV_RESULT_UNSUPPORTED  # no motor 7
    assert c.command(inject, 4, 1, 0).result == mavlink.MAV_RESULT_ACCEPTED  # GPS off
    assert within(c, "GPS_RAW_INT", 10.0, lambda m: m.fix_type == 0) is not None
    within(c, "STATUSTEXT", 1.0)
    assert any("Failure injected: gps off" in t for t in c.texts)
    assert c.command(inject, 4, ok, 0).result == mavlink.MAV_RESULT_ACCEPTED
    assert within(c, "GPS_RAW_INT", 10.0, lambda m: m.fix_type >= 3) is not None
    # Battery "wrong": the pack reads at the critical level.
    assert c.command(inject, 100, 4, 0).result == mavlink.MAV_RESULT_ACCEPTED
    assert within(c, "BATTERY_STATUS", 10.0, lambda m: m.battery_remaining <= 7) is not None
    assert c.command(inject, 100, ok, 0).result == mavlink.MAV_RESULT_ACCEPTED
    assert within(c, "SYS_STATUS", 10.0, lambda m: m.battery_remaining > 50) is not None


def test_attitude_rate_setpoints_turn_the_vehicle(client):
    c = client
    _take_off(c, 5.0)

    def rates():  # MAVSDK set_attitude_rate(0, 0, 30 deg/s, thrust 0.5)
        c.conn.mav.set_attitude_target_send(
            0, c.target, 1, 0x80, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, math.radians(30.0), 0.5
        )

    rates()
    assert c.set_mode(6).result == mavlink.MAV_RESULT_ACCEPTED
    start = c.recv("ATTITUDE")
    stream(c, rates, 3.0)
    now = c.recv("ATTITUDE")
    turned = (now.yaw - start.yaw + math.pi) % (2 * math.pi) - math.pi
    elapsed = (now.time_boot_ms - start.time_boot_ms) * 1e-3
    assert turned == pytest.approx(math.radians(30.0) * elapsed, abs=math.radians(15.0))
    assert abs(now.roll) < math.radians(5.0) and abs(now.pitch) < math.radians(5.0)
