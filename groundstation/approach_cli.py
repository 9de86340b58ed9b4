"""``pida-gcs approach ...``: start, stop and watch the vehicle's vision approach.

    approach start [--distance M] [--n N] [--wait]
                        start it (PIDA_CMD_APPROACH, 31010); --wait shows the state and the
                        distance to the target live until the vehicle holds at the safe
                        distance, or the approach ends otherwise
    approach stop       back to Hold
    approach watch      the live view alone (until holding, or the approach ends)

The live view reads what the vehicle sends: its status texts (``Approach: ...``), the
approach state it streams (NAMED_VALUE_INT ``APPR_STATE``, 2 Hz), the target it
measures (LANDING_TARGET, local NED) and its position (LOCAL_POSITION_NED, asked for at
10 Hz). Each line: simulated time, state, range to the target, horizontal
distance and height difference (target minus vehicle, up positive).

Exit status as the rest of ``pida-gcs``: 0 done (started; with --wait: holding), 1 refused
or the approach ended without holding (target not found or lost: the vehicle holds),
2 bad usage, 3 timeout.
"""

from __future__ import annotations

import argparse
import math
import time

from groundstation.mavlink_client import MavlinkClient, mavlink

EXIT_REFUSED, EXIT_TIMEOUT = 1, 3
#: The vehicle's command for the approach (see autopilot/mavlink/commands.py).
PIDA_CMD_APPROACH = 31010
#: PX4 main/sub mode the vehicle reports while approaching (AUTO.FOLLOW_TARGET).
APPROACH_MODE = (4, 8)
#: Simulated seconds between two lines of the live view.
PRINT_EVERY_S = 0.5
#: The vehicle's NAMED_VALUE_INT ``APPR_STATE`` values (autopilot/mavlink/telemetry.py).
STATE_NAMES = {0: "searching", 1: "closing", 2: "holding", 3: "failed"}


class ApproachCommandError(Exception):
    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="approach_action", metavar="ACTION", required=True)
    s = sub.add_parser("start", help="fly to the safe distance from the target the camera sees")
    s.add_argument("--distance", type=float, default=math.nan, help="m (default PPN_SAFE_DIST)")
    s.add_argument("--n", type=float, default=math.nan, help="PPN constant (default PPN_N)")
    s.add_argument("--wait", action="store_true", help="show progress until holding")
    sub.add_parser("stop", help="stop approaching and hold")
    sub.add_parser("watch", help="show progress until holding or the approach ends")


def _in_approach(heartbeat) -> bool:
    mode = heartbeat.custom_mode
    return ((mode >> 16) & 0xFF, (mode >> 24) & 0xFF) == APPROACH_MODE


def _command(client: MavlinkClient, what: str, *params: float) -> None:
    ack = client.command(PIDA_CMD_APPROACH, *params)
    if ack is None:
        raise ApproachCommandError(f"{what}: no answer from the vehicle", EXIT_TIMEOUT)
    if ack.result != mavlink.MAV_RESULT_ACCEPTED:
        text = client.recv("STATUSTEXT", 0.3)
        reason = f": {text.text}" if text is not None else ""
        raise ApproachCommandError(f"{what} refused (result {ack.result}){reason}", EXIT_REFUSED)


def state_of(text: str) -> str | None:
    """The approach state a status text announces, or None (first match wins: the
    vehicle's "target not found, holding" means the approach failed)."""
    if not text.startswith("Approach: "):
        return None
    for word, state in (
        ("not found", "failed"),
        ("holding", "holding"),
        ("lost", "searching"),
        ("found", "closing"),
        ("searching", "searching"),
    ):
        if word in text:
            return state
    return None


def watch(client: MavlinkClient, timeout_s: float, print_fn=print) -> str:
    """Show the live view until the vehicle holds at the safe distance ("holding") or the
    approach ends ("failed", or "ended" when the mode changed); raises on timeout."""
    client.command(
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e5
    )
    state, last_print = "searching", -math.inf
    seen_texts = len(client.texts)
    deadline = time.monotonic() + timeout_s
    kinds = ["STATUSTEXT", "LANDING_TARGET", "HEARTBEAT", "NAMED_VALUE_INT"]
    while time.monotonic() < deadline:
        msg = client.recv(kinds, 0.5)
        for text in client.texts[seen_texts:]:
            new = state_of(text)
            if new is not None:
                print_fn(f"{client.sim_s:7.1f} s  {text}")
                state = new
        seen_texts = len(client.texts)
        if msg is not None and msg.get_type() == "NAMED_VALUE_INT" and msg.name == "APPR_STATE":
            # The state the vehicle streams: what a watcher that joined late goes by.
            streamed = STATE_NAMES.get(msg.value, state)
            if streamed != state and streamed in ("holding", "failed"):
                print_fn(f"{client.sim_s:7.1f} s  approach {streamed}")
            state = streamed
        if state in ("holding", "failed"):
            return state
        if msg is None:
            continue
        if msg.get_type() == "HEARTBEAT":
            if msg.get_srcComponent() == 1 and not _in_approach(msg):
                print_fn(f"{client.sim_s:7.1f} s  approach ended (mode changed)")
                return "ended"
            continue
        if msg.get_type() != "LANDING_TARGET" or client.sim_s - last_print < PRINT_EVERY_S:
            continue
        last_print = client.sim_s
        pos = client.last.get("LOCAL_POSITION_NED")
        line = f"{client.sim_s:7.1f} s  {state:<9}  range {msg.distance:5.2f} m"
        if pos is not None:
            dn, de, dd = msg.x - pos.x, msg.y - pos.y, msg.z - pos.z
            line += f"  horizontal {math.hypot(dn, de):5.2f} m  height {-dd:+5.2f} m"
        print_fn(line)
    raise ApproachCommandError("timed out waiting for the approach", EXIT_TIMEOUT)


def run(client: MavlinkClient, args) -> None:
    action = args.approach_action
    if action == "stop":
        _command(client, "approach stop", 0.0)
        print("approach stopped: holding")
        return
    if action == "start":
        _command(client, "approach", 1.0, args.distance, args.n)
        print("approach started")
        if not args.wait:
            return
    result = watch(client, args.timeout)
    if result != "holding":
        raise ApproachCommandError(f"approach ended without holding ({result})", EXIT_REFUSED)
