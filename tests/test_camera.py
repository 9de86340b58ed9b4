"""The camera: its MAVLink component (id 100), its photos and their files, mission items.

Unit tests drive ``autopilot.mavlink.camera_component.CameraComponent`` over a recording
link and ``autopilot.vehicle.camera_capture.CameraCapture`` with synthetic frames; the
slow ones fly a ``pida-sitl --world paper-room`` vehicle with MAVSDK (classic and native)
and pymavlink.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink.camera_component import CAMERA_COMPONENT_ID, CameraComponent
from autopilot.navigator.mission import MissionExecutor
from autopilot.vehicle.camera_capture import CameraCapture, camera_spec, depth_mm
from common.geodesy import PX4_SITL_HOME
from common.records import (
    VehicleAttitude,
    VehicleGlobalPosition,
    VehicleLocalPosition,
    VideoStreamInfo,
)
from sim.camera import CameraIntrinsics, StereoRig

MAV = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


# -- fakes ---------------------------------------------------------------------------------


class RecordingLink:
    """A link that keeps what is sent, packed and parsed back as a client would see it."""

    def __init__(self, name: str = "api") -> None:
        self.name = name
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.sent: list = []

    def send(self, msg, to=None, addresses=None) -> None:
        buf = msg.pack(self.mav)
        self.sent.append(mavlink.MAVLink(None).parse_char(buf))

    def of(self, kind: str) -> list:
        return [m for m in self.sent if m.get_type() == kind]


@dataclass
class FakeStatus:
    armed: bool = True


@dataclass
class FakeTopics:
    time_s: float = 0.0
    origin: object = PX4_SITL_HOME
    home_position: object = None
    vehicle_status: FakeStatus = field(default_factory=FakeStatus)
    north_m: float = 0.0

    @property
    def vehicle_local_position(self) -> VehicleLocalPosition:
        return VehicleLocalPosition(np.array([self.north_m, 0.0, -5.0]), np.zeros(3), True, 0.0)

    @property
    def vehicle_global_position(self) -> VehicleGlobalPosition:
        h = PX4_SITL_HOME
        lat = h.lat_deg + self.north_m / 111_000
        return VehicleGlobalPosition(lat, h.lon_deg, h.alt_amsl_m + 5)

    @property
    def vehicle_attitude(self) -> VehicleAttitude:
        return VehicleAttitude(np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3))


@dataclass
class FakeFrame:
    time_s: float
    left: np.ndarray
    right: np.ndarray
    depth: np.ndarray


class FakeVision:
    """The camera task as the capture sees it: its rig, demands and listeners."""

    def __init__(self) -> None:
        self.rig = StereoRig(intrinsics=CameraIntrinsics.from_fov(64, 48), rate_hz=5.0)
        self.frame_demands: list = []
        self.frame_listeners: list = []
        self.rendered = 0

    def tick(self, topics: FakeTopics) -> None:
        """One camera period: a frame when someone needs one."""
        if not any(d(topics.time_s) for d in self.frame_demands):
            return
        self.rendered += 1
        k = self.rig.intrinsics
        # Smooth (JPEG keeps it close), different in each frame.
        u = np.arange(k.width)[None, :, None] * 3 + np.arange(3) * 40 + self.rendered
        left = np.broadcast_to(u + np.arange(k.height)[:, None, None], (k.height, k.width, 3))
        left = (left % 256).astype(np.uint8)
        depth = np.full((k.height, k.width), 2.5, np.float32)
        depth[0, 0] = np.inf
        frame = FakeFrame(topics.time_s, left, left[:, ::-1].copy(), depth)
        for listener in self.frame_listeners:
            listener(frame, None)


def _run(vision: FakeVision, topics: FakeTopics, seconds: float, speed_mps: float = 0.0):
    """``seconds`` of camera periods, moving north at ``speed_mps``."""
    period = 1.0 / vision.rig.rate_hz
    for _ in range(round(seconds / period)):
        topics.time_s = round(topics.time_s + period, 6)
        topics.north_m += speed_mps * period
        vision.tick(topics)


@pytest.fixture
def capture(tmp_path: Path):
    topics = FakeTopics()
    vision = FakeVision()
    return CameraCapture(vision, topics, tmp_path), vision, topics


class FakeVideo:
    def __init__(self) -> None:
        self.streaming = False

    def information(self) -> VideoStreamInfo:
        return VideoStreamInfo(
            "left", "udp://0.0.0.0:5600", 320, 240, 5.0, 1_000_000,
            mavlink.VIDEO_STREAM_ENCODING_H264, mavlink.VIDEO_STREAM_TYPE_RTPUDP, 60.0,
            self.streaming,
        )  # fmt: skip

    def start(self) -> bool:
        self.streaming = True
        return True

    def stop(self) -> None:
        self.streaming = False


class WallClock:
    def __init__(self) -> None:
        self.now_s = 0.0

    def __call__(self) -> float:
        return self.now_s


def _component(capture, video=None, clock=None):
    cam, _vision, topics = capture
    link = RecordingLink()
    clock = clock or WallClock()
    component = CameraComponent(cam, video, {"api": link}, topics, clock, lambda: 1e9)
    return component, link


def _command(component, link, command: int, *params: float, target: int = CAMERA_COMPONENT_ID):
    p = list(params) + [0.0] * (7 - len(params))
    msg = MAV.command_long_encode(1, target, command, 0, *p)
    msg = mavlink.MAVLink(None).parse_char(msg.pack(MAV))
    link.sent.clear()
    component.handle(msg, ("127.0.0.1", 14540), link)
    (ack,) = link.of("COMMAND_ACK")
    assert ack.command == command
    return ack.result


# -- the component ------------------------------------------------------------------------


def test_heartbeat_is_the_cameras_own(capture):
    component, link = _component(capture)
    component.tick()
    (beat,) = link.of("HEARTBEAT")
    assert beat.get_srcComponent() == CAMERA_COMPONENT_ID
    assert beat.type == mavlink.MAV_TYPE_CAMERA
    assert beat.autopilot == mavlink.MAV_AUTOPILOT_INVALID
    link.sent.clear()
    component.tick()
    assert not link.of("HEARTBEAT")  # 1 Hz, not every tick


def test_information_gives_the_rigs_intrinsics(capture):
    component, link = _component(capture)
    info_id = mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION
    assert _command(component, link, mavlink.MAV_CMD_REQUEST_MESSAGE, info_id) == 0
    (info,) = link.of("CAMERA_INFORMATION")
    assert info.get_srcComponent() == CAMERA_COMPONENT_ID
    k = capture[1].rig.intrinsics
    assert (info.resolution_h, info.resolution_v) == (k.width, k.height)
    # The focal length over the sensor width is the pixel focal length over the width.
    assert info.focal_length / info.sensor_size_h == pytest.approx(k.fu / k.width, rel=1e-6)
    assert info.sensor_size_v / info.sensor_size_h == pytest.approx(k.height / k.width)
    assert info.flags & mavlink.CAMERA_CAP_FLAGS_CAPTURE_IMAGE
    assert info.flags & mavlink.CAMERA_CAP_FLAGS_HAS_MODES
    assert not info.flags & mavlink.CAMERA_CAP_FLAGS_HAS_VIDEO_STREAM
    assert info.vendor_name and info.model_name
    assert _command(component, link, mavlink.MAV_CMD_REQUEST_CAMERA_INFORMATION, 1) == 0
    assert link.of("CAMERA_INFORMATION")


def test_legacy_requests_as_qgroundcontrol_sends_them(capture):
    component, link = _component(capture, FakeVideo())
    for command, params, kind in [
        (mavlink.MAV_CMD_REQUEST_CAMERA_SETTINGS, (1,), "CAMERA_SETTINGS"),
        (mavlink.MAV_CMD_REQUEST_CAMERA_CAPTURE_STATUS, (1,), "CAMERA_CAPTURE_STATUS"),
        (mavlink.MAV_CMD_REQUEST_STORAGE_INFORMATION, (0, 1), "STORAGE_INFORMATION"),
        (mavlink.MAV_CMD_REQUEST_VIDEO_STREAM_INFORMATION, (0,), "VIDEO_STREAM_INFORMATION"),
        (mavlink.MAV_CMD_REQUEST_VIDEO_STREAM_STATUS, (1,), "VIDEO_STREAM_STATUS"),
    ]:
        assert _command(component, link, command, *params) == 0
        assert len(link.of(kind)) == 1, kind
    assert _command(component, link, mavlink.MAV_CMD_REQUEST_STORAGE_INFORMATION, 3, 1) == 2
    assert _command(component, link, mavlink.MAV_CMD_REQUEST_VIDEO_STREAM_STATUS, 2) == 2
    assert _command(component, link, mavlink.MAV_CMD_REQUEST_CAMERA_SETTINGS, 0) == 0
    assert not link.of("CAMERA_SETTINGS")


def test_modes(capture):
    component, link = _component(capture)
    settings_id = mavlink.MAVLINK_MSG_ID_CAMERA_SETTINGS
    assert _command(component, link, mavlink.MAV_CMD_SET_CAMERA_MODE, 0, 1) == 0
    _command(component, link, mavlink.MAV_CMD_REQUEST_MESSAGE, settings_id)
    assert link.of("CAMERA_SETTINGS")[0].mode_id == mavlink.CAMERA_MODE_VIDEO
    for bad in (7, math.nan, 0.5, -1):
        assert _command(component, link, mavlink.MAV_CMD_SET_CAMERA_MODE, 0, bad) == 2
    _command(component, link, mavlink.MAV_CMD_REQUEST_MESSAGE, settings_id)
    assert link.of("CAMERA_SETTINGS")[0].mode_id == mavlink.CAMERA_MODE_VIDEO


def test_single_photo_announced_with_its_geotag_and_file(capture):
    component, link = _component(capture)
    cam, vision, topics = capture
    topics.north_m = 3.0
    assert _command(component, link, mavlink.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1, 1) == 0
    # A retransmission (same sequence number) takes no second photo.
    assert _command(component, link, mavlink.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1, 1) == 0
    _run(vision, topics, 1.0)
    link.sent.clear()
    component.tick()
    (shot,) = link.of("CAMERA_IMAGE_CAPTURED")
    (trigger,) = link.of("CAMERA_TRIGGER")
    assert shot.get_srcComponent() == CAMERA_COMPONENT_ID
    assert trigger.get_srcComponent() == 1 and trigger.seq == shot.image_index == 0
    g = topics.vehicle_global_position
    assert shot.lat == round(g.lat_deg * 1e7) and shot.alt == round(g.alt_amsl_m * 1000)
    assert shot.relative_alt == 5000  # above home (the origin until home is set)
    assert shot.capture_result == 1
    url = shot.file_url
    assert url.startswith("mftp:///DCIM/")
    path = cam.root / url.removeprefix("mftp:///")
    assert path.is_file()
    assert path.with_name(path.stem + "_right.jpg").is_file()
    assert path.with_name(path.stem + "_depth.png").is_file()
    assert vision.rendered == 1  # rendered for the photo only


def test_same_sequence_number_later_is_a_new_photo(capture):
    clock = WallClock()
    component, link = _component(capture, clock=clock)
    cam, vision, topics = capture
    _command(component, link, mavlink.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1, 1)
    _run(vision, topics, 0.4)
    clock.now_s += 10.0  # a new client session numbering from 1 again
    _command(component, link, mavlink.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1, 1)
    _run(vision, topics, 0.4)
    assert cam.image_count == 2


def test_interval_and_count(capture):
    component, link = _component(capture)
    _cam, vision, topics = capture
    assert _command(component, link, mavlink.MAV_CMD_IMAGE_START_CAPTURE, 0, 1.0, 5) == 0
    _run(vision, topics, 10.0)
    component.tick()
    shots = link.of("CAMERA_IMAGE_CAPTURED")
    assert [s.image_index for s in shots] == [0, 1, 2, 3, 4]
    times = np.array([s.time_boot_ms for s in shots]) / 1000
    assert np.allclose(np.diff(times), 1.0)
    # Rendered for the photos only, not at every camera period.
    assert vision.rendered == 5


def test_interval_until_stopped_and_status(capture):
    component, link = _component(capture)
    cam, vision, topics = capture
    status_id = mavlink.MAVLINK_MSG_ID_CAMERA_CAPTURE_STATUS
    assert _command(component, link, mavlink.MAV_CMD_IMAGE_START_CAPTURE, 0, 0.5, 0) == 0
    _run(vision, topics, 2.0)
    _command(component, link, mavlink.MAV_CMD_REQUEST_MESSAGE, status_id)
    (status,) = link.of("CAMERA_CAPTURE_STATUS")
    assert status.image_status == 2 and status.image_interval == pytest.approx(0.5)
    assert status.image_count == 4
    assert _command(component, link, mavlink.MAV_CMD_IMAGE_STOP_CAPTURE) == 0
    _run(vision, topics, 2.0)
    assert cam.image_count == 4
    _command(component, link, mavlink.MAV_CMD_REQUEST_MESSAGE, status_id)
    assert link.of("CAMERA_CAPTURE_STATUS")[0].image_status == 0


@pytest.mark.parametrize(
    "params",
    [
        (0, math.nan, 5),  # NaN interval
        (0, 1.0, -1),  # negative count
        (0, 1.0, math.nan),
        (0, -1.0, 3),  # negative interval
        (0, 0.0, 3),  # several photos without an interval
        (0, 1.0, 2.5),
    ],
)
def test_bad_capture_is_denied(capture, params):
    component, link = _component(capture)
    cam, vision, topics = capture
    assert _command(component, link, mavlink.MAV_CMD_IMAGE_START_CAPTURE, *params) == 2
    _run(vision, topics, 2.0)
    assert cam.image_count == 0 and vision.rendered == 0


def test_storage_information_and_format(capture):
    component, link = _component(capture)
    cam, vision, topics = capture
    storage_id = mavlink.MAVLINK_MSG_ID_STORAGE_INFORMATION
    _command(component, link, mavlink.MAV_CMD_IMAGE_START_CAPTURE, 0, 0.2, 3)
    _run(vision, topics, 1.0)
    assert len(list(cam.folder.glob("IMG_*"))) == 9
    _command(component, link, mavlink.MAV_CMD_REQUEST_MESSAGE, storage_id)
    (info,) = link.of("STORAGE_INFORMATION")
    assert info.status == mavlink.STORAGE_STATUS_READY
    assert info.total_capacity > info.available_capacity > 0
    assert 0 < info.used_capacity <= info.total_capacity - info.available_capacity
    assert _command(component, link, mavlink.MAV_CMD_STORAGE_FORMAT, 1, 0) == 2  # unconfirmed
    assert _command(component, link, mavlink.MAV_CMD_STORAGE_FORMAT, 5, 1) == 2  # no such
    assert cam.folder.is_dir()
    assert _command(component, link, mavlink.MAV_CMD_STORAGE_FORMAT, 1, 1, 1) == 0
    assert not cam.folder.exists()
    _command(component, link, mavlink.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1, 2)
    _run(vision, topics, 0.4)
    assert cam.history[-1].index == 0  # the sequence starts again


def test_missed_photo_asked_again(capture):
    component, link = _component(capture)
    _cam, vision, topics = capture
    _command(component, link, mavlink.MAV_CMD_IMAGE_START_CAPTURE, 0, 0.2, 3)
    _run(vision, topics, 1.0)
    captured_id = mavlink.MAVLINK_MSG_ID_CAMERA_IMAGE_CAPTURED
    assert _command(component, link, mavlink.MAV_CMD_REQUEST_MESSAGE, captured_id, 1) == 0
    assert link.of("CAMERA_IMAGE_CAPTURED")[0].image_index == 1
    assert _command(component, link, mavlink.MAV_CMD_REQUEST_MESSAGE, captured_id, 9) == 2
    assert _command(component, link, mavlink.MAV_CMD_REQUEST_CAMERA_IMAGE_CAPTURE, 2) == 0
    assert link.of("CAMERA_IMAGE_CAPTURED")[0].image_index == 2
    assert _command(component, link, mavlink.MAV_CMD_REQUEST_MESSAGE, captured_id, math.nan) == 2


def test_unknown_commands_and_messages(capture):
    component, link = _component(capture)
    assert _command(component, link, mavlink.MAV_CMD_SET_CAMERA_ZOOM, 1, 1) == 3
    assert _command(component, link, mavlink.MAV_CMD_REQUEST_MESSAGE, 0) == 3  # HEARTBEAT
    assert _command(component, link, mavlink.MAV_CMD_REQUEST_MESSAGE, math.nan) == 2
    video_id = mavlink.MAVLINK_MSG_ID_VIDEO_STREAM_INFORMATION
    assert _command(component, link, mavlink.MAV_CMD_REQUEST_MESSAGE, video_id) == 3
    assert _command(component, link, mavlink.MAV_CMD_VIDEO_START_STREAMING, 1) == 3


def test_video_stream_messages_and_commands(capture):
    video = FakeVideo()
    component, link = _component(capture, video)
    info_id = mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION
    _command(component, link, mavlink.MAV_CMD_REQUEST_MESSAGE, info_id)
    assert link.of("CAMERA_INFORMATION")[0].flags & mavlink.CAMERA_CAP_FLAGS_HAS_VIDEO_STREAM
    video_id = mavlink.MAVLINK_MSG_ID_VIDEO_STREAM_INFORMATION
    assert _command(component, link, mavlink.MAV_CMD_REQUEST_MESSAGE, video_id) == 0
    (info,) = link.of("VIDEO_STREAM_INFORMATION")
    assert info.uri == "udp://0.0.0.0:5600" and info.type == mavlink.VIDEO_STREAM_TYPE_RTPUDP
    assert info.encoding == mavlink.VIDEO_STREAM_ENCODING_H264 and not info.flags
    assert _command(component, link, mavlink.MAV_CMD_VIDEO_START_STREAMING, 1) == 0
    status_id = mavlink.MAVLINK_MSG_ID_VIDEO_STREAM_STATUS
    _command(component, link, mavlink.MAV_CMD_REQUEST_MESSAGE, status_id)
    assert link.of("VIDEO_STREAM_STATUS")[0].flags & mavlink.VIDEO_STREAM_STATUS_FLAGS_RUNNING
    assert _command(component, link, mavlink.MAV_CMD_VIDEO_STOP_STREAMING, 1) == 0
    assert not video.streaming
    (stopped,) = link.of("VIDEO_STREAM_STATUS")  # the new state follows the ACK at once
    assert not stopped.flags & mavlink.VIDEO_STREAM_STATUS_FLAGS_RUNNING
    assert _command(component, link, mavlink.MAV_CMD_VIDEO_START_STREAMING, 4) == 2


# -- photos and files ----------------------------------------------------------------------


def test_spec_of_the_approach_rig():
    rig = StereoRig(intrinsics=CameraIntrinsics.from_fov(320, 240, 60.0))
    spec = camera_spec(rig)
    assert spec.hfov_deg == pytest.approx(60.0)
    assert spec.focal_length_mm == pytest.approx(spec.sensor_width_mm / 2 / math.tan(math.pi / 6))


def test_files_hold_the_frame(capture):
    import cv2

    cam, vision, topics = capture
    frames = []
    vision.frame_listeners.insert(0, lambda frame, _o: frames.append(frame))
    cam.start_capture(0.0, 1)
    _run(vision, topics, 0.2)
    (frame,) = frames
    record = cam.history[-1]
    left = cv2.imread(str(cam.root / record.file))[:, :, ::-1]
    # JPEG at quality 90 of noise: close on average, not exact.
    assert np.abs(left.astype(int) - frame.left).mean() < 20
    depth = cv2.imread(str(cam.folder / "IMG_0000_depth.png"), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and depth[1, 1] == 2500 and depth[0, 0] == 0
    assert np.array_equal(depth, depth_mm(frame.depth))


def test_numbering_goes_on_after_a_restart(capture):
    cam, vision, topics = capture
    cam.start_capture(0.2, 2)
    _run(vision, topics, 1.0)
    again = CameraCapture(FakeVision(), topics, cam.root)
    assert again.next_index == 2


def test_distance_triggering(capture):
    cam, vision, topics = capture
    cam.set_trigger_distance(2.0, trigger_now=True)
    _run(vision, topics, 5.0, speed_mps=1.0)  # 5 m north
    assert [r.index for r in cam.history] == [0, 1, 2]
    norths = [(r.lat_deg - PX4_SITL_HOME.lat_deg) * 111_000 for r in cam.history]
    assert np.allclose(np.diff(norths), 2.0, atol=0.25)
    cam.set_trigger_distance(0.0)
    _run(vision, topics, 5.0, speed_mps=1.0)
    assert len(cam.history) == 3
    topics.vehicle_status.armed = False
    cam.set_trigger_distance(1.0, trigger_now=True)
    _run(vision, topics, 2.0)
    assert len(cam.history) == 3  # not on the ground


def test_mission_camera_items_drive_the_camera(capture):
    from autopilot.services.mission_store import MissionItem, MissionStore

    cam, vision, topics = capture
    executor = MissionExecutor(MissionStore(), None)
    executor.camera = cam
    nan = math.nan

    def run(command, p1=0.0, p2=0.0, p3=0.0, p4=0.0):
        item = MissionItem(0, 2, command, 0, 1, p1, p2, p3, p4, 0, 0, nan, 0)
        executor._instant(item, PX4_SITL_HOME, PX4_SITL_HOME, None)

    run(2000, 0, 0.4, 3)
    _run(vision, topics, 2.0)
    assert cam.image_count == 3
    run(2000, 0, nan, 3)  # skipped
    run(2000, 0, 1.0, -2)  # skipped
    _run(vision, topics, 2.0)
    assert cam.image_count == 3
    run(2000, 0, 0.2, 0)
    _run(vision, topics, 0.4)
    run(2001)
    _run(vision, topics, 1.0)
    assert cam.image_count == 5
    run(530, 0, 1)
    assert cam.mode == 1
    # Leaving the mission stops what it started, as PX4.
    run(2000, 0, 0.2, 0)
    run(206, 1.0, 0, 1)
    executor.pause()
    count = cam.image_count
    _run(vision, topics, 2.0, speed_mps=2.0)
    assert cam.image_count == count


def test_no_camera_without_a_world():
    """A vehicle without a world has no camera component and loads nothing of the camera
    or the vision stack."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from autopilot.vehicle.host import VehicleHost\n"
        "from groundstation.sitl import free_instance\n"
        "host = VehicleHost(free_instance())\n"
        "try:\n"
        "    assert host.camera is None and host.endpoint.camera is None\n"
        "    loaded = {'torch', 'sim.camera', 'autopilot.vehicle.camera_capture'}\n"
        "    assert not loaded & set(sys.modules), loaded & set(sys.modules)\n"
        "finally:\n"
        "    host.close()\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


