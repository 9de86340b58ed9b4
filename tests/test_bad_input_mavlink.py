"""Corrupt values in commands and setpoints are refused or dropped, and the vehicle keeps
flying: infinite and out-of-range coordinates, NaN, 1e30 in every field a client can fill."""

from __future__ import annotations

import math

import pytest
from mavlink_helpers import take_off
from vehicle_time import heartbeat_within, stream

from groundstation.mavlink_client import MavlinkClient, mavlink, px4_mode
from groundstation.pytest_plugin import start_vehicle

pytestmark = pytest.mark.slow

NAN, INF = math.nan, math.inf
LAT_MAX, LAT_MIN = 2**31 - 1, -(2**31)  # degE7: 214.7 deg, beyond any latitude
HOLD = (4, 3)
SPEED_FACTOR = 2.0


@pytest.fixture(scope="module")
def flying():
    v = start_vehicle(speed_factor=SPEED_FACTOR)
    c = MavlinkClient(v.pymavlink_url, v.sysid)
    try:
        take_off(c, 5.0)
        yield v, c
    finally:
        c.close()
        assert v.stop() == 0, "\n".join(v.stderr_lines[-20:])
        # No telemetry message failed to pack (the endpoint would drop it and say so).
        assert not any("not sent" in line for line in v.stderr_lines), v.stderr_lines


def _alive_at(c: MavlinkClient, height: float) -> None:
    """Time goes on, the vehicle is armed and holds about ``height`` m."""
    c.wait_sim(2.0)
    hb = c.wait_heartbeat(lambda m: True)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    lp = c.recv("LOCAL_POSITION_NED", 2.0)
    assert -lp.z == pytest.approx(height, abs=0.5)


def test_positions_off_the_earth_are_denied(flying):
    _, c = flying
    for command in (
        mavlink.MAV_CMD_DO_SET_HOME,
        mavlink.MAV_CMD_DO_REPOSITION,
        mavlink.MAV_CMD_DO_ORBIT,
    ):
        frame = mavlink.MAV_FRAME_GLOBAL
        ack = c.command_int(command, frame, [0, 1, 0, NAN], LAT_MAX, LAT_MIN, 500)
        assert ack.result == mavlink.MAV_RESULT_DENIED, command
        ack = c.command(command, 0, 1, 0, NAN, INF, 8.5, 500)
        assert ack.result == mavlink.MAV_RESULT_DENIED, command
    assert c.recv("STATUSTEXT", 2.0, lambda m: "invalid position" in m.text) is not None
    home = c.recv("HOME_POSITION", 5.0)  # still streamed, still where it was
    assert abs(home.latitude * 1e-7 - 47.397742) < 1e-3
    _alive_at(c, 5.0)


def test_corrupt_offboard_setpoints_are_dropped(flying):
    v, c = flying
    m = c.conn.mav
    position_only = 0b110111111000

    def setpoints(value, sim_seconds: float) -> None:
        """A setpoint ``value`` m down streamed for ``sim_seconds`` of vehicle time, read
        between as it comes, so that no status text is dropped unread."""

        def send() -> None:
            m.set_position_target_local_ned_send(
                0, v.sysid, 1, mavlink.MAV_FRAME_LOCAL_NED, position_only, 0, 0, value,
                0, 0, 0, 0, 0, 0, 0, 0,
            )  # fmt: skip

        stream(c, send, sim_seconds)

    setpoints(-5.0, 1.0)
    assert c.set_mode(6, 0).result == mavlink.MAV_RESULT_ACCEPTED
    for bad in (INF, -1e30):
        setpoints(bad, 0.6)
        m.set_attitude_target_send(0, v.sysid, 1, 0, [1e30, 0, 0, 0], 1e30, 1e30, INF, 1e30)
        m.set_position_target_global_int_send(
            0, v.sysid, 1, 6, 0, LAT_MAX, LAT_MIN, 5, 0, 0, 0, 0, 0, 0, 0, 0
        )
    # Only corrupt setpoints for longer than COM_OF_LOSS_T (1 s of wall clock: SPEED_FACTOR
    # s of vehicle time): offboard is lost, as with none.
    setpoints(INF, 2.0 * SPEED_FACTOR + 1.0)
    hold = heartbeat_within(c, lambda hb: hb.custom_mode == px4_mode(*HOLD), 10.0)
    assert hold is not None
    assert any("Offboard control lost" in t for t in c.texts), c.texts[4:]
    assert c.set_mode(*HOLD).result == mavlink.MAV_RESULT_ACCEPTED
    _alive_at(c, 5.0)
