"""``pida-gcs offboard ...``: fly the vehicle with streamed offboard setpoints, as a
MAVSDK offboard script does.

    offboard goto NORTH EAST UP [--yaw DEG] [--tolerance M]
                        position setpoints (local NED about home, up positive) until the
                        vehicle is within --tolerance (default 0.3 m), then Hold
    offboard velocity VN VE VUP --for S [--yaw-rate DEG_S]
                        velocity setpoints (m/s, NED axes, up positive) for S simulated
                        seconds, then Hold

The setpoints (SET_POSITION_TARGET_LOCAL_NED) stream at 20 Hz of the vehicle's time, as
its messages report it (``time_boot_ms``), and at 5 to 50 Hz of wall time: 20 Hz against
a real-time vehicle, as MAVSDK streams, and still 20 per simulated second against one run
slower than real time (a loaded machine) or up to 2.5 times faster; beyond, 50 Hz of wall
time, the vehicle's own cap on a stream. OFFBOARD is asked for once some have arrived,
since the vehicle refuses it without them. If the command ends early (Ctrl-C, timeout)
the stream stops and the vehicle's offboard-loss failsafe (COM_OBL_RC_ACT) takes over, as
it would for any client. Exit status as the rest of ``pida-gcs``: 0 done, 1 refused,
3 timeout.
"""

from __future__ import annotations

import argparse
import math
import time

from groundstation.mavlink_client import MavlinkClient, mavlink

EXIT_REFUSED, EXIT_TIMEOUT = 1, 3
#: Setpoints per second of the vehicle's time.
STREAM_HZ = 20.0
#: The fewest setpoints per second of wall time, however slowly the vehicle's time goes
#: (or however seldom it is heard), and the most, however fast (the vehicle's own cap on
#: one telemetry stream).
MIN_WALL_HZ, MAX_WALL_HZ = 5.0, 50.0
#: Setpoints sent before OFFBOARD is asked for.
ENGAGE_SETPOINTS = 5
#: type_mask bits (POSITION_TARGET_TYPEMASK): ignore velocity, acceleration and yaw rate,
#: so a position + yaw setpoint; yaw is ignored too when none is given.
POSITION_MASK = 0b1001_1111_1000
YAW_IGNORE = 0b0100_0000_0000
#: Ignore position, acceleration and yaw: a velocity + yaw-rate setpoint.
VELOCITY_MASK = 0b0101_1100_0111
OFFBOARD = (6, 0)


class OffboardCommandError(Exception):
    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="offboard_action", metavar="ACTION", required=True)
    s = sub.add_parser("goto", help="position setpoints until arrived")
    s.add_argument("north", type=float)
    s.add_argument("east", type=float)
    s.add_argument("up", type=float)
    s.add_argument("--yaw", type=float, default=math.nan, help="heading, deg (default: keep)")
    s.add_argument("--tolerance", type=float, default=0.3, help="arrival distance, m")
    s = sub.add_parser("velocity", help="velocity setpoints for a time")
    s.add_argument("vn", type=float)
    s.add_argument("ve", type=float)
    s.add_argument("vup", type=float)
    s.add_argument("--for", dest="duration", type=float, required=True, help="simulated s")
    s.add_argument("--yaw-rate", type=float, default=0.0, help="deg/s")


def _home_ned(client: MavlinkClient) -> tuple[float, float, float]:
    ack = client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    home = client.recv("HOME_POSITION", 3.0) if ack is not None else None
    if home is None:
        raise OffboardCommandError("offboard: no home position from the vehicle", EXIT_TIMEOUT)
    return home.x, home.y, home.z


def _send(client: MavlinkClient, mask: int, xyz, vxyz, yaw: float, yaw_rate: float) -> None:
    client.conn.mav.set_position_target_local_ned_send(
        0, client.target, 1, mavlink.MAV_FRAME_LOCAL_NED, mask, *xyz, *vxyz, 0, 0, 0,
        yaw, yaw_rate,
    )  # fmt: skip


