"""The records that pass between the parts, named after PX4's uORB topics where one exists.

- World -> flight stack: the sensor samples (``SensorSample`` with its ``BaroSample`` and
  ``GpsFix``, batched with a leading vehicle axis N), which the estimator turns into the
  estimate (``autopilot.estimation.VehicleEstimate``, ``vehicle_local_position`` with
  ``vehicle_attitude`` for N vehicles).
- Flight stack -> world: ``ActuatorMotors`` (``actuator_motors``) and ``FailureInjection``
  (``failure_injection``: what the world must break).
- Inside the flight stack: ``TrajectorySetpoint`` (``trajectory_setpoint``; batched
  ``TrajectorySetpoints``) from the flight tasks to the position loop, or from offboard
  attitude control ``VehicleAttitudeSetpoint`` and ``VehicleRatesSetpoint``
  (``vehicle_attitude_setpoint``, ``vehicle_rates_setpoint``) to the attitude loops.
- Flight stack -> wire: ``VehicleStatus``, ``VehicleLocalPosition``,
  ``VehicleGlobalPosition``, ``VehicleAttitude``, ``HomePosition``, ``BatteryStatus``,
  ``SensorReadings``, ``DistanceSensor``, ``Wind``, ``VehicleAttitudeSetpoint``,
  ``VehicleRatesSetpoint``, ``ActuatorMotors``, ``PidaStatus``, ``PpnStatus``,
  ``MissionResult``, ``OrbitStatus``, ``LandingTarget``,
  ``VehicleGroundTruth``, ``VehicleCommandAck`` and ``LogMessage``, one vehicle each.
- Wire -> flight stack: ``VehicleCommand``, ``OffboardSetpoint``,
  ``ManualControlSetpoint``, ``FollowTarget``.

The compiled closed-loop step passes the batched records as packed arrays (their layouts
live beside the code that steps them). Frames: body FRD, local NED about the origin;
units SI except where a field name says otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import NamedTuple

import numpy as np

from common.flight_mode import FlightMode


@dataclass(frozen=True)
class BaroSample:
    """One barometer reading per vehicle.

    ``pressure_pa``: static pressure, Pa, shape (N,). ``altitude_amsl_m``: the pressure
    altitude the sensor derives from it with the ISA standard atmosphere, m above mean sea
    level, (N,). ``temperature_c``: air temperature at the sensor, deg C, (N,).
    """

    pressure_pa: np.ndarray
    altitude_amsl_m: np.ndarray
    temperature_c: np.ndarray


@dataclass(frozen=True)
class GpsFix:
    """One GNSS receiver solution per vehicle.

    ``lat_deg``, ``lon_deg``: WGS-84 degrees, (N,). ``alt_amsl_m``: altitude above mean sea
    level, m, (N,). ``vel_ned``: velocity over ground, local NED, m/s, (N, 3). ``eph_m``,
    ``epv_m``: the receiver's own 1-sigma horizontal and vertical position accuracy, m, (N,).
    ``fix_type``: 0 none, 2 2-D, 3 3-D (MAVLink ``GPS_FIX_TYPE``), int (N,).
    ``satellites_visible``: int (N,).
    """

    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_amsl_m: np.ndarray
    vel_ned: np.ndarray
    eph_m: np.ndarray
    epv_m: np.ndarray
    fix_type: np.ndarray
    satellites_visible: np.ndarray


@dataclass(frozen=True)
class SensorSample:
    """What the sensor suite produced at simulated time ``time_s`` (s).

    A field is ``None`` when that sensor has no new reading this tick; the inertial fields
    ``gyro`` and ``accel`` always arrive together.

    ``gyro``: body angular rate, rad/s, FRD, (N, 3). ``accel``: specific force (the
    non-gravitational acceleration the accelerometer measures), m/s^2, FRD, (N, 3); a vehicle
    resting level reads about (0, 0, -9.81). ``mag``: magnetic flux density, gauss, FRD,
    (N, 3). ``baro``: see ``BaroSample``. ``gps``: see ``GpsFix``.
    """

    time_s: float
    gyro: np.ndarray | None = None
    accel: np.ndarray | None = None
    mag: np.ndarray | None = None
    baro: BaroSample | None = None
    gps: GpsFix | None = None


class FailureType(IntEnum):
    """What an injected failure does, numbered as MAVLink's FAILURE_TYPE."""

    OK = 0
    OFF = 1
    STUCK = 2
    GARBAGE = 3
    WRONG = 4


