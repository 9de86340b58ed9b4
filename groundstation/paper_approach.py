"""``pida-scenario paper-approach``: the paper's scenario 2 flown over MAVLink.

    pida-scenario paper-approach [--json] [--out DIR] [--speed-factor F] [--seed S]

Starts ``pida-sitl --world paper-room`` on a free instance (logging to ``DIR/log``); a
ground-station client on its GCS link then does what an operator would: waits until it
is armable, sets the takeoff height to 5 m (the paper starts at [0 0 -5] m; the vehicle
starts on the floor below), takes off and arms, starts the vision approach
(PIDA_CMD_APPROACH), watches it until the vehicle announces that it holds at the safe
distance, lets it hold for ``HOLD_S`` more, lands and waits until it disarms.

What was flown is read back from the vehicle's logs: the telemetry log (``.tlog``) for
modes, status texts, attitude and rates; the vision log (ground truth of the vehicle and
the target beside what perception measured, every camera frame) for the distances.
Metrics (simulated seconds from the approach command; distances in m, ground truth):

- ``arrival_time_s``: first time within ``ARRIVAL_TOL_M`` of the stop point (horizontal
  distance to the face ``safe_distance`` +- tol and height error within tol);
- ``holding_time_s``: when the vehicle announced that it holds;
- ``final_distance_m`` / ``height_error_m``: horizontal distance to the face and vehicle
  height minus face height, mean over the last second before landing;
- ``min_distance_m``: closest horizontal distance during the approach;
- ``max_target_lost_s``: longest run of frames without a localised target (perception)
  after the first detection, until landing; ``max_target_lost_after_found_s`` the same
  after the target was confirmed (the search phase left out);
- ``max_target_out_of_view_s``: longest run of frames in which the face was not in the
  image at all (ground truth) after the first detection: what guidance keeps in view;
- ``final_tilt_deg``: largest roll or pitch over that last second (estimate, deg).

Writes ``metrics.json``, ``trajectory.png``, ``distance.png``, ``attitude.png`` and
``frames.png`` into DIR. Exit status 0 when the approach held within tolerance, 1 not.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from groundstation import approach_cli
from groundstation.flight_log import read_tlog
from groundstation.mavlink_client import MavlinkClient, mavlink
from groundstation.sitl import start_vehicle

TAKEOFF_ALT_M = 5.0
SAFE_DISTANCE_M = 2.0
HOLD_S = 5.0
ARRIVAL_TOL_M = 0.2
#: The paper's figures (Sec. VIII): arrival after about 3 s, 2 m held at the target's height.
PAPER = {"arrival_time_s": 3.0, "final_distance_m": 2.0, "height_error_m": 0.0}


class ScenarioError(Exception):
    pass


def _accepted(ack, what: str) -> None:
    if ack is None or ack.result != mavlink.MAV_RESULT_ACCEPTED:
        raise ScenarioError(f"{what} refused ({'no answer' if ack is None else ack.result})")


def fly(client: MavlinkClient, say=print, timeout_s: float = 300.0) -> str:
    """Arm, take off to 5 m, approach, hold, land; returns the approach's end state."""
    if client.wait_armable(60.0) is None:
        raise ScenarioError("the vehicle did not become armable")
    client.param_set("MIS_TAKEOFF_ALT", TAKEOFF_ALT_M, mavlink.MAV_PARAM_TYPE_REAL32)
    nan = math.nan
    _accepted(client.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, 0, 0, nan, nan, nan, nan), "takeoff")
    _accepted(client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), "arm")
    say(f"{client.sim_s:7.1f} s  armed, taking off to {TAKEOFF_ALT_M:g} m")
    hold = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if client.recv("STATUSTEXT", 120.0, lambda m: m.text == "Takeoff complete") is None:
        raise ScenarioError("takeoff did not complete")
    client.wait_heartbeat(lambda m: m.base_mode & hold and (m.custom_mode >> 24) == 3, 10.0)
    client.wait_sim(1.0, timeout=60.0)  # settle in Hold, as an operator would
    say(f"{client.sim_s:7.1f} s  takeoff complete; starting the approach")
    _accepted(client.command(approach_cli.PIDA_CMD_APPROACH, 1.0, SAFE_DISTANCE_M, nan), "approach")
    state = approach_cli.watch(client, timeout_s, print_fn=say)
    if state == "holding":
        client.wait_sim(HOLD_S, timeout=120.0)
    say(f"{client.sim_s:7.1f} s  landing")
    _accepted(client.command(mavlink.MAV_CMD_NAV_LAND, *([nan] * 7)), "land")
    disarmed = client.recv(
        "HEARTBEAT", timeout_s, lambda m: m.get_srcComponent() == 1 and not m.base_mode & hold
    )
    if disarmed is None:
        raise ScenarioError("the vehicle did not land and disarm")
    say(f"{client.sim_s:7.1f} s  landed and disarmed")
    return state


