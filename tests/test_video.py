"""The video stream (autopilot.video): RTP packetisation of H.264, the overlay, and a
client that receives the stream on a UDP port and decodes it (PyAV) to frames in which
the target's face is visible, as rendered."""

from __future__ import annotations

import socket
import struct
import time

import numpy as np
import pytest

from autopilot.video.overlay import DETECTOR_RGB, TRACKER_RGB, ApproachView, caption, draw_overlay
from autopilot.video.rtp_stream import (
    CLOCK_HZ,
    FU_A,
    PAYLOAD_TYPE,
    RTP_HEADER_BYTES,
    RtpH264Packetizer,
    nal_type,
    rtp_timestamp,
    split_annexb,
)
from groundstation.sitl import udp_port_free

av = pytest.importorskip("av")


def _header(packet: bytes) -> dict:
    b0, b1, seq, ts, ssrc = struct.unpack("!BBHII", packet[:RTP_HEADER_BYTES])
    return {
        "version": b0 >> 6,
        "marker": bool(b1 & 0x80),
        "pt": b1 & 0x7F,
        "seq": seq,
        "ts": ts,
        "ssrc": ssrc,
        "payload": packet[RTP_HEADER_BYTES:],
    }


def _depacketize(packets: list[bytes]) -> list[tuple[int, list[bytes]]]:
    """Frames (timestamp, NAL units) of RTP packets in order (single NAL units and FU-A),
    a frame ending at its marker."""
    frames: list[tuple[int, list[bytes]]] = []
    units: list[bytes] = []
    fragment = bytearray()
    for packet in packets:
        h = _header(packet)
        p = h["payload"]
        if nal_type(p) == FU_A:
            fu = p[1]
            if fu & 0x80:
                fragment = bytearray([(p[0] & 0xE0) | (fu & 0x1F)])
            fragment += p[2:]
            if fu & 0x40:
                units.append(bytes(fragment))
        else:
            units.append(p)
        if h["marker"]:
            frames.append((h["ts"], units))
            units = []
    return frames


# -- NAL units and RTP ------------------------------------------------------------------


def test_annexb_split_finds_units_after_3_and_4_byte_start_codes():
    a, b, c = b"\x67\x42\x00\x1f", b"\x68\xce", b"\x65" + bytes(range(1, 200))
    stream = b"\x00\x00\x00\x01" + a + b"\x00\x00\x01" + b + b"\x00\x00\x00\x01" + c
    assert split_annexb(stream) == [a, b, c]
    assert [nal_type(u) for u in split_annexb(stream)] == [7, 8, 5]
    assert split_annexb(b"") == []


def test_small_units_go_in_single_nal_packets_with_the_marker_on_the_last():
    rtp = RtpH264Packetizer(ssrc=0x1234ABCD, first_sequence=65534)
    units = [b"\x67" + b"s" * 10, b"\x68" + b"p" * 3, b"\x65" + b"x" * 500]
    packets = rtp.packetize(units, timestamp=rtp_timestamp(2.0))
    headers = [_header(p) for p in packets]
    assert [h["payload"] for h in headers] == units
    assert [h["marker"] for h in headers] == [False, False, True]
    assert {h["version"] for h in headers} == {2}
    assert {h["pt"] for h in headers} == {PAYLOAD_TYPE}
    assert {h["ssrc"] for h in headers} == {0x1234ABCD}
    assert {h["ts"] for h in headers} == {2 * CLOCK_HZ}
    assert [h["seq"] for h in headers] == [65534, 65535, 0]  # wraps at 16 bits


def test_a_large_unit_is_cut_into_fu_a_fragments_within_the_mtu():
    mtu = 200
    rtp = RtpH264Packetizer(mtu=mtu, ssrc=1, first_sequence=10)
    unit = bytes([0x65]) + bytes(np.random.default_rng(0).integers(0, 256, 1000, np.uint8))
    packets = rtp.packetize([unit], timestamp=12345)
    assert len(packets) > 1
    assert all(len(p) <= mtu for p in packets)
    headers = [_header(p) for p in packets]
    for k, h in enumerate(headers):
        indicator, fu = h["payload"][0], h["payload"][1]
        assert indicator & 0x1F == FU_A
        assert indicator & 0xE0 == unit[0] & 0xE0  # F and NRI of the unit
        assert fu & 0x1F == nal_type(unit)
        assert bool(fu & 0x80) == (k == 0)  # start
        assert bool(fu & 0x40) == (k == len(packets) - 1)  # end
        assert h["marker"] == (k == len(packets) - 1)
        assert h["ts"] == 12345
    assert [h["seq"] for h in headers] == list(range(10, 10 + len(packets)))
    assert _depacketize(packets) == [(12345, [unit])]


