"""``pida-gcs mission ...``: QGroundControl plans to and from the vehicle, and flying them.

    mission upload FILE.plan      mission, geofence and rally points (an absent part clears)
    mission download FILE.plan    all three, home as the planned home
    mission start [--wait]        arm if needed, AUTO.MISSION; --wait follows the progress
                                  until the mission is complete
    mission pause                 Hold (AUTO.MISSION again resumes at the current item)
    mission clear                 all three plans

Exit status as the rest of ``pida-gcs``: 0 done, 1 refused (the vehicle's reason is
printed), 2 bad usage or a broken plan file, 3 timeout.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from groundstation import mission_transfer as transfer
from groundstation.mavlink_client import MavlinkClient, mavlink
from groundstation.plan import Plan, PlanError, load_plan, save_plan

EXIT_REFUSED, EXIT_USAGE, EXIT_TIMEOUT = 1, 2, 3
MISSION_STATE_ACTIVE, MISSION_STATE_PAUSED, MISSION_STATE_COMPLETE = 3, 4, 5
_PARTS = ((0, "mission", "items"), (1, "geofence", "items"), (2, "rally", "points"))


class MissionCommandError(Exception):
    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


def _plan_file(text: str) -> Plan:
    try:
        return load_plan(text)
    except PlanError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _output_file(text: str) -> Path:
    path = Path(text)
    if not path.parent.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: no such directory {path.parent}")
    return path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="mission_action", metavar="ACTION", required=True)
    s = sub.add_parser("upload", help="send a .plan (mission, geofence, rally points)")
    s.add_argument("plan", type=_plan_file, metavar="FILE.plan")
    s = sub.add_parser("download", help="write the vehicle's plans to a .plan")
    s.add_argument("path", type=_output_file, metavar="FILE.plan")
    s = sub.add_parser("start", help="arm if needed and fly the mission")
    s.add_argument("--wait", action="store_true", help="follow the mission until complete")
    sub.add_parser("pause", help="hold; start resumes at the current item")
    sub.add_parser("clear", help="empty the mission, geofence and rally points")


def run(client: MavlinkClient, args) -> None:
    """Run ``args.mission_action``; raises ``MissionCommandError``."""
    try:
        {
            "upload": _upload,
            "download": _download,
            "start": _start,
            "pause": _pause,
            "clear": _clear,
        }[args.mission_action](client, args)
    except transfer.TransferRefusedError as exc:
        raise MissionCommandError(str(exc), EXIT_REFUSED) from None
    except transfer.TransferTimeoutError as exc:
        raise MissionCommandError(str(exc), EXIT_TIMEOUT) from None


def _upload(client: MavlinkClient, args) -> None:
    plan: Plan = args.plan
    parts = plan.by_type()
    for mission_type, _, _ in _PARTS:
        transfer.upload(client, parts[mission_type], mission_type)
    print(", ".join(f"{name} {len(parts[t])} {unit}" for t, name, unit in _PARTS) + " uploaded")


def _download(client: MavlinkClient, args) -> None:
    parts = {t: transfer.download(client, t) for t, _, _ in _PARTS}
    home = None
    client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    msg = client.recv("HOME_POSITION", 2.0)
    if msg is not None:
        home = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
    save_plan(Plan(parts[0], parts[1], parts[2], home), args.path)
    print(
        ", ".join(f"{name} {len(parts[t])} {unit}" for t, name, unit in _PARTS) + f" -> {args.path}"
    )


def _command(client: MavlinkClient, what: str, cmd: int, *params: float) -> None:
    ack = client.command(cmd, *params)
    if ack is None:
        raise MissionCommandError(f"{what}: no answer from the vehicle", EXIT_TIMEOUT)
    if ack.result != mavlink.MAV_RESULT_ACCEPTED:
        text = client.recv("STATUSTEXT", 0.3)
        reason = f": {text.text}" if text is not None else ""
        raise MissionCommandError(f"{what} refused (result {ack.result}){reason}", EXIT_REFUSED)


def _start(client: MavlinkClient, args) -> None:
    hb = client.wait_heartbeat(lambda m: True, 3.0)
    if hb is None:
        raise MissionCommandError("no heartbeat from the vehicle", EXIT_TIMEOUT)
    if not transfer.count(client, 0):
        raise MissionCommandError("mission start refused: no mission on the vehicle", EXIT_REFUSED)
    if not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
        _command(client, "arming", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    _command(client, "mission start", mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 4)
    current = client.recv("MISSION_CURRENT", 3.0)
    total = current.total if current is not None else "?"
    print(f"mission started ({total} items)", flush=True)
    if args.wait:
        _follow(client, args.timeout)


def _follow(client: MavlinkClient, timeout_s: float) -> None:
    """Print the progress until the mission is complete (or stops being flown)."""
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        msg = client.recv(["MISSION_CURRENT", "MISSION_ITEM_REACHED"], 1.0)
        if msg is None:
            continue
        if msg.get_type() == "MISSION_ITEM_REACHED":
            print(f"item {msg.seq} reached", flush=True)
            continue
        state = (msg.seq, msg.mission_state)
        if state == last:
            continue
        last = state
        if msg.mission_state == MISSION_STATE_COMPLETE:
            print(f"mission complete ({msg.total} items)", flush=True)
            return
        if msg.mission_state == MISSION_STATE_PAUSED:
            raise MissionCommandError(f"mission paused at item {msg.seq}", EXIT_REFUSED)
        if msg.mission_state == MISSION_STATE_ACTIVE:
            print(f"flying item {msg.seq} ({msg.seq + 1} of {msg.total})", flush=True)
    raise MissionCommandError("timed out waiting for the mission to complete", EXIT_TIMEOUT)


def _pause(client: MavlinkClient, _args) -> None:
    _command(client, "pause", mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3)
    print("mission paused (Hold)")


def _clear(client: MavlinkClient, _args) -> None:
    transfer.clear(client)
    print("mission, geofence and rally points cleared")