# -- a vehicle in a world (slow) -------------------------------------------------------------

#: Fast enough for short tests, slow enough that the camera task keeps up on a busy machine.
WORLD_SPEED_FACTOR = 5.0
WORLD = ["--world", "paper-room"]
#: The geotag agrees with the estimate's position within this (m): the photo and the
#: telemetry sample compared are up to one camera period apart.
GEOTAG_TOLERANCE_M = 0.5
#: The mission test's leg north (m).
LEG_M = 10.0
M_PER_DEG_LAT = 111_195.0


def _file_of(vehicle, url: str) -> Path:
    assert url.startswith("mftp:///"), url
    return vehicle.root_dir / url.removeprefix("mftp:///")


def _horizontal_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    north = (lat1 - lat2) * M_PER_DEG_LAT
    east = (lon1 - lon2) * M_PER_DEG_LAT * math.cos(math.radians(lat1))
    return math.hypot(north, east)


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_mavsdk_classic_lists_the_camera_and_takes_a_photo(sitl_factory, tmp_path):
    """MAVSDK (classic) lists the camera and takes a photo geotagged where the estimate put
    the vehicle; the photo downloads over MAVLink FTP."""
    import asyncio

    from mavsdk_helpers import classic_system, classic_take_off, first

    vehicle = sitl_factory(speed_factor=WORLD_SPEED_FACTOR, extra=WORLD)

    async def fly():
        async with classic_system(vehicle.url) as drone:
            cams = await first(drone.camera.camera_list(), lambda c: c.cameras, 30)
            (cam,) = cams.cameras
            assert cam.component_id == CAMERA_COMPONENT_ID
            assert cam.model_name and cam.horizontal_resolution_px > 0
            await classic_take_off(drone, 5.0)
            shots = drone.camera.capture_info()
            waiting = asyncio.ensure_future(first(shots, lambda _i: True, 30))
            await asyncio.sleep(0.2)
            await drone.camera.take_photo(CAMERA_COMPONENT_ID)
            shot = await waiting
            here = await first(drone.telemetry.position(), lambda _p: True, 5)
            remote = shot.file_url.removeprefix("mftp://")
            async for _progress in drone.ftp.download(remote, str(tmp_path), False):
                pass
            return shot, here

    shot, here = asyncio.run(fly())
    assert shot.is_success
    photo = _file_of(vehicle, shot.file_url)
    assert (tmp_path / photo.name).read_bytes() == photo.read_bytes()
    p = shot.position
    assert _horizontal_m(p.latitude_deg, p.longitude_deg, here.latitude_deg, here.longitude_deg) < (
        GEOTAG_TOLERANCE_M
    )
    assert p.relative_altitude_m == pytest.approx(here.relative_altitude_m, abs=GEOTAG_TOLERANCE_M)
    assert p.relative_altitude_m > 4.0


