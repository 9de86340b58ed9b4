"""The vehicle's speed under a MAVLink flood beside its idle speed, in one run
(``python -m bench.flood``).

A ``pida-sitl`` process as fast as it can go (speed factor 1000: what the machine gives),
then one at speed factor 10; for each, its simulated seconds per wall second idle and
under 1000 datagrams a second of each kind of ``groundstation.flood.KINDS`` sent to its
GCS link, and the longest wall gap between its heartbeats, as a listener on its API link
sees them. Idle is measured before and after the floods; the ratio is the flood's speed
over the mean of the two. Aims: a ratio of at least 0.9 and no heartbeat gap over 1.5 s.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

from groundstation.flood import KINDS, VehicleWatch
from groundstation.sitl import instance_ports, start_vehicle

KEPT_AIM = 0.9
GAP_AIM_S = 1.5


def _window(watch: VehicleWatch, seconds: float) -> tuple[float, float]:
    time.sleep(0.5)
    start = time.monotonic()
    time.sleep(seconds)
    end = time.monotonic()
    return watch.speed_factor(start, end), watch.longest_heartbeat_gap(start, end)


def run(speed_factor: float, seconds: float, rate_hz: float) -> list[tuple[str, float, float]]:
    """(kind, speed factor, longest heartbeat gap) rows, idle first and last."""
    vehicle = start_vehicle(speed_factor)
    watch = VehicleWatch(instance_ports(vehicle.instance)[2], vehicle.sysid)
    gcs = ("127.0.0.1", instance_ports(vehicle.instance)[1])
    rows = []
    try:
        time.sleep(1.0)
        rows.append(("idle", *_window(watch, seconds)))
        for kind in KINDS:
            # The flood from a process of its own, as an outside sender is.
            flood = subprocess.Popen(
                [sys.executable, "-m", "groundstation.flood", f"{gcs[0]}:{gcs[1]}",
                 str(vehicle.sysid), kind, str(rate_hz), str(seconds + 1.0)],
                stdout=subprocess.DEVNULL,
            )  # fmt: skip
            try:
                rows.append((kind, *_window(watch, seconds)))
            finally:
                flood.wait(timeout=30)
        rows.append(("idle", *_window(watch, seconds)))
    finally:
        watch.close()
        vehicle.stop()
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.flood", description=__doc__)
    p.add_argument("--seconds", type=float, default=3.0, help="wall seconds per window")
    p.add_argument("--rate", type=float, default=1000.0, help="datagrams per wall second")
    args = p.parse_args(argv)
    load = os.getloadavg()[0]
    print(f"MAVLink flood, {args.rate:g} datagrams/s of one kind to the GCS link; "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load {load:.2f}")  # fmt: skip
    print(f"aims: speed under flood / idle >= {KEPT_AIM}, heartbeat gap <= {GAP_AIM_S} s")
    for factor in (1000.0, 10.0):
        rows = run(factor, args.seconds, args.rate)
        idle = (rows[0][1] + rows[-1][1]) / 2
        print(f"\nspeed factor asked {factor:g}: idle {rows[0][1]:.1f} then {rows[-1][1]:.1f}")
        print(f"{'flood':16s} {'speed':>8s} {'ratio':>6s} {'gap s':>6s}  aims")
        for kind, speed, gap in rows[1:-1]:
            ratio = speed / idle if idle > 0 else 0.0
            met = "met" if ratio >= KEPT_AIM and gap <= GAP_AIM_S else "MISSED"
            print(f"{kind:16s} {speed:8.1f} {ratio:6.2f} {gap:6.2f}  {met}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