def text_times(tlog: Path, sysid: int) -> list[tuple[float, str]]:
    """(simulated s, text) of every STATUSTEXT, timed by the latest position message."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog), dialect="common", robust_parsing=True)
    out, t = [], 0.0
    try:
        while (msg := log.recv_match(blocking=False)) is not None:
            if msg.get_type() == "BAD_DATA" or msg.get_srcSystem() != sysid:
                continue
            if hasattr(msg, "time_boot_ms"):
                t = max(t, msg.time_boot_ms * 1e-3)
            if msg.get_type() == "STATUSTEXT" and (not out or out[-1] != (t, msg.text)):
                out.append((t, msg.text))
    finally:
        log.close()
    return out


def metrics(vision: dict, texts: list[tuple[float, str]], safe_distance: float) -> dict:
    """The scenario's figures from the vision log and the timed status texts."""
    cols = list(vision["columns"])
    rows = vision["rows"]
    t = rows[:, cols.index("time_s")]
    visible = rows[:, cols.index("visible")] > 0.5
    truth = rows[:, cols.index("true_n") : cols.index("true_d") + 1]
    target = vision["target_ned"]
    d = target - truth
    horizontal = np.hypot(d[:, 0], d[:, 1])
    height_error = d[:, 2]  # vehicle height minus target height (up positive)
    start = next((s for s, text in texts if text.startswith("Approach: started")), t[0])
    held = next((s for s, text in texts if text.startswith("Approach: holding")), None)
    found = next((s for s, text in texts if text.startswith("Approach: target found")), None)
    inside = (np.abs(horizontal - safe_distance) < ARRIVAL_TOL_M) & (
        np.abs(height_error) < ARRIVAL_TOL_M
    )
    arrival = float(t[np.argmax(inside)] - start) if inside.any() else None
    last = t >= t[-1] - 1.0
    seen = np.flatnonzero(visible)
    frame_dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.2

    def longest_gap(ok: np.ndarray, since: float) -> float | None:
        """Longest run (s) of frames without ``ok`` after the first ``ok`` at ``since``."""
        keep = np.flatnonzero(ok & (t >= since))
        if keep.size == 0:
            return None
        times = np.append(t[keep], t[-1] + frame_dt)
        return max(float(np.max(np.diff(times)) - frame_dt), 0.0)

    in_view = np.all(np.isfinite(rows[:, cols.index("true_box_x1") :]), axis=1)
    first = t[seen[0]] if seen.size else np.inf
    lost = longest_gap(visible, first)
    lost_after = longest_gap(visible, found) if found is not None else None
    out_of_view = longest_gap(in_view, first)
    fixes = rows[:, cols.index("fix_n") : cols.index("fix_d") + 1][visible]
    fix_err = np.linalg.norm(fixes - target, axis=1) if len(fixes) else np.array([np.nan])
    r = lambda x: None if x is None else round(float(x), 3)  # noqa: E731
    return {
        "scenario": "paper-approach",
        "safe_distance_m": safe_distance,
        "arrival_time_s": r(arrival),
        "holding_time_s": r(None if held is None else held - start),
        "first_detection_s": r(t[seen[0]] - start) if seen.size else None,
        "target_found_s": r(None if found is None else found - start),
        "final_distance_m": r(np.mean(horizontal[last])),
        "height_error_m": r(np.mean(height_error[last])),
        "min_distance_m": r(np.min(horizontal)),
        "max_target_lost_s": r(lost),
        "max_target_lost_after_found_s": r(lost_after),
        "max_target_out_of_view_s": r(out_of_view),
        "frames": len(t),
        "frames_with_target": int(visible.sum()),
        "median_fix_error_m": r(np.median(fix_err)),
        "paper": PAPER,
    }


def final_tilt_deg(record, vision: dict) -> float | None:
    """Largest roll or pitch (deg, estimate) over the last second before landing: the
    paper's "Euler angles converge on zero" while the vehicle holds."""
    end = float(vision["rows"][-1, 0])
    t = record.attitude_time_s
    last = (t >= end - 1.0) & (t <= end)
    if not last.any():
        return None
    return round(float(np.degrees(np.abs(record.euler[last, :2]).max())), 2)