def test_timestamps_count_90_khz_of_simulated_time_and_wrap_at_32_bits():
    assert rtp_timestamp(0.0) == 0
    assert rtp_timestamp(1 / 15) == 6000
    assert rtp_timestamp(2**32 / CLOCK_HZ + 1.0) == CLOCK_HZ
    rtp = RtpH264Packetizer(ssrc=5, first_sequence=0)
    stamps = [_header(rtp.packetize([b"\x41ab"], rtp_timestamp(t))[0])["ts"] for t in (0.2, 0.4)]
    assert stamps[1] - stamps[0] == 0.2 * CLOCK_HZ


# -- the overlay ------------------------------------------------------------------------


def test_overlay_draws_both_boxes_and_the_caption_and_leaves_the_frame_alone():
    frame = np.full((240, 320, 3), 60, np.uint8)
    view = ApproachView(
        detector_box=[40, 50, 120, 150], tracker_box=[200, 60, 260, 140], range_m=3.4, state="X"
    )
    out = draw_overlay(frame, view)
    assert (frame == 60).all()  # drawn on a copy
    assert tuple(out[100, 40]) == DETECTOR_RGB  # left edge of the detector's box
    assert tuple(out[50, 80]) == DETECTOR_RGB  # its top edge
    assert tuple(out[100, 260]) == TRACKER_RGB  # right edge of the tracker's box
    assert tuple(out[100, 80]) == (60, 60, 60)  # inside a box: as rendered
    assert (out[:25, :160] != 60).any()  # the caption
    assert caption(view) == "X  range 3.40 m"


def test_overlay_skips_what_is_unknown():
    frame = np.zeros((240, 320, 3), np.uint8)
    assert draw_overlay(frame, ApproachView()) is frame
    nan_box = ApproachView(detector_box=[np.nan, 1, 2, 3], tracker_box=[1, 2], range_m=np.nan)
    assert draw_overlay(frame, nan_box) is frame
    assert caption(ApproachView(state="SEARCHING")) == "SEARCHING"
    out = draw_overlay(frame, ApproachView(state="SEARCHING"))
    assert out[30:].max() == 0 and out[:30].max() > 0  # only the caption


def test_overlay_draws_any_view_with_the_fields_as_the_camera_task_gives_it():
    from types import SimpleNamespace

    frame = np.full((240, 320, 3), 60, np.uint8)
    info = SimpleNamespace(  # the camera task's OverlayInfo: these four fields
        state="CLOSING", detector_box=None, tracker_box=np.array([20.0, 30, 60, 90]), range_m=None
    )
    out = draw_overlay(frame, info)
    assert tuple(out[60, 20]) == TRACKER_RGB
    assert (out[:25, :160] != 60).any()


# -- a client decoding the stream ---------------------------------------------------------


class _CameraTask:
    """What VideoStream uses of the camera task: the approach's rig, rate, listeners."""

    def __init__(self, rate_hz: float = 15.0):
        from sim.camera import StereoRig

        self.rig = StereoRig(tilt_rad=-0.2, rate_hz=rate_hz)  # the approach's, at rate_hz
        self.rate_hz = rate_hz
        self.frame_listeners: list = []
        self.left_frame_demands: list = []


