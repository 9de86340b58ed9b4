"""Telemetry: one builder per MAVLink message, and the per-link stream table.

Each builder turns the records the flight stack publishes (``VehicleTopics``) into one
message, converting at this edge only: degrees, degE7, millimetres, centimetres per second,
centidegrees. Streams run on simulated time (their rates are PX4's, per link profile); the
profile's default rates are also capped in wall-clock rate at ``WALL_RATE_CAP_HZ`` so that a
client is not flooded when the simulation runs many times faster than real time. A rate a
client sets with SET_MESSAGE_INTERVAL holds in the vehicle's time, as in PX4 SITL's
lockstep, up to the MAVLink task's rate (``StreamTable.shortest_interval_s`` says how fast
it must run) and up to speed factor ``REQUESTED_WALL_FACTOR``, beyond which it is capped at
that many times its rate per wall second. Commands, ACKs and parameters never pass through
here and are never capped.
"""

from __future__ import annotations

import hashlib
import math
import platform
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from autopilot.services.vehicle_link import SoftwareVersion, VehicleTopics
from common.atmosphere import isa_temperature_c
from common.flight_mode import FlightMode
from common.records import MissionResult, SensorReadings, VehicleStatus
from common.rotation import quat_from_euler, rotate_to_body

#: Most messages of one stream per wall-clock second on one link.
WALL_RATE_CAP_HZ = 50.0
#: The shortest wall interval between two messages of a stream: a fifth under the cap's
#: period, since the MAVLink task's wall times jitter about it (at exactly the period, a
#: 50 Hz stream at speed factor 1 lost every other message).
MIN_WALL_INTERVAL_S = 0.8 / WALL_RATE_CAP_HZ
#: A rate a client asks for holds in the vehicle's time up to this speed factor; beyond it
#: the stream is capped at this many times its rate per wall second (``WALL_RATE_CAP_HZ`` at
#: least, so that MAVSDK's own 1 Hz requests cost no more than the default streams).
REQUESTED_WALL_FACTOR = 20.0
#: The wall seconds of messages a requested stream may send at once: a MAVLink task faster
#: than 50 Hz runs its ticks of one pacing period back to back.
REQUESTED_WALL_BURST_S = 0.25

#: What SYS_STATUS reports as present and enabled (plus the RC receiver while
#: MANUAL_CONTROL arrives).
SENSOR_BITS = {
    "gyro": mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO,
    "accel": mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
    "mag": mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG,
    "baro": mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
    "gps": mavlink.MAV_SYS_STATUS_SENSOR_GPS,
    "attitude": mavlink.MAV_SYS_STATUS_AHRS,
    "battery": mavlink.MAV_SYS_STATUS_SENSOR_BATTERY,
}
PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK
SENSORS_PRESENT = sum(SENSOR_BITS.values()) | PREARM

#: PX4 v1.15.0, release build: major.minor.patch.type bytes.
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)

_UINT16_UNKNOWN = 65535
_INT16_MAX = 32767


def base_mode(status: VehicleStatus) -> int:
    """HEARTBEAT.base_mode as PX4 fills it for the current mode and arming state."""
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    mode = status.nav_state
    if status.armed:
        flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if mode.is_auto:
        flags |= (
            mavlink.MAV_MODE_FLAG_AUTO_ENABLED
            | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
            | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        )
    elif mode is FlightMode.OFFBOARD:
        flags |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    elif mode.is_manual_input:
        flags |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if mode is not FlightMode.ACRO and mode is not FlightMode.MANUAL:
            flags |= mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    return flags


def _boot_ms(t: VehicleTopics) -> int:
    return int(t.time_s * 1000.0)


def _us(t: VehicleTopics) -> int:
    return int(t.time_s * 1e6)


def _home_alt(t: VehicleTopics) -> float:
    """Home altitude (m AMSL), the origin's until home is set."""
    home = t.home_position
    return home.alt_amsl_m if home is not None else t.origin.alt_amsl_m


# -- builders: (mav, topics) -> message ------------------------------------------------------


