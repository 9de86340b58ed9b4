"""Speed and scale, now against before, in one run: ``python -m bench.speed_and_scale``.

Each figure is measured twice in this run by the same measuring code (``speed_probe``):
once on this tree and once on ``BEFORE_REV``, the revision before the work on speed and
many vehicles, unpacked from git into a temporary folder. Printed beside the aims:

- one ``pida-sitl`` with one MAVSDK client: start to armable, and the speed factor of a
  takeoff-hover-land when asked to run as fast as it can;
- headless scenario 1 (noisy sensors and the estimator): one vehicle's real-time factor,
  and 1000 vehicles' vehicle-steps per second;
- ``pida-swarm N`` for N = 1, 10, 100 at real time with default streams: seconds until all
  are ready, memory per vehicle beyond the first, the slowest vehicle's real-time factor;
- the paper approach over MAVLink: the speed factor of the approach phase.

Before, a swarm was a process per vehicle; a 100-vehicle one would need about a hundred
times one vehicle's memory, so it is run only when the 10-vehicle figure says it fits in
half the machine's available memory.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PROBE = Path(__file__).resolve().parent / "speed_probe.py"
#: The last revision before the work on speed and many vehicles.
BEFORE_REV = "a9cbf24"
SWARM_SIZES = (1, 10, 100)
PROBE_TIMEOUT_S = 900


def _unpack(rev: str, into: Path) -> Path | None:
    """``rev``'s tree, from this checkout's git history, under ``into``; None without it."""
    try:
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", "--format=tar", rev],
            check=True, capture_output=True,
        )  # fmt: skip
        subprocess.run(["tar", "-x", "-C", str(into)], input=archive.stdout, check=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return into


def _probe(tree: Path, *what: str) -> dict | str:
    """One ``speed_probe`` measurement of ``tree``: its result, or why there is none."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    try:
        done = subprocess.run(
            [sys.executable, str(PROBE), *what], cwd=tree, env=env,
            capture_output=True, text=True, timeout=PROBE_TIMEOUT_S,
        )  # fmt: skip
    except subprocess.TimeoutExpired:
        return f"timed out after {PROBE_TIMEOUT_S} s"
    lines = done.stdout.strip().splitlines()
    if done.returncode != 0 or not lines:
        tail = (done.stderr.strip().splitlines() or ["no output"])[-1]
        return f"failed: {tail[:120]}"
    return json.loads(lines[-1])


def _available_mb() -> float:
    with open("/proc/meminfo") as f:
        for line in f:
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) / 1e3
    return float("inf")


def measure(tree: Path, sizes: tuple[int, ...]) -> dict:
    """Every figure of the table for one source tree (see the module docstring)."""
    out: dict = {
        "warm": _probe(tree, "warm"),
        "vehicle": _probe(tree, "vehicle"),
        "headless": _probe(tree, "headless"),
        "swarm": {},
    }
    for n in sizes:
        ten = out["swarm"].get(10)
        if n > 10 and isinstance(ten, dict) and ten.get("rss_mb"):
            need_mb = ten["rss_mb"] / 10 * n
            if need_mb > 0.5 * _available_mb():
                out["swarm"][n] = f"not run: about {need_mb / 1e3:.0f} GB at its 10-vehicle rate"
                continue
        out["swarm"][n] = _probe(tree, "swarm", str(n))
    out["approach"] = _probe(tree, "approach")
    return out


def _cell(result: dict | str, key: str, fmt: str) -> str:
    if isinstance(result, str):
        return result
    value = result.get(key)
    return "n/a" if value is None else format(value, fmt)


def _per_vehicle(swarm: dict, n: int) -> dict | str:
    one, this = swarm.get(1), swarm.get(n)
    if isinstance(this, str):
        return this
    if not isinstance(one, dict) or not isinstance(this, dict):
        return "n/a"
    return {"mb": (this["rss_mb"] - one["rss_mb"]) / (n - 1)}


def rows(before: dict | None, now: dict, sizes: tuple[int, ...]) -> list[tuple[str, ...]]:
    """(measurement, before, now, aim) rows of the table."""

    def pair(get) -> tuple[str, str]:
        return ("no earlier tree" if before is None else get(before)), get(now)

    table = [
        ("vehicle speed factor, takeoff-hover-land, 1 MAVSDK client",
         *pair(lambda m: _cell(m["vehicle"], "speed_factor", ".1f")), "300"),
        ("vehicle start to armable, s (speed factor 1000)",
         *pair(lambda m: _cell(m["vehicle"], "armable_s", ".2f")), "0.5"),
        ("headless, 1 vehicle, noisy + estimator, real-time factor",
         *pair(lambda m: _cell(m["headless"], "rtf_1", ".0f")), "1000"),
        ("headless, 1000 vehicles, vehicle-steps/s",
         *pair(lambda m: _cell(m["headless"], "steps_1000", ",.0f")), "2,000,000"),
    ]  # fmt: skip
    for n in sizes:
        table += [
            (f"swarm {n}: s until all ready",
             *pair(lambda m, n=n: _cell(m["swarm"].get(n, "n/a"), "ready_s", ".1f")), "5"),
            (f"swarm {n}: real-time factor, slowest vehicle",
             *pair(lambda m, n=n: _cell(m["swarm"].get(n, "n/a"), "rtf_min", ".2f")), "1.00"),
        ]  # fmt: skip
        if n > 1:
            table.append(
                (f"swarm {n}: MB per vehicle beyond the first",
                 *pair(lambda m, n=n: _cell(_per_vehicle(m["swarm"], n), "mb", ".1f")), "20"),
            )  # fmt: skip
    table.append(
        ("paper approach, speed factor of the approach phase",
         *pair(lambda m: _cell(m["approach"], "approach_factor", ".2f")), "3"),
    )  # fmt: skip
    return table


def _load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.2f} (1 min), {five:.2f} (5 min) on {os.cpu_count()} cores"


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(prog="python -m bench.speed_and_scale")
    p.add_argument("--before", default=BEFORE_REV, help="revision to compare against")
    p.add_argument("--sizes", default=",".join(map(str, SWARM_SIZES)), help="swarm sizes")
    args = p.parse_args(argv)
    sizes = tuple(int(n) for n in args.sizes.split(","))
    load_at_start = _load()
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="pida-before-") as tmp:
        tree = _unpack(args.before, Path(tmp))
        before = measure(tree, sizes) if tree is not None else None
    now = measure(ROOT, sizes)
    print(f"Speed and scale: this tree against {args.before} (before), measured in this run")
    print(f"(machine: {load_at_start} at the start, {_load()} at the end; "
          f"{time.monotonic() - t0:.0f} s)\n")  # fmt: skip
    print(f"| measurement | before ({args.before}) | now | aim |")
    print("|---|---:|---:|---:|")
    for row in rows(before, now, sizes):
        print("| " + " | ".join(row) + " |")
    return {"before": before, "now": now}


if __name__ == "__main__":
    main()