def _approach_frames(rig, n: int):
    """Frames of the paper room along a line from the start towards the face, looking at
    it (time 1/rate apart)."""
    from common.rotation import quat_from_euler
    from sim.camera import StereoCamera
    from sim.world import named_world

    world = named_world("paper-room")
    camera = StereoCamera(world, rig, seed=0)
    target = world.target_face_center
    start = np.asarray(world.drone_start, float)
    for k in range(n):
        s = k / max(1, n - 1)
        pos = start * (1 - s) + (target + np.array([-2.5, 0.0, 0.5])) * s
        d = target - pos
        yaw = np.arctan2(d[1], d[0])
        q = np.asarray(quat_from_euler(np.array(0.0), np.array(0.0), np.array(yaw)), float)
        yield camera.render(pos, q.reshape(4), time_s=k / rig.rate_hz)


def _receiver() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.bind(("127.0.0.1", 0))  # a free port: never 5600, tests run side by side
    sock.settimeout(0.05)
    return sock


def _receive(sock: socket.socket, until) -> list[bytes]:
    packets = []
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        try:
            packets.append(sock.recv(65536))
        except TimeoutError:
            if until():
                break
    return packets


def _decode(frames: list[tuple[int, list[bytes]]]) -> dict[int, np.ndarray]:
    """Decoded RGB images by RTP timestamp."""
    codec = av.CodecContext.create("h264", "r")
    images: dict[int, np.ndarray] = {}
    packets = []
    for ts, units in frames:
        packet = av.Packet(b"".join(b"\x00\x00\x00\x01" + u for u in units))
        packet.pts = packet.dts = ts  # the decoder may hand a frame back later
        packets.append(packet)
    for packet in [*packets, None]:
        for image in codec.decode(packet):
            images[image.pts] = image.to_ndarray(format="rgb24")
    return images


def _face_matches(decoded: np.ndarray, rendered) -> bool:
    """The decoded face region's pixels follow the rendered ones' (correlation) and
    its mean colour is within 12 grey levels."""
    x1, y1, x2, y2 = (int(round(v)) for v in rendered.target_box)
    a = decoded[y1:y2, x1:x2].astype(float)
    b = rendered.left[y1:y2, x1:x2].astype(float)
    if a.size < 3 * 16 or a.shape != b.shape:
        return False
    corr = np.corrcoef(a.ravel(), b.ravel())[0, 1]
    return corr > 0.8 and np.abs(a.mean((0, 1)) - b.mean((0, 1))).max() < 12


def test_a_client_decodes_the_stream_and_sees_the_face():
    from autopilot.video.video_task import VideoOptions, VideoStream

    sock = _receiver()
    port = sock.getsockname()[1]
    task = _CameraTask()
    stream = VideoStream(task, VideoOptions(port=port, overlay=False), start=True)
    try:
        assert [due(0.0) for due in task.left_frame_demands] == [True]
        info = stream.information()
        assert info.streaming and info.uri == str(port)
        assert (info.width_px, info.height_px) == (320, 240)
        rendered = {}
        for frame in _approach_frames(task.rig, 30):
            rendered[rtp_timestamp(frame.time_s)] = frame
            for listener in task.frame_listeners:
                listener(frame, None)
            assert stream.drain()  # the test keeps every frame; the vehicle would not wait
        packets = _receive(sock, lambda: True)
    finally:
        stream.close()
        sock.close()
    assert stream.errors == 0, stream.last_error
    assert all(len(p) <= 1400 for p in packets)
    images = _decode(_depacketize(packets))
    assert len(images) == len(rendered) == stream.encoded
    with_face = [ts for ts, f in rendered.items() if f.target_box is not None]
    assert len(with_face) >= 10
    matching = [ts for ts in with_face if _face_matches(images[ts], rendered[ts])]
    assert len(matching) >= 0.9 * len(with_face)


def _free_port_pair() -> int:
    """An even UDP port free with the next one (FFmpeg's RTP takes RTP and RTCP ports)."""
    for _ in range(100):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1] & ~1
        if port != 5600 and all(udp_port_free(p) for p in (port, port + 1)):
            return port
    raise RuntimeError("no free UDP port pair")


