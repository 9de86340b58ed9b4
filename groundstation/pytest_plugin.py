"""pytest plugin: real ``pida-sitl`` vehicle processes for integration tests.

Installed with the package (entry point ``pytest11``), so any project's tests can use it:

- ``sitl``: vehicles started for the test and stopped after it, configured with a marker::

      @pytest.mark.sitl(speed_factor=20, count=2, home="47.3977,8.5456,488",
                        params={"MIS_TAKEOFF_ALT": 10})
      def test_two(sitl):
          sitl.url              # MAVSDK URL of the first vehicle ("udpin://0.0.0.0:1454N")
          sitl[1].pymavlink_url # the second vehicle; each has .instance, .sysid, .tlog_dir,
                                # .root_dir (its folder: flight logs in log/, the FTP root)

  Defaults: one vehicle at ``--sitl-speed-factor`` (10), PX4's default home, default
  parameters. ``params`` is a ``{NAME: value}`` dict or a parameter file path.
  ``signing_key=bytes(32)-like key`` starts signed vehicles (``--signing-key``): each
  has ``.signing_key``, for ``MavlinkClient(..., signing_key=)`` or pymavlink's
  ``setup_signing``.
  Each vehicle logs MAVLink to a ``.tlog`` and its inbound traffic to a ``.replay`` log,
  and has its own folder (``--root``: its ULogs, the FTP root); when the test fails, the
  logs and a plot of its flight (trajectory, attitude) are kept
  under ``--sitl-artifacts`` (default
  ``sitl-artifacts/`` beside the ``--junitxml`` report, else in the rootdir), one folder
  per test, and the terminal summary says where.
- ``sitl_factory``: call it (``sitl_factory(speed_factor=20, extra=[...])``) to start
  vehicles one by one inside a test; all are stopped when the test ends.
- ``sitl_vehicle``: one vehicle at speed factor 10.

Each vehicle gets a free SITL instance number (``groundstation.sitl.start_vehicle``), so
test runs side by side do not collide.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from groundstation.sitl import (  # noqa: F401 - re-exported for tests
    SitlVehicle,
    instance_ports,
    start_vehicle,
    udp_port_free,
)

_REPORT_KEY = pytest.StashKey[dict]()
_KEPT_KEY = pytest.StashKey[list]()


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("pida-sitl")
    group.addoption(
        "--sitl-speed-factor", type=float, default=10.0, help="speed factor of `sitl` vehicles"
    )
    group.addoption(
        "--sitl-artifacts", default=None, help="where failed tests keep their vehicles' logs"
    )


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "sitl(speed_factor, count, home, params): vehicles for the `sitl` fixture"
    )
    config.stash[_KEPT_KEY] = []


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_runtest_makereport(item: pytest.Item, call):
    report = yield
    item.stash.setdefault(_REPORT_KEY, {})[report.when] = report
    return report


class SitlFleet(list):
    """The vehicles of one test; attributes not found here are the first vehicle's."""

    def __getattr__(self, name: str):
        if not self:
            raise AttributeError(name)
        return getattr(self[0], name)


def _artifacts_root(config: pytest.Config) -> Path:
    chosen = config.getoption("--sitl-artifacts")
    if chosen:
        return Path(chosen)
    junit = config.getoption("--junitxml", default=None)
    base = Path(junit).resolve().parent if junit else Path(config.rootpath)
    return base / "sitl-artifacts"