@dataclass(frozen=True)
class FailureInjection:
    """``failure_injection``: what the world must break (or, with ``OK``, restore).

    Either a ``sensor`` ("gyro", "accel", "mag", "baro" or "gps") or ``rotors`` (0-based,
    Eq 7 order: 0 rear, 1 left, 2 front, 3 right). ``vehicles`` picks rows of a batch
    (None: every vehicle).
    """

    kind: FailureType
    sensor: str | None = None
    rotors: tuple[int, ...] | None = None
    vehicles: tuple[int, ...] | None = None


@dataclass
class TrajectorySetpoint:
    """``trajectory_setpoint`` of one vehicle: where to be and how it moves there.

    ``position_ned`` (m, local NED about the origin) and ``yaw`` (rad); for a setpoint
    that moves, its horizontal velocity ``velocity_ne`` (m/s, north/east), its horizontal
    acceleration where it turns ``accel_ne`` (m/s^2, north/east; None: none) and its
    vertical velocity and acceleration (m/s, m/s^2, down), all feed-forwards for the
    position cascade. ``horizontal`` False: hold the attitude level instead of the
    horizontal position (no position estimate, as PX4's descend).
    """

    position_ned: np.ndarray
    yaw: float
    velocity_ne: np.ndarray = field(default_factory=lambda: np.zeros(2))
    accel_ne: np.ndarray | None = None
    velocity_down: float = 0.0
    accel_down: float = 0.0
    horizontal: bool = True


@dataclass(frozen=True)
class TrajectorySetpoints:
    """``TrajectorySetpoint`` of N vehicles, each field with a leading vehicle axis:
    ``position_ned`` (N, 3), ``yaw`` (N,), ``velocity_ne`` (N, 2), ``accel_ne`` (N, 2) or
    None, ``velocity_down`` and ``accel_down`` (N,), ``horizontal`` bool (N,)."""

    position_ned: np.ndarray
    yaw: np.ndarray
    velocity_ne: np.ndarray
    accel_ne: np.ndarray | None
    velocity_down: np.ndarray
    accel_down: np.ndarray
    horizontal: np.ndarray

    @classmethod
    def of(cls, sp: TrajectorySetpoint, n: int = 1) -> TrajectorySetpoints:
        """``sp`` for each of ``n`` vehicles."""

        def each(value, dtype=float) -> np.ndarray:
            return np.array([value] * n, dtype=dtype)

        return cls(
            position_ned=each(sp.position_ned),
            yaw=each(sp.yaw),
            velocity_ne=each(sp.velocity_ne),
            accel_ne=None if sp.accel_ne is None else each(sp.accel_ne),
            velocity_down=each(sp.velocity_down),
            accel_down=each(sp.accel_down),
            horizontal=each(sp.horizontal, bool),
        )


# --- the vehicle's state as the wire reports it ---------------------------------------------
# Single-vehicle records, named after PX4's uORB topics, that the flight stack publishes
# and the MAVLink side reads (``autopilot.services.vehicle_link.VehicleTopics``). Units SI,
# local NED about the origin, body FRD, radians; degrees only for latitude and longitude.


class Result(IntEnum):
    """Outcome of a request, numbered as MAVLink's MAV_RESULT."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5


class Severity(IntEnum):
    """Status text severity, numbered as MAVLink's MAV_SEVERITY."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class LandedState(IntEnum):
    """As MAVLink's MAV_LANDED_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class SystemStatus(IntEnum):
    """HEARTBEAT.system_status, numbered as MAVLink's MAV_STATE."""

    STANDBY = 3
    ACTIVE = 4
    CRITICAL = 5
    EMERGENCY = 6
    FLIGHT_TERMINATION = 8


