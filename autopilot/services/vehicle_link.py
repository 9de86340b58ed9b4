"""What passes between the MAVLink side and the flight stack of one vehicle.

As PX4's mavlink module reads uORB topics and publishes ``vehicle_command``, the MAVLink
side (``autopilot.mavlink``) reads the records the flight stack publishes through a
``VehicleTopics`` and leaves what it receives in the flight stack's ``VehicleInbox``:
commands, offboard and manual-control setpoints, follow-me fixes, ground-station
heartbeats. The flight stack takes them at its next navigation tick and answers through
its ``VehicleOutbox``: command results, status texts, mission items reached. Neither side
holds the other; the composition root (``autopilot.vehicle.process``) hands both the same
inbox and outbox.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from autopilot.params.registry import ParamRegistry
from autopilot.services.mission_store import MissionStore
from common.geodesy import GeoPoint
from common.records import (
    ActuatorMotors,
    BatteryStatus,
    CameraCaptureStatus,
    CameraImageCaptured,
    CameraSpec,
    DistanceSensor,
    FollowTarget,
    GimbalSetpoint,
    GimbalStatus,
    GpsFix,
    HomePosition,
    LandingTarget,
    LogMessage,
    ManualControlSetpoint,
    MissionResult,
    OffboardSetpoint,
    OrbitStatus,
    PidaStatus,
    PpnStatus,
    SensorReadings,
    Severity,
    StorageStatus,
    TrajectorySetpoint,
    VehicleAttitude,
    VehicleAttitudeSetpoint,
    VehicleCommand,
    VehicleCommandAck,
    VehicleGlobalPosition,
    VehicleGroundTruth,
    VehicleLocalPosition,
    VehicleRatesSetpoint,
    VehicleStatus,
    VideoStreamInfo,
    Wind,
)

#: Status texts kept for the wire (the oldest dropped beyond this).
LOG_MESSAGES_KEPT = 64
#: Status texts kept for the shell's ``dmesg`` (the oldest dropped beyond this).
LOG_HISTORY_KEPT = 256

#: What ``VehicleServices.logger_status`` says of a vehicle without a flight logger.
LOGGER_NOT_RUNNING = "INFO  [logger] logger not running"


class VehicleTopics(Protocol):
    """The latest record of each topic the flight stack publishes (read-only).

    ``time_s`` is the simulated time (s), ``origin`` the geodetic point of the local NED
    origin. A topic that has nothing to say now is None: no GPS fix yet, no home, no
    attitude setpoint while not flying, ...
    """

    @property
    def time_s(self) -> float: ...
    @property
    def origin(self) -> GeoPoint: ...
    @property
    def vehicle_status(self) -> VehicleStatus: ...
    @property
    def home_version(self) -> int:
        """Incremented whenever home is set (0: not set yet)."""
        ...

    @property
    def status_signature(self) -> tuple:
        """What ``vehicle_status`` says of arming, mode, landed state, armability, system
        status and fence breach, cheaply, for noticing a change at once."""
        ...

    @property
    def vehicle_local_position(self) -> VehicleLocalPosition: ...
    @property
    def vehicle_global_position(self) -> VehicleGlobalPosition: ...
    @property
    def vehicle_attitude(self) -> VehicleAttitude: ...
    @property
    def vehicle_gps_position(self) -> GpsFix | None: ...
    @property
    def home_position(self) -> HomePosition | None: ...
    @property
    def battery_status(self) -> BatteryStatus: ...
    @property
    def sensor_readings(self) -> SensorReadings: ...
    @property
    def distance_sensor(self) -> DistanceSensor:
        """The downward rangefinder's latest reading."""
        ...

    @property
    def wind(self) -> Wind:
        """The wind at the vehicle."""
        ...

    @property
    def vehicle_attitude_setpoint(self) -> VehicleAttitudeSetpoint | None: ...
    @property
    def vehicle_rates_setpoint(self) -> VehicleRatesSetpoint | None: ...
    @property
    def pida_status(self) -> PidaStatus | None: ...
    @property
    def ppn_status(self) -> PpnStatus | None: ...
    @property
    def trajectory_setpoint(self) -> TrajectorySetpoint | None: ...
    @property
    def actuator_motors(self) -> ActuatorMotors: ...
    @property
    def manual_control_setpoint(self) -> ManualControlSetpoint | None: ...
    @property
    def mission_result(self) -> MissionResult: ...
    @property
    def orbit_status(self) -> OrbitStatus | None: ...
    @property
    def landing_target(self) -> LandingTarget | None: ...
    @property
    def approach_state(self) -> str | None: ...
    @property
    def ground_truth(self) -> VehicleGroundTruth: ...
    @property
    def gimbal_status(self) -> GimbalStatus | None:
        """The camera's gimbal (None: the vehicle has none)."""
        ...


class TopicSnapshot:
    """``topics`` as they stand now, each record read from them once and then reused: for
    the messages of one telemetry tick, which read the same few records many times while
    the flight stack does not run. Take a new snapshot for the next tick."""

    def __init__(self, topics: VehicleTopics) -> None:
        self._topics = topics

    def __getattr__(self, name: str) -> object:
        value = getattr(self._topics, name)
        setattr(self, name, value)  # later reads find it without coming here
        return value


