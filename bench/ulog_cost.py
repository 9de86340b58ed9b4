"""The cost of ULog logging (``python -m bench.ulog_cost``): the vehicle's speed factor with
and without its flight log, measured in one run.

Each flight is a whole ``pida-sitl`` vehicle in this process (``SitlProcess``: flight
stack, MAVLink endpoint with its streams, lockstep scheduler), asked to run as fast as it
can (speed factor 1000 and more: what the machine gives), flying a takeoff to 10 m, a
reposition 20 m away, a hover (150 s in all) and a landing to the disarm, with
``SDLOG_MODE`` 0 (a log from arming to disarming, PX4's default) or -1 (no log). Flights
with and without the log alternate, so that the machine's load falls on both alike; each
side's speed factor is that of its fastest flight (simulated seconds from arming to
disarming over their wall seconds: other load on the machine only ever slows a flight),
and the median of its flights beside it. The logger's own cost per simulated second is also
timed directly (its tick, flushes included), with the bytes it writes per simulated
second. Aim: logging keeps at least 90 % of the speed factor.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

AIM = 0.9
#: Instance numbers of the measured vehicles (their UDP ports), away from the tests'.
INSTANCE = 41


def flight(logging: bool) -> dict:
    """One flight (module docstring): its speed factor, and with the log the logger's
    wall seconds and bytes per simulated second."""
    from autopilot.vehicle.process import SitlProcess

    with tempfile.TemporaryDirectory(prefix="ulog-cost-") as root:
        p = SitlProcess(instance=INSTANCE, speed_factor=1e9, root_dir=Path(root))
        v = p.vehicle
        v.params.set("SDLOG_MODE", 0 if logging else -1)
        v.params.set("MIS_TAKEOFF_ALT", 10.0)
        logger = p.host.logger
        spent = [0.0]
        tick = logger.tick

        def timed_tick() -> None:
            t0 = time.perf_counter()
            tick()
            spent[0] += time.perf_counter() - t0

        logger.tick = timed_tick
        sched = p.scheduler
        try:
            p.warm_up()
            sched.run(lambda: not v.armable, 60.0)
            wall0, sim0 = time.perf_counter(), v.time_s
            assert v.arm().accepted and v.takeoff(None).accepted
            sched.run(lambda: True, sim0 + 20.0)
            lat, lon = 47.397742 + 20.0 / 111_320.0, 8.545594
            assert v.reposition(lat, lon, v.origin.alt_amsl_m + 10.0, 0.0).accepted
            sched.run(lambda: True, sim0 + 150.0)
            assert v.land().accepted
            sched.run(lambda: v.armed, sim0 + 210.0)
            wall, sim = time.perf_counter() - wall0, v.time_s - sim0
            files = list(Path(root).rglob("*.ulg"))
            size = sum(f.stat().st_size for f in files)
        finally:
            p.close()
    return {"factor": sim / wall, "logger_s_per_s": spent[0] / sim, "bytes_per_s": size / sim,
            "files": len(files), "sim_s": sim}  # fmt: skip


def measure(pairs: int) -> dict:
    flight(True)  # the first flight loads what the compiled step and the logger need
    plain, logged = [], []
    for _ in range(pairs):
        plain.append(flight(False))
        logged.append(flight(True))
    without = max(f["factor"] for f in plain)
    with_log = max(f["factor"] for f in logged)
    median_without = statistics.median(f["factor"] for f in plain)
    median_with = statistics.median(f["factor"] for f in logged)
    return {
        "without": without,
        "with": with_log,
        "ratio": with_log / without,
        "median_ratio": median_with / median_without,
        "logger_us_per_s": 1e6 * min(f["logger_s_per_s"] for f in logged),
        "vehicle_us_per_s": 1e6 / without,
        "kib_per_s": statistics.median(f["bytes_per_s"] for f in logged) / 1024,
        "files": [f["files"] for f in logged],
        "sim_s": statistics.median(f["sim_s"] for f in logged),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.ulog_cost", description=__doc__)
    ap.add_argument("--pairs", type=int, default=9, help="flights with and without the log")
    args = ap.parse_args(argv)
    load = os.getloadavg()[0]
    print(f"ULog logging cost, one vehicle as fast as it can go, {args.pairs} flights each way; "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load {load:.2f}")  # fmt: skip
    r = measure(args.pairs)
    met = "met" if r["ratio"] >= AIM else "MISSED"
    print("| measurement | value |")
    print("|---|---:|")
    print(f"| speed factor without the log (SDLOG_MODE -1), fastest flight | {r['without']:.1f} |")
    print(f"| speed factor with the log (SDLOG_MODE 0), fastest flight | {r['with']:.1f} |")
    print(f"| ratio (aim >= {AIM}) | {r['ratio']:.3f} ({met}) |")
    print(f"| ratio of the median flights | {r['median_ratio']:.3f} |")
    print(f"| vehicle wall time per simulated s, no log | {r['vehicle_us_per_s']:.0f} us |")
    print(
        f"| logger wall time per simulated s (tick and flushes), least | "
        f"{r['logger_us_per_s']:.0f} us ({r['logger_us_per_s'] / r['vehicle_us_per_s']:.1%}) |"
    )
    print(f"| log written per simulated s | {r['kib_per_s']:.1f} KiB |")
    print(f"| flight (arming to disarm), simulated s | {r['sim_s']:.1f} |")
    return 0 if r["files"] and all(n == 1 for n in r["files"]) else 1


if __name__ == "__main__":
    sys.exit(main())
