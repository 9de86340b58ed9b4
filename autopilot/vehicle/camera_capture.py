"""The vehicle's camera as a photo camera: captures, their files and their geotags.

A photo is the next frame the camera task renders (``autopilot.vehicle.vision_task``,
at ``StereoRig.rate_hz`` of simulated time) once it is due: single photos at once,
interval captures every ``interval_s`` (on the first frame at or after each due time),
distance triggering (``set_trigger_distance``) each time the vehicle has moved that far
horizontally from the last photo, as PX4's camera_trigger (checked on each camera
period). An interval shorter than the camera's period gives a photo every frame. The
camera task renders only while a photo is due (``frame_demands``), so a camera that takes
no photos costs nothing; a photo costs its render (about 11 ms for the 320 x 240 pair)
and about 1 ms to write its three files (about 34 KiB).

Each photo is written to ``DCIM/`` in the instance folder, which MAVLink FTP serves:

- ``IMG_NNNN.jpg``: the left image (the reference camera), JPEG;
- ``IMG_NNNN_right.jpg``: the stereo pair's right image;
- ``IMG_NNNN_depth.png``: the left image's depth along the optical axis, 16-bit PNG in
  millimetres (0 where nothing is seen or beyond 65.535 m).

``NNNN`` is the photo's sequence number (0 first; after a restart it goes on after the
highest number in the folder). Its ``CameraImageCaptured`` record carries the geotag and
attitude the flight stack's estimate published at that moment (``VehicleTopics``) and
waits in ``captured`` for the camera's MAVLink component; ``history`` keeps the latest
records for a client that asks again for one it missed.
"""

from __future__ import annotations

import math
import re
import shutil
from collections import deque
from pathlib import Path

import numpy as np

from autopilot.services.vehicle_link import VehicleTopics
from common.records import CameraCaptureStatus, CameraImageCaptured, CameraSpec, StorageStatus

#: The photos' folder in the instance folder (a camera's SD card layout).
DCIM_FOLDER = "DCIM"
#: MAV_CAMERA_MODE: image and video; the camera takes photos in both.
MODE_IMAGE = 0
MODE_VIDEO = 1
CAMERA_MODES = (MODE_IMAGE, MODE_VIDEO)
#: A 1/3" sensor (mm): the rig's pixel focal length then gives the lens's in mm.
SENSOR_WIDTH_MM = 4.8
SENSOR_HEIGHT_MM = 3.6
JPEG_QUALITY = 90
#: Records kept for clients asking again for a photo they missed.
HISTORY_KEPT = 1000
_NAME = re.compile(r"IMG_(\d+)\.jpg$")
MIB = 1024 * 1024


def camera_spec(rig) -> CameraSpec:
    """The ``CameraSpec`` of a ``sim.camera.StereoRig``'s left camera: its pixel focal
    length on a 1/3" sensor of its resolution."""
    k = rig.intrinsics
    pixel_mm = SENSOR_WIDTH_MM / k.width
    return CameraSpec(
        vendor="PIDA",
        model="SimStereo",
        focal_length_mm=float(k.fu * pixel_mm),
        sensor_width_mm=SENSOR_WIDTH_MM,
        sensor_height_mm=float(k.height * pixel_mm),
        width_px=int(k.width),
        height_px=int(k.height),
        rate_hz=float(rig.rate_hz),
        hfov_deg=float(math.degrees(2 * math.atan((k.width / 2) / k.fu))),
        firmware_version=1,
    )


def depth_mm(depth_m: np.ndarray) -> np.ndarray:
    """Depth (m, inf where nothing) as 16-bit millimetres, 0 where nothing or too far."""
    mm = np.where(np.isfinite(depth_m), depth_m * 1000.0, 0.0)
    mm = np.where(mm > 65535.0, 0.0, mm)
    return np.round(mm).astype(np.uint16)


