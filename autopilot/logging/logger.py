"""The vehicle's flight logger, as PX4's ``logger`` module: one ULog per flight.

When a log starts and stops is ``SDLOG_MODE``'s, read at boot as PX4 does: 0 from arming
to disarming (the default), 1 from boot until the first disarm (later flights from arming),
2 from boot until shutdown, 3 while the sticks' AUX1 is above 30 % (no AUX channel arrives
here: nothing is logged), 4 from the first arming until shutdown, -1 never;
``SDLOG_PROFILE`` picks the topic sets
(``autopilot.logging.logged_topics``). A log goes to ``log/YYYY-MM-DD/HH_MM_SS.ulg`` in
the instance's folder, named by the UTC time of its start (the vehicle's start wall time
plus its simulated time, and ``SDLOG_UTC_OFFSET``), and is complete and closed at the
navigation tick that sees the vehicle disarmed.

A file holds, as PX4's: the header, PX4's info keys (``sys_name`` PX4, ``ver_hw``
PX4_SITL, ``ver_sw`` the project's git commit, ``sys_uuid``, ``time_ref_utc``, ...), every
parameter and the defaults of those changed from them, then the topics as they come,
the vehicle's status texts as logged strings, the parameters changed during the flight,
and a sync message every second of flight.

The cost of logging is mostly at the navigation tick (``tick``): a row copy of the flight
stack's state (``autopilot.logging.flight_samples``) and a few checks; every
``FLUSH_EVERY_S`` of simulated time the rows are turned into the topics' messages at once
(``autopilot.logging.topic_builders``) and written.
"""

from __future__ import annotations

import contextlib
import functools
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from autopilot.logging import topic_builders
from autopilot.logging.flight_samples import SampleBuffer
from autopilot.logging.logged_topics import FORMATS, SAMPLE_PERIOD_MS, logged_topics
from autopilot.logging.topic_builders import NAV_STATES, LogContext, SampleBlock
from autopilot.logging.ulog_writer import (
    DEFAULT_SETUP,
    DEFAULT_SYSTEM,
    ULogWriter,
    data_records,
)
from autopilot.params.airframe import AIRFRAME_FILE
from autopilot.params.registry import ParamError, ParamType, read_param_file
from common.records import LogMessage

if TYPE_CHECKING:
    from autopilot.vehicle.vehicle import Vehicle

#: SDLOG_MODE values (PX4's).
MODE_ARMED, MODE_BOOT_UNTIL_DISARM, MODE_BOOT_UNTIL_SHUTDOWN, MODE_AUX1, MODE_FIRST_ARMING = range(
    5
)
#: Simulated seconds of samples held before they are written (and at every stop): the cost
#: of a flush is mostly per topic, so the longer the cheaper per second of flight.
FLUSH_EVERY_S = 30.0
#: vehicle_status is written on every change and at least this often (s), as PX4's
#: commander publishes it.
STATUS_EVERY_S = 0.5
#: Ticks between two samples of the battery and the sticks (their 200 ms interval).
SLOW_EVERY = 200 // SAMPLE_PERIOD_MS
#: The ULog message ids of the topics, in this order (PX4 numbers them as it adds them).
SOFTWARE_RELEASE = (1 << 24) | (15 << 16) | 255  # PX4 v1.15.0 release, as AUTOPILOT_VERSION


def log_path(log_dir: Path, utc_s: float) -> Path:
    """PX4's name for a log started at ``utc_s`` (s since the epoch, UTC):
    ``log_dir/YYYY-MM-DD/HH_MM_SS.ulg``."""
    t = time.gmtime(utc_s)
    return Path(log_dir) / time.strftime("%Y-%m-%d", t) / time.strftime("%H_%M_%S.ulg", t)


