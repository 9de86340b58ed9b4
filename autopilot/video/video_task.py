"""The left camera as the vehicle's video stream: frames from the camera task, what the
approach knows drawn on them, H.264 over RTP to the ground station (``rtp_stream``).

``VideoStream`` is a frame listener of ``autopilot.vehicle.vision_task.VisionTask`` and
the video-control side the MAVLink camera component answers from (``information``,
``start``, ``stop``: VIDEO_STREAM_INFORMATION / _STATUS, MAV_CMD_VIDEO_START_STREAMING /
_STOP_STREAMING). While it streams it asks the camera task for a frame whenever one is
due at the stream's rate (``left_frame_demands``: the left camera alone is rendered when
nothing else needs the pair), so the world renders at that rate (at most the camera's)
even without an approach.

It streams from the start, as PX4's Gazebo SITL camera does (QGroundControl set to UDP
video only listens on port 5600, asking for nothing); a stop command stops the frames and
their rendering, a start command resumes with a keyframe.

Bounded cost: a frame is taken at most every ``1 / rate_hz`` of simulated time (at most
the camera's rate, whose render costs five times its encoding). The simulation's thread
only hands the frame over; a worker thread draws, encodes and sends it (PyAV leaves
Python's lock while libx264 encodes). The hand-over holds one frame: a frame arriving
while the previous one still waits is dropped in its place (``dropped``), so encoding
that falls behind costs frames, never the flight.

PyAV is loaded at start by ``open_video_stream`` (how the vehicle's host makes the stream,
with a world and video only), not while the first frame waits.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from autopilot.video.overlay import draw_overlay
from autopilot.video.rtp_stream import (
    MTU,
    PAYLOAD_TYPE,
    H264Encoder,
    RtpH264Packetizer,
    UdpRtpSender,
    rtp_timestamp,
    split_annexb,
)
from common.records import VideoStreamInfo

#: PX4 Gazebo's UDP video port, where QGroundControl listens by default.
DEFAULT_PORT = 5600
#: Target bit rate (bit/s): PX4 Gazebo's camera plugin's x264enc bitrate (800 kbit/s).
DEFAULT_BITRATE_BPS = 800_000
#: Seconds of the stream between keyframes (each with SPS and PPS).
KEYFRAME_INTERVAL_S = 1.0
#: A frame this early is on time (s): half a physics step, as frames come on its grid.
FRAME_SLACK_S = 1e-3
#: The stream's name in VIDEO_STREAM_INFORMATION.
STREAM_NAME = "PIDA left camera"
#: MAVLink's VIDEO_STREAM_TYPE_RTPUDP and VIDEO_STREAM_ENCODING_H264 (kept here so that
#: this package needs no pymavlink).
VIDEO_STREAM_TYPE_RTPUDP = 1
VIDEO_STREAM_ENCODING_H264 = 1


@dataclass(frozen=True)
class VideoOptions:
    """Where and how to stream: ``host``/``port`` of the ground station, ``rate_hz`` (None:
    the camera's rate; never above it), ``bitrate_bps``, and whether to draw the overlay."""

    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    rate_hz: float | None = None
    bitrate_bps: int = DEFAULT_BITRATE_BPS
    overlay: bool = True


class VideoStream:
    """The video stream of one vehicle's camera task (see the module docstring).

    ``vision`` is the ``VisionTask`` (its ``rig``, ``rate_hz``, ``frame_listeners`` and
    ``left_frame_demands``); ``start`` False: stopped until ``start()``."""

    def __init__(
        self,
        vision,
        options: VideoOptions,
        start: bool = True,
    ) -> None:
        self.vision = vision
        self.options = options
        k = vision.rig.intrinsics
        self.width, self.height = k.width, k.height
        self.hfov_deg = math.degrees(2 * math.atan2(k.width / 2, k.fu))
        camera_hz = float(vision.rate_hz)
        self.rate_hz = min(camera_hz, options.rate_hz) if options.rate_hz else camera_hz
        self.period_s = 1.0 / self.rate_hz
        self.sender = UdpRtpSender(options.host, options.port)
        self.packetizer = RtpH264Packetizer(PAYLOAD_TYPE, MTU)
        self.streaming = False
        self.taken = 0  # frames handed to the worker
        self.skipped = 0  # frames not taken: too soon after the last (the stream's rate)
        self.dropped = 0  # frames taken but replaced before the worker got to them
        self.encoded = 0
        self.handled = 0  # frames the worker is done with (encoded, failed or empty)
        self.encode_s = 0.0  # worker time spent drawing, encoding and sending (wall s)
        self.errors = 0
        self.last_error = ""
        self._next_time_s = -math.inf
        self._encoder: H264Encoder | None = None
        self._restart = True  # a fresh encoder (keyframe first) for the next frame
        self._pending: tuple | None = None
        self._cond = threading.Condition()
        self._closed = False
        self._worker = threading.Thread(target=self._run, name="video-encoder", daemon=True)
        self._worker.start()
        vision.frame_listeners.append(self.on_frame)
        if start:
            self.start()

    # -- the video-control protocol (the camera component's MAVLink side) ------------------

    def information(self) -> VideoStreamInfo:
        """The stream as VIDEO_STREAM_INFORMATION names it; its URI is the UDP port the
        ground station listens on (MAVLink's convention for RTPUDP; every QGroundControl
        version prefixes it with ``udp://0.0.0.0:``)."""
        return VideoStreamInfo(
            name=STREAM_NAME,
            uri=str(self.options.port),
            width_px=self.width - self.width % 2,
            height_px=self.height - self.height % 2,
            framerate_hz=float(self.rate_hz),
            bitrate_bps=int(self.options.bitrate_bps),
            encoding=VIDEO_STREAM_ENCODING_H264,
            stream_type=VIDEO_STREAM_TYPE_RTPUDP,
            hfov_deg=float(self.hfov_deg),
            streaming=self.streaming,
        )

    def start(self) -> bool:
        """Stream (again); True (a stream that runs already goes on)."""
        if not self.streaming:
            self.streaming = True
            self._restart = True
            self._next_time_s = -math.inf
            self.vision.left_frame_demands.append(self._frame_due)
        return True

    def stop(self) -> None:
        """Stop streaming and rendering for it (a stopped stream stays stopped)."""
        self.streaming = False
        if self._frame_due in self.vision.left_frame_demands:
            self.vision.left_frame_demands.remove(self._frame_due)
        with self._cond:
            if self._pending is not None:
                self.dropped += 1
                self._pending = None

    # -- frames in the simulation's thread ------------------------------------------------

    def _frame_due(self, time_s: float) -> bool:
        """Whether the stream takes a frame rendered at ``time_s`` (s of simulated time)."""
        return self.streaming and time_s >= self._next_time_s - FRAME_SLACK_S

    def on_frame(self, frame, info) -> None:
        """Frame listener: take the frame if due, hand it to the worker; never blocks."""
        if not self.streaming or self._closed:
            return
        t = float(frame.time_s)
        if t < self._next_time_s - FRAME_SLACK_S:
            self.skipped += 1
            return
        # On the stream's own grid, so that a rate the camera's does not divide holds on
        # average; a frame more than a period late starts the grid afresh.
        due = self._next_time_s + self.period_s
        self._next_time_s = due if due > t else t + self.period_s
        overlay = info if self.options.overlay else None
        with self._cond:
            if self._pending is not None:
                self.dropped += 1
            self._pending = (frame.left, overlay, t)
            self.taken += 1
            self._cond.notify()

    # -- the worker ----------------------------------------------------------------------

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                left, overlay, t = self._pending
                self._pending = None
            started = time.perf_counter()
            try:
                self._send(left, overlay, t)
            except Exception as exc:  # the stream fails, never the flight
                self.errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}".splitlines()[0][:200]
                self._restart = True
            self.encode_s += time.perf_counter() - started
            with self._cond:
                self.handled += 1

    def _send(self, left: np.ndarray, overlay, time_s: float) -> None:
        if self._restart or self._encoder is None:
            if self._encoder is not None:
                self._encoder.close()
            gop = max(1, round(KEYFRAME_INTERVAL_S * self.rate_hz))
            self._encoder = H264Encoder(
                self.width, self.height, self.rate_hz, self.options.bitrate_bps, gop
            )
            self._restart = False
        rgb = draw_overlay(left, overlay) if overlay is not None else left
        ts = rtp_timestamp(time_s)
        unit = self._encoder.encode(rgb, ts)
        if not unit:
            return
        self.sender.send(self.packetizer.packetize(split_annexb(unit), ts))
        self.encoded += 1

    def drain(self, timeout_s: float = 5.0) -> bool:
        """Wait (wall clock) until the worker holds no frame; whether it got there."""
        deadline = time.perf_counter() + timeout_s
        while time.perf_counter() < deadline:
            with self._cond:
                idle = self._pending is None
            if idle and not self._busy():
                return True
            time.sleep(0.005)
        return False

    def _busy(self) -> bool:
        return self.taken - self.dropped > self.handled

    def close(self) -> None:
        self.stop()
        if self.on_frame in self.vision.frame_listeners:
            self.vision.frame_listeners.remove(self.on_frame)
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._worker.join(timeout=5.0)
        if self._encoder is not None:
            self._encoder.close()
            self._encoder = None
        self.sender.close()


def open_video_stream(vision, options: VideoOptions) -> VideoStream | None:
    """The camera task's video stream, streaming (PyAV loaded now, with the camera's
    other libraries at start); None, with a line on stderr, when PyAV is not installed."""
    try:
        import av  # noqa: F401 - loaded at start rather than in the first frame
    except ImportError:
        sys.stderr.write(
            "pida-sitl: no video: PyAV is not installed (pip install 'pida-sitl[video]')\n"
        )
        return None
    return VideoStream(vision, options)