class BreachType(IntEnum):
    """As MAVLink's FENCE_BREACH."""

    NONE = 0
    MINALT = 1
    MAXALT = 2
    BOUNDARY = 3


@dataclass(frozen=True)
class Health:
    """What the pre-arm checks and SYS_STATUS read: each sensor/estimate is usable."""

    gyro: bool
    accel: bool
    mag: bool
    baro: bool
    gps: bool
    attitude: bool
    position: bool
    home: bool
    battery: bool

    def failures(self) -> list[str]:
        """Reasons arming is not possible now, most basic first."""
        checks = (
            (self.gyro and self.accel, "gyro/accelerometer not ready"),
            (self.mag, "magnetometer not ready"),
            (self.baro, "barometer not ready"),
            (self.attitude, "attitude estimate not ready"),
            (self.gps, "no GPS fix"),
            (self.position, "no position estimate"),
            (self.home, "home position not set"),
            (self.battery, "battery low"),
        )
        return [why for ok, why in checks if not ok]


@dataclass(frozen=True)
class VehicleStatus:
    """``vehicle_status``: arming, the mode (``nav_state``), what the failsafes and the
    pre-arm checks say, the RC receiver (MANUAL_CONTROL arriving), the geofence, and this
    boot's flights (FLIGHT_INFORMATION: arming and takeoff times of the current flight,
    s of simulated time, None before they happen)."""

    armed: bool
    nav_state: FlightMode
    system_status: SystemStatus
    landed_state: LandedState
    health: Health
    rc_available: bool
    fence_enabled: bool
    fence_breach: BreachType
    fence_breach_count: int
    fence_breach_time_s: float
    flight_count: int
    arming_time_s: float | None
    takeoff_time_s: float | None


@dataclass(frozen=True)
class VehicleLocalPosition:
    """``vehicle_local_position``: the estimate's position (m) and velocity (m/s), NED
    about the origin; whether the position is valid; the ground's NED down coordinate
    under the vehicle as the land detector knows it (m)."""

    position_ned: np.ndarray
    velocity_ned: np.ndarray
    position_valid: bool
    ground_down_m: float


@dataclass(frozen=True)
class VehicleGlobalPosition:
    """``vehicle_global_position``: the estimate as latitude, longitude (deg) and altitude
    (m AMSL)."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


@dataclass(frozen=True)
class VehicleAttitude:
    """``vehicle_attitude`` with ``vehicle_angular_velocity``: quaternion [w, x, y, z]
    (body FRD -> NED), Z-Y-X Euler [roll, pitch, yaw] (rad), body rates (rad/s, FRD)."""

    quaternion: np.ndarray
    euler: np.ndarray
    rates: np.ndarray


@dataclass(frozen=True)
class HomePosition:
    """``home_position``: where RTL returns to, geodetic and local NED (m); ``version``
    changes whenever home does."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    position_ned: np.ndarray
    version: int


@dataclass(frozen=True)
class BatteryStatus:
    """``battery_status``: voltage (V), current (A), state of charge (0..1), charge drawn
    (mAh) and cell voltages (V)."""

    voltage_v: float
    current_a: float
    remaining: float
    consumed_mah: float
    cell_voltages_v: tuple[float, ...]


@dataclass(frozen=True)
class SensorReadings:
    """``sensor_combined`` with the magnetometer and barometer: the latest reading of each
    simulated sensor, as the autopilot saw it: ``gyro`` (rad/s, FRD), ``accel`` (specific
    force, m/s^2, FRD), ``mag`` (gauss, FRD), ``pressure_pa`` (Pa) and the barometer's
    ``pressure_alt_m`` (m AMSL). Zero before the first reading."""

    gyro: np.ndarray
    accel: np.ndarray
    mag: np.ndarray
    pressure_pa: float
    pressure_alt_m: float