@dataclass
class VehicleInbox:
    """What the wire received for the flight stack, not yet taken.

    ``commands`` in arrival order; of the setpoint streams only the latest matters:
    ``offboard`` (the latest offboard setpoint), ``manual`` (sticks), ``follow_targets``
    (fixes since the last tick); ``gcs_heartbeats`` counts ground-station heartbeats.
    """

    commands: deque[VehicleCommand] = field(default_factory=deque)
    offboard: OffboardSetpoint | None = None
    manual: ManualControlSetpoint | None = None
    follow_targets: deque[FollowTarget] = field(default_factory=deque)
    gcs_heartbeats: int = 0
    #: Gimbal angles and rates from the wire (GIMBAL_MANAGER_SET_ATTITUDE, ...), in order.
    gimbal_setpoints: deque[GimbalSetpoint] = field(default_factory=lambda: deque(maxlen=16))

    def submit(self, command: VehicleCommand) -> None:
        self.commands.append(command)


@dataclass
class VehicleOutbox:
    """What the flight stack has for the wire: command results, status texts and the
    mission items reached, in order, each taken once."""

    acks: deque[VehicleCommandAck] = field(default_factory=deque)
    log_messages: deque[LogMessage] = field(default_factory=lambda: deque(maxlen=LOG_MESSAGES_KEPT))
    items_reached: deque[int] = field(default_factory=deque)
    #: The latest status texts the wire took, oldest first (the shell's ``dmesg``).
    log_history: deque[LogMessage] = field(default_factory=lambda: deque(maxlen=LOG_HISTORY_KEPT))
    #: Status texts the wire took since the start (``log_history`` holds the last of them).
    sent_count: int = 0

    def say(self, severity: Severity | int, text: str) -> None:
        """Queue a status text."""
        self.log_messages.append(LogMessage(Severity(int(severity)), text))

    def take_log_message(self) -> LogMessage:
        """The oldest status text not yet sent (IndexError if none), kept in
        ``log_history`` from now on."""
        message = self.log_messages.popleft()
        self.log_history.append(message)
        self.sent_count += 1
        return message


class CameraControl(Protocol):
    """The vehicle's camera (``autopilot.vehicle.camera_capture``), as its MAVLink
    component (``autopilot.mavlink.camera_component``) drives it. Arguments are checked by
    the caller: intervals finite and positive (s of simulated time), counts >= 0."""

    @property
    def spec(self) -> CameraSpec: ...
    @property
    def captured(self) -> deque[CameraImageCaptured]:
        """Photos taken and not yet announced, oldest first (the wire takes them)."""
        ...

    def status(self) -> CameraCaptureStatus: ...
    def set_mode(self, mode: int) -> bool:
        """MAV_CAMERA_MODE ``mode``; False if the camera has no such mode."""
        ...

    def start_capture(self, interval_s: float, count: int) -> None:
        """``count`` photos (0: until stopped) ``interval_s`` apart, the first at the next
        frame."""
        ...

    def stop_capture(self) -> None: ...
    def storage(self) -> StorageStatus: ...
    def format_storage(self) -> None:
        """Remove every image; the sequence starts again at 0."""
        ...

    def record(self, index: int) -> CameraImageCaptured | None:
        """The record of photo ``index`` (None if not kept)."""
        ...


class VideoStreamControl(Protocol):
    """The vehicle's video stream (``autopilot.video``): what it is, start and stop."""

    def information(self) -> VideoStreamInfo: ...
    def start(self) -> bool:
        """Start streaming; False if it cannot."""
        ...

    def stop(self) -> None: ...


@dataclass(frozen=True)
class SoftwareVersion:
    """The vehicle's own software, as the shell's ``ver`` reports it: the package's name
    and version, and the git commit (40 hex digits), branch and commit time (UTC,
    ``%b %d %Y %H:%M:%S`` as PX4's build date) of its source; '' where unknown (not run
    from a git checkout)."""

    name: str = "pida-sitl"
    version: str = ""
    git_hash: str = ""
    git_branch: str = ""
    commit_time: str = ""


@dataclass
class VehicleServices:
    """Everything the MAVLink side of one vehicle is given: its published ``topics``, its
    ``inbox`` and ``outbox``, its parameters (with ``on_param_change`` called with the name
    of each one a client sets, and ``save_params`` to write them to disk, which may take
    milliseconds), its stored plans (``missions``), and the offboard thrust (0..1) that
    holds a hover, and the instance's folder (``files_root``); ``logger_status`` is PX4's
    ``logger status`` text of the flight logger (``autopilot.logging``): whether it logs,
    the file, the bytes written and for how long."""

    topics: VehicleTopics
    inbox: VehicleInbox
    outbox: VehicleOutbox
    params: ParamRegistry
    missions: MissionStore
    on_param_change: Callable[[str], None]
    hover_thrust: float
    save_params: Callable[[], None] = lambda: None
    #: The instance's folder (PX4 SITL's ``rootfs/N``): the FTP root, logs in ``log/``.
    files_root: Path | None = None
    #: PX4's ``logger status`` text, one line each (``INFO  [logger] ...``).
    logger_status: Callable[[], str] = lambda: LOGGER_NOT_RUNNING
    #: The vehicle's software version (looked up when first asked: it may read git).
    software: Callable[[], SoftwareVersion] = SoftwareVersion
    #: The camera (with ``--world``; None without): its own MAVLink component.
    camera: CameraControl | None = None
    #: The video stream of the camera (None when there is none).
    video: VideoStreamControl | None = None
