"""Gimbal protocol v2 on the autopilot's component, as PX4 speaks it for its own gimbal.

PX4's ``gimbal`` module is the gimbal manager of component 1; a gimbal it drives itself
(PX4 SITL's, or one on PWM outputs) is a non-MAVLink gimbal device, id 1, whose messages the
autopilot sends too. So here, for the camera's gimbal (``common.records.GimbalStatus``,
published by the flight stack; None: the vehicle has no gimbal, and every request for
these messages is UNSUPPORTED, as PX4 without a gimbal):

- on request (MAV_CMD_REQUEST_MESSAGE): GIMBAL_MANAGER_INFORMATION (capabilities, ranges,
  ``gimbal_device_id`` 1) and GIMBAL_DEVICE_INFORMATION for device 1, with which MAVSDK's
  gimbal plugin announces the gimbal and stops asking;
- streamed: GIMBAL_MANAGER_STATUS (who controls it) at ``STATUS_RATE_HZ`` and
  GIMBAL_DEVICE_ATTITUDE_STATUS (its attitude as a quaternion) at ``ATTITUDE_RATE_HZ`` of
  the vehicle's time, on both links, at most ``WALL_RATE_CAP_HZ`` a wall second;
- received: GIMBAL_MANAGER_SET_ATTITUDE and GIMBAL_MANAGER_SET_PITCHYAW become a
  ``GimbalSetpoint`` in the flight stack's inbox (``gimbal_setpoints``); the
  MAV_CMD_DO_GIMBAL_MANAGER_* commands go to the flight stack as every other command.

Attitude frames (MAVLink): the device's roll and pitch are as its angles give them (the
simulated gimbal holds them relative to the body, like PX4's own output with
stabilisation off, which reports its setpoint the same way); yaw is relative to the
vehicle's heading (flag YAW_IN_VEHICLE_FRAME) unless it is earth-locked
(YAW_IN_EARTH_FRAME, from north).
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from common.records import GimbalSetpoint, GimbalStatus
from common.rotation import euler_from_quat, quat_from_euler

STATUS_RATE_HZ = 5.0
ATTITUDE_RATE_HZ = 10.0
#: At most this many of each message a wall second (a fast simulation is not a flood).
WALL_RATE_CAP_HZ = 20.0

MESSAGE_IDS = (
    mavlink.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION,
    mavlink.MAVLINK_MSG_ID_GIMBAL_DEVICE_INFORMATION,
    mavlink.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS,
    mavlink.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS,
)

_CAP_FLAGS = (
    mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_NEUTRAL
    | mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_AXIS
    | mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_LOCK
    | mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_AXIS
    | mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_FOLLOW
    | mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_LOCK
    | mavlink.GIMBAL_MANAGER_CAP_FLAGS_CAN_POINT_LOCATION_GLOBAL
    | mavlink.GIMBAL_MANAGER_CAP_FLAGS_SUPPORTS_YAW_IN_EARTH_FRAME
)
#: The device's capability bits are the manager's first twelve (MAVLink defines them so).
_DEVICE_CAP_FLAGS = _CAP_FLAGS & 0x0FFF


def _ms(status: GimbalStatus) -> int:
    return int(status.time_s * 1000.0) & 0xFFFFFFFF


def _frame_flags(status: GimbalStatus) -> int:
    flags = mavlink.GIMBAL_DEVICE_FLAGS_ROLL_LOCK | mavlink.GIMBAL_DEVICE_FLAGS_PITCH_LOCK
    if status.yaw_lock:
        return (
            flags
            | mavlink.GIMBAL_DEVICE_FLAGS_YAW_LOCK
            | mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME
        )
    return flags | mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME


def manager_information(mav, status: GimbalStatus):
    """GIMBAL_MANAGER_INFORMATION: capabilities and ranges (rad) of the gimbal."""
    return mav.gimbal_manager_information_encode(
        _ms(status), _CAP_FLAGS, status.device_id, 0.0, 0.0,
        *status.pitch_range_rad, *status.yaw_range_rad,
    )  # fmt: skip


def device_information(mav, status: GimbalStatus):
    """GIMBAL_DEVICE_INFORMATION of the simulated device (answered by its manager)."""
    return mav.gimbal_device_information_encode(
        _ms(status), b"pida-sitl", b"2-axis camera gimbal", b"", 0, 0, 0,
        _DEVICE_CAP_FLAGS, 0, 0.0, 0.0, *status.pitch_range_rad, *status.yaw_range_rad,
        status.device_id,
    )  # fmt: skip


def manager_status(mav, status: GimbalStatus):
    """GIMBAL_MANAGER_STATUS: the manager's flags and who is in control."""
    return mav.gimbal_manager_status_encode(
        _ms(status), _frame_flags(status) & 0x7F, status.device_id,
        *status.primary_control, *status.secondary_control,
    )  # fmt: skip