def heartbeat(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    status = t.vehicle_status
    return mav.heartbeat_encode(
        mavlink.MAV_TYPE_QUADROTOR,
        mavlink.MAV_AUTOPILOT_PX4,
        base_mode(status),
        status.nav_state.custom_mode,
        int(status.system_status),  # MAV_STATE: standby, active, critical, emergency, ...
    )


def sys_status(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    status = t.vehicle_status
    health = status.health
    bits = sum(bit for name, bit in SENSOR_BITS.items() if getattr(health, name))
    if not health.failures():
        bits |= PREARM
    # Health bits mean "no error": the geofence bit is clear only while it is breached
    # (MAVProxy's fence module announces a breach when it is clear).
    present = SENSORS_PRESENT
    if status.fence_enabled:
        present |= mavlink.MAV_SYS_STATUS_GEOFENCE
    if not status.fence_breach:
        bits |= mavlink.MAV_SYS_STATUS_GEOFENCE
    if status.rc_available:
        present |= mavlink.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
        bits |= mavlink.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    b = t.battery_status
    return mav.sys_status_encode(
        present,
        present,
        bits,
        300,  # load, per mille
        int(b.voltage_v * 1000),
        int(b.current_a * 100),
        int(round(b.remaining * 100)),
        0,
        0,
        0,
        0,
        0,
        0,
    )


def _heading_cdeg(yaw: float) -> int:
    return int(round(math.degrees(yaw) % 360.0 * 100)) % 36000


def global_position_int(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    g = t.vehicle_global_position
    vel = t.vehicle_local_position.velocity_ned
    return mav.global_position_int_encode(
        _boot_ms(t),
        int(round(g.lat_deg * 1e7)),
        int(round(g.lon_deg * 1e7)),
        int(round(g.alt_amsl_m * 1000)),
        int(round((g.alt_amsl_m - _home_alt(t)) * 1000)),
        int(round(vel[0] * 100)),
        int(round(vel[1] * 100)),
        int(round(vel[2] * 100)),
        _heading_cdeg(float(t.vehicle_attitude.euler[2])),
    )


def local_position_ned(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    local = t.vehicle_local_position
    p, vel = local.position_ned, local.velocity_ned
    return mav.local_position_ned_encode(_boot_ms(t), *map(float, p), *map(float, vel))


def attitude(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    att = t.vehicle_attitude
    return mav.attitude_encode(_boot_ms(t), *map(float, att.euler), *map(float, att.rates))


def attitude_quaternion(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    att = t.vehicle_attitude
    return mav.attitude_quaternion_encode(
        _boot_ms(t), *map(float, att.quaternion), *map(float, att.rates), [0.0, 0.0, 0.0, 0.0]
    )


def gps_raw_int(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    gps = t.vehicle_gps_position
    t_us = _us(t)
    if gps is None:
        return mav.gps_raw_int_encode(t_us, 0, 0, 0, 0, _UINT16_UNKNOWN, _UINT16_UNKNOWN,
                                      _UINT16_UNKNOWN, _UINT16_UNKNOWN, 0)  # fmt: skip
    vel = gps.vel_ned[0]
    ground_speed = float(np.hypot(vel[0], vel[1]))
    cog = _heading_cdeg(math.atan2(vel[1], vel[0])) if ground_speed > 0.2 else _UINT16_UNKNOWN
    alt_mm = int(round(float(gps.alt_amsl_m[0]) * 1000))
    return mav.gps_raw_int_encode(
        t_us,
        int(gps.fix_type[0]),
        int(round(float(gps.lat_deg[0]) * 1e7)),
        int(round(float(gps.lon_deg[0]) * 1e7)),
        alt_mm,
        int(round(float(gps.eph_m[0]) * 100)),
        int(round(float(gps.epv_m[0]) * 100)),
        int(round(ground_speed * 100)),
        cog,
        int(gps.satellites_visible[0]),
        alt_ellipsoid=alt_mm,
        h_acc=int(round(float(gps.eph_m[0]) * 1000)),
        v_acc=int(round(float(gps.epv_m[0]) * 1000)),
        vel_acc=300,
    )


def home_position(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message | None:
    h = t.home_position
    if h is None:
        return None
    x = h.position_ned
    return mav.home_position_encode(
        int(round(h.lat_deg * 1e7)),
        int(round(h.lon_deg * 1e7)),
        int(round(h.alt_amsl_m * 1000)),
        float(x[0]),
        float(x[1]),
        float(x[2]),
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
        time_usec=_us(t),
    )


def extended_sys_state(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    landed = int(t.vehicle_status.landed_state)
    return mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)


def battery_status(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    b = t.battery_status
    cells = [int(c * 1000) for c in b.cell_voltages_v][:10]
    cells += [_UINT16_UNKNOWN] * (10 - len(cells))
    return mav.battery_status_encode(
        0,
        mavlink.MAV_BATTERY_FUNCTION_ALL,
        mavlink.MAV_BATTERY_TYPE_LIPO,
        _INT16_MAX,
        cells,
        int(b.current_a * 100),
        int(b.consumed_mah),
        -1,
        int(round(b.remaining * 100)),
    )


def vfr_hud(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    vel = t.vehicle_local_position.velocity_ned
    speed = float(np.hypot(vel[0], vel[1]))
    heading = int(round(math.degrees(float(t.vehicle_attitude.euler[2])) % 360.0)) % 360
    throttle = float(np.mean(t.actuator_motors.control))
    alt = t.vehicle_global_position.alt_amsl_m
    return mav.vfr_hud_encode(
        speed, speed, heading, int(round(throttle * 100)), alt, -float(vel[2])
    )


def altitude(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    alt = t.vehicle_global_position.alt_amsl_m
    local = t.vehicle_local_position
    down = float(local.position_ned[2])
    above_ground = local.ground_down_m - down
    return mav.altitude_encode(
        _us(t), alt, alt, -down, alt - _home_alt(t), math.nan, max(above_ground, 0.0)
    )


def hil_state_quaternion(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    """Ground truth (PX4 SITL sends it on request; MAVSDK's ``ground_truth()``)."""
    s = t.ground_truth
    vel = s.velocity_ned
    return mav.hil_state_quaternion_encode(
        _us(t),
        [float(x) for x in s.quaternion],
        *map(float, s.rates),
        int(round(s.lat_deg * 1e7)),
        int(round(s.lon_deg * 1e7)),
        int(round(s.alt_amsl_m * 1000)),
        *(int(round(float(x) * 100)) for x in vel),
        int(round(float(np.hypot(vel[0], vel[1])) * 100)),
        int(round(float(np.hypot(vel[0], vel[1])) * 100)),
        0,
        0,
        0,
    )


#: HIGHRES_IMU.fields_updated: accelerometer, gyroscope, magnetometer, absolute
#: pressure, pressure altitude and temperature (bits 0-9, 11, 12).
_HIGHRES_FIELDS = 0x1BFF
_G = 9.80665


def _temperature_c(r: SensorReadings) -> float:
    """Air (and sensor) temperature, degC: ISA at the barometer's altitude."""
    return float(isa_temperature_c(np.array(r.pressure_alt_m)))


def highres_imu(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    """The latest IMU, magnetometer and barometer readings in SI units (MAVSDK's
    ``telemetry.imu()``): specific force m/s^2 and rates rad/s (FRD), field gauss,
    pressure hPa, pressure altitude m."""
    r = t.sensor_readings
    return mav.highres_imu_encode(
        _us(t),
        *map(float, r.accel),
        *map(float, r.gyro),
        *map(float, r.mag),
        r.pressure_pa / 100.0,
        0.0,
        r.pressure_alt_m,
        _temperature_c(r),
        _HIGHRES_FIELDS,
    )


def scaled_imu(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    """The same readings scaled as SCALED_IMU: mG, mrad/s, mgauss, cdegC."""
    r = t.sensor_readings
    return mav.scaled_imu_encode(
        _boot_ms(t),
        *(_clamp_int16(a / _G * 1000.0) for a in r.accel),
        *(_clamp_int16(w * 1000.0) for w in r.gyro),
        *(_clamp_int16(m * 1000.0) for m in r.mag),
        _clamp_int16(_temperature_c(r) * 100.0),
    )


def scaled_pressure(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    """Barometer: absolute pressure hPa, no differential sensor, temperature cdegC."""
    r = t.sensor_readings
    return mav.scaled_pressure_encode(
        _boot_ms(t), r.pressure_pa / 100.0, 0.0, _clamp_int16(_temperature_c(r) * 100.0)
    )


def raw_imu(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    """RAW_IMU, which PX4 does not send (MAVSDK's ``telemetry.raw_imu()`` subscribes to
    it): the same readings in the units ArduPilot sends it in, SCALED_IMU's (mG, mrad/s,
    mgauss, cdegC), which MAVSDK hands on unconverted."""
    r = t.sensor_readings
    return mav.raw_imu_encode(
        _us(t),
        *(_clamp_int16(a / _G * 1000.0) for a in r.accel),
        *(_clamp_int16(w * 1000.0) for w in r.gyro),
        *(_clamp_int16(m * 1000.0) for m in r.mag),
        id=0,
        temperature=_clamp_int16(_temperature_c(r) * 100.0),
    )


def wind_cov(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    """WIND_COV (MAVSDK's ``telemetry.wind()``) from the wind at the vehicle: PX4 sends its
    estimator's estimate; this vehicle sends the simulated world's wind itself (ground
    truth, m/s NED), the gusts' standard deviation as its variability (m/s) and no
    accuracy error (0), at the vehicle's altitude (m AMSL)."""
    w = t.wind
    std = w.gust_std_ned
    return mav.wind_cov_encode(
        _us(t),
        *map(float, w.velocity_ned),
        float(math.hypot(std[0], std[1])),
        float(std[2]),
        t.vehicle_global_position.alt_amsl_m,
        0.0,
        0.0,
    )


def _cm(m: float) -> int:
    return int(max(0.0, min(round(m * 100.0), 65535.0)))


def distance_sensor(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    """DISTANCE_SENSOR of the downward rangefinder, filled as PX4's stream fills it:
    distances in cm, a laser, id 0, facing down (PITCH_270), noise variance in cm^2, one
    ray (no field of view), orientation quaternion unused (zeros)."""
    d = t.distance_sensor
    return mav.distance_sensor_encode(
        int(d.time_s * 1000.0),
        _cm(d.min_distance_m),
        _cm(d.max_distance_m),
        _cm(d.current_distance_m),
        mavlink.MAV_DISTANCE_SENSOR_LASER,
        0,
        d.orientation,
        int(max(0.0, min(round(d.variance_m2 * 1e4), 255.0))),
        horizontal_fov=0.0,
        vertical_fov=0.0,
        quaternion=[0.0, 0.0, 0.0, 0.0],
        # As PX4 maps it: MAVLink's 0 means unknown, so no return goes out as 1 (invalid).
        signal_quality=max(int(d.signal_quality), 1),
    )


def gps_global_origin(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message | None:
    """GPS_GLOBAL_ORIGIN: the geodetic point of the estimator's local NED origin (degE7,
    mm AMSL), once the position estimate is valid (None before, as PX4 sends it only
    with a global reference)."""
    if not t.vehicle_local_position.position_valid:
        return None
    o = t.origin
    return mav.gps_global_origin_encode(
        int(round(o.lat_deg * 1e7)),
        int(round(o.lon_deg * 1e7)),
        int(round(o.alt_amsl_m * 1000.0)),
        time_usec=_us(t),
    )


def odometry(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    """The estimate as PX4 sends it: position in local NED, attitude, velocity and rates
    in the body frame (FRD); covariances unknown (NaN)."""
    att, local = t.vehicle_attitude, t.vehicle_local_position
    q = att.quaternion
    vel_body = rotate_to_body(q[None, :], local.velocity_ned[None, :])[0]
    unknown = [math.nan] + [0.0] * 20
    return mav.odometry_encode(
        _us(t),
        mavlink.MAV_FRAME_LOCAL_NED,
        mavlink.MAV_FRAME_BODY_FRD,
        *map(float, local.position_ned),
        [float(x) for x in q],
        *map(float, vel_body),
        *map(float, att.rates),
        unknown,
        unknown,
        0,
        mavlink.MAV_ESTIMATOR_TYPE_GPS_INS,
        100 if local.position_valid else 0,
    )


#: ATTITUDE_TARGET.type_mask: body rates not given (PX4 sends the attitude and thrust).
_ATTITUDE_ONLY = (
    mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
)


def attitude_target(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message | None:
    """What the attitude loops fly (QGC plots it against ATTITUDE); None on the ground."""
    sp = t.vehicle_attitude_setpoint
    if sp is None:
        return None
    q = quat_from_euler(*(np.array([a]) for a in sp.euler))[0]
    return mav.attitude_target_encode(
        _boot_ms(t), _ATTITUDE_ONLY, [float(x) for x in q], 0.0, 0.0, 0.0, sp.thrust
    )


#: POSITION_TARGET_LOCAL_NED.type_mask: position, velocity, acceleration and yaw given,
#: yaw rate not.
_POSITION_TARGET = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE


def position_target_local_ned(
    mav: mavlink.MAVLink, t: VehicleTopics
) -> mavlink.MAVLink_message | None:
    """The setpoint the position loop tracks (local NED); None on the ground."""
    sp = t.trajectory_setpoint
    if sp is None:
        return None
    accel = sp.accel_ne if sp.accel_ne is not None else (0.0, 0.0)
    return mav.position_target_local_ned_encode(
        _boot_ms(t),
        mavlink.MAV_FRAME_LOCAL_NED,
        _POSITION_TARGET,
        *map(float, sp.position_ned),
        float(sp.velocity_ne[0]),
        float(sp.velocity_ne[1]),
        float(sp.velocity_down),
        float(accel[0]),
        float(accel[1]),
        float(sp.accel_down),
        float(sp.yaw),
        0.0,
    )


#: Motor PWM (us): disarmed, and the range the thrust fraction maps onto (PX4's defaults).
PWM_DISARMED, PWM_MIN, PWM_MAX = 900, 1000, 2000


def servo_output_raw(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    """The four motor outputs as PWM: the rotors' commanded thrust fractions mapped onto
    PWM_MIN..PWM_MAX while armed (rotor order of the airframe), PWM_DISARMED otherwise."""
    if t.vehicle_status.armed:
        outputs = t.actuator_motors.control
        pwm = [int(round(PWM_MIN + (PWM_MAX - PWM_MIN) * float(f))) for f in outputs]
    else:
        pwm = [PWM_DISARMED] * 4
    return mav.servo_output_raw_encode(_us(t) & 0xFFFFFFFF, 0, *pwm, 0, 0, 0, 0)


def rc_channels(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message | None:
    """MANUAL_CONTROL's sticks as four RC channels (roll, pitch, throttle, yaw; us), while
    they arrive (None otherwise), signal strength unknown (255)."""
    sticks = t.manual_control_setpoint
    if sticks is None:
        return None
    us = lambda x: int(round(1500 + 500 * max(-1.0, min(1.0, x))))  # noqa: E731
    channels = [us(sticks.y), us(sticks.x), us(2.0 * sticks.z - 1.0), us(sticks.r)]
    return mav.rc_channels_encode(_boot_ms(t), 4, *channels, *([_UINT16_UNKNOWN] * 14), 255)


def actuator_output_status(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    """The four rotors' commanded thrust fractions (0..1, airframe rotor order), all zero
    while disarmed (MAVSDK's ``telemetry.actuator_output_status()``)."""
    armed = t.vehicle_status.armed
    outputs = [float(f) for f in t.actuator_motors.control] if armed else [0.0] * 4
    return mav.actuator_output_status_encode(_us(t), 0b1111, outputs + [0.0] * 28)


def flight_information(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    """As PX4 fills it: arming and takeoff times in us since boot (the fields say UTC;
    MAVSDK reads them as since boot), 0 before they happen; the flight's number this boot
    as its id."""
    status = t.vehicle_status
    us = lambda s: 0 if s is None else int(s * 1e6)  # noqa: E731
    return mav.flight_information_encode(
        _boot_ms(t), us(status.arming_time_s), us(status.takeoff_time_s), status.flight_count
    )


def _clamp_int16(x: float) -> int:
    return int(max(-_INT16_MAX, min(_INT16_MAX, round(float(x)))))


def fence_status(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message | None:
    """FENCE_STATUS, once a fence or a fence limit exists (none before)."""
    s = t.vehicle_status
    if not (s.fence_enabled or s.fence_breach_count):
        return None
    return mav.fence_status_encode(
        int(bool(s.fence_breach)),
        min(s.fence_breach_count, 65535),
        int(s.fence_breach),
        int(s.fence_breach_time_s * 1000),
        mavlink.FENCE_MITIGATE_NONE,
    )


def mission_current(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message:
    return mission_current_of(mav, t.mission_result)


def mission_current_of(mav: mavlink.MAVLink, m: MissionResult) -> mavlink.MAVLink_message:
    """MISSION_CURRENT of the mission state ``m``."""
    # After the last item PX4 keeps reporting the last one (with state COMPLETE).
    # mission_mode: 1 in a mode that flies the mission, 2 suspended (any other mode).
    mission_mode = 1 if m.in_mission_mode else 2
    return mav.mission_current_encode(
        min(m.current, max(m.total - 1, 0)), m.total, m.state, mission_mode
    )


def system_time(mav: mavlink.MAVLink, t: VehicleTopics, unix_start_s: float):
    return mav.system_time_encode(int((unix_start_s + t.time_s) * 1e6), _boot_ms(t))


#: AUTOPILOT_VERSION's flight, middleware and OS custom versions, 8 bytes each.
CustomVersions = tuple[list[int], list[int], list[int]]
#: Of the firmware's git hash PX4 sends the first 5 bytes (10 hex digits); the low 3 bytes
#: of the flight custom version carry the vendor version (none here: 0).
_GIT_BYTES_SENT = 0xFFFFFFFFFF000000


def _hash_binary(hex_digest: str) -> int:
    """The first 16 hex digits of a hash as the uint64 PX4's version header makes of them."""
    return int(hex_digest[:16], 16)


def custom_versions(software: SoftwareVersion) -> CustomVersions:
    """The custom versions as PX4 fills them (``send_autopilot_capabilities``): a git hash
    as a little-endian uint64, which MAVSDK's ``info.get_version()`` shows back as hex.

    The firmware's hash is its source's git commit, or (not run from a checkout) a SHA-1 of
    the package's name and version; the OS's, which PX4 takes from NuttX's git (0 in SITL),
    is a SHA-1 of the name of the OS the vehicle runs on (its name alone, so that a flight
    replayed on another machine sends the same).
    """
    try:
        firmware = _hash_binary(software.git_hash)
    except ValueError:  # no commit known
        package = f"{software.name} {software.version}".encode()
        firmware = _hash_binary(hashlib.sha1(package).hexdigest())
    system = platform.system().encode()
    os_version = _hash_binary(hashlib.sha1(system).hexdigest())
    sent = (firmware & _GIT_BYTES_SENT).to_bytes(8, "little")
    return list(sent), list(sent), list(os_version.to_bytes(8, "little"))


def autopilot_version(
    mav: mavlink.MAVLink, sysid: int, versions: CustomVersions
) -> mavlink.MAVLink_message:
    flight, middleware, os_version = versions
    return mav.autopilot_version_encode(
        CAPABILITIES,
        FLIGHT_SW_VERSION,
        0,
        0,
        0,
        flight,
        middleware,
        os_version,
        0,
        0,
        0x5049444100000000 + sysid,  # "PIDA" + system id
    )


def landing_target(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message | None:
    """The vision approach's latest target fix (None without a fresh one): direction off
    the camera axis and box size (rad), range (m), and the target in local NED (m)."""
    r = t.landing_target
    if r is None:
        return None
    x, y, z = (float(c) for c in r.position_ned)
    return mav.landing_target_encode(
        int(r.time_s * 1e6),
        0,
        mavlink.MAV_FRAME_LOCAL_NED,
        r.angle_x,
        r.angle_y,
        r.range_m,
        r.size_x,
        r.size_y,
        x,
        y,
        z,
        [1.0, 0.0, 0.0, 0.0],
        mavlink.LANDING_TARGET_TYPE_VISION_OTHER,
        1,
    )


def orbit_execution_status(
    mav: mavlink.MAVLink, t: VehicleTopics
) -> mavlink.MAVLink_message | None:
    """ORBIT_EXECUTION_STATUS while orbiting (None otherwise): signed radius (m, positive
    clockwise), centre latitude/longitude (degE7, frame GLOBAL) and altitude AMSL (m)."""
    orbit = t.orbit_status
    if orbit is None:
        return None
    return mav.orbit_execution_status_encode(
        _us(t),
        orbit.radius_m,
        mavlink.MAV_FRAME_GLOBAL,
        int(round(orbit.lat_deg * 1e7)),
        int(round(orbit.lon_deg * 1e7)),
        orbit.alt_amsl_m,
    )


#: NAMED_VALUE_INT ``APPR_STATE`` values, one per approach state.
APPROACH_STATE_CODES = {"searching": 0, "closing": 1, "holding": 2, "failed": 3}


def approach_state(mav: mavlink.MAVLink, t: VehicleTopics) -> mavlink.MAVLink_message | None:
    """NAMED_VALUE_INT ``APPR_STATE`` while an approach is engaged (None otherwise): its
    state as ``APPROACH_STATE_CODES``, so a ground station that joins late still knows it."""
    state = t.approach_state
    if state is None:
        return None
    return mav.named_value_int_encode(_boot_ms(t), b"APPR_STATE", APPROACH_STATE_CODES[state])


# -- streams ---------------------------------------------------------------------------------

Builder = Callable[[mavlink.MAVLink, VehicleTopics], "mavlink.MAVLink_message | None"]

#: Message id -> (name, builder) of every message a stream can carry.
STREAMABLE: dict[int, tuple[str, Builder]] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: ("HEARTBEAT", heartbeat),
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: ("SYS_STATUS", sys_status),
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: ("EXTENDED_SYS_STATE", extended_sys_state),
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: ("GLOBAL_POSITION_INT", global_position_int),
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: ("LOCAL_POSITION_NED", local_position_ned),
    mavlink.MAVLINK_MSG_ID_ATTITUDE: ("ATTITUDE", attitude),
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: ("ATTITUDE_QUATERNION", attitude_quaternion),
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: ("GPS_RAW_INT", gps_raw_int),
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: ("HOME_POSITION", home_position),
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: ("BATTERY_STATUS", battery_status),
    mavlink.MAVLINK_MSG_ID_VFR_HUD: ("VFR_HUD", vfr_hud),
    mavlink.MAVLINK_MSG_ID_ALTITUDE: ("ALTITUDE", altitude),
    mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: ("HIL_STATE_QUATERNION", hil_state_quaternion),
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: ("MISSION_CURRENT", mission_current),
    mavlink.MAVLINK_MSG_ID_FENCE_STATUS: ("FENCE_STATUS", fence_status),
    mavlink.MAVLINK_MSG_ID_LANDING_TARGET: ("LANDING_TARGET", landing_target),
    mavlink.MAVLINK_MSG_ID_NAMED_VALUE_INT: ("NAMED_VALUE_INT", approach_state),
    mavlink.MAVLINK_MSG_ID_ORBIT_EXECUTION_STATUS: (
        "ORBIT_EXECUTION_STATUS",
        orbit_execution_status,
    ),
    mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: ("HIGHRES_IMU", highres_imu),
    mavlink.MAVLINK_MSG_ID_SCALED_IMU: ("SCALED_IMU", scaled_imu),
    mavlink.MAVLINK_MSG_ID_RAW_IMU: ("RAW_IMU", raw_imu),
    mavlink.MAVLINK_MSG_ID_WIND_COV: ("WIND_COV", wind_cov),
    mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR: ("DISTANCE_SENSOR", distance_sensor),
    mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: ("GPS_GLOBAL_ORIGIN", gps_global_origin),
    mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE: ("SCALED_PRESSURE", scaled_pressure),
    mavlink.MAVLINK_MSG_ID_ODOMETRY: ("ODOMETRY", odometry),
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: ("ATTITUDE_TARGET", attitude_target),
    mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: (
        "POSITION_TARGET_LOCAL_NED",
        position_target_local_ned,
    ),
    mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: ("SERVO_OUTPUT_RAW", servo_output_raw),
    mavlink.MAVLINK_MSG_ID_RC_CHANNELS: ("RC_CHANNELS", rc_channels),
    mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: (
        "ACTUATOR_OUTPUT_STATUS",
        actuator_output_status,
    ),
    mavlink.MAVLINK_MSG_ID_FLIGHT_INFORMATION: ("FLIGHT_INFORMATION", flight_information),
}

#: Default rates (Hz, simulated time) of the two PX4 link profiles.
ONBOARD_RATES = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 5.0,
    "EXTENDED_SYS_STATE": 5.0,
    "GLOBAL_POSITION_INT": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "ATTITUDE": 50.0,
    "ATTITUDE_QUATERNION": 50.0,
    "GPS_RAW_INT": 5.0,
    "HOME_POSITION": 0.5,
    "BATTERY_STATUS": 0.5,
    "VFR_HUD": 10.0,
    "ALTITUDE": 10.0,
    "SYSTEM_TIME": 1.0,
    "MISSION_CURRENT": 1.0,
    "LANDING_TARGET": 10.0,
    "NAMED_VALUE_INT": 2.0,
    "ORBIT_EXECUTION_STATUS": 2.0,
    # PX4's onboard profile has HIGHRES_IMU at 50 Hz, ODOMETRY at 30; these are enough for
    # MAVSDK's subscriptions and cheaper for the vehicle's loop.
    "HIGHRES_IMU": 20.0,
    "SCALED_PRESSURE": 1.0,
    "ODOMETRY": 10.0,
    "ATTITUDE_TARGET": 10.0,
    "POSITION_TARGET_LOCAL_NED": 10.0,
    "SERVO_OUTPUT_RAW": 10.0,
    "RC_CHANNELS": 20.0,
    "ACTUATOR_OUTPUT_STATUS": 5.0,
    "DISTANCE_SENSOR": 10.0,
    "WIND_COV": 10.0,
}
NORMAL_RATES = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 1.0,
    "GLOBAL_POSITION_INT": 5.0,
    "LOCAL_POSITION_NED": 1.0,
    "ATTITUDE": 15.0,
    "ATTITUDE_QUATERNION": 5.0,
    "GPS_RAW_INT": 1.0,
    "HOME_POSITION": 0.5,
    "BATTERY_STATUS": 0.5,
    "VFR_HUD": 4.0,
    "ALTITUDE": 1.0,
    "SYSTEM_TIME": 1.0,
    "MISSION_CURRENT": 1.0,
    "LANDING_TARGET": 10.0,
    "NAMED_VALUE_INT": 2.0,
    "ORBIT_EXECUTION_STATUS": 2.0,
    "ATTITUDE_TARGET": 2.0,
    "POSITION_TARGET_LOCAL_NED": 1.0,
    "SERVO_OUTPUT_RAW": 1.0,
    "RC_CHANNELS": 5.0,
    "SCALED_PRESSURE": 1.0,
    "DISTANCE_SENSOR": 0.5,
    "WIND_COV": 0.5,
}

NAME_TO_ID = {name: msg_id for msg_id, (name, _) in STREAMABLE.items()}
NAME_TO_ID["SYSTEM_TIME"] = mavlink.MAVLINK_MSG_ID_SYSTEM_TIME


@dataclass
class Stream:
    """One periodic message on one link: interval in simulated time, and the wall-clock cap
    unless a client set the interval (``requested``)."""

    name: str
    default_interval_s: float | None
    interval_s: float | None
    next_sim_s: float = 0.0
    last_wall_s: float = -math.inf
    requested: bool = False
    #: A requested stream's cap: messages per wall second, and those it may send now.
    wall_rate_hz: float = 0.0
    wall_tokens: float = 0.0

    def ask(self, interval_s: float) -> None:
        """A client set ``interval_s``: it holds in the vehicle's time, with the wall cap of
        ``REQUESTED_WALL_FACTOR``."""
        self.interval_s = interval_s
        self.requested = True
        self.wall_rate_hz = max(WALL_RATE_CAP_HZ, REQUESTED_WALL_FACTOR / interval_s)
        self.wall_tokens = self.wall_rate_hz * REQUESTED_WALL_BURST_S

    def wall_token(self, wall_s: float) -> bool:
        """Whether the requested stream may send at ``wall_s`` (a token bucket: bursts of
        the ticks of one pacing period pass, a sustained rate above the cap does not)."""
        burst = self.wall_rate_hz * REQUESTED_WALL_BURST_S
        tokens = min(burst, self.wall_tokens + (wall_s - self.last_wall_s) * self.wall_rate_hz)
        self.last_wall_s = wall_s
        if tokens < 1.0:
            self.wall_tokens = tokens
            return False
        self.wall_tokens = tokens - 1.0
        return True

    def due(self, sim_s: float, wall_s: float) -> bool:
        if self.interval_s is None or sim_s < self.next_sim_s:
            return False
        # Skip, rather than burst, intervals that passed while the wall cap held it back.
        self.next_sim_s += self.interval_s
        if self.next_sim_s <= sim_s:
            self.next_sim_s = sim_s + self.interval_s
        if self.requested:
            return self.wall_token(wall_s)
        if wall_s - self.last_wall_s < MIN_WALL_INTERVAL_S:
            return False
        self.last_wall_s = wall_s
        return True


class StreamTable:
    """The streams of one link, with SET_MESSAGE_INTERVAL semantics.

    A stream is sent at most once per MAVLink tick; a stream whose interval is shorter than
    the tick's period keeps its rate on average when the ticks come faster than it
    (``shortest_interval_s``: what the MAVLink task's rate must follow).
    """

    def __init__(self, rates_hz: dict[str, float]) -> None:
        self.streams: dict[str, Stream] = {}
        for name in NAME_TO_ID:
            hz = rates_hz.get(name)
            interval = 1.0 / hz if hz else None
            self.streams[name] = Stream(name, interval, interval)
        self._earliest_s = 0.0  # no stream is due before this simulated time
        self._arrange()

    def _arrange(self) -> None:
        """The streams that are on, those at the profile's rates (capped on the wall clock)
        apart from those a client asked for; the shortest interval of any of them."""
        on = [s for s in self.streams.values() if s.interval_s is not None]
        self._capped = [s for s in on if not s.requested]
        self._asked = [s for s in on if s.requested]
        #: The shortest interval of any stream that is on (s of simulated time).
        self.shortest_interval_s = min((s.interval_s for s in on), default=math.inf)

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """0 = default rate, -1 = off, otherwise microseconds; False if not streamable."""
        name = next((n for n, i in NAME_TO_ID.items() if i == msg_id), None)
        if name is None:
            return False
        s = self.streams[name]
        s.requested = False
        if interval_us == 0 or not math.isfinite(interval_us):
            s.interval_s = s.default_interval_s
        elif interval_us < 0:
            s.interval_s = None
        else:
            s.ask(interval_us * 1e-6)
        s.next_sim_s = self._earliest_s = 0.0
        self._arrange()
        return True

    def heartbeat_due(self, sim_s: float, wall_s: float) -> bool:
        """Whether the HEARTBEAT stream is due (alone: the other streams wait, and resume
        without a burst, ``Stream.due``)."""
        if self._earliest_s > 0.0:
            self._earliest_s = 0.0  # the other streams' times are stale from here on
        return self.streams["HEARTBEAT"].due(sim_s, wall_s)

    def due(self, sim_s: float, wall_s: float) -> list[str]:
        """Names of the streams to send now (``Stream.due`` of each, written out inline
        since this runs at the MAVLink task's rate)."""
        if sim_s < self._earliest_s:
            return []
        names = []
        earliest = math.inf
        min_wall_interval = MIN_WALL_INTERVAL_S
        for s in self._capped:
            if sim_s >= s.next_sim_s:
                interval = s.interval_s
                next_sim_s = s.next_sim_s + interval
                if next_sim_s <= sim_s:
                    next_sim_s = sim_s + interval
                s.next_sim_s = next_sim_s
                if not wall_s - s.last_wall_s < min_wall_interval:
                    s.last_wall_s = wall_s
                    names.append(s.name)
            if s.next_sim_s < earliest:
                earliest = s.next_sim_s
        for s in self._asked:
            if sim_s >= s.next_sim_s:
                interval = s.interval_s
                next_sim_s = s.next_sim_s + interval
                if next_sim_s <= sim_s:
                    next_sim_s = sim_s + interval
                s.next_sim_s = next_sim_s
                if s.wall_token(wall_s):
                    names.append(s.name)
            if s.next_sim_s < earliest:
                earliest = s.next_sim_s
        self._earliest_s = earliest
        return names