@dataclass(frozen=True)
class DistanceSensor:
    """``distance_sensor``: one reading of a rangefinder, ``time_s`` (s) the sample's time,
    ``current_distance_m`` along the sensor's axis (m, clamped to ``min_distance_m`` ..
    ``max_distance_m``), ``variance_m2`` of its noise (m^2), ``orientation`` as MAVLink's
    MAV_SENSOR_ORIENTATION (25: facing down, PITCH_270), ``signal_quality`` 0..100 (0: no
    return within the range)."""

    time_s: float
    current_distance_m: float
    min_distance_m: float
    max_distance_m: float
    variance_m2: float
    orientation: int
    signal_quality: int


@dataclass(frozen=True)
class Wind:
    """``wind``: the air's velocity over the ground at the vehicle, ``velocity_ned``
    (m/s, NED, (3,)), and the standard deviation of its gusts per axis, ``gust_std_ned``
    (m/s, (3,)). PX4 estimates it; here it is the simulated world's wind itself."""

    velocity_ned: np.ndarray
    gust_std_ned: np.ndarray


@dataclass(frozen=True)
class VehicleAttitudeSetpoint:
    """``vehicle_attitude_setpoint``: what the attitude loops fly, Z-Y-X [roll, pitch, yaw]
    (rad), and the collective thrust as a fraction 0..1 of full thrust."""

    euler: np.ndarray
    thrust: float


@dataclass(frozen=True)
class VehicleRatesSetpoint:
    """``vehicle_rates_setpoint``: body rates to turn at (rad/s, FRD) and the collective
    thrust as a fraction 0..1 of full thrust."""

    rates: np.ndarray
    thrust: float


@dataclass(frozen=True)
class PidaStatus:
    """``pida_status`` (the paper's controller): the four PIDA loops at their last control
    step, each field (4,) per channel [roll, pitch, yaw, altitude]: the setpoint and the
    measurement it was compared with (rad; altitude m above home, up), the error, the P, I,
    D and A terms of Eq 25 and the output within its limits (N m; altitude N beyond the
    hover thrust)."""

    setpoint: np.ndarray
    measurement: np.ndarray
    error: np.ndarray
    p: np.ndarray
    i: np.ndarray
    d: np.ndarray
    a: np.ndarray
    output: np.ndarray


@dataclass(frozen=True)
class PpnStatus:
    """``ppn_status``: the pure proportional navigation of the vision approach at its last
    step (``time_s``, s): the approach's state, the navigation constant N, the line of
    sight to the stop point (m, NED) with its range (m), azimuth from north and elevation
    (rad), its rotation rate (Eq 37, rad/s), the PPN acceleration (Eq 36) and the whole
    command with the closing term (m/s^2), and the velocity command it steered (m/s)."""

    time_s: float
    state: str
    nav_constant: float
    los: np.ndarray
    range_m: float
    los_azimuth: float
    los_elevation: float
    los_rate: np.ndarray
    acc_ppn: np.ndarray
    acc_cmd: np.ndarray
    velocity_cmd: np.ndarray


@dataclass(frozen=True)
class ActuatorMotors:
    """``actuator_motors``: the four rotors' commanded thrust fractions 0..1 (Eq 7 order)."""

    control: np.ndarray


@dataclass(frozen=True)
class ManualControlSetpoint:
    """``manual_control_setpoint`` (MANUAL_CONTROL, RC as PX4 takes it): pitch ``x`` and
    roll ``y`` in -1..1 (forward, right), throttle ``z`` in 0..1 (0.5 centre), yaw ``r``
    in -1..1, and when they arrived (s)."""

    time_s: float
    x: float
    y: float
    z: float
    r: float


@dataclass(frozen=True)
class MissionResult:
    """``mission_result``: the current item, the items in the mission, its state (MAVLink's
    MISSION_STATE) and whether a mode flying it is engaged."""

    current: int
    total: int
    state: int
    in_mission_mode: bool


@dataclass(frozen=True)
class OrbitStatus:
    """``orbit_status``: the circle being flown: signed radius (m, positive clockwise seen
    from above), centre latitude, longitude (deg) and altitude (m AMSL)."""

    radius_m: float
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


