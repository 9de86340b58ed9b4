"""``pida-swarm``: N vehicles in one process, as PX4's multi-vehicle SITL gives N px4s.

    pida-swarm N [--first-instance I] [--spacing M] [--speed-factor F] [--home LAT,LON,ALT]
                 [--seed S] [--log-dir DIR] [--ephemeral-params]

Vehicle k (0..N-1) is instance I+k, so it has its own ports and system id (I+k+1, API link
14580+I+k -> 14540+I+k, GCS link 18570+I+k -> 14550: one QGC on 14550 sees them all), its
own parameters and parameter file, home and seed. All of them run in this one process on
one scheduler (``autopilot.vehicle.swarm_process``), paced to ``--speed-factor``. Vehicle
k's home is M metres east of the first's (default 3 m), and its seed is S+k. One ready line
per vehicle is printed (as ``pida-sitl`` prints it) once all are up, then one line saying
all are; SIGINT or SIGTERM stops them all. If any vehicle cannot start (a port in use, a
bad parameter file) nothing runs and the exit status is 2; a vehicle that fails later is
stopped alone (one line on stderr), the others fly on, and the exit status is 1.
"""

from __future__ import annotations

import argparse
import errno
import math
import signal
import sys

from autopilot.vehicle.cli import _home, _instance, _speed, number
from common.geodesy import PX4_SITL_HOME, GeoPoint

PROG = "pida-swarm"
EARTH_RADIUS_M = 6371000.0


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:
        sys.stderr.write(f"{PROG}: error: {message}\n")
        raise SystemExit(2)


def _count(text: str) -> int:
    value = number(text, int, "an integer")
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


def _ready_line(instance: int, speed_factor: float) -> str:
    from autopilot.mavlink.endpoint import link_ports

    (api_local, api_remote), (gcs_local, gcs_remote) = link_ports(instance).values()
    return (
        f"pida-sitl: ready: instance {instance}, sysid {instance + 1}, "
        f"API udp {api_local}->{api_remote} (MAVSDK: udpin://0.0.0.0:{api_remote}), "
        f"GCS udp {gcs_local}->{gcs_remote}, speed factor {speed_factor:g}"
    )


def _start_error(exc: BaseException, instance: int) -> str:
    from autopilot.mavlink.endpoint import link_ports

    if isinstance(exc, OSError):
        ports = ", ".join(str(local) for local, _ in link_ports(instance).values())
        if exc.errno == errno.EADDRINUSE:
            return f"UDP port in use (ports {ports}); is instance {instance} already running?"
        return f"cannot open UDP ports {ports}: {exc.strerror or exc}"
    return str(exc)


def build_hosts(args) -> list:
    """The swarm's vehicles (``VehicleHost``), or SystemExit(2) naming the one that failed."""
    from autopilot.params.persistence import default_param_file
    from autopilot.params.registry import ParamError
    from autopilot.vehicle.host import VehicleHost

    hosts = []
    try:
        for k in range(args.count):
            instance = args.first_instance + k
            params_file = None if args.ephemeral_params else default_param_file(instance)
            try:
                hosts.append(
                    VehicleHost(
                        instance=instance,
                        home=home_of(args.home, k, args.spacing),
                        seed=args.seed + k,
                        log_dir=args.log_dir,
                        params_file=params_file,
                    )
                )
            except (OSError, ParamError) as exc:
                sys.stderr.write(f"{PROG}: error: vehicle {k}: {_start_error(exc, instance)}\n")
                raise SystemExit(2) from None
    except BaseException:
        for host in hosts:
            host.close()
        raise
    return hosts


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    last = args.first_instance + args.count - 1
    if last > 99:
        sys.stderr.write(f"{PROG}: error: instances {args.first_instance}..{last} exceed 99\n")
        return 2
    from autopilot.vehicle.swarm_process import SwarmProcess

    hosts = build_hosts(args)
    swarm = SwarmProcess(hosts, args.speed_factor, prog=PROG)

    def _on_signal(_signum, _frame) -> None:
        swarm.stop()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    swarm.warm_up()
    for host in hosts:
        print(_ready_line(host.instance, args.speed_factor))
    print(
        f"{PROG}: ready: {args.count} vehicles, instances {args.first_instance}..{last}",
        flush=True,
    )
    swarm.run()
    sched = swarm.scheduler
    sys.stderr.write(
        f"{PROG}: stopped at {sched.sim_time_s:.1f} s simulated, "
        f"achieved speed factor {sched.achieved_speed_factor:.2f}\n"
    )
    return 1 if swarm.failed else 0


if __name__ == "__main__":
    sys.exit(main())