def format_report(m: dict) -> str:
    def f(x, unit):
        return "n/a" if x is None else f"{x:.2f} {unit}"

    rows = [
        ("arrival (within 0.2 m of the stop point)", f(m["arrival_time_s"], "s"), "about 3 s"),
        ("target confirmed (found)", f(m["target_found_s"], "s"), "-"),
        ("holding announced", f(m["holding_time_s"], "s"), "-"),
        ("final horizontal distance", f(m["final_distance_m"], "m"), "2 m"),
        ("height error (vehicle - target)", f(m["height_error_m"], "m"), "0 m (same height)"),
        ("closest horizontal distance", f(m["min_distance_m"], "m"), "-"),
        ("longest time without a fix", f(m["max_target_lost_s"], "s"), "-"),
        (
            "  the same once the target was confirmed",
            f(m["max_target_lost_after_found_s"], "s"),
            "-",
        ),
        ("longest time the face was out of the image", f(m["max_target_out_of_view_s"], "s"), "-"),
        ("largest roll/pitch, last second held", f(m.get("final_tilt_deg"), "deg"), "near 0"),
    ]
    lines = [f"{'':<42} {'this run':>10}   paper", "-" * 70]
    lines += [f"{a:<42} {b:>10}   {c}" for a, b, c in rows]
    return "\n".join(lines)


def run(out: Path, speed_factor: float, seed: int, as_json: bool,
        vehicle_args: list[str] | None = None) -> int:  # fmt: skip
    """Fly the scenario on a fresh ``pida-sitl --world paper-room`` (with ``vehicle_args``
    besides), write its metrics, plots and logs under ``out``; 0 if it held."""
    out.mkdir(parents=True, exist_ok=True)
    log_dir = out / "log"
    for old in [*log_dir.glob("*.tlog"), *log_dir.glob("*-vision.npz")]:
        old.unlink()
    say = (lambda _line: None) if as_json else (lambda line: print(line, flush=True))
    t0 = time.monotonic()
    vehicle = start_vehicle(
        speed_factor,
        ["--world", "paper-room", "--log-dir", str(log_dir), "--seed", str(seed),
         *(vehicle_args or [])],
    )  # fmt: skip
    say(vehicle.ready_line)
    state, error = None, None
    try:
        client = MavlinkClient(
            f"udpout:127.0.0.1:{18570 + vehicle.instance}", vehicle.sysid, ids=(255, 190)
        )
        try:
            state = fly(client, say)
        finally:
            client.close()
    except (ScenarioError, approach_cli.ApproachCommandError, TimeoutError) as exc:
        error = str(exc)
    finally:
        vehicle.stop()
    wall = time.monotonic() - t0
    achieved = next((line for line in vehicle.stderr_lines if "achieved" in line), "")
    tlogs, visions = sorted(log_dir.glob("*.tlog")), sorted(log_dir.glob("*-vision.npz"))
    if not (tlogs and visions):
        print(f"pida-scenario: error: {error or 'the vehicle wrote no logs'}", file=sys.stderr)
        return 1
    vision = dict(np.load(visions[-1]))
    texts = text_times(tlogs[-1], vehicle.sysid)
    result = metrics(vision, texts, SAFE_DISTANCE_M)
    result["end_state"] = state
    result["error"] = error
    result["wall_s"] = round(wall, 1)
    result["vehicle"] = achieved.removeprefix("pida-sitl: ")
    ok = (
        error is None
        and state == "holding"
        and abs(result["final_distance_m"] - SAFE_DISTANCE_M) <= ARRIVAL_TOL_M
        and abs(result["height_error_m"]) <= ARRIVAL_TOL_M
    )
    result["ok"] = ok
    from groundstation.approach_plots import plot_approach

    record = read_tlog(tlogs[-1], sysid=vehicle.sysid)
    result["final_tilt_deg"] = final_tilt_deg(record, vision)
    files = plot_approach(record, vision, texts, out, SAFE_DISTANCE_M)
    (out / "metrics.json").write_text(json.dumps(result, indent=2) + "\n")
    if as_json:
        print(json.dumps(result))
        return 0 if ok else 1
    print()
    print(format_report(result))
    if error:
        print(f"\nerror: {error}")
    print(f"\n{achieved}")
    print("wrote " + ", ".join(str(f) for f in [*files, out / "metrics.json"]))
    return 0 if ok else 1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out", type=Path, default=Path("out/paper-approach"), help="output folder"
    )
    parser.add_argument("--json", action="store_true", help="print the metrics as JSON")
    parser.add_argument(
        "--speed-factor", type=float, default=1000.0, help="vehicle pace (large: as fast as it can)"
    )
    parser.add_argument("--seed", type=int, default=1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="pida-scenario paper-approach")
    add_arguments(parser)
    args = parser.parse_args(argv)
    return run(args.out, args.speed_factor, args.seed, args.json)


if __name__ == "__main__":
    sys.exit(main())
