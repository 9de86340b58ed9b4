"""Offboard setpoint decoding: the SET_POSITION_TARGET_LOCAL_NED and SET_ATTITUDE_TARGET
messages exactly as MAVSDK builds them (type_mask and frame per spec section 6.1) become the
vehicle's OffboardSetpoint."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink import offboard
from autopilot.vehicle.core import HOVER_THRUST
from autopilot.vehicle.topics import PublishedTopics
from autopilot.vehicle.vehicle import OffboardSetpoint, Vehicle
from common.rotation import quat_from_euler


@pytest.fixture(scope="module")
def vehicle() -> Vehicle:
    return Vehicle()


def _topics(v: Vehicle) -> PublishedTopics:
    """What the MAVLink side reads of ``v``."""
    return PublishedTopics(v)


def _local(mask: int, frame=mavlink.MAV_FRAME_LOCAL_NED, pos=(0, 0, 0), vel=(0, 0, 0),
           acc=(0, 0, 0), yaw=0.0, yaw_rate=0.0):  # fmt: skip
    return mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, frame, mask, *pos, *vel, *acc, yaw, yaw_rate
    )


def test_position_ned_with_yaw(vehicle):
    sp = offboard.local_ned(_local(0x9F8, pos=(1, 2, -3), yaw=1.5), _topics(vehicle))
    np.testing.assert_allclose(sp.position, [1, 2, -3])
    assert sp.velocity is None and sp.acceleration is None and sp.yaw_rate is None
    assert sp.yaw == pytest.approx(1.5) and not sp.is_attitude


def test_velocity_ned_and_position_velocity(vehicle):
    sp = offboard.local_ned(_local(0x9C7, vel=(1, -1, 0.5), yaw=0.2), _topics(vehicle))
    assert sp.position is None
    np.testing.assert_allclose(sp.velocity, [1, -1, 0.5])
    both = offboard.local_ned(_local(0x9C0, pos=(4, 0, -2), vel=(1, 0, 0)), _topics(vehicle))
    np.testing.assert_allclose(both.position, [4, 0, -2])
    np.testing.assert_allclose(both.velocity, [1, 0, 0])


def test_acceleration_ned(vehicle):
    sp = offboard.local_ned(_local(0xC3F, acc=(0.5, 0, -1)), _topics(vehicle))
    assert sp.position is None and sp.velocity is None and sp.yaw is None
    np.testing.assert_allclose(sp.acceleration, [0.5, 0, -1])


def test_body_velocity_is_rotated_by_the_heading_and_keeps_yaw_rate():
    v = Vehicle()
    for _ in range(1000):  # let the estimate settle
        v.physics_tick()
    yaw = float(v.estimate.euler[0, 2])
    sp = offboard.local_ned(
        _local(0x5C7, frame=mavlink.MAV_FRAME_BODY_NED, vel=(2, 0, 0), yaw_rate=0.3), _topics(v)
    )
    np.testing.assert_allclose(sp.velocity, [2 * math.cos(yaw), 2 * math.sin(yaw), 0], atol=1e-9)
    assert sp.yaw is None and sp.yaw_rate == pytest.approx(0.3)


def _attitude(mask: int, q=(1, 0, 0, 0), rates=(0, 0, 0), thrust=0.5):
    return mavlink.MAVLink_set_attitude_target_message(0, 1, 1, mask, list(q), *rates, thrust)


def test_attitude_quaternion_becomes_euler_with_thrust(vehicle):
    q = quat_from_euler(0.1, -0.35, 1.0)
    sp = offboard.attitude(_attitude(0x07, q=q, thrust=0.7), _topics(vehicle))
    np.testing.assert_allclose(sp.attitude, [0.1, -0.35, 1.0], atol=1e-6)
    assert sp.thrust == pytest.approx(0.7) and sp.body_rates is None and sp.is_attitude


def test_body_rates_with_thrust(vehicle):
    sp = offboard.attitude(_attitude(0x80, rates=(0.1, 0.2, 0.3), thrust=0.4), _topics(vehicle))
    assert sp.attitude is None
    np.testing.assert_allclose(sp.body_rates, [0.1, 0.2, 0.3])
    masked = offboard.attitude(_attitude(0x80 | 0b011, rates=(0.1, 0.2, 0.3)), _topics(vehicle))
    np.testing.assert_allclose(masked.body_rates, [0, 0, 0.3])  # ignored axes held still


def test_ignored_thrust_keeps_the_last_one():
    v = Vehicle()
    ignored = _attitude(0x07 | 0x40, thrust=0.9)
    assert (
        offboard.attitude(ignored, _topics(v), v.inbox.offboard, HOVER_THRUST).thrust
        == HOVER_THRUST
    )
    v.offboard_setpoint(OffboardSetpoint(v.time_s, attitude=np.zeros(3), thrust=0.62))
    assert offboard.attitude(ignored, _topics(v), v.inbox.offboard).thrust == pytest.approx(0.62)


def test_attitude_setpoints_allow_offboard_without_a_position(vehicle):
    """OFFBOARD with attitude setpoints needs only an attitude (PX4's offboard attitude test
    runs without a position estimate); position setpoints need the position."""
    from autopilot.commander.commander import Commander
    from common.flight_mode import FlightMode
    from common.records import Health

    no_position = Health(True, True, True, True, False, True, False, False, True)
    c = Commander(vehicle.params)
    assert c.check_mode(FlightMode.OFFBOARD, no_position, offboard_ready=True,
                        offboard_attitude=True).accepted  # fmt: skip
    assert not c.check_mode(FlightMode.OFFBOARD, no_position, offboard_ready=True).accepted
    assert not c.check_mode(FlightMode.OFFBOARD, no_position, offboard_attitude=True).accepted
