"""``pida-sitl``: run one simulated vehicle that MAVLink clients fly like a PX4 SITL.

    pida-sitl [--instance N] [--speed-factor F] [--home LAT,LON,ALT] [--seed S]
              [--log-dir DIR] [--params FILE | --ephemeral-params] [--world NAME]
              [--load-params FILE|NAME] [--link-loss P] [--link-delay MS[:JITTER]]

Instance N binds UDP 14580+N (API link, sending to 14540+N) and 18570+N (GCS link, sending
to 14550), with MAVLink system id N+1. One line on stdout says when it is ready; SIGINT or
SIGTERM stops it cleanly and a last line on stderr reports the speed factor achieved. Bad
options or a port in use end it at once with exit status 2 and a one-line message.

The links bind 127.0.0.1 unless ``--bind ADDR`` opens them (``0.0.0.0``: every interface);
the ready line says which. ``--signing-key FILE`` starts with that MAVLink 2 signing key;
without it a key provisioned by ``SETUP_SIGNING`` is kept beside the parameter file (see
``autopilot.mavlink.signing``), and the ready line says whether signing is on.

Parameters persist as PX4 SITL's do: read at start from the instance's parameter file
(``--params FILE``, or ``autopilot.params.persistence.default_param_file(N)``) and written
back atomically after every change; ``--ephemeral-params`` starts from the defaults and
saves nothing. ``--load-params`` applies a parameter file over the airframe's defaults
first and never writes it (``hand-design``: the hand-designed gains the tuner starts from).

``--link-loss P`` and ``--link-delay MS[:JITTER]`` impair both links for testing clients:
each datagram, each way, is dropped with probability P (0..1), and one kept arrives MS
milliseconds late plus a uniform 0..JITTER ms (``autopilot.mavlink.impairment``), drawn
from random streams seeded by ``--seed`` (the same datagrams meet the same fate; live
traffic interleaves a little differently from run to run); the ready line says so.

``--world NAME`` (``paper-room``, ``office``, ``empty-room``) puts the vehicle in that
simulated room with a stereo camera and target perception (loaded at start, a few seconds),
so that it can fly the vision approach (mode APPROACH; see the README's *Approach*). The
vehicle starts on the floor below the world's start point. Its left camera streams as RTP
H.264 over UDP to ``--remote-host`` port 5600 (QGroundControl's default video), as PX4's
Gazebo SITL camera: ``--video HOST:PORT`` elsewhere, ``--video off`` not at all;
``--video-rate HZ``, ``--video-bitrate KBIT/S``, ``--no-video-overlay``.
"""

from __future__ import annotations

import argparse
import errno
import math
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from common.geodesy import PX4_SITL_HOME, GeoPoint

if TYPE_CHECKING:
    from autopilot.mavlink.link_options import Impairment

PROG = "pida-sitl"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, not usage + message
        sys.stderr.write(f"{PROG}: error: {message}\n")
        raise SystemExit(2)


def _home(text: str) -> GeoPoint:
    try:
        lat, lon, alt = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected LAT,LON,ALT in degrees and metres, got {text!r}"
        ) from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
        raise argparse.ArgumentTypeError(f"home out of range: {text!r}")
    return GeoPoint(lat, lon, alt)


def number(text: str, kind: type = float, what: str = "a number"):
    """``text`` as a ``kind`` (float or int), or argparse's one-line error."""
    try:
        return kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not {what}: {text!r}") from None