@pytest.mark.slow
def test_ffmpeg_decodes_the_stream_from_an_sdp_file_as_a_ground_station_would(tmp_path):
    """An independent depacketiser: FFmpeg's RTP demuxer (PyAV) opening an SDP file."""
    import threading

    from autopilot.video.video_task import VideoOptions, VideoStream

    port = _free_port_pair()
    sdp = tmp_path / "stream.sdp"
    sdp.write_text(
        "v=0\no=- 0 0 IN IP4 127.0.0.1\ns=PIDA\nc=IN IP4 127.0.0.1\nt=0 0\n"
        f"m=video {port} RTP/AVP 96\na=rtpmap:96 H264/90000\n"
    )
    decoded: list[np.ndarray] = []
    failure: list[BaseException] = []

    def read() -> None:
        options = {"protocol_whitelist": "file,udp,rtp", "analyzeduration": "500000"}
        try:
            # PyAV's read timeout (wall s without a datagram) ends the stream.
            with av.open(str(sdp), format="sdp", options=options, timeout=(10.0, 1.0)) as c:
                try:
                    for image in c.decode(video=0):
                        decoded.append(image.to_ndarray(format="rgb24"))
                except av.error.ExitError:
                    pass
        except BaseException as exc:  # reported below
            failure.append(exc)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    deadline = time.monotonic() + 10.0
    while udp_port_free(port) and time.monotonic() < deadline:  # until FFmpeg listens
        time.sleep(0.02)
    task = _CameraTask()
    stream = VideoStream(task, VideoOptions(port=port, overlay=False))
    rendered = []
    try:
        for frame in _approach_frames(task.rig, 30):
            rendered.append(frame)
            stream.on_frame(frame, None)
            assert stream.drain()
            time.sleep(0.01)  # a camera's pace rather than a burst
    finally:
        stream.close()
    reader.join(20.0)
    assert not failure, failure
    assert len(decoded) >= 25  # FFmpeg listened from the start; none lost on the way
    # In order, one for one: FFmpeg's timestamps start at its second frame.
    pairs = [(im, f) for im, f in zip(decoded, rendered, strict=False) if f.target_box is not None]
    assert sum(_face_matches(im, f) for im, f in pairs) >= 0.9 * len(pairs)


def test_a_client_joining_late_decodes_from_the_next_keyframe():
    from autopilot.video.video_task import VideoOptions, VideoStream

    sock = _receiver()
    task = _CameraTask()
    stream = VideoStream(task, VideoOptions(port=sock.getsockname()[1]))
    try:
        frames = list(_approach_frames(task.rig, 40))
        for frame in frames:
            stream.on_frame(frame, None)
            stream.drain()
        packets = _receive(sock, lambda: True)
    finally:
        stream.close()
        sock.close()
    received = _depacketize(packets)
    late = received[7:]  # joined after the first keyframe
    idr = [k for k, (_, units) in enumerate(late) if any(nal_type(u) == 5 for u in units)]
    assert idr, "no keyframe after the first"
    first = late[idr[0]][1]
    assert [nal_type(u) for u in first][:2] == [7, 8]  # SPS and PPS with it
    images = _decode(late[idr[0] :])
    assert len(images) == len(late) - idr[0]


def test_frames_come_at_most_at_the_stream_rate_and_stop_with_the_stream():
    from autopilot.video.video_task import VideoOptions, VideoStream

    sock = _receiver()
    task = _CameraTask(rate_hz=15.0)
    stream = VideoStream(task, VideoOptions(port=sock.getsockname()[1], rate_hz=5.0))
    view = ApproachView(detector_box=[10, 10, 50, 50], range_m=4.0, state="CLOSING")
    try:
        assert stream.rate_hz == 5.0
        assert stream.information().framerate_hz == 5.0
        frames = list(_approach_frames(task.rig, 30))  # 2 s at 15 Hz
        for frame in frames:
            stream.on_frame(frame, view)
            stream.drain()
        assert stream.taken == 10 and stream.skipped == 20
        assert stream.encoded == 10 and stream.errors == 0, stream.last_error
        # The camera renders for the stream only when it takes a frame: every third here.
        (due,) = task.left_frame_demands
        assert [due(f.time_s) for f in frames[:7]] == [False] * 7  # the last taken: 1.8 s
        assert due(2.0) and not due(1.9)
        stream.stop()
        assert task.left_frame_demands == []
        assert not stream.information().streaming
        for frame in frames:
            stream.on_frame(frame, None)
        assert stream.taken == 10
        stream.start()
        assert [due(0.0) for due in task.left_frame_demands] == [True]  # a frame at once
    finally:
        stream.close()
        sock.close()


