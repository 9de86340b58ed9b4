"""What the flight log holds: PX4's uORB topics with their fields, at PX4's rates.

The formats are PX4's message definitions (``msg/*.msg`` of PX4-Autopilot main, 2026,
fields in the order of the definition, packed without padding), named by topic as PX4's
logger names them, so that Flight Review, PlotJuggler and pyulog find the fields they
plot; a field this vehicle has no value for stays zero (NaN where PX4 writes NaN for
"none"). The project's own topics (``pida_status``, ``ppn_status``, ``vision_target``)
follow PX4's conventions: ``timestamp`` first, microseconds since boot, SI units, NED.

The intervals are those of PX4's default logger profile
(``src/modules/logger/logged_topics.cpp``, ``add_default_topics``), in ms (0: every
update). The vehicle publishes its records at the navigation rate (50 Hz), so nothing is
logged faster than every 20 ms; ``SDLOG_PROFILE``'s high-rate and system-identification
sets lower the intervals of their topics to that.
"""

from __future__ import annotations

from dataclasses import dataclass

from autopilot.control.attitude_altitude import PIDA_STATUS_FIELDS
from autopilot.logging.ulog_writer import Field, Format

#: The navigation period the records are sampled at, ms.
SAMPLE_PERIOD_MS = 20

_PX4_FORMATS: dict[str, str] = {
    "vehicle_local_position": (
        "uint64_t timestamp;uint64_t timestamp_sample;bool xy_valid;bool z_valid;"
        "bool v_xy_valid;bool v_z_valid;float x;float y;float z;float[2] delta_xy;"
        "uint8_t xy_reset_counter;float delta_z;uint8_t z_reset_counter;float vx;"
        "float vy;float vz;float z_deriv;float[2] delta_vxy;uint8_t vxy_reset_counter;"
        "float delta_vz;uint8_t vz_reset_counter;float ax;float ay;float az;"
        "float heading;float heading_var;float unaided_heading;float delta_heading;"
        "uint8_t heading_reset_counter;bool heading_good_for_control;float tilt_var;"
        "bool xy_global;bool z_global;uint64_t ref_timestamp;double ref_lat;"
        "double ref_lon;float ref_alt;bool dist_bottom_valid;float dist_bottom;"
        "float dist_bottom_var;float delta_dist_bottom;uint8_t dist_bottom_reset_counter;"
        "uint8_t dist_bottom_sensor_bitfield;float eph;float epv;float evh;float evv;"
        "bool dead_reckoning;float vxy_max;float vz_max;float hagl_min;float hagl_max_z;"
        "float hagl_max_xy;"
    ),
    "vehicle_global_position": (
        "uint64_t timestamp;uint64_t timestamp_sample;double lat;double lon;float alt;"
        "float alt_ellipsoid;bool lat_lon_valid;bool alt_valid;float delta_alt;"
        "float delta_terrain;uint8_t lat_lon_reset_counter;uint8_t alt_reset_counter;"
        "uint8_t terrain_reset_counter;float eph;float epv;float terrain_alt;"
        "bool terrain_alt_valid;bool dead_reckoning;"
    ),
    "vehicle_attitude": (
        "uint64_t timestamp;uint64_t timestamp_sample;float[4] q;float[4] delta_q_reset;"
        "uint8_t quat_reset_counter;"
    ),
    "vehicle_attitude_setpoint": (
        "uint64_t timestamp;float yaw_sp_move_rate;float[4] q_d;float[3] thrust_body;"
    ),
    "vehicle_rates_setpoint": (
        "uint64_t timestamp;float roll;float pitch;float yaw;float[3] thrust_body;"
        "bool reset_integral;"
    ),
    "vehicle_angular_velocity": (
        "uint64_t timestamp;uint64_t timestamp_sample;float[3] xyz;float[3] xyz_derivative;"
    ),
    "actuator_motors": (
        "uint64_t timestamp;uint64_t timestamp_sample;uint16_t reversible_flags;float[12] control;"
    ),
    "actuator_outputs": "uint64_t timestamp;uint32_t noutputs;float[16] output;",
    "sensor_combined": (
        "uint64_t timestamp;float[3] gyro_rad;uint32_t gyro_integral_dt;"
        "int32_t accelerometer_timestamp_relative;float[3] accelerometer_m_s2;"
        "uint32_t accelerometer_integral_dt;uint8_t accelerometer_clipping;"
        "uint8_t gyro_clipping;uint8_t accel_calibration_count;"
        "uint8_t gyro_calibration_count;"
    ),
    "vehicle_gps_position": (
        "uint64_t timestamp;uint64_t timestamp_sample;uint32_t device_id;"
        "double latitude_deg;double longitude_deg;double altitude_msl_m;"
        "double altitude_ellipsoid_m;float s_variance_m_s;float c_variance_rad;"
        "uint8_t fix_type;float eph;float epv;float hdop;float vdop;int32_t noise_per_ms;"
        "uint16_t automatic_gain_control;uint8_t jamming_state;int32_t jamming_indicator;"
        "uint8_t spoofing_state;uint8_t authentication_state;float vel_m_s;"
        "float vel_n_m_s;float vel_e_m_s;float vel_d_m_s;float cog_rad;"
        "bool vel_ned_valid;int32_t timestamp_time_relative;uint64_t time_utc_usec;"
        "uint8_t satellites_used;uint32_t system_error;float heading;"
        "float heading_offset;float heading_accuracy;float rtcm_injection_rate;"
        "uint8_t selected_rtcm_instance;bool rtcm_crc_failed;uint8_t rtcm_msg_used;"
        "float antenna_offset_x;float antenna_offset_y;float antenna_offset_z;"
    ),
    "battery_status": (
        "uint64_t timestamp;bool connected;float voltage_v;float current_a;"
        "float current_average_a;float discharged_mah;float remaining;float scale;"
        "float time_remaining_s;float temperature;uint8_t cell_count;uint8_t source;"
        "uint8_t priority;uint16_t capacity;uint16_t cycle_count;"
        "uint16_t average_time_to_empty;uint16_t manufacture_date;"
        "uint16_t state_of_health;uint16_t max_error;uint8_t id;uint16_t interface_error;"
        "float[14] voltage_cell_v;float max_cell_voltage_delta;bool is_powering_off;"
        "bool is_required;uint8_t warning;uint16_t faults;float full_charge_capacity_wh;"
        "float remaining_capacity_wh;uint16_t over_discharge_count;float nominal_voltage;"
        "float internal_resistance_estimate;float ocv_estimate;"
        "float ocv_estimate_filtered;float volt_based_soc_estimate;"
        "float voltage_prediction;float prediction_error;"
        "float estimation_covariance_norm;"
    ),
    "vehicle_status": (
        "uint64_t timestamp;uint64_t armed_time;uint64_t takeoff_time;"
        "uint8_t arming_state;uint8_t latest_arming_reason;"
        "uint8_t latest_disarming_reason;uint64_t nav_state_timestamp;"
        "uint8_t nav_state_user_intention;uint8_t nav_state;uint8_t executor_in_charge;"
        "uint8_t nav_state_display;uint32_t valid_nav_states_mask;"
        "uint32_t can_set_nav_states_mask;uint8_t hil_state;uint8_t vehicle_type;"
        "bool failsafe;bool failsafe_and_user_took_over;uint8_t failsafe_defer_state;"
        "bool gcs_connection_lost;uint8_t gcs_connection_lost_counter;"
        "bool high_latency_data_link_lost;bool is_vtol;bool is_vtol_tailsitter;"
        "bool in_transition_mode;bool in_transition_to_fw;uint8_t system_type;"
        "uint8_t system_id;uint8_t component_id;bool safety_button_available;"
        "bool safety_off;bool power_input_valid;bool usb_connected;"
        "bool open_drone_id_system_present;bool open_drone_id_system_healthy;"
        "bool parachute_system_present;bool parachute_system_healthy;"
        "bool traffic_avoidance_system_present;bool rc_calibration_in_progress;"
        "bool calibration_enabled;bool pre_flight_checks_pass;"
    ),
    "position_setpoint": (
        "uint64_t timestamp;bool valid;uint8_t type;float vx;float vy;float vz;"
        "double lat;double lon;float alt;float yaw;float loiter_radius;"
        "float loiter_minor_radius;bool loiter_direction_counter_clockwise;"
        "float loiter_orientation;uint8_t loiter_pattern;float acceptance_radius;"
        "float alt_acceptance_radius;float cruising_speed;bool gliding_enabled;"
        "float cruising_throttle;"
    ),
    "position_setpoint_triplet": (
        "uint64_t timestamp;position_setpoint previous;position_setpoint current;"
        "position_setpoint next;"
    ),
    "vehicle_local_position_setpoint": (
        "uint64_t timestamp;float x;float y;float z;float vx;float vy;float vz;"
        "float[3] acceleration;float[3] thrust;float yaw;float yawspeed;"
    ),
    "trajectory_setpoint": (
        "uint64_t timestamp;float[3] position;float[3] velocity;float[3] acceleration;"
        "float[3] jerk;float yaw;float yawspeed;"
    ),
    "manual_control_setpoint": (
        "uint64_t timestamp;uint64_t timestamp_sample;bool valid;uint8_t data_source;"
        "float roll;float pitch;float yaw;float throttle;float flaps;float aux1;"
        "float aux2;float aux3;float aux4;float aux5;float aux6;bool sticks_moving;"
        "uint16_t buttons;"
    ),
}