@pytest.mark.slow
def test_mavsdk_native_interval_capture_of_five_and_a_photo(sitl_factory):
    """MAVSDK (native) lists the camera, an interval gives five photos, then one photo is
    geotagged where telemetry puts the vehicle."""
    import threading

    from mavsdk_helpers import native_system, wait_for

    pytest.importorskip("mavsdk")
    from mavsdk.plugins.camera import Camera
    from mavsdk.plugins.telemetry import Telemetry

    vehicle = sitl_factory(speed_factor=WORLD_SPEED_FACTOR, extra=WORLD)
    with native_system(vehicle.url) as system:
        camera = Camera(system)
        telemetry = Telemetry(system)
        try:
            cams = wait_for(lambda: camera.camera_list().cameras, 30, "the camera listed")
            assert cams[0].component_id == CAMERA_COMPONENT_ID
            shots: list = []
            lock = threading.Lock()

            def on_shot(info, _user_data) -> None:
                with lock:
                    shots.append(info)

            camera.subscribe_capture_info(on_shot)
            # MAVSDK's interval capture runs until stopped: stop it after the fifth.
            camera.start_photo_interval(CAMERA_COMPONENT_ID, 0.4)
            wait_for(lambda: len(shots) >= 5, 30, "five photos")
            camera.stop_photo_interval(CAMERA_COMPONENT_ID)
            with lock:
                first_five = shots[:5]
            # On the ground, standing still: the estimate where the photo was taken is
            # where telemetry says the vehicle is.
            wait_for(lambda: telemetry.health().is_global_position_ok, 30, "a position")
            count = len(shots)
            camera.take_photo(CAMERA_COMPONENT_ID)
            wait_for(lambda: len(shots) > count, 30, "the photo")
            with lock:
                photo = shots[-1]
            here = telemetry.position()
        finally:
            camera.destroy()
    assert photo.is_success and _file_of(vehicle, photo.file_url).is_file()
    p = photo.position
    assert _horizontal_m(p.latitude_deg, p.longitude_deg, here.latitude_deg, here.longitude_deg) < (
        GEOTAG_TOLERANCE_M
    )
    assert p.absolute_altitude_m == pytest.approx(here.absolute_altitude_m, abs=GEOTAG_TOLERANCE_M)
    assert [s.index for s in first_five] == [0, 1, 2, 3, 4]
    for s in first_five:
        assert s.is_success and _file_of(vehicle, s.file_url).is_file()
    times = np.array([s.time_utc_us for s in first_five]) * 1e-6
    assert np.allclose(np.diff(times), 0.4, atol=0.21)  # one camera period at 5 Hz


