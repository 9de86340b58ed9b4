"""H.264 over RTP on UDP, as PX4's Gazebo SITL camera streams it to QGroundControl.

PX4's Gazebo camera plugin runs ``x264enc tune=zerolatency ! rtph264pay ! udpsink
host=127.0.0.1 port=5600``: H.264 at payload type 96 with a 90 kHz clock. Here:

- ``H264Encoder`` encodes RGB frames with PyAV's libx264 (ultrafast, zerolatency,
  constrained baseline, one thread, a keyframe every ``gop`` frames) into Annex B access
  units; libx264 repeats SPS and PPS before every keyframe (its ``repeat-headers``, on
  when the codec has no global header), so a client that joins late decodes from the next
  keyframe, at most ``gop`` frames later;
- ``RtpH264Packetizer`` turns an access unit into RTP packets per RFC 6184
  (single NAL unit packets, FU-A fragments beyond the MTU, the marker bit on the last
  packet of a frame, one timestamp per frame);
- ``UdpRtpSender`` sends them to a host and port, never blocking and never raising.

The packetiser is our own rather than FFmpeg's ``rtp`` muxer through PyAV: that muxer
writes through FFmpeg's ``udp://`` protocol, which turns the ICMP port-unreachable of a
ground station not (yet) listening into write errors, its timestamps follow the muxer's
wall-clock start rather than the simulated time of each frame, and a muxer per stream
hides the packets from tests. Building the RTP header is a few lines; the sockets stay
ours.

PyAV is imported only when an ``H264Encoder`` is made (``pida-sitl --world`` with video).
"""

from __future__ import annotations

import random
import socket
import struct
from collections.abc import Iterable

import numpy as np

#: RTP payload type of the stream (dynamic; rtph264pay's default and PX4 Gazebo's).
PAYLOAD_TYPE = 96
#: H.264's RTP clock (Hz, RFC 6184).
CLOCK_HZ = 90_000
#: Largest RTP packet sent (header included), bytes: rtph264pay's default MTU, which stays
#: below Ethernet's 1500 with IP and UDP headers.
MTU = 1400
RTP_HEADER_BYTES = 12
#: NAL unit type of an FU-A fragment (RFC 6184 5.8).
FU_A = 28
#: NAL unit types: coded slice of an IDR picture, sequence and picture parameter sets.
NAL_IDR, NAL_SPS, NAL_PPS = 5, 7, 8


def split_annexb(data: bytes) -> list[bytes]:
    """The NAL units of an Annex B byte stream (start codes 00 00 01 or 00 00 00 01
    removed; empty units dropped)."""
    units: list[bytes] = []
    n = len(data)
    start = -1  # first byte of the current unit
    i = 0
    while i + 2 < n:
        if data[i] == 0 and data[i + 1] == 0 and data[i + 2] == 1:
            if start >= 0:
                end = i
                # A zero before the start code belongs to the 4-byte start code.
                while end > start and data[end - 1] == 0:
                    end -= 1
                if end > start:
                    units.append(bytes(data[start:end]))
            i += 3
            start = i
        else:
            i += 1
    if start >= 0 and start < n:
        units.append(bytes(data[start:]))
    return units


def nal_type(unit: bytes) -> int:
    """A NAL unit's type (the low 5 bits of its header byte)."""
    return unit[0] & 0x1F