#: The PIDA channels as ``pida_status`` names its fields, and the quantities of each.
PIDA_CHANNELS = ("roll", "pitch", "yaw", "altitude")
PIDA_QUANTITIES = PIDA_STATUS_FIELDS

_OWN_FORMATS: dict[str, str] = {
    # The paper's four PIDA loops at their last control step: setpoint and measurement
    # (rad; altitude m above home, up), error, the P, I, D and A terms of Eq 25 and the
    # clipped output (N m; altitude N, added to the hover thrust).
    "pida_status": "uint64_t timestamp;"
    + "".join(f"float {ch}_{q};" for ch in PIDA_CHANNELS for q in PIDA_QUANTITIES),
    # Pure proportional navigation (Eq 36-37) while the vision approach closes in:
    # the line of sight to the stop point (NED m, its range m, azimuth from north and
    # elevation above the horizon, rad), its rotation rate (rad/s), the PPN acceleration
    # and the whole command with the closing term (m/s^2), the velocity command (m/s).
    "ppn_status": (
        "uint64_t timestamp;uint8_t state;float nav_constant;float[3] los;float range;"
        "float los_azimuth;float los_elevation;float[3] los_rate;float[3] acc_ppn;"
        "float[3] acc_cmd;float[3] velocity_cmd;"
    ),
    # Each camera frame's target fix: box (left image, px), the detector's score or the
    # tracker's fitness, disparity (px), range (m), the face centre in FRD body and local
    # NED (m) with its 1-sigma (m); source 0 none, 1 detector, 2 tracker, 3 coasting.
    "vision_target": (
        "uint64_t timestamp;uint64_t timestamp_sample;bool visible;uint8_t source;"
        "float score;float[4] box;float disparity;float range;float[3] position_body;"
        "float[3] position_ned;float[3] sigma_ned;"
    ),
}