@pytest.mark.slow
def test_pymavlink_counted_capture_gives_five_images_captured(sitl_factory):
    from groundstation.mavlink_client import MavlinkClient

    vehicle = sitl_factory(speed_factor=WORLD_SPEED_FACTOR, extra=WORLD)
    client = MavlinkClient(vehicle.pymavlink_url, vehicle.sysid)
    try:
        from_camera = lambda m: m.get_srcComponent() == CAMERA_COMPONENT_ID  # noqa: E731
        assert client.recv("HEARTBEAT", 10, from_camera) is not None
        client.drain()
        mav = client.conn.mav
        mav.command_long_send(
            client.target, CAMERA_COMPONENT_ID, mavlink.MAV_CMD_IMAGE_START_CAPTURE, 0,
            0, 0.5, 5, 0, 0, 0, 0,
        )  # fmt: skip
        ack = client.recv("COMMAND_ACK", 5, from_camera)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        shots, triggers = [], []
        while len(shots) < 5:
            msg = client.recv(["CAMERA_IMAGE_CAPTURED", "CAMERA_TRIGGER"], 10)
            assert msg is not None, f"{len(shots)} photos of 5"
            (shots if msg.get_type() == "CAMERA_IMAGE_CAPTURED" else triggers).append(msg)
        client.recv("CAMERA_TRIGGER", 2, lambda m: m.seq == 4)
        assert client.recv("CAMERA_IMAGE_CAPTURED", 3) is None  # five, not more
    finally:
        client.close()
    assert [s.image_index for s in shots] == [0, 1, 2, 3, 4]
    assert all(_file_of(vehicle, s.file_url).is_file() for s in shots)