@dataclass(frozen=True)
class LandingTarget:
    """``landing_target_pose`` of the vision approach's latest fix: when it was taken (s),
    the target in local NED (m), its range (m), its direction off the optical axis and the
    box size (rad)."""

    time_s: float
    position_ned: np.ndarray
    range_m: float
    angle_x: float
    angle_y: float
    size_x: float
    size_y: float


@dataclass(frozen=True)
class VehicleGroundTruth:
    """The true state (never for control; PX4 SITL sends it as HIL_STATE_QUATERNION):
    quaternion, body rates (rad/s), position (m, NED), velocity (m/s, NED), and the
    position as latitude, longitude (deg) and altitude (m AMSL)."""

    quaternion: np.ndarray
    rates: np.ndarray
    position_ned: np.ndarray
    velocity_ned: np.ndarray
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


# --- what the wire asks of the flight stack --------------------------------------------------


@dataclass(frozen=True)
class OffboardSetpoint:
    """``offboard_control_mode`` with its setpoint: the latest offboard setpoint and the
    simulated time it arrived (s).

    Position stack: position, velocity and/or acceleration (local NED, m, m/s, m/s^2; None
    if not given; NaN position components keep the current value), yaw (rad) or yaw rate
    (rad/s), each None if not given. A position with a velocity is tracked with the
    velocity as its feed-forward.

    Attitude stack (SET_ATTITUDE_TARGET): ``thrust`` 0..1 (not None marks these), with
    ``attitude`` = Z-Y-X [roll, pitch, yaw] (rad) or ``body_rates`` (rad/s, FRD).
    """

    time_s: float
    position: np.ndarray | None = None
    velocity: np.ndarray | None = None
    yaw: float | None = None
    acceleration: np.ndarray | None = None
    yaw_rate: float | None = None
    attitude: np.ndarray | None = None
    body_rates: np.ndarray | None = None
    thrust: float | None = None

    @property
    def is_attitude(self) -> bool:
        return self.thrust is not None


@dataclass(frozen=True)
class FollowTarget:
    """``follow_target`` (FOLLOW_TARGET) received at ``time_s`` (s): the target at
    ``lat_deg``/``lon_deg`` (deg) and ``alt_amsl_m`` (m), moving at ``velocity_ned`` (m/s;
    None if unknown)."""

    time_s: float
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    velocity_ned: tuple[float, float, float] | None


@dataclass(frozen=True)
class GimbalSetpoint:
    """``gimbal_manager_set_attitude``: GIMBAL_MANAGER_SET_ATTITUDE or _SET_PITCHYAW from
    ``sender`` (system id, component id) at ``time_s`` (s). Angles (rad; pitch positive up,
    yaw positive right) and rates (rad/s); NaN leaves an axis's angle, or gives no rate.
    ``yaw_lock``: yaw is in the earth frame (from north) rather than the vehicle's."""

    time_s: float
    sender: tuple[int, int]
    pitch_rad: float
    yaw_rad: float
    pitch_rate_rad_s: float = float("nan")
    yaw_rate_rad_s: float = float("nan")
    yaw_lock: bool = False


@dataclass(frozen=True)
class GimbalStatus:
    """``gimbal_device_attitude_status`` and ``gimbal_manager_status`` of the camera's
    gimbal at ``time_s`` (s): its angles relative to the body (rad; pitch positive up, yaw
    positive right of the heading), its yaw from north (rad), its rates (rad/s), whether
    yaw is earth-locked, its ranges (rad) and largest rate (rad/s), who controls it
    (system id, component id; (0, 0): no one) and the region of interest it points at
    (local NED m, or None)."""

    time_s: float
    pitch_rad: float
    yaw_rad: float
    yaw_earth_rad: float
    pitch_rate_rad_s: float
    yaw_rate_rad_s: float
    yaw_lock: bool
    pitch_range_rad: tuple[float, float]
    yaw_range_rad: tuple[float, float]
    max_rate_rad_s: float
    primary_control: tuple[int, int] = (0, 0)
    secondary_control: tuple[int, int] = (0, 0)
    roi_ned: tuple[float, float, float] | None = None
    #: The device's id at its manager (1: a non-MAVLink gimbal of the autopilot).
    device_id: int = 1


