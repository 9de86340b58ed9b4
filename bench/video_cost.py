"""The cost of the video stream (``python -m bench.video_cost``), measured in one run.

1. Per simulated second, in this process: the stream (``autopilot.video.VideoStream``)
   fed the frames of the paper room along the approach (320 x 240, rendered once
   beforehand), each encoded before the next is handed over (none dropped). Its wall time
   per frame: the hand-over in the simulation's thread, the worker's drawing, encoding,
   packetising and sending (overlay on and off); times the camera task's rate, the wall
   seconds per simulated second; the bytes sent per simulated second. Beside it the
   render of the left camera alone, which the stream asks for at the camera's rate also
   outside an approach (without video nothing renders until the approach), and of the pair.
2. The approach's speed factor with and without video: the paper's scenario flown over
   MAVLink (``bench.approach_speed.flight``: a ``pida-sitl --world paper-room`` process
   asked to run as fast as it can), once with ``--video`` to a local port this process
   reads and once with ``--video off``; the ratio of their speed factors (whole flight,
   and the approach to holding).
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import threading
import time

import numpy as np

#: The camera task's rate (Hz of simulated time): the stream's default rate.
CAMERA_HZ = 5.0


class _Sink:
    """A UDP port read and discarded in a thread, counting bytes."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.bytes = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.bytes += len(self.sock.recv(65536))
            except TimeoutError:
                continue
            except OSError:
                return

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.sock.close()


class _CameraTask:
    """What the stream uses of the camera task (its rig, rate, listeners)."""

    def __init__(self, rig, rate_hz: float) -> None:
        self.rig = rig
        self.rate_hz = rate_hz
        self.frame_listeners: list = []
        self.left_frame_demands: list = []


def _frames(n: int):
    """``n`` frames along the approach (start to 2.5 m before the face, looking at it),
    ``1 / CAMERA_HZ`` apart, and the median render time (wall s)."""
    from autopilot.vehicle.vision_task import approach_rig
    from common.rotation import quat_from_euler
    from sim.camera import StereoCamera
    from sim.world import named_world

    world = named_world("paper-room")
    rig = approach_rig(CAMERA_HZ)
    camera = StereoCamera(world, rig, seed=0)
    target = world.target_face_center
    start = np.asarray(world.drone_start, float)
    frames, render_s, pair_s = [], [], []
    for k in range(n):
        s = k / max(1, n - 1)
        pos = start * (1 - s) + (target + np.array([-2.5, 0.0, 0.5])) * s
        d = target - pos
        q = np.asarray(
            quat_from_euler(np.array(0.0), np.array(0.0), np.array(np.arctan2(d[1], d[0]))),
            float,
        ).reshape(4)
        t0 = time.perf_counter()
        frames.append(camera.render(pos, q, time_s=k / CAMERA_HZ, left_only=True))
        render_s.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        camera.render(pos, q, time_s=k / CAMERA_HZ)
        pair_s.append(time.perf_counter() - t0)
    return rig, frames, float(np.median(render_s[2:])), float(np.median(pair_s[2:]))


def stream_cost(n: int = 150) -> dict:
    """Part 1 of the module docstring."""
    from autopilot.video.overlay import ApproachView
    from autopilot.video.video_task import VideoOptions, VideoStream

    rig, frames, render_s, pair_s = _frames(n)
    out = {"render_ms": render_s * 1e3, "pair_ms": pair_s * 1e3, "frames": n,
           "sim_s": n / CAMERA_HZ}  # fmt: skip
    for overlay in (True, False):
        sink = _Sink()
        task = _CameraTask(rig, CAMERA_HZ)
        stream = VideoStream(task, VideoOptions(port=sink.port, overlay=overlay))
        handover = []
        try:
            for frame in frames:
                box = frame.target_box
                view = ApproachView(detector_box=box, tracker_box=box, range_m=4.2, state="CLOSING")
                t0 = time.perf_counter()
                stream.on_frame(frame, view)
                handover.append(time.perf_counter() - t0)
                stream.drain()
            time.sleep(0.2)  # the last datagrams
        finally:
            stream.close()
            sink.close()
        key = "overlay" if overlay else "plain"
        out[f"{key}_worker_ms"] = stream.encode_s / max(1, stream.handled) * 1e3
        out[f"{key}_handover_us"] = float(np.median(handover)) * 1e6
        out[f"{key}_kbit_per_s"] = stream.sender.bytes_sent * 8 / 1e3 / out["sim_s"]
        out[f"{key}_received"] = sink.bytes / max(1, stream.sender.bytes_sent)
        out[f"{key}_errors"] = stream.errors
    return out