def test_a_rate_the_cameras_does_not_divide_holds_on_average():
    from autopilot.video.video_task import VideoOptions, VideoStream

    task = _CameraTask(rate_hz=5.0)
    stream = VideoStream(task, VideoOptions(port=9, rate_hz=2.0), start=True)
    stream._send = lambda *_: None  # no encoding: only which frames are taken
    frame = next(_approach_frames(task.rig, 1))
    taken = []
    try:
        for k in range(50):  # 10 s at 5 Hz
            frame.time_s = k / 5.0
            before = stream.taken
            stream.on_frame(frame, None)
            if stream.taken > before:
                taken.append(round(frame.time_s, 3))
    finally:
        stream.close()
    assert len(taken) == 20  # 2 Hz
    assert taken[:5] == [0.0, 0.6, 1.0, 1.6, 2.0]


def test_a_busy_encoder_drops_frames_instead_of_holding_the_caller():
    from autopilot.video.video_task import VideoOptions, VideoStream

    task = _CameraTask()
    stream = VideoStream(task, VideoOptions(port=9))
    frame = next(_approach_frames(task.rig, 1))
    stream._send = lambda *_: time.sleep(0.05)  # an encoder far slower than the camera
    try:
        started = time.perf_counter()
        for k in range(200):
            frame.time_s = k / task.rate_hz
            stream.on_frame(frame, None)
        handed_over_s = time.perf_counter() - started
        stream.drain()
    finally:
        stream.close()
    assert stream.taken == 200
    assert stream.dropped > 0
    assert stream.handled + stream.dropped == 200
    assert stream.handled < 50
    assert handed_over_s < 2.0  # 200 frames handed over; encoding them would take 10 s


# -- a vehicle's stream -----------------------------------------------------------------


class _Collector:
    """Receives datagrams on a free UDP port in a thread until closed."""

    def __init__(self):
        import threading

        self.sock = _receiver()
        self.port = self.sock.getsockname()[1]
        self.packets: list[bytes] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            try:
                self.packets.append(self.sock.recv(65536))
            except TimeoutError:
                continue
            except OSError:
                return

    def close(self) -> list[bytes]:
        self._stop.set()
        self._thread.join(5.0)
        self.sock.close()
        return self.packets


#: RGB to brightness (BT.601 luma weights).
LUMA = np.array([0.299, 0.587, 0.114])


def _interior(box, margin: int = 2):
    x1, y1, x2, y2 = (int(round(v)) for v in box)
    return x1 + margin, y1 + margin, x2 - margin, y2 - margin


@pytest.mark.slow
def test_a_vehicle_streams_its_approach_with_the_overlay(tmp_path):
    """The paper's approach flown over MAVLink while a client receives the vehicle's
    stream: decoded frames show the face where the vehicle's vision log saw it (the
    overlay's box lines left out), and the overlay's caption where the log has none."""
    from mavlink_helpers import gcs_client

    from groundstation.paper_approach import fly
    from groundstation.sitl import start_vehicle

    log_dir = tmp_path / "log"
    collector = _Collector()
    try:
        vehicle = start_vehicle(
            1000.0,
            [
                "--world", "paper-room", "--log-dir", str(log_dir),
                "--video", f"127.0.0.1:{collector.port}",
            ],
        )  # fmt: skip
        try:
            client = gcs_client(vehicle)
            try:
                state = fly(client, say=lambda _line: None)
            finally:
                client.close()
        finally:
            vehicle.stop()
    finally:
        packets = collector.close()
    assert state == "holding"
    images = _decode(_depacketize(packets))
    assert len(images) > 20, len(packets)
    assert {im.shape for im in images.values()} == {(240, 320, 3)}
    vision = dict(np.load(next(log_dir.glob("*-vision.npz"))))
    matched = 0
    faces = 0
    for t, left, box in zip(
        vision["snapshot_time_s"], vision["snapshot_left"], vision["snapshot_true_box"], strict=True
    ):
        image = images.get(rtp_timestamp(float(t)))
        if image is None:
            continue
        matched += 1
        # The caption (state and range) is drawn at the top left: the log's frame has none.
        caption_diff = np.abs(image[:20, :120].astype(float) - left[:20, :120]).max()
        assert caption_diff > 100
        if not np.isfinite(box).all():
            continue
        x1, y1, x2, y2 = _interior(box, margin=3)
        if x2 - x1 < 6 or y2 - y1 < 6:
            continue
        # Brightness: the colour of the boxes' lines bleeds a few px at 4:2:0.
        a = image[y1:y2, x1:x2].astype(float) @ LUMA
        b = left[y1:y2, x1:x2].astype(float) @ LUMA
        assert abs(a.mean() - b.mean()) < 12
        assert np.corrcoef(a.ravel(), b.ravel())[0, 1] > 0.7
        faces += 1
    assert matched >= 5
    assert faces >= 3