class FlightLogger:
    """One vehicle's logger (see module docstring). ``tick`` runs after each navigation
    tick; ``close`` at shutdown ends a log still open."""

    def __init__(
        self,
        vehicle: Vehicle,
        log_dir: Path,
        unix_start_s: float | Callable[[], float],
        sysid: int = 1,
        software_hash: Callable[[], str] = lambda: "0" * 40,
    ) -> None:
        """``unix_start_s``: the vehicle's start (s since the epoch, UTC) or what gives it;
        ``software_hash``: the project's version as 40 hex digits (``ver_sw``)."""
        self.vehicle = vehicle
        self.log_dir = Path(log_dir)
        self._unix_start = unix_start_s if callable(unix_start_s) else (lambda: unix_start_s)
        self.sysid = sysid
        self._software_hash = software_hash
        self._read_params()
        self._booted = False
        self._loop = vehicle.core.loop
        self._approach = vehicle.approach
        self._messages = vehicle.outbox.log_messages
        self._was_armed = False
        self._armed_once = False
        self._writer: ULogWriter | None = None
        self._samples: SampleBuffer | None = None
        #: Paths of the logs written by this process, oldest first.
        self.files: list[Path] = []
        self._started_s = 0.0
        self._reset_flight_state()

    def _read_params(self) -> None:
        """The SDLOG_* parameters, read at boot as PX4's (a change acts after a restart)."""
        p = self.vehicle.params
        self.mode = int(p["SDLOG_MODE"])
        self.enabled = self.mode >= 0 and self.mode != MODE_AUX1
        self.topics = logged_topics(int(p["SDLOG_PROFILE"]))
        self._utc_offset_s = 60 * int(p["SDLOG_UTC_OFFSET"])
        self._uuid = bool(int(p["SDLOG_UUID"]))

    def _reset_flight_state(self) -> None:
        self._msg_ids: dict[str, int] = {}
        self._previous_row: np.ndarray | None = None
        self._status_armed: bool | None = None
        self._status_mode: object = None
        self._next_status_s = -math.inf
        self._nav_changes: list[tuple[float, int]] = []
        self._last_message: LogMessage | None = None
        self._guidance: object = None
        self._measurement: object = None
        self._params: dict[str, float | int] = {}
        self._params_dirty = False

    # -- state ------------------------------------------------------------------------------

    @property
    def logging(self) -> bool:
        return self._writer is not None

    @property
    def current_file(self) -> Path | None:
        return None if self._writer is None else self._writer.path

    @property
    def bytes_written(self) -> int:
        return 0 if self._writer is None else self._writer.bytes_written

    def status(self) -> str:
        """PX4's ``logger status`` text (lines of ``INFO  [logger] ...``)."""
        lines = ["Running in mode: file" if self.enabled else "Running in mode: none",
                 f"Number of subscriptions: {len(self.topics)}"]  # fmt: skip
        if self._writer is None:
            lines.append("Not logging")
        else:
            kib = self._writer.bytes_written / 1024
            seconds = max(self.vehicle.time_s - self._started_s, 1e-9)
            size = f"{kib:4.2f} KiB" if kib < 0.1 * 1024 else f"{kib / 1024:4.2f} MiB"
            name = self._writer.path.relative_to(self.log_dir.parent)
            lines += [
                "Full File Logging Running:",
                f"Log file: ./{name}",
                f"Wrote {size} (avg {kib / seconds:5.2f} KiB/s)",
                f"Logging for {seconds:.1f} s of simulated time",
                "Since last status: dropouts: 0 (max len: 0.000 s)",
            ]
        return "\n".join(f"INFO  [logger] {line}" for line in lines)

    # -- the tick ---------------------------------------------------------------------------

    def tick(self) -> None:
        """After a navigation tick: start or stop a log as ``SDLOG_MODE`` says, and sample.

        Every navigation tick of a flight comes here: the common path is a row copy and a
        handful of identity checks (module docstring)."""
        commander = self.vehicle.commander
        armed = commander.armed
        if armed is not self._was_armed or not self._booted:
            self._transition(armed)
        s = self._samples
        if s is None:
            return
        t = s.take()
        if (
            armed is not self._status_armed
            or commander.mode is not self._status_mode
            or t >= self._next_status_s
        ):
            self._sample_status(t)
        if s.tick % SLOW_EVERY == 1:
            self._sample_slow(t)
        approach = self._approach
        if approach.approach is not None or approach.measurement is not self._measurement:
            self._sample_vision(t)
        messages = self._messages
        if messages and messages[-1] is not self._last_message:
            self._log_messages(messages, t)
        if self._params_dirty or s.n == s.capacity:
            self.flush()

    def _transition(self, armed: bool) -> None:
        booting = not self._booted
        if booting:
            self._read_params()  # the first navigation tick is the boot
        self._booted = True
        disarming = self._was_armed and not armed
        self._was_armed = armed
        if not self.enabled:
            return
        mode = self.mode
        if armed or (booting and mode in (MODE_BOOT_UNTIL_DISARM, MODE_BOOT_UNTIL_SHUTDOWN)):
            self.start()
        elif disarming and mode in (MODE_ARMED, MODE_BOOT_UNTIL_DISARM):
            if self._samples is not None:  # the log ends with the disarmed state
                self._samples.take()
                self._sample_status(self._loop.time_s)
            self.stop()

    def param_changed(self, _name: str = "") -> None:
        """A parameter changed (the change is logged at the next tick)."""
        self._params_dirty = True

    def _sample_status(self, t: float) -> None:
        v = self.vehicle
        c = v.commander
        if c.mode is not self._status_mode:
            self._nav_changes.append((t, NAV_STATES.get(c.mode.name, 4)))
        self._status_armed, self._status_mode = c.armed, c.mode
        self._next_status_s = t + STATUS_EVERY_S
        nan = math.nan
        armed_at = v.arming_time_s if v.arming_time_s is not None else nan
        took_off = v.takeoff_time_s if v.takeoff_time_s is not None else nan
        since = self._nav_changes[-1][0] if self._nav_changes else t
        self._samples.add("vehicle_status", (
            t, c.armed, NAV_STATES.get(c.mode.name, 4), armed_at, took_off,
            bool(v.failsafes.active), v.failsafes.link_lost, v.armable, since,
        ))  # fmt: skip

    def _sample_slow(self, t: float) -> None:
        v = self.vehicle
        b = v.battery
        p = v.params
        remaining = b.remaining
        warning = 0
        if remaining <= float(p["BAT_EMERGEN_THR"]):
            warning = 3
        elif remaining <= float(p["BAT_CRIT_THR"]):
            warning = 2
        elif remaining <= float(p["BAT_LOW_THR"]):
            warning = 1
        self._samples.add("battery_status", (t, b.voltage_v, b.current_a, b.consumed_mah,
                                             remaining, warning))  # fmt: skip
        m = v.sticks
        if m is not None:
            self._samples.add("manual_control_setpoint", (t, m.time_s, m.x, m.y, m.z, m.r))

    def _sample_vision(self, t: float) -> None:
        approach = self.vehicle.approach
        engaged = approach.approach
        if engaged is not None:
            g = engaged.guidance
            if g is not None and g is not self._guidance:
                self._guidance = g
                los, v_cmd, a_cmd = g
                self._samples.add("ppn_status", (t, list(type(engaged.state)).index(engaged.state),
                                                 engaged.config.n, los, v_cmd, a_cmd))  # fmt: skip
        m = approach.measurement
        if m is not None and m is not self._measurement:
            self._samples.add("vision_target", (
                t, m.time_s, m.visible, m.source, m.score,
                None if m.box is None else np.asarray(m.box, float), m.disparity_px, m.range_m,
                m.position_body, m.position_ned, m.sigma_ned,
            ))  # fmt: skip
        self._measurement = m

    def _log_messages(self, messages, t: float) -> None:
        """The status texts said since the last tick (the wire takes them after this)."""
        new = list(messages)
        last = self._last_message
        if last is not None:
            for k in range(len(new) - 1, -1, -1):
                if new[k] is last:
                    new = new[k + 1 :]
                    break
        us = round(t * 1e6)
        for severity, text in new:
            self._writer.logged_string(int(severity), us, text)
        self._last_message = messages[-1]

    # -- a log's start, flushes and end ----------------------------------------------------------

    def start(self) -> Path | None:
        """Open a new log now (None if one is open already)."""
        if self._writer is not None:
            return None
        v = self.vehicle
        now_s = v.time_s
        utc_s = math.floor(self._unix_start() + now_s + self._utc_offset_s)
        path = log_path(self.log_dir, utc_s)
        while path in self.files or path.exists():  # two logs in one second: the next name
            utc_s += 1
            path = log_path(self.log_dir, utc_s)
        self._reset_flight_state()
        self._params = v.params.values()
        try:
            writer = ULogWriter(path, round(now_s * 1e6))
            self._writer = writer
            self._write_definitions(writer)
            self._write_parameters(writer)
        except OSError as exc:
            self._failed(exc, path)
            return None
        self._started_s = now_s
        self.files.append(path)
        self._samples = SampleBuffer(v, max(1, round(FLUSH_EVERY_S * 1000 / SAMPLE_PERIOD_MS)))
        self._loop = v.core.loop
        self._approach = v.approach
        self._messages = v.outbox.log_messages
        # Word for word PX4's, down to the trailing tab (its mark of a text for logs only).
        v.commander.say(6, f"[logger] ./{path.relative_to(self.log_dir.parent)}\t")
        return path

    def _failed(self, exc: OSError, path: Path) -> None:
        """The file cannot be written (the disk full, the folder not writable): this log
        ends, as PX4's on a write error, and the vehicle flies on."""
        self.vehicle.commander.say(3, f"[logger] failed to write {path}: {exc.strerror or exc}")
        if self._writer is not None:
            with contextlib.suppress(OSError):
                self._writer.close()
        self._writer = None
        self._samples = None

    def stop(self) -> None:
        """Write what is held and close the log."""
        if self._writer is None:
            return
        self.flush()
        if self._writer is None:  # the flush failed
            return
        try:
            self._writer.close()
        except OSError as exc:
            self._failed(exc, self._writer.path)
            return
        self._writer = None
        self._samples = None

    def close(self) -> None:
        """At shutdown: end a log still open."""
        self.stop()

    def _write_definitions(self, w: ULogWriter) -> None:
        v = self.vehicle
        w.info("ver_sw", self._software_hash())
        w.info("ver_sw_release", SOFTWARE_RELEASE, "uint32_t")
        w.info("ver_hw", "PX4_SITL")
        w.info("sys_name", "PX4")
        w.info("sys_os_name", "Linux")
        w.info("sys_toolchain", "CPython")
        w.info("sys_mcu", "pida-sitl simulated vehicle")
        w.info("ver_data_format", 2, "uint32_t")
        if self._uuid:
            w.info("sys_uuid", f"{0x5049444100000000 + self.sysid:024x}")
        w.info("time_ref_utc", self._utc_offset_s, "int32_t")
        w.info("boot_time_utc_us", round(self._unix_start() * 1e6), "uint64_t")
        w.info_multiple("perf_top_preflightup", f"pida-sitl, {v.time_s:.3f} s after boot\n")
        names = ["position_setpoint"] + [n for n in self.topics if n in FORMATS]
        for name in dict.fromkeys(names):
            w.format(FORMATS[name])

    def _write_parameters(self, w: ULogWriter) -> None:
        """Every parameter ('P'), and for those not at their default the defaults ('Q'),
        as PX4's logger: the system's and the airframe's (``AIRFRAME_FILE``, the current
        setup's) in one message where they agree, each of its own where they differ."""
        params = self.vehicle.params
        values = self._params
        for name, value in values.items():
            w.parameter(name, value, params.definition(name).type is ParamType.INT32)
        setup = _airframe_defaults()
        for name, value in values.items():
            d = params.definition(name)
            is_int = d.type is ParamType.INT32
            airframe = setup.get(name, d.default)
            if airframe == d.default:
                if value != d.default:
                    w.parameter_default(name, d.default, is_int, DEFAULT_SYSTEM | DEFAULT_SETUP)
                continue
            if value != airframe:
                w.parameter_default(name, airframe, is_int, DEFAULT_SETUP)
            if value != d.default:
                w.parameter_default(name, d.default, is_int, DEFAULT_SYSTEM)

    def flush(self) -> None:
        """Turn the samples held into messages and write them, then the parameters that
        changed since the last flush (after the data up to now, so that readers date them
        by it)."""
        w, s = self._writer, self._samples
        if w is None or s is None:
            return
        try:
            self._flush(w, s)
        except OSError as exc:
            self._failed(exc, w.path)

    def _flush(self, w: ULogWriter, s: SampleBuffer) -> None:
        rows, first, slow = s.drain()
        w.sync()
        out: list[bytes] = []
        if len(rows):
            block = SampleBlock(rows, first, self._previous_row)
            self._previous_row = rows[-1].copy()
            self._build_rows(w, block, out)
        for name, samples in slow.items():
            if name in self.topics and samples:
                records = self._records(w, name, len(samples))
                topic_builders.SLOW_BUILDERS[name](samples, records["fields"], self._ctx)
                out.append(records.tobytes())
        w.data_bytes(b"".join(out))
        self._params_dirty = False
        values = self.vehicle.params.values()
        if values != self._params:
            params = self.vehicle.params
            for name, value in values.items():
                if self._params.get(name) != value:
                    w.parameter(name, value, params.definition(name).type is ParamType.INT32)
            self._params = values
        w.flush()

    def _build_rows(self, w: ULogWriter, block: SampleBlock, out: list[bytes]) -> None:
        """The messages of the topics built from tick rows, appended to ``out``."""
        ctx = self._ctx
        due: dict[int, np.ndarray] = {}
        for name, topic in self.topics.items():
            build = topic_builders.ROW_BUILDERS.get(name)
            if build is None and name != "position_setpoint_triplet":
                continue
            idx = due.get(topic.every)
            if idx is None:
                idx = due[topic.every] = block.due(topic.every)
            keep = topic_builders.ROW_FILTERS.get(name)
            if keep is not None:
                idx = keep(block, idx)
            if not len(idx):
                continue
            records = self._records(w, name, len(idx))
            if build is None:
                topic_builders.position_setpoint_triplet(
                    block, idx, records["fields"], ctx, self._nav_states(block.t[idx])
                )
            else:
                build(block, idx, records["fields"], ctx)
            out.append(records.tobytes())

    def _nav_states(self, t: np.ndarray) -> np.ndarray:
        """The PX4 navigation state at each time ``t`` (s) of the flight."""
        if not self._nav_changes:
            return np.full(len(t), NAV_STATES["HOLD"])
        times, states = zip(*self._nav_changes, strict=True)
        k = np.searchsorted(np.asarray(times), t, side="right") - 1
        return np.asarray(states)[np.maximum(k, 0)]

    def _records(self, w: ULogWriter, name: str, n: int) -> np.ndarray:
        """``n`` messages of topic ``name``; its subscription is added on its first data,
        as PX4 adds a topic once it is published."""
        msg_id = self._msg_ids.get(name)
        if msg_id is None and n:
            msg_id = self._msg_ids[name] = len(self._msg_ids)
            w.add_subscription(msg_id, name)
        return data_records(_dtype(name), msg_id or 0, n)

    @functools.cached_property
    def _ctx(self) -> LogContext:
        v = self.vehicle
        p = v.params
        sensors = v.core.world.sensors.params
        est = v.core.loop.estimator.params
        return LogContext(
            origin=v.origin,
            gps_timeout_s=est.gps_timeout_s,
            baro_timeout_s=est.baro_timeout_s,
            gps_eph_m=sensors.gps_eph_m,
            gps_epv_m=sensors.gps_epv_m,
            gps_fix_type=sensors.gps_fix_type,
            gps_satellites=sensors.gps_satellites,
            battery_cells=v.battery.params.cells,
            battery_capacity_mah=v.battery.params.capacity_mah,
            sysid=self.sysid,
            acceptance_radius_m=float(p["NAV_ACC_RAD"]),
            altitude_acceptance_m=float(p["NAV_MC_ALT_RAD"]),
        )


@functools.cache
def _airframe_defaults() -> dict[str, float]:
    """The values the airframe file sets (PX4's airframe defaults)."""
    try:
        return read_param_file(AIRFRAME_FILE)
    except ParamError:
        return {}


@functools.cache
def _dtype(name: str) -> np.dtype:
    return FORMATS[name].dtype(FORMATS)