def _parse(name: str, text: str) -> Format:
    fields = []
    for decl in filter(None, text.split(";")):
        type_part, field_name = decl.split()
        base, _, count = type_part.partition("[")
        fields.append(Field(base, field_name, int(count.rstrip("]")) if count else 0))
    return Format(name, tuple(fields))


#: Every format the log can hold, by name (``position_setpoint`` nested in the triplet).
FORMATS: dict[str, Format] = {
    name: _parse(name, text) for name, text in (_PX4_FORMATS | _OWN_FORMATS).items()
}


@dataclass(frozen=True)
class LoggedTopic:
    """A topic of the log and how often it is written (ms; 0: every update)."""

    name: str
    interval_ms: int

    @property
    def every(self) -> int:
        """Navigation ticks between two samples: as PX4's logger, the first update at
        least ``interval_ms`` after the last written (at least one tick)."""
        return max(1, -(-self.interval_ms // SAMPLE_PERIOD_MS))


#: PX4's default profile (``SDLOG_PROFILE`` bit 0) for the topics this vehicle has; the
#: project's own at the rate of the loop they describe.
DEFAULT_TOPICS: dict[str, int] = {
    "vehicle_local_position": 100,
    "vehicle_global_position": 200,
    "vehicle_attitude": 50,
    "vehicle_attitude_setpoint": 50,
    "vehicle_rates_setpoint": 20,
    "vehicle_angular_velocity": 20,
    "actuator_motors": 100,
    "actuator_outputs": 100,
    "sensor_combined": 0,
    "vehicle_gps_position": 100,
    "battery_status": 200,
    "vehicle_status": 0,
    "position_setpoint_triplet": 200,
    "vehicle_local_position_setpoint": 100,
    "trajectory_setpoint": 200,
    "manual_control_setpoint": 200,
    "pida_status": 0,
    "ppn_status": 0,
    "vision_target": 0,
}
#: ``SDLOG_PROFILE`` bit 3, system identification: these at full rate.
SYSTEM_ID_TOPICS = ("sensor_combined", "vehicle_angular_velocity", "actuator_motors")
#: ``SDLOG_PROFILE`` bit 4, high rate (fast manoeuvres): these at full rate.
HIGH_RATE_TOPICS = (
    "manual_control_setpoint", "sensor_combined", "vehicle_angular_velocity",
    "vehicle_attitude", "vehicle_attitude_setpoint", "vehicle_rates_setpoint",
    "actuator_motors",
)  # fmt: skip
PROFILE_DEFAULT, PROFILE_SYSTEM_ID, PROFILE_HIGH_RATE = 1 << 0, 1 << 3, 1 << 4


def logged_topics(profile: int) -> dict[str, LoggedTopic]:
    """The topics of ``SDLOG_PROFILE`` ``profile``, by name, as PX4 builds the set: the
    default set, then each further set lowering the intervals of its topics (the project's
    own topics are always logged)."""
    own = ("pida_status", "ppn_status", "vision_target")
    intervals = {n: ms for n, ms in DEFAULT_TOPICS.items() if profile & PROFILE_DEFAULT or n in own}
    further = ((PROFILE_SYSTEM_ID, SYSTEM_ID_TOPICS), (PROFILE_HIGH_RATE, HIGH_RATE_TOPICS))
    for bit, names in further:
        if profile & bit:
            intervals.update(dict.fromkeys(names, 0))
    return {n: LoggedTopic(n, ms) for n, ms in intervals.items()}