@pytest.mark.slow
def test_mission_camera_items_take_photos(sitl_factory):
    """Distance triggering every 2 m over a 10 m leg, then a single photo; each geotag is
    where GLOBAL_POSITION_INT put the vehicle at that moment."""
    from groundstation.mavlink_client import MavlinkClient

    vehicle = sitl_factory(speed_factor=WORLD_SPEED_FACTOR, extra=WORLD)
    client = MavlinkClient(vehicle.pymavlink_url, vehicle.sysid)
    WATCHED = ["CAMERA_IMAGE_CAPTURED", "GLOBAL_POSITION_INT", "MISSION_ITEM_REACHED"]
    try:
        assert client.wait_armable() is not None
        client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        home = client.recv("HOME_POSITION", 3.0)
        assert home is not None
        t, nan = client.target, math.nan
        end = (home.latitude + round(LEG_M / M_PER_DEG_LAT * 1e7), home.longitude)

        def item(seq, command, frame=2, xy=(0, 0), z=nan, params=(0, 0, 0, nan)):
            return mavlink.MAVLink_mission_item_int_message(
                t, 1, seq, frame, command, int(seq == 0), 1, *params, xy[0], xy[1], z, 0
            )

        items = [
            item(0, mavlink.MAV_CMD_NAV_TAKEOFF, 3, (0, 0), 5.0, (nan, nan, nan, nan)),
            item(1, mavlink.MAV_CMD_DO_SET_CAM_TRIGG_DIST, params=(2.0, 0, 1, 0)),
            item(2, mavlink.MAV_CMD_NAV_WAYPOINT, 3, end, 5.0),
            item(3, mavlink.MAV_CMD_DO_SET_CAM_TRIGG_DIST, params=(0, 0, 0, 0)),
            item(4, mavlink.MAV_CMD_IMAGE_START_CAPTURE, params=(0, 0, 1, 0)),
            item(5, mavlink.MAV_CMD_NAV_LOITER_TIME, 3, end, 5.0, (2, 0, 0, nan)),
        ]
        client.conn.mav.mission_count_send(t, 1, len(items), 0)
        while True:
            msg = client.recv(["MISSION_REQUEST_INT", "MISSION_ACK"], 2.0)
            assert msg is not None
            if msg.get_type() == "MISSION_ACK":
                assert msg.type == mavlink.MAV_MISSION_ACCEPTED
                break
            client.conn.mav.send(items[msg.seq])
        assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
        assert client.set_mode(4, 4).result == 0
        shots, fixes = [], []
        reached = set()
        while 5 not in reached:
            msg = client.recv(WATCHED, 30)
            assert msg is not None, f"mission stalled after {sorted(reached)}"
            kind = msg.get_type()
            if kind == "CAMERA_IMAGE_CAPTURED":
                shots.append(msg)
            elif kind == "GLOBAL_POSITION_INT":
                fixes.append(msg)
            else:
                reached.add(msg.seq)
        shots += [m for m in [client.recv("CAMERA_IMAGE_CAPTURED", 2)] if m is not None]
    finally:
        client.close()
    # Distance photos: the first at once, then one every 2 m of the leg until the waypoint
    # counts reached (within its acceptance radius); then the single photo.
    norths = [(s.lat - home.latitude) * 1e-7 * M_PER_DEG_LAT for s in shots]
    assert [s.image_index for s in shots] == list(range(len(shots)))
    distance_shots = norths[:-1]
    assert len(distance_shots) >= LEG_M / 2 - 1, norths
    assert abs(distance_shots[0]) < 0.5
    gaps = np.diff(distance_shots)
    # At least 2 m; beyond by up to what the vehicle flies in a camera period (5 Hz at up
    # to 6 m/s), as the distance is checked on the camera's frames.
    assert np.all(gaps > 1.9) and np.all(gaps < 2.0 + 6.0 / 5.0 + 0.1), norths
    assert norths[-1] > LEG_M - 3.0
    for s in shots:
        fix = min(fixes, key=lambda f: abs(f.time_boot_ms - s.time_boot_ms))
        assert abs(fix.time_boot_ms - s.time_boot_ms) <= 100
        d = _horizontal_m(s.lat * 1e-7, s.lon * 1e-7, fix.lat * 1e-7, fix.lon * 1e-7)
        assert d < GEOTAG_TOLERANCE_M
        assert abs(s.relative_alt - fix.relative_alt) < GEOTAG_TOLERANCE_M * 1000
        assert _file_of(vehicle, s.file_url).is_file()


