"""One hosted vehicle: its flight stack, MAVLink endpoint, parameter file and logs.

``VehicleHost`` is everything of one SITL instance but the pacing: the ``Vehicle``, its
``MavlinkEndpoint`` on the instance's two UDP links (binding raises ``OSError`` if a port is
taken), the parameter file it persists to and the plans file beside it
(``autopilot.services.dataman``), its folder (``autopilot.vehicle.rootfs``: flight logs,
the FTP root), its ``.tlog`` and, with a ``world``, its camera
and perception (``autopilot.vehicle.vision_task``) and with ``video`` too the camera's
RTP video stream (``autopilot.video``). A ``pida-sitl`` process hosts one
(``autopilot.vehicle.process.SitlProcess``); a ``pida-swarm`` process hosts many on one
scheduler (``autopilot.vehicle.swarm_process``). The scheduler calls its ticks in
simulated time; ``poll`` answers what waits on its sockets.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from pathlib import Path
from typing import TYPE_CHECKING

from autopilot.logging.logger import FlightLogger
from autopilot.mavlink.endpoint import MavlinkEndpoint
from autopilot.mavlink.link_options import LinkOptions
from autopilot.mavlink.timeline import (
    FlightLog,
    FlightRecorder,
    MavlinkTimeline,
    ReplayTimeline,
)
from autopilot.mavlink.tlog import TlogWriter
from autopilot.params.persistence import ParamFile
from autopilot.services.dataman import PlanFile, decode_plans, encode_plans, plans_file_for
from autopilot.services.vehicle_link import SoftwareVersion, VehicleServices
from autopilot.vehicle.core import HOVER_THRUST
from autopilot.vehicle.gimbal_control import GimbalControl
from autopilot.vehicle.rootfs import InstanceRoot
from autopilot.vehicle.topics import PublishedTopics
from autopilot.vehicle.vehicle import Vehicle, vehicle_registry
from autopilot.vehicle.version import software_version
from common.geodesy import PX4_SITL_HOME, GeoPoint
from common.records import Severity

if TYPE_CHECKING:
    from autopilot.video.video_task import VideoOptions


def _software_hash(software: SoftwareVersion) -> str:
    """The source's git commit, or without one the SHA-1 of the package version (hex)."""
    return software.git_hash or hashlib.sha1(software.version.encode()).hexdigest()