def _speed(text: str) -> float:
    value = number(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive: {text!r}")
    return value


def _instance(text: str) -> int:
    value = number(text, int, "an integer")
    if not 0 <= value <= 99:
        raise argparse.ArgumentTypeError(f"must be 0..99: {text!r}")
    return value


def _bind_address(text: str) -> str:
    import ipaddress

    try:
        return str(ipaddress.IPv4Address(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an IPv4 address: {text!r}") from None


def _loss(text: str) -> float:
    value = number(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a probability 0..1: {text!r}")
    return value


def _delay(text: str) -> tuple[float, float]:
    """``MS[:JITTER]`` (milliseconds) -> (delay, jitter) in seconds."""
    try:
        parts = [float(x) for x in text.split(":")]
    except ValueError:
        parts = []
    if not 1 <= len(parts) <= 2:
        raise argparse.ArgumentTypeError(f"expected MS or MS:JITTER in milliseconds: {text!r}")
    if not all(math.isfinite(x) and x >= 0 for x in parts):
        raise argparse.ArgumentTypeError(f"must be finite and not negative: {text!r}")
    delay_ms, jitter_ms = parts if len(parts) == 2 else (parts[0], 0.0)
    return delay_ms / 1000.0, jitter_ms / 1000.0


def _video_destination(text: str) -> tuple[str, int] | str:
    """``HOST:PORT`` (or ``PORT`` on 127.0.0.1) of the video's ground station, or
    ``"off"``."""
    if text.strip().lower() == "off":
        return "off"
    host, _, port_text = text.rpartition(":")
    port = number(port_text, int, "a port")
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"port must be 1..65535: {text!r}")
    host = host or "127.0.0.1"
    try:
        import socket

        address = socket.gethostbyname(host)
    except OSError:
        raise argparse.ArgumentTypeError(f"unknown host: {host!r}") from None
    return address, port


def _video_rate(text: str) -> float:
    value = number(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive frame rate in Hz: {text!r}")
    return value


def _video_bitrate(text: str) -> int:
    value = number(text)
    if not (math.isfinite(value) and 10 <= value <= 100_000):
        raise argparse.ArgumentTypeError(f"must be 10..100000 kbit/s: {text!r}")
    return round(value * 1000)


def _impairment(args: argparse.Namespace) -> Impairment | None:
    """The links' ``Impairment`` from ``--link-loss``/``--link-delay`` (None: neither)."""
    from autopilot.mavlink.link_options import Impairment

    if args.link_loss is None and args.link_delay is None:
        return None
    delay_s, jitter_s = args.link_delay or (0.0, 0.0)
    return Impairment(args.link_loss or 0.0, delay_s, jitter_s, args.seed)


def _impairment_note(impairment: Impairment | None) -> str:
    """The ready line's words on the links' impairment ("" when none)."""
    if impairment is None:
        return ""
    return (
        f", links impaired: loss {impairment.loss:g} each way, delay "
        f"{impairment.delay_s * 1000:g}+0..{impairment.jitter_s * 1000:g} ms, "
        f"seed {impairment.seed}"
    )


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="A PX4-compatible SITL quadcopter flying the PIDA stack.")
    p.add_argument("--instance", type=_instance, default=0, help="SITL instance N (0..99)")
    p.add_argument(
        "--speed-factor",
        type=_speed,
        default=1.0,
        help="simulated seconds per wall second (1 = real time; large = as fast as possible)",
    )
    p.add_argument(
        "--home", type=_home, default=PX4_SITL_HOME, help="LAT,LON,ALT (deg, deg, m AMSL)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of sensor noise and disturbances")
    p.add_argument("--log-dir", default=None, help="write a .tlog of all MAVLink traffic here")
    files = p.add_mutually_exclusive_group()
    files.add_argument(
        "--params",
        default=None,
        help="the instance's parameter file: read at start, rewritten after every change",
    )
    files.add_argument(
        "--ephemeral-params", action="store_true", help="start from defaults, save nothing"
    )
    p.add_argument(
        "--root",
        default=None,
        metavar="DIR",
        help="the instance's folder, as PX4 SITL's rootfs/N: flight logs in log/, the MAVLink "
        "FTP root (default: the parameter file's folder; a temporary one, removed at exit, "
        "with --ephemeral-params)",
    )
    p.add_argument(
        "--load-params",
        default=None,
        metavar="FILE|NAME",
        help="apply this parameter file over the airframe defaults at start, before the "
        "instance's file (never written; NAME: hand-design, the hand-designed gains)",
    )
    p.add_argument("--remote-host", default="127.0.0.1", help="host the links send to first")
    p.add_argument(
        "--bind",
        default="127.0.0.1",
        metavar="ADDR",
        type=_bind_address,
        help="local address the links bind (default 127.0.0.1; 0.0.0.0 opens them to the network)",
    )
    p.add_argument(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing key (32 bytes, or 64 hex digits): sign everything, refuse "
        "unsigned frames",
    )
    p.add_argument(
        "--link-loss",
        type=_loss,
        default=None,
        metavar="P",
        help="test impairment: drop each datagram, each way, with probability P (0..1)",
    )
    p.add_argument(
        "--link-delay",
        type=_delay,
        default=None,
        metavar="MS[:JITTER]",
        help="test impairment: deliver each datagram, each way, MS ms late plus 0..JITTER ms",
    )
    p.add_argument(
        "--replay",
        default=None,
        metavar="LOG",
        help="re-fly the flight of a .replay log (written beside the .tlog with --log-dir) "
        "without any client, its new tlog to --log-dir (default: LOG's folder/replayed)",
    )
    p.add_argument(
        "--world",
        default=None,
        choices=("paper-room", "office", "empty-room"),
        help="fly in this simulated room with a stereo camera and perception (loads torch)",
    )
    video = p.add_argument_group("video (with --world; see the README's Video)")
    video.add_argument(
        "--video",
        type=_video_destination,
        default=None,
        metavar="HOST:PORT|off",
        help="send the left camera as RTP H.264 over UDP here (default: --remote-host, "
        "port 5600, where QGroundControl listens, as PX4's Gazebo SITL); off: no video",
    )
    video.add_argument(
        "--video-rate",
        type=_video_rate,
        default=None,
        metavar="HZ",
        help="frames per simulated second (default and at most: the camera's rate)",
    )
    video.add_argument(
        "--video-bitrate",
        type=_video_bitrate,
        default=800_000,
        metavar="KBIT/S",
        help="target bit rate of the H.264 stream in kbit/s (default 800, as PX4 Gazebo)",
    )
    video.add_argument(
        "--video-overlay",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="draw the detector's and the tracker's box, the range and the approach's "
        "state on the video (default on)",
    )
    return p


def _video_options(args: argparse.Namespace):
    """The video's ``VideoOptions`` for a vehicle with a world, or None."""
    if args.world is None or args.video == "off":
        return None
    from autopilot.video.video_task import DEFAULT_PORT, VideoOptions

    host, port = args.video or (args.remote_host, DEFAULT_PORT)
    return VideoOptions(
        host=host,
        port=port,
        rate_hz=args.video_rate,
        bitrate_bps=args.video_bitrate,
        overlay=args.video_overlay,
    )


def _replay(log: str, out_dir: str | None) -> int:
    """``--replay LOG``: re-fly it and say whether the flight came out the same."""
    from autopilot.vehicle.replay import ReplayDivergedError, replay

    out = Path(out_dir) if out_dir else Path(log).parent / "replayed"
    try:
        result = replay(log, out)
    except (OSError, ValueError, KeyError) as exc:
        sys.stderr.write(f"{PROG}: error: cannot replay {log}: {exc}\n")
        return 2
    except ReplayDivergedError as exc:
        sys.stderr.write(f"{PROG}: {exc}\n")
        return 1
    print(
        f"{PROG}: replayed {result.steps} steps ({result.sim_s:.1f} s simulated) in "
        f"{result.wall_s:.1f} s; tlog {result.tlog}"
    )
    if result.original_tlog is None:
        print(f"{PROG}: no original tlog beside the log to compare with")
        return 0
    if result.first_difference is None:
        print(f"{PROG}: tlog identical to {result.original_tlog}")
        return 0
    print(f"{PROG}: tlog differs from {result.original_tlog} at byte {result.first_difference}")
    return 1


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.replay is not None:
        return _replay(args.replay, args.log_dir)
    from autopilot.mavlink.endpoint import link_ports
    from autopilot.mavlink.link_options import LinkOptions
    from autopilot.params.persistence import default_param_file
    from autopilot.params.registry import ParamError
    from autopilot.vehicle.process import SitlProcess
    from common.signing_key import SigningKeyError

    params_file = (
        None if args.ephemeral_params else (args.params or default_param_file(args.instance))
    )
    options = LinkOptions(
        remote_host=args.remote_host,
        bind_host=args.bind,
        signing_key_file=args.signing_key,
        signing_state_dir=None if params_file is None else Path(params_file).parent,
        impairment=_impairment(args),
    )
    try:
        proc = SitlProcess(
            instance=args.instance,
            speed_factor=args.speed_factor,
            home=args.home,
            seed=args.seed,
            log_dir=args.log_dir,
            link_options=options,
            params_file=params_file,
            world=args.world,
            load_params=args.load_params,
            root_dir=None if args.root is None else Path(args.root),
            video=_video_options(args),
        )
    except (ParamError, SigningKeyError) as exc:
        sys.stderr.write(f"{PROG}: error: {exc}\n")
        return 2
    except OSError as exc:
        ports = ", ".join(str(local) for local, _ in link_ports(args.instance).values())
        if exc.errno == errno.EADDRINUSE:
            why = f"UDP port in use (ports {ports}); is instance {args.instance} already running?"
        else:
            why = f"cannot open UDP ports {ports}: {exc.strerror or exc}"
        sys.stderr.write(f"{PROG}: error: {why}\n")
        return 2

    def _stop(_signum, _frame) -> None:
        proc.stop()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    proc.warm_up()
    if proc.host.video is not None:
        host, port = proc.host.video.options.host, proc.host.video.options.port
        sys.stderr.write(
            f"{PROG}: video: RTP H.264 to {host}:{port} "
            f"(QGroundControl: Video Source UDP h.264 Video Stream, UDP Port {port})\n"
        )
    (api_local, api_remote), (gcs_local, gcs_remote) = link_ports(args.instance).values()
    print(
        f"{PROG}: ready: instance {args.instance}, sysid {args.instance + 1}, "
        f"API udp {api_local}->{api_remote} (MAVSDK: udpin://0.0.0.0:{api_remote}), "
        f"GCS udp {gcs_local}->{gcs_remote}, speed factor {args.speed_factor:g}, "
        f"links on {args.bind}{' (open to the network)' if args.bind != '127.0.0.1' else ''}, "
        f"signing {'on' if proc.endpoint.signing.active else 'off'}"
        f"{_impairment_note(options.impairment)}, root {proc.host.root.path}",
        flush=True,
    )
    proc.run()
    sched = proc.scheduler
    sys.stderr.write(
        f"{PROG}: stopped at {sched.sim_time_s:.1f} s simulated, "
        f"achieved speed factor {sched.achieved_speed_factor:.1f}\n"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
