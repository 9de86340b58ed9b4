"""A test farm: one script run against each of N SITL vehicles at once, on Ray actors.

Each vehicle is a Ray actor (``VehicleSlot``) that owns one ``pida-sitl`` process on a
free instance of the node it lives on (``groundstation.sitl.start_vehicle``: its own
ports and system id) and logs it to a ``.tlog``; it runs the user's script once against
it and hands back what happened. The script learns its vehicle from the environment:

- ``PIDA_SITL_URL``: the MAVSDK connection URL of the vehicle's API link
  (``udpin://0.0.0.0:14540+instance``), ``PIDA_SITL_PYMAVLINK_URL`` the same for pymavlink;
- ``PIDA_SITL_INSTANCE`` and ``PIDA_SITL_SYSID``; and ``{url}``, ``{pymavlink_url}``,
  ``{instance}`` and ``{sysid}`` in the script's arguments are replaced by them.

``run_farm`` collects, per vehicle, the exit code, the script's output, the tlog and plots
of the flight from it, under ``OUT/vehicle-K/``, and ``OUT/farm.json`` with every result.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

#: Vehicles one machine can host for a farm: the API client ports of instances 1..9.
MAX_VEHICLES_PER_NODE = 9


@dataclass
class FarmResult:
    """One vehicle's run of the script."""

    vehicle: int
    node: str
    instance: int
    sysid: int
    exit_code: int
    wall_s: float
    stdout: str
    stderr: str
    tlog: str | None
    plots: list[str]


class VehicleSlot:
    """One SITL vehicle and the runs of a script against it (a Ray actor; see module
    docstring)."""

    def __init__(self, vehicle: int, speed_factor: float) -> None:
        self.vehicle = vehicle
        self.speed_factor = speed_factor

    def run(self, script: str, args: list[str], timeout_s: float) -> FarmResult:
        from groundstation.sitl import start_vehicle

        log_dir = Path(tempfile.mkdtemp(prefix=f"pida-farm-{self.vehicle}-"))
        vehicle = start_vehicle(self.speed_factor, ["--log-dir", str(log_dir)])
        env = dict(
            os.environ,
            PIDA_SITL_URL=vehicle.url,
            PIDA_SITL_PYMAVLINK_URL=vehicle.pymavlink_url,
            PIDA_SITL_INSTANCE=str(vehicle.instance),
            PIDA_SITL_SYSID=str(vehicle.sysid),
        )
        fields = {"url": vehicle.url, "pymavlink_url": vehicle.pymavlink_url,
                  "instance": vehicle.instance, "sysid": vehicle.sysid}  # fmt: skip
        argv = [a.format(**fields) for a in args]
        t0 = time.monotonic()
        try:
            done = subprocess.run([sys.executable, script, *argv], env=env,
                                  capture_output=True, text=True, timeout=timeout_s)  # fmt: skip
            code, out, err = done.returncode, done.stdout, done.stderr
        except subprocess.TimeoutExpired as exc:
            code, out = 124, _text(exc.stdout)
            err = _text(exc.stderr) + f"\nfarm: timed out after {timeout_s:g} s\n"
        finally:
            vehicle.stop()
        # A start that lost a port race to another vehicle leaves a tlog of its instance.
        tlogs = sorted(log_dir.glob(f"*-instance{vehicle.instance}.tlog"))
        return FarmResult(self.vehicle, _node(), vehicle.instance, vehicle.sysid, code,
                          time.monotonic() - t0, out, err,
                          str(tlogs[0]) if tlogs else None, [])  # fmt: skip


def _text(data: bytes | str | None) -> str:
    if data is None:
        return ""
    return data.decode(errors="replace") if isinstance(data, bytes) else data


def _node() -> str:
    import ray

    return ray.get_runtime_context().get_node_id() if ray.is_initialized() else "local"


def run_farm(
    script: Path,
    vehicles: int,
    out_dir: Path,
    args: list[str] | None = None,
    speed_factor: float = 10.0,
    timeout_s: float = 300.0,
    address: str | None = None,
) -> list[FarmResult]:
    """Run ``script`` against ``vehicles`` vehicles at once on Ray (a local Ray without
    ``address``); the results, also written under ``out_dir`` (module docstring)."""
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    import ray

    started = not ray.is_initialized()
    if started:
        options = {"include_dashboard": False, "log_to_driver": False,
                   "configure_logging": False}  # fmt: skip
        if address is None:
            # A vehicle and its script are processes of their own: the actors only wait.
            ray.init(num_cpus=vehicles, _node_ip_address="127.0.0.1", **options)
        else:
            ray.init(address=address, **options)
    try:
        slot = ray.remote(num_cpus=1)(VehicleSlot)
        actors = [slot.remote(k, speed_factor) for k in range(vehicles)]
        refs = [a.run.remote(str(Path(script).resolve()), list(args or []), timeout_s)
                for a in actors]  # fmt: skip
        found = ray.get(refs)
        for a in actors:
            ray.kill(a)
    finally:
        if started:
            ray.shutdown()
    return [_collect(r, out_dir) for r in found]


def _collect(result: FarmResult, out_dir: Path) -> FarmResult:
    """The result's output, tlog and plots under ``out_dir/vehicle-K``."""
    here = out_dir / f"vehicle-{result.vehicle}"
    here.mkdir(parents=True, exist_ok=True)
    (here / "stdout.txt").write_text(result.stdout)
    (here / "stderr.txt").write_text(result.stderr)
    if result.tlog is not None and Path(result.tlog).exists():
        tlog = here / Path(result.tlog).name
        tlog.write_bytes(Path(result.tlog).read_bytes())
        result.tlog = str(tlog)
        result.plots = [str(p) for p in _plots(tlog, result.sysid, here)]
    return result


def _plots(tlog: Path, sysid: int, here: Path) -> list[Path]:
    from groundstation.flight_log import read_tlog
    from groundstation.flight_plots import plot_flight

    try:
        record = read_tlog(tlog, sysid)
        if record.position_ned.shape[0] < 2:
            return []
        return plot_flight(record, here)
    except (ValueError, IndexError, OSError):
        return []  # a script that never flew leaves nothing to plot


def write_summary(results: list[FarmResult], out_dir: Path) -> Path:
    path = out_dir / "farm.json"
    rows = [{k: v for k, v in asdict(r).items() if k not in ("stdout", "stderr")} for r in results]
    path.write_text(json.dumps(rows, indent=2))
    return path
