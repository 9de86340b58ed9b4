"""The logged topics' fields, built from a block of navigation-tick samples at once.

Each builder fills the PX4 fields of one topic (``autopilot.logging.logged_topics``) for
the rows ``idx`` of a ``SampleBlock`` (``autopilot.logging.flight_samples``), or from the
slow samples of that topic, with whole-column numpy operations: the cost is per block
(a few seconds of flight), not per sample. Timestamps are microseconds of simulated time
since boot, as PX4's ``hrt_absolute_time``. Frames: local NED about the origin, body FRD.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from autopilot.control.attitude_altitude import (
    CTL_FRACTIONS,
    CTL_MODE,
    CTL_RATE_MODE,
    CTL_RATES,
    CTL_SETPOINT,
    MODE_ALTITUDE,
    MODE_OFF,
    pida_status_of,
)
from autopilot.control.position import (
    SP_ACCEL_DOWN,
    SP_ACCEL_NE,
    SP_POSITION,
    SP_VELOCITY_DOWN,
    SP_VELOCITY_NE,
    SP_YAW,
)
from autopilot.estimation.complementary import (
    PACKED_ACCELERATION,
    PACKED_ALT_INIT,
    PACKED_EULER,
    PACKED_HEAD_INIT,
    PACKED_POSITION,
    PACKED_POSITION_INIT,
    PACKED_Q,
    PACKED_RATES,
    PACKED_T_BARO,
    PACKED_T_GPS,
    PACKED_TIME,
    PACKED_VELOCITY,
)
from autopilot.guidance.ppn import los_geometry
from autopilot.logging.flight_samples import (
    COL_CTL,
    COL_EST,
    COL_GAINS,
    COL_PIDA,
    COL_READINGS,
    COL_SP,
    COL_TIME,
    ROW_SIZE,
)
from common.geodesy import GeoPoint, ned_to_geodetic
from common.rotation import quat_from_euler, wrap_pi

#: ``sim.sensors`` readings rows: gyro, specific force, magnetometer, baro, GPS, GPS velocity.
_GYRO, _ACCEL, _GEO, _GPS_VEL = 0, 1, 4, 5
#: PX4's disarmed and minimum/maximum PWM (PWM_MAIN_DIS/MIN/MAX), for actuator_outputs.
PWM_DISARMED, PWM_MIN, PWM_MAX = 900.0, 1000.0, 2000.0
#: PX4's position_setpoint types.
SETPOINT_POSITION, SETPOINT_LOITER, SETPOINT_TAKEOFF, SETPOINT_LAND = 0, 2, 3, 4
#: vision_target.source of perception's ``TargetMeasurement.source``.
VISION_SOURCES = {"none": 0, "detector": 1, "tracker": 2, "coasting": 3}


@dataclass(frozen=True)
class LogContext:
    """What the builders need beside the samples: the local origin, the estimator's
    freshness limits (s), the GPS receiver's reported accuracy (m), fix type and
    satellites, the battery's cell count and capacity (mAh), the system id, and the
    waypoint acceptance radii (m) for the position setpoints."""

    origin: GeoPoint
    gps_timeout_s: float
    baro_timeout_s: float
    gps_eph_m: float
    gps_epv_m: float
    gps_fix_type: int
    gps_satellites: int
    battery_cells: int
    battery_capacity_mah: float
    sysid: int
    acceptance_radius_m: float
    altitude_acceptance_m: float


def float_columns(f: np.ndarray, first: str, count: int) -> np.ndarray:
    """A view (n, ``count``) of ``count`` consecutive float fields of the records ``f``,
    from field ``first`` on (they must all be float32, packed)."""
    root = f
    while isinstance(root.base, np.ndarray):
        root = root.base  # the records' own (contiguous) array
    start = f.__array_interface__["data"][0] - root.__array_interface__["data"][0]
    offset = start + f.dtype.fields[first][1]
    return np.ndarray((len(f), count), np.float32, buffer=root, offset=offset,
                      strides=(f.strides[0], 4))  # fmt: skip


class SampleBlock:
    """A block of navigation-tick rows (``flight_samples`` layout): ``first_tick`` the
    index of its first row since the log began, ``previous`` the row before it (None at
    the start), for rates of change."""

    def __init__(self, rows: np.ndarray, first_tick: int, previous: np.ndarray | None) -> None:
        n = len(rows)
        self.n = n
        self.first_tick = first_tick
        self.t = rows[:, COL_TIME]
        self.t_us = np.round(self.t * 1e6).astype(np.uint64)
        self.est = rows[:, COL_EST:COL_CTL]
        #: The time of the GPS fix fused last (s; NaN: none yet), the fix's own time.
        self.gps_time = self.est[:, PACKED_T_GPS]
        self.ctl = rows[:, COL_CTL:COL_PIDA]
        self.pida = rows[:, COL_PIDA:COL_GAINS].reshape(n, 4, 5)
        self.gains = rows[:, COL_GAINS:COL_READINGS].reshape(n, 4, 8)
        self.readings = rows[:, COL_READINGS:COL_SP].reshape(n, 6, 3)
        self.sp = rows[:, COL_SP:ROW_SIZE]
        self.previous = previous
        self.flying = self.ctl[:, CTL_MODE] >= MODE_ALTITUDE

    def due(self, every: int) -> np.ndarray:
        """The rows of a topic sampled every ``every`` ticks."""
        ticks = self.first_tick + np.arange(self.n)
        return np.flatnonzero(ticks % every == 0)

    def rate_of(
        self, columns: np.ndarray, previous: np.ndarray | None, wrapped: int | None = None
    ) -> np.ndarray:
        """Per row, the change of ``columns`` (n, k) since the row before (``previous``
        before the first; None: none, zero change) over the time between; the change of
        column ``wrapped`` (an angle, rad) wrapped to [-pi, pi)."""
        before = np.empty_like(columns)
        before[1:] = columns[:-1]
        before[0] = columns[0] if previous is None else previous
        change = columns - before
        if wrapped is not None:
            change[:, wrapped] = wrap_pi(change[:, wrapped])
        dt = np.diff(self.t, prepend=self.t[0] if self.previous is None
                     else self.previous[COL_TIME])  # fmt: skip
        dt[dt <= 0] = np.inf
        return change / dt[:, None]

    @property
    def collective(self) -> np.ndarray:
        """The rotors' mean thrust fraction, 0..1 (the thrust setpoint)."""
        return self.ctl[:, CTL_FRACTIONS : CTL_FRACTIONS + 4].mean(axis=1)