@dataclass(frozen=True)
class VehicleCommand:
    """``vehicle_command``: a COMMAND_LONG or COMMAND_INT (or SET_MODE) for the flight stack.

    ``params`` are params 1-4; ``lat``/``lon`` degrees and ``alt`` metres (NaN if absent),
    in ``frame`` (MAV_FRAME; None for COMMAND_LONG, whose params 5-7 they are as given).
    ``reply_to`` is the wire's own token of where the answer goes; ``ack_as`` the command
    number the answer carries (None: the sender expects no COMMAND_ACK).
    """

    command: int
    params: tuple[float, float, float, float]
    lat: float = float("nan")
    lon: float = float("nan")
    alt: float = float("nan")
    frame: int | None = None
    reply_to: object = None
    ack_as: int | None = None
    #: The sender's (system id, component id), where the wire knows it.
    sender: tuple[int, int] | None = None


@dataclass(frozen=True)
class VehicleCommandAck:
    """``vehicle_command_ack``: the result of a ``VehicleCommand``, for its ``reply_to``;
    ``mission`` the mission's state right after the command, for a command the answer of
    which is MISSION_CURRENT (None for the others); ``progress`` percent done of a command
    IN_PROGRESS."""

    command: VehicleCommand
    result: Result
    mission: MissionResult | None = None
    #: Percent done of a command still IN_PROGRESS (COMMAND_ACK.progress).
    progress: int = 0


class LogMessage(NamedTuple):
    """``mavlink_log``: a status text for the ground stations."""

    severity: Severity
    text: str


@dataclass(frozen=True)
class CameraSpec:
    """What a camera is: vendor and model, its lens (focal length, mm) and sensor (mm),
    its image (px) and frame rate (Hz of simulated time), the horizontal field of view
    (deg) and the firmware version (CAMERA_INFORMATION's packing: 0xDDCCBBAA = A.B.C.D)."""

    vendor: str
    model: str
    focal_length_mm: float
    sensor_width_mm: float
    sensor_height_mm: float
    width_px: int
    height_px: int
    rate_hz: float
    hfov_deg: float
    firmware_version: int = 0


@dataclass(frozen=True)
class CameraCaptureStatus:
    """``camera_capture_status``: the camera's mode (MAV_CAMERA_MODE), whether an interval
    capture runs and at which interval (s), the images taken since the storage was last
    formatted, and the simulated time (s) the last capture started (NaN if none)."""

    mode: int
    capturing: bool
    interval_s: float
    image_count: int
    capture_started_s: float = float("nan")


@dataclass(frozen=True)
class CameraImageCaptured:
    """``camera_capture``: one photo taken at ``time_s`` (simulated s), ``index`` its
    sequence number (0 first since the storage was formatted), where the estimate put the
    vehicle then (deg, m AMSL, m above home; NaN without a position estimate) and its
    attitude (quaternion w x y z, body to NED), the image's path relative to the files
    root ('' when writing failed) and whether it was written."""

    time_s: float
    index: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    relative_alt_m: float
    quaternion: tuple[float, float, float, float]
    file: str
    written: bool


@dataclass(frozen=True)
class StorageStatus:
    """The camera's storage: the disk holding its folder (MiB) and the images kept."""

    total_mib: float
    used_mib: float
    available_mib: float
    image_count: int


@dataclass(frozen=True)
class VideoStreamInfo:
    """One video stream as VIDEO_STREAM_INFORMATION names it: its name and URI (e.g.
    ``udp://0.0.0.0:5600``), resolution (px), frame rate (Hz), bit rate (bit/s), encoding
    (MAV_VIDEO_STREAM_ENCODING), type (MAV_VIDEO_STREAM_TYPE), horizontal field of view
    (deg) and whether it streams now."""

    name: str
    uri: str
    width_px: int
    height_px: int
    framerate_hz: float
    bitrate_bps: int
    encoding: int
    stream_type: int
    hfov_deg: float
    streaming: bool
