"""``pida-gcs autotune ...``: the vehicle's in-flight autotune, driven as QGroundControl does.

    autotune [--wait] [--timeout S]
                        start it (MAV_CMD_DO_AUTOTUNE_ENABLE, param1 1) in a vehicle hovering
                        in Hold; --wait repeats the command once a second, as QGC's PID
                        tuning page does, and prints the progress the vehicle answers and
                        its autotune status texts until the tune ends
    autotune stop       abort it (param1 0): the vehicle flies its previous gains again

The vehicle answers each command with COMMAND_ACK: IN_PROGRESS and a percentage while it
tunes (below 20 starting, 20-39 roll, 40-59 pitch, 60-79 yaw, 80-94 altitude, 95 waiting
for disarm to apply), ACCEPTED with 100 once done, FAILED after an abort.

Exit status as the rest of ``pida-gcs``: 0 done (started; with --wait: tuned), 1 refused
or aborted, 2 bad usage, 3 timeout.
"""

from __future__ import annotations

import argparse
import time

from groundstation.mavlink_client import MavlinkClient, mavlink

EXIT_REFUSED, EXIT_TIMEOUT = 1, 3
PROGRESS_DONE = 100
POLL_S = 1.0
#: Unanswered polls in a row after which --wait gives up.
POLL_TRIES = 5
STAGES = ((20, "starting"), (40, "roll"), (60, "pitch"), (80, "yaw"), (95, "altitude"))


class AutotuneCommandError(Exception):
    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("action", nargs="?", choices=("start", "stop"), default="start")
    parser.add_argument("--wait", action="store_true", help="follow the tune until it ends")
    parser.add_argument(
        "--timeout", type=float, default=900.0, help="wall seconds --wait waits (default 900)"
    )


def stage_of(progress: int) -> str:
    """What QGroundControl shows for an IN_PROGRESS percentage."""
    for below, name in STAGES:
        if progress < below:
            return name
    return "waiting for disarm" if progress == 95 else "in progress"


def _ask(client: MavlinkClient, enable: float, tries: int = 1):
    """The vehicle's COMMAND_ACK to DO_AUTOTUNE_ENABLE; ``tries`` polls of 2 s each before
    giving up (a vehicle far faster than real time may take a moment to answer)."""
    for _ in range(tries):
        ack = client.command(mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE, enable)
        if ack is not None:
            return ack
    raise AutotuneCommandError("autotune: no answer from the vehicle", EXIT_TIMEOUT)


def _refused(client: MavlinkClient, ack) -> AutotuneCommandError:
    text = client.recv("STATUSTEXT", 0.3)
    reason = f": {text.text}" if text is not None else ""
    what = "failed" if ack.result == mavlink.MAV_RESULT_FAILED else f"refused (result {ack.result})"
    return AutotuneCommandError(f"autotune {what}{reason}", EXIT_REFUSED)


def run(client: MavlinkClient, args: argparse.Namespace) -> None:
    """Carry out ``pida-gcs autotune`` (see the module docstring)."""
    if args.action == "stop":
        ack = _ask(client, 0.0)
        if ack.result != mavlink.MAV_RESULT_ACCEPTED:
            raise _refused(client, ack)
        print("autotune stopped")
        return
    seen = len(client.texts)
    ack = _ask(client, 1.0)
    if ack.result != mavlink.MAV_RESULT_IN_PROGRESS:
        raise _refused(client, ack)
    print(f"autotune started ({ack.progress} %)")
    if not args.wait:
        return
    deadline = time.monotonic() + args.timeout
    shown = ack.progress
    while time.monotonic() < deadline:
        client.recv("STATUSTEXT", POLL_S, lambda m: False)  # keep reading for a second
        for text in client.texts[seen:]:
            if text.startswith("Autotune"):
                print(f"  {text}")
        seen = len(client.texts)
        ack = _ask(client, 1.0, tries=POLL_TRIES)
        if ack.result == mavlink.MAV_RESULT_ACCEPTED and ack.progress == PROGRESS_DONE:
            for text in client.texts[seen:]:
                if text.startswith("Autotune"):
                    print(f"  {text}")
            print("autotune done: the new gains fly and are saved")
            return
        if ack.result != mavlink.MAV_RESULT_IN_PROGRESS:
            raise _refused(client, ack)
        if ack.progress != shown:
            shown = ack.progress
            print(f"{ack.progress:3d} %  {stage_of(ack.progress)}")
    raise AutotuneCommandError("timed out waiting for the autotune to finish", EXIT_TIMEOUT)
