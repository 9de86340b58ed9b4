"""The vehicle's topics as PX4's ``listener`` prints them (``orb_print_message_internal``).

Each topic the flight stack publishes (``VehicleTopics``) is printed under its PX4 uORB
name with PX4's field names and units where PX4 has the field (``vehicle_local_position``
x/y/z in m NED, ``vehicle_attitude`` q, ``sensor_combined`` gyro_rad...), fields in PX4's
order (its message generator sorts them by size: 64-bit first, then 32-bit, then bytes).
A topic PX4 has no name for (and any the flight stack adds later) is printed under its own
name with the record's own fields. Numbers as PX4 prints them: float ``%.5f``, double
``%.6f``, bool ``True``/``False``, arrays ``[a, b]``, ``timestamp`` in microseconds of
simulated time with how long ago, a quaternion ``q`` with its Euler angles in degrees.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable

import numpy as np

from autopilot.services.vehicle_link import VehicleTopics
from common.flight_mode import FlightMode
from common.records import LandedState
from common.rotation import quat_from_euler

#: One printed field: its name, its value (a number, bool, string or sequence) and its
#: C type as PX4 prints it: "u64" (a time, µs), "f" float, "d" double, "i" integer, "b" bool.
Field = tuple[str, object, str]

#: VehicleTopics members that are not topics.
NOT_TOPICS = frozenset({"time_s", "origin", "home_version", "status_signature"})

#: PX4's vehicle_status.nav_state numbers and names (commander's ``nav_state_names``).
NAV_STATES: dict[FlightMode, tuple[int, str]] = {
    FlightMode.MANUAL: (0, "MANUAL"),
    FlightMode.ALTCTL: (1, "ALTCTL"),
    FlightMode.POSCTL: (2, "POSCTL"),
    FlightMode.MISSION: (3, "AUTO_MISSION"),
    FlightMode.HOLD: (4, "AUTO_LOITER"),
    # PX4 has no nav_state for AUTO.READY; it holds as AUTO_LOITER does.
    FlightMode.READY: (4, "AUTO_READY"),
    FlightMode.RTL: (5, "AUTO_RTL"),
    FlightMode.ACRO: (10, "ACRO"),
    FlightMode.OFFBOARD: (14, "OFFBOARD"),
    FlightMode.STABILIZED: (15, "STAB"),
    FlightMode.TAKEOFF: (17, "AUTO_TAKEOFF"),
    FlightMode.LAND: (18, "AUTO_LAND"),
    FlightMode.APPROACH: (19, "AUTO_FOLLOW_TARGET"),
    FlightMode.ORBIT: (21, "ORBIT"),
}


def _us(time_s: float) -> int:
    return max(int(round(time_s * 1e6)), 0)


def _vec(a) -> list[float]:
    return [float(x) for x in np.ravel(a)]


def _first(a) -> float:
    return float(np.ravel(a)[0])


def _local_position(r, t: VehicleTopics) -> list[Field]:
    now = _us(t.time_s)
    origin = t.origin
    x, y, z = _vec(r.position_ned)
    vx, vy, vz = _vec(r.velocity_ned)
    yaw = float(np.ravel(t.vehicle_attitude.euler)[2])
    valid = bool(r.position_valid)
    return [
        ("timestamp", now, "u64"),
        ("timestamp_sample", now, "u64"),
        ("ref_timestamp", 0, "u64"),
        ("ref_lat", origin.lat_deg, "d"),
        ("ref_lon", origin.lon_deg, "d"),
        ("x", x, "f"), ("y", y, "f"), ("z", z, "f"),
        ("vx", vx, "f"), ("vy", vy, "f"), ("vz", vz, "f"),
        ("z_deriv", vz, "f"),
        ("heading", yaw, "f"),
        ("ref_alt", origin.alt_amsl_m, "f"),
        ("dist_bottom", float(r.ground_down_m) - z, "f"),
        ("xy_valid", valid, "b"), ("z_valid", valid, "b"),
        ("v_xy_valid", valid, "b"), ("v_z_valid", valid, "b"),
        ("heading_good_for_control", True, "b"),
        ("xy_global", valid, "b"), ("z_global", valid, "b"),
        ("dist_bottom_valid", valid, "b"),
    ]  # fmt: skip


def _global_position(r, t: VehicleTopics) -> list[Field]:
    now = _us(t.time_s)
    return [
        ("timestamp", now, "u64"),
        ("timestamp_sample", now, "u64"),
        ("lat", float(r.lat_deg), "d"),
        ("lon", float(r.lon_deg), "d"),
        ("alt", float(r.alt_amsl_m), "f"),
        ("lat_lon_valid", True, "b"),
        ("alt_valid", True, "b"),
    ]


def _attitude(r, t: VehicleTopics) -> list[Field]:
    now = _us(t.time_s)
    return [("timestamp", now, "u64"), ("timestamp_sample", now, "u64"),
            ("q", _vec(r.quaternion), "f")]  # fmt: skip


def _angular_velocity(r, t: VehicleTopics) -> list[Field]:
    now = _us(t.time_s)
    return [("timestamp", now, "u64"), ("timestamp_sample", now, "u64"),
            ("xyz", _vec(r.rates), "f")]  # fmt: skip


def _sensor_combined(r, t: VehicleTopics) -> list[Field]:
    return [
        ("timestamp", _us(t.time_s), "u64"),
        ("gyro_rad", _vec(r.gyro), "f"),
        ("accelerometer_timestamp_relative", 0, "i"),
        ("accelerometer_m_s2", _vec(r.accel), "f"),
    ]


def _air_data(r, t: VehicleTopics) -> list[Field]:
    return [
        ("timestamp", _us(t.time_s), "u64"),
        ("baro_alt_meter", float(r.pressure_alt_m), "f"),
        ("baro_pressure_pa", float(r.pressure_pa), "f"),
    ]


def _magnetometer(r, t: VehicleTopics) -> list[Field]:
    return [("timestamp", _us(t.time_s), "u64"), ("magnetometer_ga", _vec(r.mag), "f")]


def _gps(r, t: VehicleTopics) -> list[Field]:
    vn, ve, vd = _vec(np.reshape(r.vel_ned, (-1, 3))[0])
    return [
        ("timestamp", _us(t.time_s), "u64"),
        ("latitude_deg", _first(r.lat_deg), "d"),
        ("longitude_deg", _first(r.lon_deg), "d"),
        ("altitude_msl_m", _first(r.alt_amsl_m), "d"),
        ("eph", _first(r.eph_m), "f"),
        ("epv", _first(r.epv_m), "f"),
        ("vel_m_s", math.hypot(vn, ve), "f"),
        ("vel_n_m_s", vn, "f"), ("vel_e_m_s", ve, "f"), ("vel_d_m_s", vd, "f"),
        ("fix_type", int(_first(r.fix_type)), "i"),
        ("vel_ned_valid", True, "b"),
        ("satellites_used", int(_first(r.satellites_visible)), "i"),
    ]  # fmt: skip


def _battery(r, t: VehicleTopics) -> list[Field]:
    cells = _vec(r.cell_voltages_v)
    return [
        ("timestamp", _us(t.time_s), "u64"),
        ("voltage_v", float(r.voltage_v), "f"),
        ("current_a", float(r.current_a), "f"),
        ("discharged_mah", float(r.consumed_mah), "f"),
        ("remaining", float(r.remaining), "f"),
        ("voltage_cell_v", cells, "f"),
        ("cell_count", len(cells), "i"),
        ("connected", True, "b"),
    ]


def _status(r, t: VehicleTopics) -> list[Field]:
    nav_state = NAV_STATES.get(r.nav_state, (0, ""))[0]
    armed_us = 0 if r.arming_time_s is None else _us(r.arming_time_s)
    takeoff_us = 0 if r.takeoff_time_s is None else _us(r.takeoff_time_s)
    return [
        ("timestamp", _us(t.time_s), "u64"),
        ("armed_time", armed_us, "u64"),
        ("takeoff_time", takeoff_us, "u64"),
        ("arming_state", 2 if r.armed else 1, "i"),
        ("nav_state", nav_state, "i"),
        ("nav_state_user_intention", nav_state, "i"),
        ("vehicle_type", 1, "i"),  # ROTARY_WING
        ("failsafe", int(r.system_status) >= 5, "b"),  # MAV_STATE CRITICAL and worse
        ("system_type", 2, "i"),  # MAV_TYPE_QUADROTOR
        ("rc_signal_lost", not r.rc_available, "b"),
        ("pre_flight_checks_pass", not r.health.failures(), "b"),
    ]


def _land_detected(r, t: VehicleTopics) -> list[Field]:
    landed = r.landed_state is LandedState.ON_GROUND
    return [
        ("timestamp", _us(t.time_s), "u64"),
        ("landed", landed, "b"),
        ("maybe_landed", landed, "b"),
        ("ground_contact", landed, "b"),
    ]


def _home(r, t: VehicleTopics) -> list[Field]:
    x, y, z = _vec(r.position_ned)
    return [
        ("timestamp", _us(t.time_s), "u64"),
        ("lat", float(r.lat_deg), "d"), ("lon", float(r.lon_deg), "d"),
        ("alt", float(r.alt_amsl_m), "f"),
        ("x", x, "f"), ("y", y, "f"), ("z", z, "f"),
        ("valid_alt", True, "b"), ("valid_hpos", True, "b"), ("valid_lpos", True, "b"),
    ]  # fmt: skip


def _motors(r, t: VehicleTopics) -> list[Field]:
    control = _vec(r.control)
    control += [math.nan] * (12 - len(control))  # PX4's 12 outputs, unused ones NaN
    return [("timestamp", _us(t.time_s), "u64"), ("control", control, "f")]


def _attitude_setpoint(r, t: VehicleTopics) -> list[Field]:
    q = quat_from_euler(*_vec(r.euler))
    return [
        ("timestamp", _us(t.time_s), "u64"),
        ("q_d", _vec(q), "f"),
        ("thrust_body", [0.0, 0.0, -float(r.thrust)], "f"),
    ]


def _trajectory_setpoint(r, t: VehicleTopics) -> list[Field]:
    vn, ve = _vec(r.velocity_ne)
    an, ae = _vec(r.accel_ne) if r.accel_ne is not None else (math.nan, math.nan)
    return [
        ("timestamp", _us(t.time_s), "u64"),
        ("position", _vec(r.position_ned), "f"),
        ("velocity", [vn, ve, float(r.velocity_down)], "f"),
        ("acceleration", [an, ae, float(r.accel_down)], "f"),
        ("yaw", float(r.yaw), "f"),
    ]


def _manual_control(r, t: VehicleTopics) -> list[Field]:
    return [
        ("timestamp", _us(t.time_s), "u64"),
        ("timestamp_sample", _us(r.time_s), "u64"),
        ("roll", float(r.y), "f"),
        ("pitch", float(r.x), "f"),
        ("yaw", float(r.r), "f"),
        ("throttle", 2.0 * float(r.z) - 1.0, "f"),  # PX4: -1..1, ours 0..1
        ("valid", True, "b"),
        ("data_source", 2, "i"),  # SOURCE_MAVLINK_0
    ]


def _mission_result(r, t: VehicleTopics) -> list[Field]:
    return [
        ("timestamp", _us(t.time_s), "u64"),
        ("seq_current", int(r.current), "i"),
        ("seq_total", int(r.total), "i"),
        ("valid", r.total > 0, "b"),
        ("finished", int(r.state) == 5, "b"),  # MISSION_STATE_COMPLETE
    ]


def _distance_sensor(r, t: VehicleTopics) -> list[Field]:
    return [
        ("timestamp", _us(r.time_s), "u64"),
        ("min_distance", float(r.min_distance_m), "f"),
        ("max_distance", float(r.max_distance_m), "f"),
        ("current_distance", float(r.current_distance_m), "f"),
        ("variance", float(r.variance_m2), "f"),
        ("signal_quality", int(r.signal_quality), "i"),
        ("type", 0, "i"),  # MAV_DISTANCE_SENSOR_LASER
        ("orientation", int(r.orientation), "i"),
    ]


def _wind(r, t: VehicleTopics) -> list[Field]:
    vn, ve, _ = _vec(r.velocity_ned)
    sn, se, _ = _vec(r.gust_std_ned)
    return [
        ("timestamp", _us(t.time_s), "u64"),
        ("timestamp_sample", _us(t.time_s), "u64"),
        ("windspeed_north", vn, "f"), ("windspeed_east", ve, "f"),
        ("variance_north", sn * sn, "f"), ("variance_east", se * se, "f"),
    ]  # fmt: skip


#: PX4 topic name -> (the VehicleTopics member it is printed from, its fields).
PX4_TOPICS: dict[str, tuple[str, Callable[[object, VehicleTopics], list[Field]]]] = {
    "vehicle_local_position": ("vehicle_local_position", _local_position),
    "vehicle_global_position": ("vehicle_global_position", _global_position),
    "vehicle_attitude": ("vehicle_attitude", _attitude),
    "vehicle_angular_velocity": ("vehicle_attitude", _angular_velocity),
    "sensor_combined": ("sensor_readings", _sensor_combined),
    "vehicle_air_data": ("sensor_readings", _air_data),
    "vehicle_magnetometer": ("sensor_readings", _magnetometer),
    "vehicle_gps_position": ("vehicle_gps_position", _gps),
    "battery_status": ("battery_status", _battery),
    "vehicle_status": ("vehicle_status", _status),
    "vehicle_land_detected": ("vehicle_status", _land_detected),
    "home_position": ("home_position", _home),
    "actuator_motors": ("actuator_motors", _motors),
    "vehicle_attitude_setpoint": ("vehicle_attitude_setpoint", _attitude_setpoint),
    "trajectory_setpoint": ("trajectory_setpoint", _trajectory_setpoint),
    "manual_control_setpoint": ("manual_control_setpoint", _manual_control),
    "mission_result": ("mission_result", _mission_result),
    "distance_sensor": ("distance_sensor", _distance_sensor),
    "wind": ("wind", _wind),
}


def topic_members(topics: VehicleTopics) -> list[str]:
    """The members of ``topics`` that are topics: its properties (and those the
    ``VehicleTopics`` protocol declares), less time, origin and the change counters."""
    names = {n for n in dir(type(topics)) if isinstance(getattr(type(topics), n), property)}
    names |= {n for n in vars(VehicleTopics) if not n.startswith("_") and hasattr(topics, n)}
    return sorted(n for n in names if not n.startswith("_") and n not in NOT_TOPICS)


def topic_names(topics: VehicleTopics) -> list[str]:
    """Every topic ``listener`` prints: PX4's names, then the flight stack's other
    topics under their own names."""
    members = topic_members(topics)
    covered = {member for member, _ in PX4_TOPICS.values()}
    px4 = [name for name, (member, _) in PX4_TOPICS.items() if member in members]
    own = [m for m in members if m not in covered and m not in PX4_TOPICS]
    return sorted(px4) + own


def _generic_fields(record, t: VehicleTopics) -> list[Field]:
    """The record's own fields, named as the record names them (nested records flattened
    with a dot; a string record printed as ``value``)."""
    fields: list[Field] = [("timestamp", _us(t.time_s), "u64")]

    def add(prefix: str, value) -> None:
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            for f in dataclasses.fields(value):
                add(f"{prefix}.{f.name}" if prefix else f.name, getattr(value, f.name))
        elif isinstance(value, tuple) and hasattr(value, "_fields"):  # a NamedTuple
            for name in value._fields:
                add(f"{prefix}.{name}" if prefix else name, getattr(value, name))
        else:
            fields.append(_field(prefix or "value", value))

    add("", record)
    return fields


def _field(name: str, value) -> Field:
    if isinstance(value, bool | np.bool_):
        return (name, bool(value), "b")
    if isinstance(value, FlightMode):
        return (name, NAV_STATES.get(value, (0, ""))[0], "i")
    if isinstance(value, int | np.integer):  # IntEnums print as their number, as in C
        return (name, int(value), "i")
    if isinstance(value, float | np.floating):
        return (name, float(value), "f")
    if isinstance(value, np.ndarray | list | tuple):
        flat = np.ravel(np.asarray(value, dtype=float)) if len(value) else np.zeros(0)
        return (name, [float(x) for x in flat], "f")
    return (name, str(value), "s")


def fields_of(name: str, topics: VehicleTopics) -> list[Field] | None:
    """The fields of topic ``name`` now; None if it has nothing published (no GPS fix
    yet, no setpoint while landed...). KeyError for a name that is no topic."""
    if name in PX4_TOPICS:
        member, build = PX4_TOPICS[name]
        if member not in topic_members(topics):
            raise KeyError(name)
    elif name in topic_members(topics):
        member, build = name, _generic_fields
    else:
        raise KeyError(name)
    record = getattr(topics, member)
    return None if record is None else build(record, topics)


def _number(value: float, kind: str) -> str:
    if kind == "d":
        return f"{value:.6f}"
    if kind == "f":
        return f"{value:.5f}"
    return str(int(value))


def _euler_deg(q: list[float]) -> str:
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    r, p, yy = (math.degrees(a) for a in (roll, pitch, yaw))
    return f" (Roll: {r:.1f} deg, Pitch: {p:.1f} deg, Yaw: {yy:.1f} deg)"


def format_fields(name: str, fields: Iterable[Field], now_s: float) -> str:
    """The topic as ``orb_print_message_internal`` prints it: its name, then one
    ``    field: value`` line per field."""
    now = _us(now_s)
    lines = [f" {name}\n"]
    stamp = 0
    for field_name, value, kind in fields:
        if kind == "b":
            text = "True" if value else "False"
        elif kind == "s":
            text = f'"{value}"'
        elif isinstance(value, list):
            text = "[" + ", ".join(_number(v, kind) for v in value) + "]"
            if len(value) == 4 and (field_name == "q" or field_name.startswith("q_")):
                text += _euler_deg(value)
        else:
            text = _number(value, kind)
            if kind == "u64" and field_name == "timestamp":
                stamp = int(value)
                if stamp:
                    text += f" ({(now - stamp) / 1e6:.6f} seconds ago)"
            elif kind == "u64" and field_name == "timestamp_sample" and stamp and value:
                text += f" ({stamp - int(value)} us before timestamp)"
        lines.append(f"    {field_name}: {text}\n")
    return "".join(lines)