# -- options ----------------------------------------------------------------------------


def test_video_options_default_to_the_ground_stations_host_and_port_5600_with_a_world():
    from autopilot.vehicle.cli import _video_options, build_parser

    def options(*argv: str):
        return _video_options(build_parser().parse_args(list(argv)))

    assert options() is None  # no world, no video
    default = options("--world", "paper-room")
    assert (default.host, default.port, default.rate_hz, default.overlay) == (
        "127.0.0.1", 5600, None, True,
    )  # fmt: skip
    assert options("--world", "paper-room", "--remote-host", "10.1.2.3").host == "10.1.2.3"
    assert options("--world", "paper-room", "--video", "off") is None
    custom = options(
        "--world", "office", "--video", "127.0.0.1:5611", "--video-rate", "2",
        "--video-bitrate", "300", "--no-video-overlay",
    )  # fmt: skip
    assert (custom.port, custom.rate_hz, custom.bitrate_bps, custom.overlay) == (
        5611, 2.0, 300_000, False,
    )  # fmt: skip


@pytest.mark.parametrize(
    "argv",
    [
        ["--video", "127.0.0.1:70000"],
        ["--video", "127.0.0.1:port"],
        ["--video", "no-such-host.invalid:5600"],
        ["--video-rate", "0"],
        ["--video-rate", "inf"],
        ["--video-bitrate", "-5"],
    ],
)
def test_bad_video_options_end_with_a_one_line_error(argv, capsys):
    from autopilot.vehicle.cli import build_parser

    with pytest.raises(SystemExit) as stop:
        build_parser().parse_args(["--world", "paper-room", *argv])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error: argument --video" in err