@pytest.mark.slow
def test_a_flight_with_photos_replays_bit_for_bit(sitl_factory, tmp_path):
    import subprocess
    import sys

    from groundstation.mavlink_client import MavlinkClient

    logs = tmp_path / "logs"
    vehicle = sitl_factory(speed_factor=WORLD_SPEED_FACTOR, extra=[*WORLD, "--log-dir", str(logs)])
    client = MavlinkClient(vehicle.pymavlink_url, vehicle.sysid)
    try:
        client.conn.mav.command_long_send(
            client.target, CAMERA_COMPONENT_ID, mavlink.MAV_CMD_IMAGE_START_CAPTURE, 0,
            0, 0.4, 4, 0, 0, 0, 0,
        )  # fmt: skip
        for k in range(4):
            assert client.recv("CAMERA_IMAGE_CAPTURED", 10) is not None, f"photo {k}"
        client.wait_sim(1.0)
    finally:
        client.close()
    assert vehicle.stop() == 0
    (log,) = logs.glob("*.replay")
    command = [sys.executable, "-m", "autopilot.vehicle.cli", "--replay", str(log)]
    done = subprocess.run(
        [*command, "--log-dir", str(tmp_path / "again")], capture_output=True, text=True,
        timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    assert "tlog identical" in done.stdout