def flights() -> dict:
    """Part 2 of the module docstring."""
    from bench.approach_speed import flight

    sink = _Sink()
    try:
        with_video = flight(["--video", f"127.0.0.1:{sink.port}"])
    finally:
        sink.close()
    without = flight(["--video", "off"])
    return {"with": with_video, "without": without, "video_bytes": sink.bytes}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.video_cost", description=__doc__)
    ap.add_argument("--frames", type=int, default=150, help="frames of part 1")
    ap.add_argument("--no-flights", action="store_true", help="part 1 only")
    args = ap.parse_args(argv)
    load = os.getloadavg()[0]
    print(f"Video stream cost (RTP H.264, 320 x 240 at {CAMERA_HZ:g} Hz of simulated time); "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load {load:.2f}")  # fmt: skip
    c = stream_cost(args.frames)
    per_s = lambda ms: ms * CAMERA_HZ  # noqa: E731 - ms per frame to ms per simulated s
    print("| measurement | value |")
    print("|---|---:|")
    for key, name in (("overlay", "overlay on"), ("plain", "overlay off")):
        print(f"| {name}: worker (draw, encode, packetise, send), ms per frame | "
              f"{c[f'{key}_worker_ms']:.2f} |")  # fmt: skip
        print(f"| {name}: worker, ms per simulated s | {per_s(c[f'{key}_worker_ms']):.1f} |")
        print(f"| {name}: hand-over in the flight's thread, us per frame | "
              f"{c[f'{key}_handover_us']:.0f} |")  # fmt: skip
        print(f"| {name}: stream, kbit per simulated s | {c[f'{key}_kbit_per_s']:.0f} |")
    print(f"| render of the left camera (what the stream asks for outside an approach), "
          f"ms per frame | {c['render_ms']:.1f} |")  # fmt: skip
    print(f"| render, ms per simulated s | {per_s(c['render_ms']):.0f} |")
    print(f"| render of the pair (perception, photos), ms per frame | {c['pair_ms']:.1f} |")
    errors = c["overlay_errors"] + c["plain_errors"]
    if args.no_flights:
        return 0 if errors == 0 else 1
    f = flights()
    w, wo = f["with"], f["without"]
    print()
    print("Approach over MAVLink (pida-sitl --world paper-room, as fast as it can), one flight "
          "each way")  # fmt: skip
    print("| measurement | with video | without (--video off) | ratio |")
    print("|---|---:|---:|---:|")
    for key, name in (("flight_factor", "speed factor, whole flight"),
                      ("approach_factor", "speed factor, approach to holding")):  # fmt: skip
        print(f"| {name} | {w[key]:.1f} | {wo[key]:.1f} | {w[key] / wo[key]:.2f} |")
    print(f"| simulated s, whole flight | {w['flight_sim_s']:.1f} | {wo['flight_sim_s']:.1f} | |")
    print(f"| video received, KiB | {f['video_bytes'] / 1024:.0f} | 0 | |")
    print(f"\napproach ended: {w['state']} (with), {wo['state']} (without)")
    ok = errors == 0 and w["state"] == wo["state"] == "holding" and f["video_bytes"] > 0
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