Builder = Callable[[SampleBlock, np.ndarray, np.ndarray, LogContext], None]


def _valid(b: SampleBlock, ctx: LogContext) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, altitude and heading validity per row, as the estimator judges them."""
    e = b.est
    t = e[:, PACKED_TIME]
    gps = (t - e[:, PACKED_T_GPS]) < ctx.gps_timeout_s
    baro = (t - e[:, PACKED_T_BARO]) < ctx.baro_timeout_s
    position = (e[:, PACKED_POSITION_INIT] != 0.0) & gps
    altitude = (e[:, PACKED_ALT_INIT] != 0.0) & (gps | baro)
    return position, altitude, e[:, PACKED_HEAD_INIT] != 0.0


def vehicle_local_position(b: SampleBlock, idx, f, ctx: LogContext) -> None:
    e = b.est[idx]
    position, altitude, heading = (v[idx] for v in _valid(b, ctx))
    f["timestamp"] = f["timestamp_sample"] = b.t_us[idx]
    f["xy_valid"] = f["v_xy_valid"] = f["xy_global"] = position
    f["z_valid"] = f["v_z_valid"] = f["z_global"] = altitude
    for k, name in enumerate("xyz"):
        f[name] = e[:, PACKED_POSITION + k]
        f["v" + name] = e[:, PACKED_VELOCITY + k]
        f["a" + name] = e[:, PACKED_ACCELERATION + k]
    f["z_deriv"] = e[:, PACKED_VELOCITY + 2]
    f["heading"] = e[:, PACKED_EULER + 2]
    f["unaided_heading"] = np.nan
    f["heading_good_for_control"] = heading
    f["ref_lat"], f["ref_lon"], f["ref_alt"] = (
        ctx.origin.lat_deg, ctx.origin.lon_deg, ctx.origin.alt_amsl_m
    )  # fmt: skip
    f["eph"], f["epv"] = ctx.gps_eph_m, ctx.gps_epv_m
    f["dist_bottom"] = np.nan
    for name in ("vxy_max", "vz_max", "hagl_min", "hagl_max_z", "hagl_max_xy"):
        f[name] = np.inf  # PX4's "no limit"


def vehicle_global_position(b: SampleBlock, idx, f, ctx: LogContext) -> None:
    e = b.est[idx]
    position, altitude, _ = (v[idx] for v in _valid(b, ctx))
    lat, lon, alt = ned_to_geodetic(e[:, PACKED_POSITION : PACKED_POSITION + 3], ctx.origin)
    f["timestamp"] = f["timestamp_sample"] = b.t_us[idx]
    f["lat"], f["lon"], f["alt"], f["alt_ellipsoid"] = lat, lon, alt, alt
    f["lat_lon_valid"], f["alt_valid"] = position, altitude
    f["eph"], f["epv"] = ctx.gps_eph_m, ctx.gps_epv_m
    f["terrain_alt"] = np.nan


def vehicle_attitude(b: SampleBlock, idx, f, _ctx) -> None:
    f["timestamp"] = f["timestamp_sample"] = b.t_us[idx]
    f["q"] = b.est[idx, PACKED_Q : PACKED_Q + 4]


def vehicle_attitude_setpoint(b: SampleBlock, idx, f, _ctx) -> None:
    sp = b.ctl[idx, CTL_SETPOINT : CTL_SETPOINT + 3]
    f["timestamp"] = b.t_us[idx]
    f["q_d"] = quat_from_euler(sp[:, 0], sp[:, 1], sp[:, 2])
    f["thrust_body"][:, 2] = -b.collective[idx]


def vehicle_rates_setpoint(b: SampleBlock, idx, f, _ctx) -> None:
    """In offboard rate control the rates asked for; otherwise (the PIDA angle loops turn
    attitude errors into torques, with no rate loop between) the rates at which the
    attitude setpoint moves, Euler angles taken as body rates."""
    sp = b.ctl[:, CTL_SETPOINT : CTL_SETPOINT + 3]
    previous = None if b.previous is None else b.previous[COL_CTL + CTL_SETPOINT :][:3]
    moving = b.rate_of(sp, previous, wrapped=2)
    rates = np.where(b.ctl[:, CTL_RATE_MODE, None] != 0.0,
                     b.ctl[:, CTL_RATES : CTL_RATES + 3], moving)  # fmt: skip
    f["timestamp"] = b.t_us[idx]
    f["roll"], f["pitch"], f["yaw"] = rates[idx].T
    f["thrust_body"][:, 2] = -b.collective[idx]


def vehicle_angular_velocity(b: SampleBlock, idx, f, _ctx) -> None:
    rates = b.est[:, PACKED_RATES : PACKED_RATES + 3]
    previous = None if b.previous is None else b.previous[COL_EST + PACKED_RATES :][:3]
    f["timestamp"] = f["timestamp_sample"] = b.t_us[idx]
    f["xyz"] = rates[idx]
    f["xyz_derivative"] = b.rate_of(rates, previous)[idx]


def actuator_motors(b: SampleBlock, idx, f, _ctx) -> None:
    f["timestamp"] = f["timestamp_sample"] = b.t_us[idx]
    control = f["control"]
    control[:] = np.nan  # PX4: NaN for outputs that are not motors
    control[:, :4] = b.ctl[idx, CTL_FRACTIONS : CTL_FRACTIONS + 4]


def actuator_outputs(b: SampleBlock, idx, f, _ctx) -> None:
    fractions = b.ctl[idx, CTL_FRACTIONS : CTL_FRACTIONS + 4]
    off = b.ctl[idx, CTL_MODE] == MODE_OFF
    pwm = PWM_MIN + (PWM_MAX - PWM_MIN) * fractions
    pwm[off] = PWM_DISARMED
    f["timestamp"] = b.t_us[idx]
    f["noutputs"] = 4
    f["output"][:, :4] = pwm


def sensor_combined(b: SampleBlock, idx, f, _ctx) -> None:
    f["timestamp"] = b.t_us[idx]
    f["gyro_rad"] = b.readings[idx, _GYRO]
    f["accelerometer_m_s2"] = b.readings[idx, _ACCEL]


def vehicle_gps_position(b: SampleBlock, idx, f, ctx: LogContext) -> None:
    geo, vel = b.readings[idx, _GEO], b.readings[idx, _GPS_VEL]
    f["timestamp"] = b.t_us[idx]
    f["timestamp_sample"] = np.round(b.gps_time[idx] * 1e6).astype(np.uint64)
    f["device_id"] = 0xAD7F09  # a simulated GPS, as PX4 SITL's
    f["latitude_deg"], f["longitude_deg"] = geo[:, 0], geo[:, 1]
    f["altitude_msl_m"] = f["altitude_ellipsoid_m"] = geo[:, 2]
    f["fix_type"] = ctx.gps_fix_type
    f["eph"], f["epv"] = ctx.gps_eph_m, ctx.gps_epv_m
    f["hdop"], f["vdop"] = 0.7, 1.1
    f["vel_n_m_s"], f["vel_e_m_s"], f["vel_d_m_s"] = vel.T
    f["vel_m_s"] = np.hypot(vel[:, 0], vel[:, 1])
    f["cog_rad"] = np.arctan2(vel[:, 1], vel[:, 0])
    f["vel_ned_valid"] = True
    f["satellites_used"] = ctx.gps_satellites
    f["heading"] = f["heading_offset"] = f["heading_accuracy"] = np.nan


def pida_status(b: SampleBlock, idx, f, _ctx) -> None:
    """The four PIDA loops at their last control step (``pida_status_of``)."""
    status = pida_status_of(b.ctl[idx], b.pida[idx], b.gains[idx])
    f["timestamp"] = b.t_us[idx]
    # Per channel PIDA_STATUS_FIELDS, all float and in that order after the timestamp (as
    # logged_topics lays them out): one strided view takes them at once.
    float_columns(f, "roll_setpoint", status[0].size)[...] = status.reshape(len(idx), -1)


def _setpoint_ned(b: SampleBlock, idx) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    sp = b.sp[idx]
    velocity = np.column_stack((sp[:, SP_VELOCITY_NE : SP_VELOCITY_NE + 2],
                                sp[:, SP_VELOCITY_DOWN]))  # fmt: skip
    accel = np.column_stack((sp[:, SP_ACCEL_NE : SP_ACCEL_NE + 2], sp[:, SP_ACCEL_DOWN]))
    return sp[:, SP_POSITION : SP_POSITION + 3], velocity, accel


def vehicle_local_position_setpoint(b: SampleBlock, idx, f, _ctx) -> None:
    """While the position loop flies (not offboard attitude): its setpoint, and the thrust
    vector the attitude and thrust setpoints make (NED, fraction of full thrust)."""
    position, velocity, accel = _setpoint_ned(b, idx)
    roll, pitch, yaw = b.ctl[idx, CTL_SETPOINT : CTL_SETPOINT + 3].T
    thrust = b.collective[idx]
    f["timestamp"] = b.t_us[idx]
    f["x"], f["y"], f["z"] = position.T
    f["vx"], f["vy"], f["vz"] = velocity.T
    f["acceleration"] = accel
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))  # fmt: skip
    f["thrust"] = -thrust[:, None] * np.column_stack(
        (cr * sp * cy + sr * sy, cr * sp * sy - sr * cy, cr * cp)
    )
    f["yaw"] = b.sp[idx, SP_YAW]


def trajectory_setpoint(b: SampleBlock, idx, f, _ctx) -> None:
    position, velocity, accel = _setpoint_ned(b, idx)
    f["timestamp"] = b.t_us[idx]
    f["position"], f["velocity"], f["acceleration"] = position, velocity, accel
    f["jerk"] = np.nan
    f["yaw"] = b.sp[idx, SP_YAW]
    f["yawspeed"] = np.nan


def position_setpoint_triplet(
    b: SampleBlock, idx, f, ctx: LogContext, nav_states: np.ndarray
) -> None:
    """The navigator's current setpoint (``nav_states`` the PX4 navigation state of each
    row of ``idx``); previous and next are not kept here (invalid)."""
    position, velocity, _ = _setpoint_ned(b, idx)
    lat, lon, alt = ned_to_geodetic(position, ctx.origin)
    f["timestamp"] = b.t_us[idx]
    cur = f["current"]
    cur["timestamp"] = b.t_us[idx]
    cur["valid"] = True
    kinds = np.full(len(idx), SETPOINT_POSITION, np.uint8)
    kinds[nav_states == NAV_STATES["TAKEOFF"]] = SETPOINT_TAKEOFF
    kinds[nav_states == NAV_STATES["LAND"]] = SETPOINT_LAND
    kinds[nav_states == NAV_STATES["HOLD"]] = SETPOINT_LOITER
    cur["type"] = kinds
    cur["vx"], cur["vy"], cur["vz"] = velocity.T
    cur["lat"], cur["lon"], cur["alt"] = lat, lon, alt
    cur["yaw"] = b.sp[idx, SP_YAW]
    cur["acceptance_radius"] = ctx.acceptance_radius_m
    cur["alt_acceptance_radius"] = ctx.altitude_acceptance_m
    cur["cruising_speed"] = cur["cruising_throttle"] = np.nan
    cur["loiter_radius"] = np.nan


#: PX4's vehicle_status.nav_state of this vehicle's modes (``FlightMode`` names).
NAV_STATES: dict[str, int] = {
    "MANUAL": 0, "ALTCTL": 1, "POSCTL": 2, "MISSION": 3, "HOLD": 4, "RTL": 5, "ACRO": 10,
    "OFFBOARD": 14, "STABILIZED": 15, "TAKEOFF": 17, "LAND": 18, "APPROACH": 19, "ORBIT": 21,
    "READY": 4,
}  # fmt: skip


def _flying(b: SampleBlock, idx: np.ndarray) -> np.ndarray:
    return idx[b.flying[idx]]


def _position_control(b: SampleBlock, idx: np.ndarray) -> np.ndarray:
    return idx[b.ctl[idx, CTL_MODE] == MODE_ALTITUDE]


def _gps_fix(b: SampleBlock, idx: np.ndarray) -> np.ndarray:
    return idx[np.isfinite(b.gps_time[idx])]


#: Which of its due rows a topic is written for, where not all: what the controllers
#: publish only while flying (or while the position loop flies), the GPS once it has a fix.
ROW_FILTERS: dict[str, Callable[[SampleBlock, np.ndarray], np.ndarray]] = {
    "vehicle_attitude_setpoint": _flying,
    "vehicle_rates_setpoint": _flying,
    "pida_status": _flying,
    "position_setpoint_triplet": _flying,
    "vehicle_local_position_setpoint": _position_control,
    "trajectory_setpoint": _position_control,
    "vehicle_gps_position": _gps_fix,
}

#: The builders of the topics made from the tick rows.
ROW_BUILDERS: dict[str, Builder] = {
    "vehicle_local_position": vehicle_local_position,
    "vehicle_global_position": vehicle_global_position,
    "vehicle_attitude": vehicle_attitude,
    "vehicle_attitude_setpoint": vehicle_attitude_setpoint,
    "vehicle_rates_setpoint": vehicle_rates_setpoint,
    "vehicle_angular_velocity": vehicle_angular_velocity,
    "actuator_motors": actuator_motors,
    "actuator_outputs": actuator_outputs,
    "sensor_combined": sensor_combined,
    "vehicle_gps_position": vehicle_gps_position,
    "pida_status": pida_status,
    "vehicle_local_position_setpoint": vehicle_local_position_setpoint,
    "trajectory_setpoint": trajectory_setpoint,
}


# --- the slow samples ---------------------------------------------------------------------
# Each a tuple, as ``autopilot.logging.logger`` records it; its builder fills the fields
# from the columns of the samples.


def _us(seconds) -> np.ndarray:
    """Seconds of simulated time as PX4 timestamps (us; NaN, "never": 0)."""
    s = np.nan_to_num(np.asarray(seconds, float), nan=0.0)
    return np.round(s * 1e6).astype(np.uint64)


#: vehicle_status samples: time, armed, nav_state, arming time, takeoff time (s, NaN:
#: none), failsafe (a failsafe's mode), ground-station link lost, pre-flight checks pass,
#: the time the mode began.
def vehicle_status(samples: list[tuple], f, ctx: LogContext) -> None:
    t, armed, nav, armed_at, took_off_at, failsafe, gcs_lost, checks, nav_since = zip(
        *samples, strict=True
    )
    f["timestamp"] = _us(t)
    f["armed_time"], f["takeoff_time"] = _us(armed_at), _us(took_off_at)
    f["arming_state"] = np.where(armed, 2, 1)
    f["nav_state"] = f["nav_state_user_intention"] = f["nav_state_display"] = nav
    f["nav_state_timestamp"] = _us(nav_since)
    f["vehicle_type"] = 1  # rotary wing
    f["system_type"] = 2  # MAV_TYPE_QUADROTOR
    f["system_id"], f["component_id"] = ctx.sysid, 1
    f["failsafe"], f["gcs_connection_lost"] = failsafe, gcs_lost
    f["safety_off"] = f["power_input_valid"] = True
    f["pre_flight_checks_pass"] = checks


#: battery_status samples: time, voltage (V), current (A), charge drawn (mAh), state of
#: charge (0..1), warning (PX4's: 0 none, 1 low, 2 critical, 3 emergency).
def battery_status(samples: list[tuple], f, ctx: LogContext) -> None:
    t, voltage, current, drawn, remaining, warning = zip(*samples, strict=True)
    f["timestamp"] = _us(t)
    f["connected"] = True
    f["voltage_v"] = voltage
    f["current_a"] = f["current_average_a"] = current
    f["discharged_mah"], f["remaining"], f["warning"] = drawn, remaining, warning
    f["scale"] = 1.0
    f["time_remaining_s"] = f["temperature"] = np.nan
    f["cell_count"] = ctx.battery_cells
    f["capacity"] = int(ctx.battery_capacity_mah)
    cells = min(ctx.battery_cells, 14)
    f["voltage_cell_v"][:, :cells] = np.asarray(voltage)[:, None] / ctx.battery_cells
    f["is_required"] = True


#: manual_control_setpoint samples: time, time received, x (pitch), y (roll), z (throttle
#: 0..1), r (yaw), as MANUAL_CONTROL gives them.
def manual_control_setpoint(samples: list[tuple], f, _ctx) -> None:
    t, received, x, y, z, r = zip(*samples, strict=True)
    f["timestamp"], f["timestamp_sample"] = _us(t), _us(received)
    f["valid"] = True
    f["data_source"] = 2  # SOURCE_MAVLINK_0
    f["roll"], f["pitch"], f["yaw"] = y, x, r
    f["throttle"] = np.asarray(z, float) * 2.0 - 1.0  # PX4's -1..1
    for aux in ("flaps", "aux1", "aux2", "aux3", "aux4", "aux5", "aux6"):
        f[aux] = np.nan


#: ppn_status samples: time, approach state (ordinal), N, the line of sight (3), the
#: velocity command (3), the whole acceleration command (3).
def ppn_status(samples: list[tuple], f, _ctx) -> None:
    t, state, n, los, v_cmd, a_cmd = zip(*samples, strict=True)
    r, v = np.array(los, float), np.array(v_cmd, float)
    f["timestamp"] = _us(t)
    f["state"], f["nav_constant"] = state, n
    f["los"], f["velocity_cmd"], f["acc_cmd"] = r, v, np.array(a_cmd, float)
    geometry = los_geometry(r, v, np.asarray(n, float))
    f["range"], f["los_azimuth"], f["los_elevation"], f["los_rate"], f["acc_ppn"] = geometry


#: vision_target samples: time, the frame's time, visible, source, score, box (4 or
#: None), disparity, range (or None), body and NED position (3 or None), NED sigma.
def vision_target(samples: list[tuple], f, _ctx) -> None:
    def arr(values, width):
        return np.array([np.full(width, np.nan) if v is None else v for v in values], float)

    t, frame_t, visible, source, score, box, disparity, rng, body, ned, sigma = zip(
        *samples, strict=True
    )
    f["timestamp"], f["timestamp_sample"] = _us(t), _us(frame_t)
    f["visible"] = visible
    f["source"] = [VISION_SOURCES.get(s, 0) for s in source]
    f["score"], f["disparity"] = score, disparity
    f["range"] = [np.nan if r is None else r for r in rng]
    f["box"] = arr(box, 4)
    f["position_body"], f["position_ned"], f["sigma_ned"] = arr(body, 3), arr(ned, 3), arr(sigma, 3)


#: The builders of the topics made from slow samples.
SLOW_BUILDERS = {
    "vehicle_status": vehicle_status,
    "battery_status": battery_status,
    "manual_control_setpoint": manual_control_setpoint,
    "ppn_status": ppn_status,
    "vision_target": vision_target,
}