class CameraCapture:
    """Photos of the camera task ``vision`` (see the module docstring); ``topics`` the
    flight stack's published records, ``root`` the instance folder."""

    def __init__(self, vision, topics: VehicleTopics, root: Path) -> None:
        self.vision = vision
        self.topics = topics
        self.root = Path(root)
        self.folder = self.root / DCIM_FOLDER
        self.spec = camera_spec(vision.rig)
        self.captured: deque[CameraImageCaptured] = deque(maxlen=HISTORY_KEPT)
        self.history: deque[CameraImageCaptured] = deque(maxlen=HISTORY_KEPT)
        self.mode = MODE_IMAGE
        self.next_index = self._first_free_index()
        #: Photos taken since the storage was last formatted (CAMERA_CAPTURE_STATUS).
        self.image_count = 0
        self._next_s: float | None = None  # when the next photo of a capture is due
        self._interval_s = 0.0
        self._remaining = 0  # photos left of the capture (-1: until stopped)
        self._first = False  # the next photo is the capture's first
        self._started_s = math.nan
        self._trigger_distance_m = 0.0
        self._last_photo_ne: np.ndarray | None = None
        #: Wall seconds spent writing photos, and how many (the cost per photo).
        self.write_s = 0.0
        self.photos = 0
        vision.frame_demands.append(self.photo_due)
        vision.frame_listeners.append(self.on_frame)

    # -- what the camera component asks ---------------------------------------------------

    def status(self) -> CameraCaptureStatus:
        capturing = self._next_s is not None and self._remaining != 1
        return CameraCaptureStatus(
            self.mode,
            capturing,
            self._interval_s if capturing else 0.0,
            self.image_count,
            self._started_s,
        )

    def set_mode(self, mode: int) -> bool:
        if mode not in CAMERA_MODES:
            return False
        self.mode = mode
        return True

    def start_capture(self, interval_s: float, count: int) -> None:
        """``count`` photos (0: until stopped) ``interval_s`` apart, the first on the next
        frame; replaces a capture that runs."""
        self._interval_s = float(interval_s) if count != 1 else 0.0
        self._remaining = -1 if count == 0 else int(count)
        self._next_s = self.topics.time_s
        self._started_s = self.topics.time_s
        self._first = True

    def stop_capture(self) -> None:
        self._next_s = None
        self._remaining = 0

    def set_trigger_distance(self, distance_m: float, trigger_now: bool = False) -> None:
        """A photo every ``distance_m`` (m, horizontally; 0 stops), and one at once with
        ``trigger_now`` (PX4's DO_SET_CAM_TRIGG_DIST)."""
        finite = math.isfinite(distance_m) and distance_m > 0.0
        self._trigger_distance_m = float(distance_m) if finite else 0.0
        # None: the next frame is a photo (at once), else the distance counts from here.
        self._last_photo_ne = None if trigger_now else self._position_ne()
        if trigger_now and not finite and self._next_s is None:
            self.start_capture(0.0, 1)

    def storage(self) -> StorageStatus:
        usage = shutil.disk_usage(self.root)
        count = len(list(self.folder.glob("IMG_*.jpg"))) if self.folder.is_dir() else 0
        return StorageStatus(usage.total / MIB, usage.used / MIB, usage.free / MIB, count)

    def format_storage(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)
        self.next_index = 0
        self.image_count = 0
        self.history.clear()
        self.captured.clear()

    # -- what the camera task calls -------------------------------------------------------

    def photo_due(self, time_s: float) -> bool:
        """Whether a photo is due at ``time_s`` (simulated s)."""
        if self._next_s is not None and time_s >= self._next_s - 1e-6:
            return True
        if self._trigger_distance_m > 0.0 and self.topics.vehicle_status.armed:
            here = self._position_ne()
            if self._last_photo_ne is None:
                return True
            return float(np.hypot(*(here - self._last_photo_ne))) >= self._trigger_distance_m
        return False

    def on_frame(self, frame, _overlay) -> None:
        if not self.photo_due(frame.time_s):
            return
        self._take(frame)
        if self._next_s is not None and frame.time_s >= self._next_s - 1e-6:
            if self._first:
                self._next_s = frame.time_s  # the interval counts from the first photo
                self._first = False
            if self._remaining > 0:
                self._remaining -= 1
            if self._remaining == 0:
                self._next_s = None
            else:
                self._next_s += self._interval_s
                if self._next_s <= frame.time_s + 1e-6:
                    self._next_s = frame.time_s + self._interval_s

    # -- photos ---------------------------------------------------------------------------

    def _position_ne(self) -> np.ndarray:
        return np.asarray(self.topics.vehicle_local_position.position_ned[:2], float).copy()

    def _first_free_index(self) -> int:
        if not self.folder.is_dir():
            return 0
        numbers = [int(m.group(1)) for p in self.folder.iterdir() if (m := _NAME.match(p.name))]
        return max(numbers) + 1 if numbers else 0

    def _take(self, frame) -> None:
        """Write ``frame`` as the next photo and queue its record."""
        import time

        import cv2

        t0 = time.perf_counter()
        t = self.topics
        index = self.next_index
        self.next_index += 1
        self.image_count += 1
        self._last_photo_ne = self._position_ne()
        name = f"IMG_{index:04d}"
        written = True
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            jpeg = [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY]
            ok = cv2.imwrite(
                str(self.folder / f"{name}.jpg"), cv2.cvtColor(frame.left, cv2.COLOR_RGB2BGR), jpeg
            )
            ok &= cv2.imwrite(
                str(self.folder / f"{name}_right.jpg"),
                cv2.cvtColor(frame.right, cv2.COLOR_RGB2BGR),
                jpeg,
            )
            ok &= cv2.imwrite(str(self.folder / f"{name}_depth.png"), depth_mm(frame.depth))
            written = bool(ok)
        except (OSError, cv2.error):
            written = False
        g = t.vehicle_global_position
        home = t.home_position
        home_alt = home.alt_amsl_m if home is not None else t.origin.alt_amsl_m
        valid = t.vehicle_local_position.position_valid
        nan = math.nan
        q = tuple(float(x) for x in t.vehicle_attitude.quaternion)
        record = CameraImageCaptured(
            time_s=float(t.time_s),
            index=index,
            lat_deg=float(g.lat_deg) if valid else nan,
            lon_deg=float(g.lon_deg) if valid else nan,
            alt_amsl_m=float(g.alt_amsl_m) if valid else nan,
            relative_alt_m=float(g.alt_amsl_m - home_alt) if valid else nan,
            quaternion=q,
            file=f"{DCIM_FOLDER}/{name}.jpg" if written else "",
            written=written,
        )
        self.captured.append(record)
        self.history.append(record)
        self.write_s += time.perf_counter() - t0
        self.photos += 1

    def record(self, index: int) -> CameraImageCaptured | None:
        """The record of photo ``index`` if still kept."""
        for r in self.history:
            if r.index == index:
                return r
        return None