def _keep(vehicle: SitlVehicle, folder: Path) -> list[Path]:
    """Copy the vehicle's tlogs to ``folder`` and plot the last one there."""
    folder.mkdir(parents=True, exist_ok=True)
    kept = []
    for tlog in sorted(Path(vehicle.tlog_dir).glob("*.tlog")):
        kept.append(Path(shutil.copy2(tlog, folder / tlog.name)))
    for log in sorted(Path(vehicle.tlog_dir).glob("*.replay")):
        shutil.copy2(log, folder / log.name)  # pida-sitl --replay re-flies it exactly
    for ulog in sorted((Path(vehicle.tlog_dir) / "root" / "log").glob("*/*.ulg")):
        shutil.copy2(ulog, folder / f"{ulog.parent.name}_{ulog.name}")  # the flight logs
    if kept:
        try:
            from groundstation.flight_log import read_tlog
            from groundstation.flight_plots import plot_flight

            kept += plot_flight(read_tlog(kept[-1], sysid=vehicle.sysid), folder)
        except (ImportError, ValueError) as exc:  # no matplotlib, or nothing flown yet
            (folder / "plot-skipped.txt").write_text(f"{exc}\n")
    return kept


def _param_args(params, folder: Path, k: int) -> list[str]:
    if params is None:
        return []
    path = folder / f"vehicle{k}.params"
    if isinstance(params, dict):
        path.write_text("".join(f"{name} {value}\n" for name, value in params.items()))
    else:
        shutil.copy2(params, path)  # the vehicle rewrites its file; keep the user's intact
    return ["--params", str(path)]


@pytest.fixture
def sitl(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory):
    marker = request.node.get_closest_marker("sitl")
    options = dict(marker.kwargs) if marker else {}
    unknown = set(options) - {"speed_factor", "count", "home", "params", "signing_key"}
    if unknown:
        raise pytest.UsageError(f"sitl marker: unknown options {sorted(unknown)}")
    speed = float(options.get("speed_factor", request.config.getoption("--sitl-speed-factor")))
    work = tmp_path_factory.mktemp("sitl")
    fleet = SitlFleet()
    try:
        for k in range(int(options.get("count", 1))):
            log_dir = work / f"vehicle{k}"
            log_dir.mkdir()
            # Each vehicle its own folder (flight logs, FTP root), kept for a failed test.
            extra = ["--log-dir", str(log_dir), "--seed", str(k), "--root", str(log_dir / "root")]
            extra += _param_args(options.get("params"), work, k)
            if "home" in options:
                extra += ["--home", str(options["home"])]
            key = options.get("signing_key")
            if key is not None:
                key_file = work / f"vehicle{k}.key"
                key_file.write_text(bytes(key).hex() + "\n")
                extra += ["--signing-key", str(key_file)]
            vehicle = start_vehicle(speed, extra)
            vehicle.tlog_dir = log_dir
            vehicle.signing_key = None if key is None else bytes(key)
            fleet.append(vehicle)
        yield fleet
    finally:
        for vehicle in fleet:
            vehicle.stop()
        reports = request.node.stash.get(_REPORT_KEY, {})
        if any(r.failed for r in reports.values()):
            name = re.sub(r"[^A-Za-z0-9_.-]+", "_", request.node.nodeid)
            folder = _artifacts_root(request.config) / name
            for k, vehicle in enumerate(fleet):
                _keep(vehicle, folder / f"vehicle{k}")
            request.config.stash[_KEPT_KEY].append((request.node.nodeid, folder))


def pytest_terminal_summary(terminalreporter, exitstatus, config: pytest.Config) -> None:
    kept = config.stash.get(_KEPT_KEY, [])
    if kept:
        terminalreporter.section("pida-sitl: flights of failed tests")
        for nodeid, folder in kept:
            terminalreporter.write_line(
                f"{nodeid}: tlog, ULog, plots and replay log in {folder} "
                f"(re-fly: pida-sitl --replay {folder}/vehicle0/*.replay)"
            )


@pytest.fixture
def sitl_factory():
    started: list[SitlVehicle] = []

    def factory(speed_factor: float = 10.0, extra: list[str] | None = None) -> SitlVehicle:
        vehicle = start_vehicle(speed_factor, extra)
        started.append(vehicle)
        return vehicle

    yield factory
    for vehicle in started:
        vehicle.stop()


@pytest.fixture
def sitl_vehicle(sitl_factory) -> SitlVehicle:
    return sitl_factory()