class _Pace:
    """Calls ``send_one`` every 1/STREAM_HZ of the vehicle's time (``client.sim_s``, from
    the messages read meanwhile), at least every 1/MIN_WALL_HZ and at most every
    1/MAX_WALL_HZ of wall time; ``tick`` as often as messages are read."""

    def __init__(self, client: MavlinkClient, send_one) -> None:
        self.client, self.send_one = client, send_one
        self.next_sim, self.last_wall = -math.inf, -math.inf
        self.sent = 0

    def tick(self) -> None:
        now, sim = time.monotonic(), self.client.sim_s
        since = now - self.last_wall
        if since < 1.0 / MAX_WALL_HZ or (sim < self.next_sim and since < 1.0 / MIN_WALL_HZ):
            return
        self.send_one()
        self.sent += 1
        # On the vehicle's clock, not from the message that happened to tell it, unless
        # behind: 20 Hz on average however its messages fall.
        self.next_sim, self.last_wall = max(self.next_sim + 1.0 / STREAM_HZ, sim), now


def _engage(client: MavlinkClient, send_one) -> None:
    """A few setpoints first, then OFFBOARD (refused if the vehicle is not flying-ready)."""
    pace = _Pace(client, send_one)
    while pace.sent < ENGAGE_SETPOINTS:
        pace.tick()
        client.recv("__never__", 0.005)
    ack = client.set_mode(*OFFBOARD)
    if ack is None:
        raise OffboardCommandError("offboard: no answer from the vehicle", EXIT_TIMEOUT)
    if ack.result != mavlink.MAV_RESULT_ACCEPTED:
        text = client.recv("STATUSTEXT", 0.3)
        why = f": {text.text}" if text is not None else ""
        raise OffboardCommandError(f"offboard refused{why}", EXIT_REFUSED)


def _stream_until(client: MavlinkClient, send_one, done, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    pace = _Pace(client, send_one)
    while True:
        pace.tick()
        msg = client.recv("LOCAL_POSITION_NED", 0.005)
        if msg is not None and done(msg):
            return
        if time.monotonic() > deadline:
            raise OffboardCommandError(f"timed out waiting for {what}", EXIT_TIMEOUT)


def run(client: MavlinkClient, args) -> None:
    # PX4 accepts OFFBOARD disarmed (it flies once armed); this command would wait forever.
    hb = client.wait_heartbeat(lambda m: True, 5.0)
    if hb is None:
        raise OffboardCommandError("offboard: no heartbeat from the vehicle", EXIT_TIMEOUT)
    if not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
        raise OffboardCommandError("offboard: the vehicle is not armed", EXIT_REFUSED)
    hx, hy, hz = _home_ned(client)
    if args.offboard_action == "goto":
        target = (hx + args.north, hy + args.east, hz - args.up)
        given = math.isfinite(args.yaw)
        yaw = math.radians(args.yaw) if given else 0.0
        mask = POSITION_MASK if given else POSITION_MASK | YAW_IGNORE

        def send_one() -> None:
            _send(client, mask, target, (0, 0, 0), yaw, 0.0)

        _engage(client, send_one)
        _stream_until(
            client,
            send_one,
            lambda m: math.dist((m.x, m.y, m.z), target) < args.tolerance,
            args.timeout,
            "the vehicle to arrive",
        )
        print(f"arrived within {args.tolerance:g} m of {args.north:g} N {args.east:g} E "
              f"{args.up:g} up")  # fmt: skip
    else:
        velocity = (args.vn, args.ve, -args.vup)
        rate = math.radians(args.yaw_rate)

        def send_one() -> None:
            _send(client, VELOCITY_MASK, (0, 0, 0), velocity, 0.0, rate)

        _engage(client, send_one)
        start = client.recv("LOCAL_POSITION_NED", 3.0)
        if start is None:
            raise OffboardCommandError("offboard: no position from the vehicle", EXIT_TIMEOUT)
        end_ms = start.time_boot_ms + args.duration * 1000.0
        _stream_until(
            client, send_one, lambda m: m.time_boot_ms >= end_ms, args.timeout, "the time"
        )
        print(f"flew {args.vn:g} N {args.ve:g} E {args.vup:g} up m/s for {args.duration:g} s")
    ack = client.set_mode(4, 3)
    if ack is None or ack.result != mavlink.MAV_RESULT_ACCEPTED:
        raise OffboardCommandError("offboard done, but Hold was refused", EXIT_REFUSED)