class VehicleHost:
    """One SITL instance's vehicle and MAVLink side (see module docstring)."""

    def __init__(
        self,
        instance: int = 0,
        home: GeoPoint = PX4_SITL_HOME,
        seed: int = 0,
        log_dir: Path | None = None,
        link_options: LinkOptions | None = None,
        params_file: Path | None = None,
        world: str | None = None,
        load_params: str | Path | None = None,
        replay: FlightLog | None = None,
        root_dir: Path | None = None,
        video: VideoOptions | None = None,
    ) -> None:
        self.instance = instance
        if root_dir is None and params_file is not None:
            root_dir = Path(params_file).parent
        #: The instance's folder (``autopilot.vehicle.rootfs``): logs, the FTP root.
        self.root = InstanceRoot(root_dir, instance)
        params = vehicle_registry(load_params)
        if replay is not None:
            params.update(replay.header["params"])
        params.set("MAV_SYS_ID", instance + 1)
        self.param_file: ParamFile | None = None
        if params_file is not None:
            self.param_file = ParamFile(params, Path(params_file))
            self.param_file.load()
        self.vehicle = Vehicle(origin=home, seed=seed, params=params)
        self.vehicle.save_params = self.save_params
        # The plans persist with the parameters (PX4's dataman), beside their file.
        self.plan_file: PlanFile | None = None
        if params_file is not None:
            self.plan_file = PlanFile(plans_file_for(Path(params_file)))
            self.plan_file.load(self.vehicle.missions)
            self.vehicle.missions.on_change = self.save_plans
        if replay is not None and replay.header.get("plans") is not None:
            plans = decode_plans(replay.header["plans"], sorted(self.vehicle.missions.plans))
            for mission_type, items in plans.items():
                self.vehicle.missions.replace(mission_type, items)
        self.unix_start_s = time.time() if replay is None else replay.header["unix_start_s"]
        self.tlog: TlogWriter | None = None
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(self.unix_start_s))
        self.vision = None
        if world is not None:
            from autopilot.vehicle.vision_task import CAMERA_TILT_RAD, VisionTask

            # The camera rides a gimbal (PX4 SITL has one where its model carries a camera);
            # its neutral pitch is the approach's fixed tilt.
            self.vehicle.gimbal = GimbalControl(self.sysid, neutral_pitch_rad=CAMERA_TILT_RAD)

            vision_log = None
            if log_dir is not None:
                vision_log = Path(log_dir) / f"{stamp}-instance{instance}-vision.npz"
            self.vision = VisionTask(self.vehicle, world, seed=seed, log_path=vision_log)
        #: The left camera's RTP video stream (``autopilot.video``), with a world and video.
        self.video = None
        if replay is not None and replay.header.get("video") is not None:
            # As in the flight: the stream decides when the camera renders, and the camera
            # component answers for it.
            from autopilot.video.video_task import VideoOptions

            video = VideoOptions(**replay.header["video"])
        if self.vision is not None and video is not None:
            from autopilot.video.video_task import open_video_stream

            self.video = open_video_stream(self.vision, video)
        #: The camera's photos (``autopilot.vehicle.camera_capture``), with a world; its
        #: MAVLink component is the endpoint's ``camera``; mission camera items use it.
        self.camera = None
        if self.vision is not None:
            from autopilot.vehicle.camera_capture import CameraCapture

            self.camera = CameraCapture(self.vision, PublishedTopics(self.vehicle), self.root.path)
            self.vehicle.mission.camera = self.camera
        if log_dir is not None:
            self.tlog = TlogWriter(
                Path(log_dir) / f"{stamp}-instance{instance}.tlog",
                lambda: self.unix_start_s + self.vehicle.time_s,
            )
        v = self.vehicle
        # A replay flies the software version of its flight (its AUTOPILOT_VERSION, shell
        # and log name that commit, not the one checked out now).
        if replay is not None and replay.header.get("software") is not None:
            software = SoftwareVersion(**replay.header["software"])
        else:
            software = software_version()
        self.software = software
        #: The flight logger (PX4's logger: a ULog per flight in the instance's log folder).
        self.logger = FlightLogger(
            v,
            self.root.log_dir,
            lambda: self.unix_start_s,
            self.sysid,
            lambda: _software_hash(software),
        )
        services = VehicleServices(
            topics=PublishedTopics(v),
            inbox=v.inbox,
            outbox=v.outbox,
            params=v.params,
            missions=v.missions,
            on_param_change=self._param_changed,
            save_params=self.save_params,
            hover_thrust=HOVER_THRUST,
            files_root=self.root.path,
            logger_status=self.logger.status,
            software=lambda: software,
            video=self.video,
            camera=self.camera,
        )
        if replay is not None:
            timeline = ReplayTimeline(replay)
        elif log_dir is not None:
            header = self._replay_header(seed, home, world, stamp)
            timeline = MavlinkTimeline(
                FlightRecorder(Path(log_dir) / f"{stamp}-instance{instance}.replay", header)
            )
        else:
            timeline = MavlinkTimeline()
        try:
            self.endpoint = MavlinkEndpoint(
                services,
                instance,
                link_options,
                on_packet=self.tlog.write if self.tlog is not None else None,
                timeline=timeline,
            )
        except OSError:
            if self.video is not None:
                self.video.close()
            self._close_logs()
            self.root.close()
            raise
        self.endpoint.unix_start_s = self.unix_start_s

    def _replay_header(self, seed: int, home: GeoPoint, world: str | None, stamp: str) -> dict:
        """What a replay needs to start the same vehicle: everything but the inbound
        traffic (``autopilot.mavlink.timeline``)."""
        missions = self.vehicle.missions
        return {
            "instance": self.instance,
            "seed": seed,
            "home": [home.lat_deg, home.lon_deg, home.alt_amsl_m],
            "world": world,
            "video": None if self.video is None else dataclasses.asdict(self.video.options),
            "unix_start_s": self.unix_start_s,
            "tlog": f"{stamp}-instance{self.instance}.tlog",
            "params": self.vehicle.params.values(),
            "plans": encode_plans(missions) if any(missions.versions.values()) else None,
            "software": dataclasses.asdict(self.software),
        }

    @property
    def sysid(self) -> int:
        return self.instance + 1

    def _param_changed(self, name: str) -> None:
        """A client set parameter ``name``: the flight stack applies it, the log notes it."""
        self.vehicle.on_param_changed(name)
        self.logger.param_changed(name)

    def save_params(self) -> None:
        """Rewrite the parameter file (if any) with the changed parameters."""
        if self.param_file is None:
            return
        try:
            self.param_file.save()
        except OSError as exc:
            self.vehicle.commander.say(
                Severity.ERROR, f"Parameters not saved to {self.param_file.path}: {exc.strerror}"
            )

    def save_plans(self, _mission_type: int = 0) -> None:
        """Rewrite the plans file (if any) after a plan changed."""
        if self.plan_file is None:
            return
        try:
            self.plan_file.save(self.vehicle.missions)
        except OSError as exc:
            self.vehicle.commander.say(
                Severity.ERROR, f"Plans not saved to {self.plan_file.path}: {exc.strerror}"
            )

    # -- what the scheduler calls ---------------------------------------------------------

    def navigation_tick(self) -> None:
        self.vehicle.navigation_tick()
        self.logger.tick()

    def mavlink_tick(self, speed_factor: float) -> None:
        """Send what is due; ``speed_factor`` (simulated s per wall s lately) scales the
        timeouts of inputs that arrive at a wall-clock rate."""
        self.vehicle.time_scale = speed_factor
        self.endpoint.tick(speed_factor)

    def physics_ticks(self, n: int) -> None:
        self.vehicle.physics_ticks(n)

    def fileno_list(self) -> list[int]:
        return self.endpoint.fileno_list()

    def poll(self) -> int:
        """Answer what waits on the links; the messages handled."""
        return self.endpoint.poll()

    def close(self) -> None:
        self.endpoint.close()
        if self.video is not None:
            self.video.close()
            self.video = None
        if self.vision is not None:
            self.vision.close()
            self.vision = None
        self.logger.close()
        self._close_logs()
        self.root.close()

    def _close_logs(self) -> None:
        if self.tlog is not None:
            self.tlog.close()
            self.tlog = None
