"""Offboard setpoints: SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT and SET_ATTITUDE_TARGET.

Decoded into ``common.records.OffboardSetpoint`` (local NED about the estimator's origin),
with the vehicle's heading, position and home read from its published records.
``type_mask`` bits say which fields to ignore (MAVLink POSITION_TARGET_TYPEMASK): 1|2|4
position, 8|16|32 velocity, 64|128|256 acceleration, 1024 yaw, 2048 yaw rate (bit 512,
force, is not used: accelerations are accelerations). Body frames (BODY_NED,
BODY_OFFSET_NED) are rotated by the current heading, offset frames added to the current
position. Setpoints are accepted in any mode, as PX4 does; they only steer the vehicle in
OFFBOARD.

SET_ATTITUDE_TARGET (ATTITUDE_TARGET_TYPEMASK: 1|2|4 ignore the body roll/pitch/yaw rates,
64 ignore thrust, 128 ignore the attitude): the quaternion ``q`` (w, x, y, z, body FRD to
NED) with ``thrust``, or body rates (rad/s, FRD) with ``thrust``; thrust 0..1 is the
fraction of full collective thrust (the vehicle's ``hover_thrust`` hovers). An ignored
rate axis is held at zero; an ignored thrust keeps the previous one (hover at first).
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from autopilot.services.vehicle_link import VehicleTopics
from common.geodesy import geodetic_to_ned, valid_position
from common.records import OffboardSetpoint
from common.rotation import euler_from_quat

IGNORE_POSITION = 0b111
IGNORE_VELOCITY = 0b111 << 3
IGNORE_ACCELERATION = 0b111 << 6
IGNORE_YAW = 1 << 10
IGNORE_YAW_RATE = 1 << 11
#: ATTITUDE_TARGET_TYPEMASK bits.
IGNORE_BODY_RATES = 0b111
IGNORE_THRUST = 1 << 6
IGNORE_ATTITUDE = 1 << 7

_BODY_FRAMES = {mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED}
_OFFSET_FRAMES = {mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED}
_RELATIVE_FRAMES = {
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
}


#: Body-rate setpoints are limited to PX4's defaults (MC_ROLLRATE_MAX / PITCHRATE 220
#: deg/s, MC_YAWRATE_MAX 200 deg/s); thrust to 0..1.
MAX_BODY_RATES = np.radians([220.0, 220.0, 200.0])


#: Largest magnitude a setpoint field may have (m, m/s, m/s^2, rad, rad/s): beyond it, or
#: infinite, the whole setpoint is refused as corrupt (NaN stays "not given").
FIELD_LIMIT = 1e6


class InvalidSetpointError(ValueError):
    """A setpoint with an infinite or absurd field; the vehicle drops it."""


def _check(name: str, *values: float) -> None:
    for v in values:
        if not (math.isnan(v) or abs(v) <= FIELD_LIMIT):
            raise InvalidSetpointError(f"{name}: {v!r}")


def _rotate_yaw(v: np.ndarray, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])


def local_ned(msg, t: VehicleTopics, previous=None, hover_thrust=0.5) -> OffboardSetpoint:
    _check("SET_POSITION_TARGET_LOCAL_NED", msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
    _check("SET_POSITION_TARGET_LOCAL_NED", msg.afx, msg.afy, msg.afz, msg.yaw, msg.yaw_rate)
    mask = int(msg.type_mask)
    frame = int(msg.coordinate_frame)
    yaw_now = float(t.vehicle_attitude.euler[2])
    position = velocity = None
    if mask & IGNORE_POSITION != IGNORE_POSITION:
        p = np.array([msg.x, msg.y, msg.z], dtype=float)
        p[[bool(mask & (1 << i)) for i in range(3)]] = math.nan
        if frame in _BODY_FRAMES:
            p = _rotate_yaw(p, yaw_now)
        if frame in _OFFSET_FRAMES:
            here = t.vehicle_local_position.position_ned
            p = np.asarray(here, dtype=float) + np.nan_to_num(p)
        position = p
    if mask & IGNORE_VELOCITY != IGNORE_VELOCITY:
        v = np.array([msg.vx, msg.vy, msg.vz], dtype=float)
        v[[bool(mask & (1 << (i + 3))) for i in range(3)]] = 0.0
        velocity = _rotate_yaw(v, yaw_now) if frame in _BODY_FRAMES else v
    acceleration = None
    if mask & IGNORE_ACCELERATION != IGNORE_ACCELERATION:
        a = np.array([msg.afx, msg.afy, msg.afz], dtype=float)
        a[[bool(mask & (1 << (i + 6))) for i in range(3)]] = 0.0
        acceleration = _rotate_yaw(a, yaw_now) if frame in _BODY_FRAMES else a
    yaw = None if mask & IGNORE_YAW else float(msg.yaw)
    yaw_rate = None if mask & IGNORE_YAW_RATE else float(msg.yaw_rate)
    return OffboardSetpoint(
        t.time_s, position, velocity, yaw, acceleration=acceleration, yaw_rate=yaw_rate
    )


def global_int(msg, t: VehicleTopics, previous=None, hover_thrust=0.5) -> OffboardSetpoint:
    _check("SET_POSITION_TARGET_GLOBAL_INT", msg.alt, msg.vx, msg.vy, msg.vz, msg.yaw)
    _check("SET_POSITION_TARGET_GLOBAL_INT", msg.afx, msg.afy, msg.afz, msg.yaw_rate)
    mask = int(msg.type_mask)
    origin = t.origin
    position = velocity = None
    if mask & IGNORE_POSITION != IGNORE_POSITION:
        frame = int(msg.coordinate_frame)
        alt = float(msg.alt)
        if frame in _RELATIVE_FRAMES:
            home = t.home_position
            alt += home.alt_amsl_m if home is not None else origin.alt_amsl_m
        if not valid_position(msg.lat_int * 1e-7, msg.lon_int * 1e-7, alt):
            where = f"{msg.lat_int}, {msg.lon_int}"
            raise InvalidSetpointError(f"SET_POSITION_TARGET_GLOBAL_INT: {where}")
        position = geodetic_to_ned(msg.lat_int * 1e-7, msg.lon_int * 1e-7, alt, origin)
    if mask & IGNORE_VELOCITY != IGNORE_VELOCITY:
        velocity = np.array([msg.vx, msg.vy, msg.vz], dtype=float)
    yaw = None if mask & IGNORE_YAW else float(msg.yaw)
    yaw_rate = None if mask & IGNORE_YAW_RATE else float(msg.yaw_rate)
    return OffboardSetpoint(t.time_s, position, velocity, yaw, yaw_rate=yaw_rate)


def attitude(
    msg, t: VehicleTopics, previous: OffboardSetpoint | None = None, hover_thrust: float = 0.5
) -> OffboardSetpoint:
    """``previous`` is the latest setpoint before this one (its thrust stands in for an
    ignored one), ``hover_thrust`` the thrust (0..1) that holds a hover."""
    _check("SET_ATTITUDE_TARGET", *msg.q, msg.thrust)
    _check("SET_ATTITUDE_TARGET", msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
    mask = int(msg.type_mask)
    thrust = float(msg.thrust)
    if mask & IGNORE_THRUST or not math.isfinite(thrust):
        thrust = previous.thrust if previous is not None and previous.is_attitude else None
        thrust = hover_thrust if thrust is None else thrust
    thrust = min(max(thrust, 0.0), 1.0)
    if not mask & IGNORE_ATTITUDE:
        q = np.array(msg.q, dtype=float)
        norm = float(np.linalg.norm(q))
        if math.isfinite(norm) and norm > 0.5:
            return OffboardSetpoint(t.time_s, attitude=euler_from_quat(q / norm), thrust=thrust)
    rates = np.array([msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate], dtype=float)
    rates[[bool(mask & (1 << i)) for i in range(3)]] = 0.0
    rates[~np.isfinite(rates)] = 0.0
    rates = np.clip(rates, -MAX_BODY_RATES, MAX_BODY_RATES)
    return OffboardSetpoint(t.time_s, body_rates=rates, thrust=thrust)


DECODERS = {
    "SET_POSITION_TARGET_LOCAL_NED": local_ned,
    "SET_POSITION_TARGET_GLOBAL_INT": global_int,
    "SET_ATTITUDE_TARGET": attitude,
}