def test_nothing_of_the_video_is_loaded_without_a_world_or_with_video_off():
    import subprocess
    import sys

    code = (
        "import sys\n"
        "import autopilot.vehicle.cli as cli, autopilot.vehicle.process\n"
        "assert cli._video_options(cli.build_parser().parse_args([])) is None\n"
        "off = ['--world', 'paper-room', '--video', 'off']\n"
        "assert cli._video_options(cli.build_parser().parse_args(off)) is None\n"
        "print(sorted(m for m in sys.modules if m == 'av' or m.startswith(('av.', "
        "'autopilot.video'))))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def _camera_command(client, command: int, *params: float):
    """COMMAND_LONG to the camera's component (100); its COMMAND_ACK or None."""
    p = [*params] + [0.0] * (7 - len(params))
    for _ in range(3):
        client.drain()
        client.conn.mav.command_long_send(client.target, 100, command, 0, *p)
        ack = client.recv("COMMAND_ACK", 3.0, lambda m: m.command == command)
        if ack is not None:
            return ack
    return None


def _camera_message(client, msg_id: int, kind: str):
    """A message of the camera's component asked for with MAV_CMD_REQUEST_MESSAGE."""
    from groundstation.mavlink_client import mavlink

    client.drain()
    client.conn.mav.command_long_send(
        client.target, 100, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, 0, 0, 0, 0, 0, 0
    )
    return client.recv(kind, 5.0, lambda m: m.get_srcComponent() == 100)


@pytest.mark.slow
def test_video_stream_messages_name_the_stream_and_commands_stop_and_start_it(sitl_factory):
    from mavlink_helpers import gcs_client

    from groundstation.mavlink_client import mavlink

    collector = _Collector()
    running = mavlink.VIDEO_STREAM_STATUS_FLAGS_RUNNING
    try:
        vehicle = sitl_factory(
            speed_factor=2.0,
            extra=["--world", "paper-room", "--video", f"127.0.0.1:{collector.port}"],
        )
        client = gcs_client(vehicle)
        try:
            assert client.wait_armable(60.0) is not None
            info = _camera_message(
                client, mavlink.MAVLINK_MSG_ID_VIDEO_STREAM_INFORMATION, "VIDEO_STREAM_INFORMATION"
            )
            assert info is not None
            assert info.uri == str(collector.port)
            assert info.type == mavlink.VIDEO_STREAM_TYPE_RTPUDP
            assert info.encoding == mavlink.VIDEO_STREAM_ENCODING_H264
            assert (info.resolution_h, info.resolution_v) == (320, 240)
            assert info.flags & running
            client.wait_sim(2.0, timeout=60.0)
            streaming = len(collector.packets)
            assert streaming > 0  # streaming from the start, as PX4's Gazebo camera

            ack = _camera_command(client, mavlink.MAV_CMD_VIDEO_STOP_STREAMING, 1)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
            status = _camera_message(
                client, mavlink.MAVLINK_MSG_ID_VIDEO_STREAM_STATUS, "VIDEO_STREAM_STATUS"
            )
            assert status is not None and not status.flags & running
            client.wait_sim(0.5, timeout=60.0)  # what was on its way arrives
            stopped = len(collector.packets)
            client.wait_sim(2.0, timeout=60.0)
            assert len(collector.packets) == stopped

            ack = _camera_command(client, mavlink.MAV_CMD_VIDEO_START_STREAMING, 1)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
            client.wait_sim(2.0, timeout=60.0)
        finally:
            client.close()
    finally:
        packets = collector.close()
    assert len(packets) > stopped
    # The stream restarts with a keyframe (SPS, PPS, IDR) that decodes on its own.
    resumed = _depacketize(packets[stopped:])
    assert [nal_type(u) for u in resumed[0][1]][:2] == [7, 8]
    assert len(_decode(resumed)) == len(resumed)


@pytest.mark.slow
def test_a_flight_with_video_replays_bit_for_bit(sitl_factory, tmp_path):
    """The stream decides when the camera renders and the camera component answers for
    it: the replay makes the same stream from the log's header, and the flight with its
    video messages and commands comes out the same."""
    import subprocess
    import sys

    from mavlink_helpers import gcs_client

    from groundstation.mavlink_client import mavlink

    logs = tmp_path / "logs"
    collector = _Collector()
    try:
        vehicle = sitl_factory(
            speed_factor=5.0,
            extra=[
                "--world", "paper-room", "--log-dir", str(logs),
                "--video", f"127.0.0.1:{collector.port}", "--video-rate", "2",
            ],
        )  # fmt: skip
        client = gcs_client(vehicle)
        try:
            info_id = mavlink.MAVLINK_MSG_ID_VIDEO_STREAM_INFORMATION
            assert _camera_message(client, info_id, "VIDEO_STREAM_INFORMATION") is not None
            client.wait_sim(1.0, timeout=60.0)
            stop = _camera_command(client, mavlink.MAV_CMD_VIDEO_STOP_STREAMING, 1)
            assert stop is not None and stop.result == mavlink.MAV_RESULT_ACCEPTED
            client.wait_sim(1.0, timeout=60.0)
            start = _camera_command(client, mavlink.MAV_CMD_VIDEO_START_STREAMING, 1)
            assert start is not None and start.result == mavlink.MAV_RESULT_ACCEPTED
            client.wait_sim(1.0, timeout=60.0)
        finally:
            client.close()
        assert vehicle.stop() == 0
    finally:
        collector.close()
    (log,) = logs.glob("*.replay")
    done = subprocess.run(
        [sys.executable, "-m", "autopilot.vehicle.cli", "--replay", str(log),
         "--log-dir", str(tmp_path / "again")],
        capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    assert "tlog identical" in done.stdout
