"""The camera's own MAVLink component (camera protocol v2), as PX4's Gazebo SITL camera.

With a camera (``VehicleServices.camera``, ``pida-sitl --world``) the vehicle's system
has a second component, MAV_COMP_ID_CAMERA (100), on both links: its own HEARTBEAT
(MAV_TYPE_CAMERA, MAV_AUTOPILOT_INVALID) at 1 Hz of simulated time and at least once a
wall second, and the answers to what is addressed to component 100:

- MAV_CMD_REQUEST_MESSAGE (and the legacy MAV_CMD_REQUEST_CAMERA_INFORMATION,
  _CAMERA_SETTINGS, _CAMERA_CAPTURE_STATUS, _STORAGE_INFORMATION) for CAMERA_INFORMATION
  (the lens and sensor in mm, the resolution, what it can do), CAMERA_SETTINGS (the
  mode), CAMERA_CAPTURE_STATUS, STORAGE_INFORMATION (the disk of the instance folder,
  MiB), CAMERA_IMAGE_CAPTURED (param2: the photo's index, for a client that missed it;
  also MAV_CMD_REQUEST_CAMERA_IMAGE_CAPTURE with the index in param1),
  VIDEO_STREAM_INFORMATION and VIDEO_STREAM_STATUS (with a video stream);
- MAV_CMD_SET_CAMERA_MODE (image or video), MAV_CMD_IMAGE_START_CAPTURE (param2 interval
  s, param3 count: 1 a single photo, 0 until stopped; param4 the sequence number of a
  single photo, which a retransmission repeats and is not taken twice),
  MAV_CMD_IMAGE_STOP_CAPTURE, MAV_CMD_STORAGE_FORMAT (removes the photos),
  MAV_CMD_VIDEO_START_STREAMING / _STOP_STREAMING (with a video stream).

Each photo taken (by a command, an interval or a mission) is announced with
CAMERA_IMAGE_CAPTURED from component 100 and CAMERA_TRIGGER from the autopilot (as PX4's
camera_trigger), on both links. Bad input (NaN, a negative count or interval, an unknown
mode) is DENIED; anything else for component 100 is UNSUPPORTED.

Messages from component 100 are packed by the link's own MAVLink object with its source
component switched for that message (``FromComponent``), so they share the link's
socket, signing and sequence numbers as a component behind PX4's mavlink router does.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink.commands import decode
from autopilot.services.vehicle_link import CameraControl, VehicleTopics, VideoStreamControl
from common.records import CameraImageCaptured, Result, VehicleCommand

CAMERA_COMPONENT_ID = mavlink.MAV_COMP_ID_CAMERA
#: Streams of the camera (one: the left image).
VIDEO_STREAM_ID = 1
STORAGE_ID = 1
#: STORAGE_INFORMATION.type: a disk (the instance folder's).
STORAGE_TYPE_HD = 7
HEARTBEAT_INTERVAL_S = 1.0
#: A single photo asked for again by the same sender with the same sequence number within
#: this long (wall s) is a retransmission (MAVSDK resends after 0.5 s, three times) and
#: taken once; another client, or the same one later, may start again at 1.
RETRANSMISSION_S = 3.0

_LEGACY_REQUESTS = {
    mavlink.MAV_CMD_REQUEST_CAMERA_INFORMATION: mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION,
    mavlink.MAV_CMD_REQUEST_CAMERA_SETTINGS: mavlink.MAVLINK_MSG_ID_CAMERA_SETTINGS,
    mavlink.MAV_CMD_REQUEST_CAMERA_CAPTURE_STATUS: mavlink.MAVLINK_MSG_ID_CAMERA_CAPTURE_STATUS,
    mavlink.MAV_CMD_REQUEST_STORAGE_INFORMATION: mavlink.MAVLINK_MSG_ID_STORAGE_INFORMATION,
    mavlink.MAV_CMD_REQUEST_VIDEO_STREAM_INFORMATION: (
        mavlink.MAVLINK_MSG_ID_VIDEO_STREAM_INFORMATION
    ),
    mavlink.MAV_CMD_REQUEST_VIDEO_STREAM_STATUS: mavlink.MAVLINK_MSG_ID_VIDEO_STREAM_STATUS,
}

_VIDEO_REQUESTS = (
    mavlink.MAV_CMD_REQUEST_VIDEO_STREAM_INFORMATION,
    mavlink.MAV_CMD_REQUEST_VIDEO_STREAM_STATUS,
)


class FromComponent:
    """A message to be packed as sent by component ``compid`` of the link's system."""

    def __init__(self, msg, compid: int) -> None:
        self.msg = msg
        self.compid = compid

    def get_type(self) -> str:
        return self.msg.get_type()

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        own = mav.srcComponent
        mav.srcComponent = self.compid
        try:
            return self.msg.pack(mav, force_mavlink1=force_mavlink1)
        finally:
            mav.srcComponent = own


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class CameraComponent:
    """Component 100 of the vehicle's system (see the module docstring).

    ``links`` the endpoint's links by name, ``topics`` the flight stack's records (for
    the boot time), ``clock`` the wall clock (monotonic s), ``unix_start_s`` the Unix
    time of simulated time 0.
    """

    def __init__(
        self,
        camera: CameraControl,
        video: VideoStreamControl | None,
        links: dict,
        topics: VehicleTopics,
        clock: Callable[[], float],
        unix_start_s: Callable[[], float],
    ) -> None:
        self.camera = camera
        self.video = video
        self.links = links
        self.topics = topics
        self.clock = clock
        self.unix_start_s = unix_start_s
        self._next_heartbeat_s = 0.0
        self._heartbeat_wall_s = -math.inf
        #: The last single photo asked for: (sender, sequence number, wall time s).
        self._last_single: tuple | None = None
        self.commands_received = 0
        self._builders: dict[int, Callable] = {
            mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION: self._information,
            mavlink.MAVLINK_MSG_ID_CAMERA_SETTINGS: self._settings,
            mavlink.MAVLINK_MSG_ID_CAMERA_CAPTURE_STATUS: self._capture_status,
            mavlink.MAVLINK_MSG_ID_STORAGE_INFORMATION: self._storage_information,
        }
        if video is not None:
            self._builders[mavlink.MAVLINK_MSG_ID_VIDEO_STREAM_INFORMATION] = self._video_info
            self._builders[mavlink.MAVLINK_MSG_ID_VIDEO_STREAM_STATUS] = self._video_status
        self._commands: dict[int, Callable[[VehicleCommand, object], Result]] = {
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            mavlink.MAV_CMD_SET_CAMERA_MODE: self._set_mode,
            mavlink.MAV_CMD_IMAGE_START_CAPTURE: self._start_capture,
            mavlink.MAV_CMD_IMAGE_STOP_CAPTURE: self._stop_capture,
            mavlink.MAV_CMD_STORAGE_FORMAT: self._format,
            mavlink.MAV_CMD_REQUEST_CAMERA_IMAGE_CAPTURE: self._request_image_captured,
            mavlink.MAV_CMD_VIDEO_START_STREAMING: self._start_streaming,
            mavlink.MAV_CMD_VIDEO_STOP_STREAMING: self._stop_streaming,
            **dict.fromkeys(_LEGACY_REQUESTS, self._legacy_request),
        }
        #: What follows the ACK of the command being answered (a requested message).
        self._follow_up: list = []

    # -- outbound -------------------------------------------------------------------------

    def _send(self, link, msg, to=None) -> None:
        link.send(FromComponent(msg, CAMERA_COMPONENT_ID), to)

    def _boot_ms(self) -> int:
        return int(self.topics.time_s * 1000) & 0xFFFFFFFF

    def tick(self) -> None:
        """The heartbeat when due, and the photos taken since the last tick."""
        sim_s, wall_s = self.topics.time_s, self.clock()
        if sim_s >= self._next_heartbeat_s or wall_s - self._heartbeat_wall_s > 1.0:
            self._next_heartbeat_s = sim_s + HEARTBEAT_INTERVAL_S
            self._heartbeat_wall_s = wall_s
            for link in self.links.values():
                self._send(link, self._heartbeat(link.mav))
        captured = self.camera.captured
        while captured:
            record = captured.popleft()
            for link in self.links.values():
                self._send(link, self._image_captured(link.mav, record))
                time_usec = int((self.unix_start_s() + record.time_s) * 1e6)
                link.send(link.mav.camera_trigger_encode(time_usec, record.index))

    def _heartbeat(self, mav):
        return mav.heartbeat_encode(
            mavlink.MAV_TYPE_CAMERA,
            mavlink.MAV_AUTOPILOT_INVALID,
            0,
            0,
            mavlink.MAV_STATE_ACTIVE,
            3,
        )

    def flags(self) -> int:
        """CAMERA_INFORMATION's capability flags."""
        flags = (
            mavlink.CAMERA_CAP_FLAGS_CAPTURE_IMAGE
            | mavlink.CAMERA_CAP_FLAGS_HAS_MODES
            | mavlink.CAMERA_CAP_FLAGS_CAN_CAPTURE_IMAGE_IN_VIDEO_MODE
        )
        if self.video is not None:
            flags |= mavlink.CAMERA_CAP_FLAGS_HAS_VIDEO_STREAM
        return flags

    def _information(self, mav):
        s = self.camera.spec
        return mav.camera_information_encode(
            self._boot_ms(),
            s.vendor.encode()[:32].ljust(32, b"\0"),
            s.model.encode()[:32].ljust(32, b"\0"),
            s.firmware_version,
            s.focal_length_mm,
            s.sensor_width_mm,
            s.sensor_height_mm,
            s.width_px,
            s.height_px,
            0,
            self.flags(),
            0,
            b"",
            self._gimbal_device_id(),
            0,
        )

    def _gimbal_device_id(self) -> int:
        """The gimbal carrying the camera (1-6: one of the autopilot's), 0 without one."""
        gimbal = getattr(self.topics, "gimbal_status", None)
        return int(gimbal.device_id) if gimbal is not None else 0

    def _settings(self, mav):
        return mav.camera_settings_encode(self._boot_ms(), self.camera.status().mode, 1.0, 0.0, 0)

    def _capture_status(self, mav):
        st = self.camera.status()
        # image_status: 0 idle, 2 interval capture running (MAVLink's CAMERA_CAPTURE_STATUS).
        return mav.camera_capture_status_encode(
            self._boot_ms(),
            2 if st.capturing else 0,
            0,
            st.interval_s,
            0,
            self.camera.storage().available_mib,
            st.image_count,
            0,
        )

    def _storage_information(self, mav):
        s = self.camera.storage()
        return mav.storage_information_encode(
            self._boot_ms(),
            STORAGE_ID,
            1,
            mavlink.STORAGE_STATUS_READY,
            s.total_mib,
            s.used_mib,
            s.available_mib,
            0.0,
            0.0,
            STORAGE_TYPE_HD,
            b"instance folder",
            mavlink.STORAGE_USAGE_FLAG_SET | mavlink.STORAGE_USAGE_FLAG_PHOTO,
        )

    def _image_captured(self, mav, r: CameraImageCaptured):
        def deg_e7(x: float) -> int:
            return int(round(x * 1e7)) if math.isfinite(x) else 0

        def mm(x: float) -> int:
            return int(round(x * 1000)) if math.isfinite(x) else 0

        url = ("mftp:///" + r.file).encode()[:205] if r.written else b""
        return mav.camera_image_captured_encode(
            int(r.time_s * 1000) & 0xFFFFFFFF,
            int((self.unix_start_s() + r.time_s) * 1e6),
            0,
            deg_e7(r.lat_deg),
            deg_e7(r.lon_deg),
            mm(r.alt_amsl_m),
            mm(r.relative_alt_m),
            list(r.quaternion),
            r.index,
            1 if r.written else 0,
            url,
        )

    def _video_info(self, mav):
        v = self.video.information()
        flags = mavlink.VIDEO_STREAM_STATUS_FLAGS_RUNNING if v.streaming else 0
        return mav.video_stream_information_encode(
            VIDEO_STREAM_ID,
            1,
            v.stream_type,
            flags,
            v.framerate_hz,
            v.width_px,
            v.height_px,
            v.bitrate_bps,
            0,
            int(round(v.hfov_deg)),
            v.name.encode()[:32],
            v.uri.encode()[:160],
            v.encoding,
            0,
        )

    def _video_status(self, mav):
        v = self.video.information()
        flags = mavlink.VIDEO_STREAM_STATUS_FLAGS_RUNNING if v.streaming else 0
        return mav.video_stream_status_encode(
            VIDEO_STREAM_ID,
            flags,
            v.framerate_hz,
            v.width_px,
            v.height_px,
            v.bitrate_bps,
            0,
            int(round(v.hfov_deg)),
            0,
        )

    # -- inbound --------------------------------------------------------------------------

    def handle(self, msg, addr, link) -> None:
        """A message addressed to component 100."""
        if msg.get_type() not in ("COMMAND_LONG", "COMMAND_INT"):
            return  # nothing else is for a camera without a definition file
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        cmd = decode(msg, (link.name, addr, src))
        self.commands_received += 1
        self._follow_up = []
        handler = self._commands.get(cmd.command)
        result = Result.UNSUPPORTED if handler is None else handler(cmd, link)
        self._send(
            link,
            link.mav.command_ack_encode(
                cmd.command, int(result), target_system=src[0], target_component=src[1]
            ),
            addr,
        )
        for msg_out in self._follow_up:
            self._send(link, msg_out, addr)
        self._follow_up = []

    def _reply(self, msg_id: int, link, index: float = math.nan) -> Result:
        """Queue message ``msg_id`` after the ACK; the ACK's result."""
        if msg_id == mavlink.MAVLINK_MSG_ID_CAMERA_IMAGE_CAPTURED:
            if not _finite(index) or index < 0:
                return Result.DENIED
            record = self.camera.record(int(index))
            if record is None:
                return Result.DENIED
            self._follow_up.append(self._image_captured(link.mav, record))
            return Result.ACCEPTED
        builder = self._builders.get(msg_id)
        if builder is None:
            return Result.UNSUPPORTED
        msg = builder(link.mav)
        if msg is None:
            return Result.DENIED
        self._follow_up.append(msg)
        return Result.ACCEPTED

    def _request_message(self, cmd: VehicleCommand, link) -> Result:
        if not _finite(cmd.params[0]):
            return Result.DENIED
        return self._reply(int(cmd.params[0]), link, cmd.params[1])

    def _request_image_captured(self, cmd: VehicleCommand, link) -> Result:
        """The legacy MAV_CMD_REQUEST_CAMERA_IMAGE_CAPTURE: param1 the photo's index."""
        return self._reply(mavlink.MAVLINK_MSG_ID_CAMERA_IMAGE_CAPTURED, link, cmd.params[0])

    def _legacy_request(self, cmd: VehicleCommand, link) -> Result:
        """MAV_CMD_REQUEST_<message>: param1 1 asks for it (0 acknowledged, nothing sent);
        for the storage, param1 the storage (0: all) and param2 1; for a video stream,
        param1 the stream (0: all)."""
        p1, p2 = cmd.params[0], cmd.params[1]
        if cmd.command == mavlink.MAV_CMD_REQUEST_STORAGE_INFORMATION:
            if p1 not in (0.0, STORAGE_ID):
                return Result.DENIED
            asked = p2 == 1.0
        elif cmd.command in _VIDEO_REQUESTS:
            if self.video is None:
                return Result.UNSUPPORTED
            if p1 not in (0.0, VIDEO_STREAM_ID):
                return Result.DENIED
            asked = True
        else:
            asked = p1 == 1.0
        if not asked:
            return Result.ACCEPTED
        return self._reply(_LEGACY_REQUESTS[cmd.command], link)

    def _set_mode(self, cmd: VehicleCommand, _link) -> Result:
        mode = cmd.params[1]
        if not _finite(mode) or mode != int(mode):
            return Result.DENIED
        return Result.ACCEPTED if self.camera.set_mode(int(mode)) else Result.DENIED

    def _start_capture(self, cmd: VehicleCommand, _link) -> Result:
        _camera_id, interval_s, count, seq = cmd.params
        if not _finite(interval_s, count) or count < 0 or count != int(count) or interval_s < 0:
            return Result.DENIED
        count = int(count)
        if count == 1:
            now, sender = self.clock(), cmd.reply_to[2]
            last = self._last_single
            if (
                _finite(seq)
                and seq > 0
                and last is not None
                and last[:2] == (sender, seq)
                and now - last[2] < RETRANSMISSION_S
            ):
                return Result.ACCEPTED  # a retransmission: the photo is being taken
            self._last_single = (sender, seq, now)
        elif interval_s <= 0:
            return Result.DENIED  # several photos need an interval
        self.camera.start_capture(interval_s, count)
        return Result.ACCEPTED

    def _stop_capture(self, _cmd: VehicleCommand, _link) -> Result:
        self.camera.stop_capture()
        return Result.ACCEPTED

    def _format(self, cmd: VehicleCommand, _link) -> Result:
        storage_id = cmd.params[0]
        if _finite(storage_id) and storage_id not in (0, STORAGE_ID):
            return Result.DENIED
        if cmd.params[1] != 1.0:
            return Result.DENIED  # param2 1 confirms the format
        self.camera.format_storage()
        return Result.ACCEPTED

    def _stream_id_ok(self, cmd: VehicleCommand) -> bool:
        sid = cmd.params[0]
        return _finite(sid) and sid in (0, VIDEO_STREAM_ID)

    def _start_streaming(self, cmd: VehicleCommand, link) -> Result:
        if self.video is None:
            return Result.UNSUPPORTED
        if not self._stream_id_ok(cmd):
            return Result.DENIED
        if not self.video.start():
            return Result.FAILED
        # The new state at once: MAVSDK asks for the status only every 5 s.
        self._follow_up.append(self._video_status(link.mav))
        return Result.ACCEPTED

    def _stop_streaming(self, cmd: VehicleCommand, link) -> Result:
        if self.video is None:
            return Result.UNSUPPORTED
        if not self._stream_id_ok(cmd):
            return Result.DENIED
        self.video.stop()
        self._follow_up.append(self._video_status(link.mav))
        return Result.ACCEPTED