def device_attitude_status(mav, status: GimbalStatus):
    """GIMBAL_DEVICE_ATTITUDE_STATUS: the gimbal's attitude and rates (rad, rad/s), and
    its yaw relative to the heading (``delta_yaw``)."""
    yaw = status.yaw_earth_rad if status.yaw_lock else status.yaw_rad
    q = quat_from_euler(0.0, status.pitch_rad, yaw)
    return mav.gimbal_device_attitude_status_encode(
        0, 0, _ms(status), _frame_flags(status), [float(x) for x in q],
        0.0, status.pitch_rate_rad_s, status.yaw_rate_rad_s, 0,
        status.yaw_rad, math.nan, status.device_id,
    )  # fmt: skip


BUILDERS = {
    mavlink.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION: manager_information,
    mavlink.MAVLINK_MSG_ID_GIMBAL_DEVICE_INFORMATION: device_information,
    mavlink.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS: manager_status,
    mavlink.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS: device_attitude_status,
}


def setpoint_from(msg, time_s: float) -> GimbalSetpoint | None:
    """The GimbalSetpoint of a GIMBAL_MANAGER_SET_ATTITUDE or _SET_PITCHYAW, or None
    for one addressed to another device."""
    if int(msg.gimbal_device_id) not in (0, 1):
        return None
    sender = (msg.get_srcSystem(), msg.get_srcComponent())
    flags = int(msg.flags)
    lock = _yaw_in_earth(flags)
    if msg.get_type() == "GIMBAL_MANAGER_SET_PITCHYAW":
        return GimbalSetpoint(
            time_s, sender, float(msg.pitch), float(msg.yaw),
            float(msg.pitch_rate), float(msg.yaw_rate), lock,
        )  # fmt: skip
    q = [float(x) for x in msg.q]
    pitch = yaw = math.nan
    if all(math.isfinite(x) for x in q) and any(q):
        _roll, pitch, yaw = (float(a) for a in euler_from_quat(_unit(q)))
    return GimbalSetpoint(
        time_s, sender, pitch, yaw,
        float(msg.angular_velocity_y), float(msg.angular_velocity_z), lock,
    )  # fmt: skip


def _unit(q: list[float]) -> np.ndarray:
    a = np.asarray(q, float)
    return a / np.linalg.norm(a)


def _yaw_in_earth(flags: int) -> bool:
    earth = mavlink.GIMBAL_MANAGER_FLAGS_YAW_IN_EARTH_FRAME
    vehicle = mavlink.GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME
    if flags & (earth | vehicle):
        return bool(flags & earth)
    return bool(flags & mavlink.GIMBAL_MANAGER_FLAGS_YAW_LOCK)


class GimbalStreams:
    """GIMBAL_MANAGER_STATUS and GIMBAL_DEVICE_ATTITUDE_STATUS at their rates of the
    vehicle's time, capped per wall second (see the module docstring)."""

    def __init__(self, clock) -> None:
        self._clock = clock
        self._next_sim_s = {
            mavlink.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS: 0.0,
            mavlink.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS: 0.0,
        }
        self._intervals = {
            mavlink.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS: 1.0 / STATUS_RATE_HZ,
            mavlink.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS: 1.0 / ATTITUDE_RATE_HZ,
        }
        self._defaults = dict(self._intervals)
        self._last_wall_s = dict.fromkeys(self._next_sim_s, -math.inf)

    def streams(self, msg_id: int) -> bool:
        return msg_id in self._intervals

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL for one of these streams (both links): 0 its default
        rate, -1 off, else that interval (us, at most ``WALL_RATE_CAP_HZ``'s rate); False
        for a value that means nothing."""
        if not math.isfinite(interval_us) or interval_us < -1:
            return False
        if interval_us == 0:
            self._intervals[msg_id] = self._defaults[msg_id]
        elif interval_us == -1:
            self._intervals[msg_id] = math.inf
        else:
            self._intervals[msg_id] = max(interval_us * 1e-6, 1 / WALL_RATE_CAP_HZ)
        self._next_sim_s[msg_id] = 0.0
        return True

    def tick(self, status: GimbalStatus | None, links) -> None:
        """Send what is due on each link that has a receiver."""
        if status is None:
            return
        wall = self._clock()
        for msg_id, next_s in self._next_sim_s.items():
            if status.time_s < next_s or wall - self._last_wall_s[msg_id] < 1 / WALL_RATE_CAP_HZ:
                continue
            if math.isinf(self._intervals[msg_id]):
                continue
            self._next_sim_s[msg_id] = status.time_s + self._intervals[msg_id]
            self._last_wall_s[msg_id] = wall
            for link in links:
                if link.has_receiver():
                    link.send(BUILDERS[msg_id](link.mav, status))
