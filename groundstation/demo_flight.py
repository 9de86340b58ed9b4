"""``pida-demo``: one vehicle flown by the ground station, plotted from its telemetry log.

    pida-demo [--out DIR] [--speed-factor F] [--seed S]

Starts ``pida-sitl`` on a free instance with ``--log-dir DIR``, then runs ``pida-gcs``
commands against it, each as its own process, as a user's script would: take off to
10 m (arming after the takeoff command, as QGC does), three gotos (three corners of a
20 m square, at 10-15 m), RTL until the vehicle has landed and disarmed itself. It prints
each command with its wall time, then reads the flight's ``.tlog`` back and prints what
was flown (simulated times, arrival errors, landing distance from home), and writes
``trajectory.png``, ``attitude.png`` and ``summary.json`` into DIR.
Exit status 0 when every command succeeded, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from groundstation.flight_log import FlightRecord, read_tlog
from groundstation.flight_plots import plot_flight
from groundstation.sitl import SitlVehicle, start_vehicle

#: Goto targets, metres from home: north, east, up.
GOTOS = ((20.0, 0.0, 10.0), (20.0, 20.0, 15.0), (0.0, 20.0, 10.0))
TAKEOFF_ALT_M = 10.0
#: RTL climbs to this height above home first (PX4's default of 60 m is for open fields).
RTL_ALT_M = 20.0
#: Within this distance of a goto target counts as arrived (m), as ``pida-gcs goto --wait``.
ARRIVAL_RADIUS_M = 1.0


def _gcs(vehicle: SitlVehicle, *args: str) -> tuple[int, float]:
    """Run one ``pida-gcs`` command against ``vehicle``; returns (exit status, wall s)."""
    cmd = [sys.executable, "-m", "groundstation.cli", "--instance", str(vehicle.instance), *args]
    print(f"$ pida-gcs --instance {vehicle.instance} {' '.join(args)}", flush=True)
    t0 = time.monotonic()
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    wall = time.monotonic() - t0
    for line in (done.stdout + done.stderr).strip().splitlines():
        print(f"    {line}")
    print(f"    -> exit {done.returncode} after {wall:.1f} s wall", flush=True)
    return done.returncode, wall


def _arrivals(record: FlightRecord, targets_ned: list[np.ndarray]) -> list[dict]:
    """For each target in turn: when the vehicle first came within ARRIVAL_RADIUS_M."""
    t, p = record.position_time_s, record.position_ned
    start = 0
    out = []
    for target in targets_ned:
        d = np.linalg.norm(p[start:] - target, axis=1)
        inside = np.flatnonzero(d < ARRIVAL_RADIUS_M)
        if inside.size == 0:
            out.append({"target_ned_m": target.tolist(), "arrived": False})
            continue
        i = start + int(inside[0])
        out.append(
            {
                "target_ned_m": target.round(2).tolist(),
                "arrived": True,
                "arrival_time_s": round(float(t[i]), 2),
                "closest_m": round(float(d.min()), 3),
            }
        )
        start = i
    return out


def summarise(record: FlightRecord, home_ned: np.ndarray) -> dict:
    """What the log says was flown (times in s since boot, distances in m)."""
    targets = [home_ned + np.array([n, e, -u]) for n, e, u in GOTOS]
    armed = [t for t, _mode, is_armed in record.modes if is_armed]
    disarmed = [t for t, _mode, is_armed in record.modes if not is_armed and armed and t > armed[0]]
    p = record.position_ned
    tilt = np.degrees(np.max(np.hypot(record.euler[:, 0], record.euler[:, 1])))
    return {
        "armed_at_s": round(armed[0], 2) if armed else None,
        "disarmed_at_s": round(disarmed[0], 2) if disarmed else None,
        "max_altitude_m": round(float(-(p[:, 2] - home_ned[2]).min()), 2),
        "max_tilt_deg": round(float(tilt), 1),
        "gotos": _arrivals(record, targets),
        "landed_from_home_m": round(float(np.linalg.norm(p[-1, :2] - home_ned[:2])), 2),
        "modes": [
            name
            for i, (_t, name, _a) in enumerate(record.modes)
            if i == 0 or name != record.modes[i - 1][1]
        ],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="pida-demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    parser.add_argument("--speed-factor", type=float, default=20.0, help="simulation speed")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    log_dir = out / "tlog"
    for old in log_dir.glob("*.tlog"):
        old.unlink()

    vehicle = start_vehicle(
        args.speed_factor, ["--log-dir", str(log_dir), "--seed", str(args.seed)]
    )
    print(f"{vehicle.ready_line}", flush=True)
    steps = [
        ("status",),
        ("param", "set", "MIS_TAKEOFF_ALT", f"{TAKEOFF_ALT_M:g}"),
        ("param", "set", "RTL_RETURN_ALT", f"{RTL_ALT_M:g}"),
        ("takeoff", "--arm", "--wait"),
        *(("goto", f"{n:g}", f"{e:g}", f"{u:g}", "--wait") for n, e, u in GOTOS),
        ("rtl", "--wait"),
    ]
    failed = False
    wall_s = 0.0
    try:
        for step in steps:
            code, wall = _gcs(vehicle, *step)
            wall_s += wall
            if code != 0:
                failed = True
                break
    finally:
        vehicle.stop()
    achieved = next((line for line in vehicle.stderr_lines if "achieved" in line), "")
    if achieved:
        print(achieved)

    tlogs = sorted(log_dir.glob("*.tlog"))
    if not tlogs:
        print("pida-demo: error: the vehicle wrote no telemetry log", file=sys.stderr)
        return 1
    record = read_tlog(tlogs[-1], sysid=vehicle.sysid)
    home_ned = record.home_ned if record.home_ned is not None else record.position_ned[0]
    summary = summarise(record, home_ned)
    summary["commands_wall_s"] = round(wall_s, 1)
    summary["ok"] = not failed
    files = plot_flight(record, out, [tuple(home_ned + np.array([n, e, -u])) for n, e, u in GOTOS])
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")

    print("\nFlight, from the telemetry log (times simulated, s since boot):")
    armed, disarmed = summary["armed_at_s"], summary["disarmed_at_s"]
    if armed is not None and disarmed is not None:
        print(f"  armed {armed:.1f} s, disarmed by itself {disarmed:.1f} s "
              f"({disarmed - armed:.1f} s in the air and on the pad)")  # fmt: skip
    for i, g in enumerate(summary["gotos"], 1):
        n, e, u = GOTOS[i - 1]
        where = f"goto {i} ({n:g} N, {e:g} E, {u:g} up)"
        if g["arrived"]:
            print(f"  {where}: within {ARRIVAL_RADIUS_M:g} m at {g['arrival_time_s']:.1f} s, "
                  f"closest {g['closest_m']:.2f} m")  # fmt: skip
        else:
            print(f"  {where}: not reached")
    print(
        f"  highest {summary['max_altitude_m']:.1f} m, largest tilt {summary['max_tilt_deg']} deg"
    )
    print(f"  landed {summary['landed_from_home_m']:.2f} m from home")
    print(f"  modes: {' -> '.join(summary['modes'])}")
    print("\nwrote " + ", ".join(str(f) for f in [*files, out / "summary.json", tlogs[-1]]))
    if math.isnan(summary["landed_from_home_m"]) or failed:
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
