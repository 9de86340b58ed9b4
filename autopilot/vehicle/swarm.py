"""``pida-swarm``: start N vehicles in one command, as PX4's multi-vehicle SITL does.

    pida-swarm N [--first-instance I] [--spacing M] [--speed-factor F] [--home LAT,LON,ALT]
                 [--seed S] [--log-dir DIR] [--ephemeral-params]

Vehicle k (0..N-1) is a ``pida-sitl`` process on instance I+k, so it has its own ports
and system id (I+k+1, API link 14580+I+k -> 14540+I+k, GCS link 18570+I+k -> 14550: one
QGC on 14550 sees them all). Vehicle k's home is M metres east of the first's (default
3 m), and its seed is S+k. Each vehicle keeps its own parameter file. One line per vehicle
is printed as it becomes ready, then one line once all are; SIGINT or SIGTERM stops them
all. If any vehicle cannot start (a port in use, a bad option) the others are stopped and
the exit status is 2; a vehicle that dies later stops the swarm with status 1.
"""

from __future__ import annotations

import argparse
import math
import select
import signal
import subprocess
import sys
import time

from autopilot.vehicle.cli import _home, _instance, _speed
from common.geodesy import PX4_SITL_HOME, GeoPoint

PROG = "pida-swarm"
READY_TIMEOUT_S = 60.0
EARTH_RADIUS_M = 6371000.0


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:
        sys.stderr.write(f"{PROG}: error: {message}\n")
        raise SystemExit(2)


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not 1 <= value <= 100:
        raise argparse.ArgumentTypeError(f"must be 1..100: {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="Start N pida-sitl vehicles on consecutive instances.")
    p.add_argument("count", type=_count, help="number of vehicles")
    p.add_argument("--first-instance", type=_instance, default=0, help="instance of vehicle 0")
    p.add_argument("--spacing", type=float, default=3.0, help="metres east between homes")
    p.add_argument("--speed-factor", type=_speed, default=1.0)
    p.add_argument("--home", type=_home, default=PX4_SITL_HOME, help="home of vehicle 0")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--log-dir", default=None)
    p.add_argument("--ephemeral-params", action="store_true")
    return p


def home_of(first: GeoPoint, k: int, spacing_m: float) -> GeoPoint:
    """Vehicle ``k``'s home: ``k * spacing_m`` east of ``first`` (small distances)."""
    d_lon = math.degrees(k * spacing_m / (EARTH_RADIUS_M * math.cos(math.radians(first.lat_deg))))
    return GeoPoint(first.lat_deg, first.lon_deg + d_lon, first.alt_amsl_m)


def _command(args, k: int) -> list[str]:
    home = home_of(args.home, k, args.spacing)
    cmd = [
        sys.executable, "-m", "autopilot.vehicle.cli",
        "--instance", str(args.first_instance + k),
        "--speed-factor", f"{args.speed_factor:g}",
        "--home", f"{home.lat_deg:.8f},{home.lon_deg:.8f},{home.alt_amsl_m:.3f}",
        "--seed", str(args.seed + k),
    ]  # fmt: skip
    if args.log_dir:
        cmd += ["--log-dir", args.log_dir]
    if args.ephemeral_params:
        cmd.append("--ephemeral-params")
    return cmd


def _stop_all(procs: list[subprocess.Popen], timeout_s: float = 10.0) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    for p in procs:
        try:
            p.wait(max(deadline - time.monotonic(), 0.1))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _wait_ready(proc: subprocess.Popen) -> str | None:
    """The vehicle's ready line, or None if it exited or timed out first."""
    deadline = time.monotonic() + READY_TIMEOUT_S
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            line = proc.stdout.readline()
            if "ready" in line:
                return line.strip()
            if not line:
                return None
        elif proc.poll() is not None:
            return None
    return None


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    last = args.first_instance + args.count - 1
    if last > 99:
        sys.stderr.write(f"{PROG}: error: instances {args.first_instance}..{last} exceed 99\n")
        return 2
    stopping = False

    def _on_signal(_signum, _frame) -> None:
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    procs: list[subprocess.Popen] = []
    try:
        for k in range(args.count):
            proc = subprocess.Popen(
                _command(args, k), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
            )
            procs.append(proc)
            line = _wait_ready(proc)
            if line is None:
                if proc.poll() is None:
                    proc.kill()
                err = proc.communicate()[1].strip().splitlines()
                why = err[-1] if err else "did not become ready"
                sys.stderr.write(f"{PROG}: error: vehicle {k}: {why}\n")
                return 2
            print(line, flush=True)
            if stopping:
                return 0
        print(
            f"{PROG}: ready: {args.count} vehicles, instances {args.first_instance}..{last}",
            flush=True,
        )
        while not stopping:
            for k, proc in enumerate(procs):
                if proc.poll() is not None:
                    sys.stderr.write(
                        f"{PROG}: error: vehicle {k} (instance {args.first_instance + k}) "
                        f"exited with status {proc.returncode}\n"
                    )
                    return 1
            time.sleep(0.2)
        return 0
    finally:
        _stop_all(procs)
        for proc in procs:
            live = proc.stderr is not None and not proc.stderr.closed
            for line in (proc.stderr.read() if live else "").splitlines():
                if "achieved" in line:
                    sys.stderr.write(line + "\n")
            for pipe in (proc.stdout, proc.stderr):
                if pipe is not None and not pipe.closed:
                    pipe.close()


if __name__ == "__main__":
    sys.exit(main())