class RtpH264Packetizer:
    """RTP packets of H.264 access units for one stream (RFC 3550 header, RFC 6184
    payloads: single NAL unit packets and FU-A; no aggregation, as rtph264pay's default).

    ``ssrc`` and the first sequence number are random unless given, as RFC 3550 asks."""

    def __init__(
        self,
        payload_type: int = PAYLOAD_TYPE,
        mtu: int = MTU,
        ssrc: int | None = None,
        first_sequence: int | None = None,
    ) -> None:
        if mtu <= RTP_HEADER_BYTES + 2:
            raise ValueError(f"MTU {mtu} leaves no room for an FU-A payload")
        rng = random.Random()
        self.payload_type = payload_type
        self.mtu = mtu
        self.ssrc = rng.getrandbits(32) if ssrc is None else ssrc & 0xFFFFFFFF
        self.sequence = rng.getrandbits(16) if first_sequence is None else first_sequence
        self.sequence &= 0xFFFF

    def _header(self, marker: bool, timestamp: int) -> bytes:
        header = struct.pack(
            "!BBHII",
            0x80,  # version 2, no padding, no extension, no CSRC
            (0x80 if marker else 0) | self.payload_type,
            self.sequence,
            timestamp & 0xFFFFFFFF,
            self.ssrc,
        )
        self.sequence = (self.sequence + 1) & 0xFFFF
        return header

    def packetize(self, units: Iterable[bytes], timestamp: int) -> list[bytes]:
        """The packets of one frame's NAL units (without start codes), all stamped
        ``timestamp`` (90 kHz ticks, taken modulo 2**32); the last carries the marker."""
        payloads: list[bytes] = []
        room = self.mtu - RTP_HEADER_BYTES
        for unit in units:
            if not unit:
                continue
            if len(unit) <= room:
                payloads.append(unit)
                continue
            header = unit[0]
            indicator = (header & 0xE0) | FU_A  # F and NRI of the unit, type 28
            body = memoryview(unit)[1:]
            chunk = room - 2
            pieces = [body[i : i + chunk] for i in range(0, len(body), chunk)]
            for k, piece in enumerate(pieces):
                fu_header = header & 0x1F
                if k == 0:
                    fu_header |= 0x80  # start
                if k == len(pieces) - 1:
                    fu_header |= 0x40  # end
                payloads.append(bytes((indicator, fu_header)) + bytes(piece))
        last = len(payloads) - 1
        return [self._header(i == last, timestamp) + p for i, p in enumerate(payloads)]


def rtp_timestamp(time_s: float) -> int:
    """The 90 kHz RTP timestamp of a simulated time (s), modulo 2**32."""
    return round(time_s * CLOCK_HZ) & 0xFFFFFFFF


class UdpRtpSender:
    """Sends RTP packets to ``(host, port)`` over a non-blocking UDP socket: a full send
    buffer or an unreachable ground station costs the packet, never the flight."""

    def __init__(self, host: str, port: int) -> None:
        self.address = (host, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.packets_sent = 0
        self.bytes_sent = 0
        self.send_errors = 0

    def send(self, packets: Iterable[bytes]) -> None:
        for packet in packets:
            try:
                self.sock.sendto(packet, self.address)
            except OSError:
                # EAGAIN (buffer full), ECONNREFUSED (an earlier packet's ICMP), no route.
                self.send_errors += 1
                continue
            self.packets_sent += 1
            self.bytes_sent += len(packet)

    def close(self) -> None:
        self.sock.close()


class H264Encoder:
    """RGB frames to H.264 access units (Annex B) with PyAV's libx264 (see module doc).

    ``bitrate_bps`` is the target rate (bits per second of the stream's own clock),
    ``rate_hz`` the nominal frame rate, ``gop`` frames between keyframes."""

    def __init__(self, width: int, height: int, rate_hz: float, bitrate_bps: int, gop: int) -> None:
        from fractions import Fraction

        import av  # only with video (see the module docstring)

        self._av = av
        ctx = av.CodecContext.create("libx264", "w")
        # x264 wants even dimensions in 4:2:0.
        ctx.width, ctx.height = width - width % 2, height - height % 2
        ctx.pix_fmt = "yuv420p"
        ctx.time_base = Fraction(1, CLOCK_HZ)
        ctx.framerate = Fraction(rate_hz).limit_denominator(1000)
        ctx.bit_rate = int(bitrate_bps)
        ctx.gop_size = int(gop)
        ctx.max_b_frames = 0
        ctx.thread_count = 1
        ctx.options = {
            "preset": "ultrafast",
            "tune": "zerolatency",
            "profile": "baseline",  # libx264 writes constrained baseline
            # One keyframe every gop frames exactly, and SPS/PPS with each.
            "x264-params": f"keyint={int(gop)}:min-keyint={int(gop)}:scenecut=0:repeat-headers=1",
        }
        ctx.open()
        self._ctx = ctx
        self.frames = 0

    @property
    def size(self) -> tuple[int, int]:
        """Encoded width and height, px."""
        return self._ctx.width, self._ctx.height

    def encode(self, rgb: np.ndarray, pts: int) -> bytes:
        """One frame (``(H, W, 3)`` uint8 RGB) at ``pts`` (90 kHz ticks) to its access
        unit; empty if the encoder holds it (not with zerolatency)."""
        w, h = self.size
        frame = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb[:h, :w]), "rgb24")
        frame = frame.reformat(format="yuv420p")
        frame.pts = pts
        self.frames += 1
        return b"".join(bytes(p) for p in self._ctx.encode(frame))

    def close(self) -> None:
        try:
            for _ in self._ctx.encode(None):
                pass
        except Exception:  # flushing a failed encoder: nothing more to send
            pass
