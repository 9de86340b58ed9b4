"""The commands of the vehicle's MAVLink shell, as PX4's nsh has them where they mean
something here, with PX4's output.

- ``help``, ``?``: nsh's help; ``exit`` ends the session.
- ``ver all|hw|git|bdate|uri|gcc|px4guid|mcu``: PX4's ``ver`` (the PX4 version the vehicle
  reports in AUTOPILOT_VERSION, the project's git commit).
- ``param show [-c] [-q NAME] [PATTERN]``, ``param set NAME VALUE``, ``param get NAME``:
  PX4's ``param`` (PX4 has no ``get``: it prints the value alone, as ``show -q``). A set
  is checked against the registry's type and range first (a refusal is printed, nothing
  changes); an accepted one goes through the parameter protocol as a client's PARAM_SET
  does, so its PARAM_VALUE echo reaches every ground station.
- ``commander status|arm [-f]|disarm [-f]|takeoff|land|mode MODE``: the changes become
  ``VehicleCommand``s in the flight stack's inbox, as a COMMAND_LONG would; the command
  waits for its result and prints the status texts said meanwhile and the outcome.
- ``listener TOPIC [N]`` (or ``-n N``, ``-r RATE_HZ``): PX4's listener over the vehicle's
  topics (``autopilot.mavlink.listener``); with N > 1 a record per MAVLink tick until N,
  or any key; ``uorb status`` lists the topics.
- ``top [once]``: this process's CPU load and the speed factor, every wall second until
  any key (``once``: one screen).
- ``logger status``: the flight logger's own report (``VehicleServices.logger_status``).
- ``dmesg``: the status texts sent so far, as PX4's console prints log messages.
- anything else: ``nsh: NAME: command not found``.

A command is a generator of output text; it yields None to wait for the next MAVLink tick
(a command's result, the next record, the next second of ``top``).
"""

from __future__ import annotations

import math
import os
import platform
import shlex
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink import listener
from autopilot.mavlink.params import ParamService, encode_value
from autopilot.mavlink.telemetry import FLIGHT_SW_VERSION
from autopilot.params.registry import ParamError, ParamRegistry, ParamType
from autopilot.services.vehicle_link import VehicleServices
from common.flight_mode import FlightMode
from common.records import LandedState, LogMessage, Result, Severity, VehicleCommand

#: What a command yields: text to print, or None to wait for the next tick.
Output = Iterator[str | None]

#: PX4's ``commander mode`` names.
MODES: dict[str, FlightMode] = {
    "manual": FlightMode.MANUAL,
    "acro": FlightMode.ACRO,
    "offboard": FlightMode.OFFBOARD,
    "stabilized": FlightMode.STABILIZED,
    "altctl": FlightMode.ALTCTL,
    "posctl": FlightMode.POSCTL,
    "auto:mission": FlightMode.MISSION,
    "auto:loiter": FlightMode.HOLD,
    "auto:rtl": FlightMode.RTL,
    "auto:takeoff": FlightMode.TAKEOFF,
    "auto:land": FlightMode.LAND,
}
#: MAV_CMD_COMPONENT_ARM_DISARM param2 that forces it (``commander arm -f``).
FORCE_MAGIC = 21196.0
#: Longest a command waits for the flight stack's answer, s of simulated time.
COMMAND_TIMEOUT_S = 3.0
#: ``listener`` gives up after this long without a new record (wall s, as PX4).
LISTENER_TIMEOUT_S = 2.0
#: ``top`` refreshes this often (wall s).
TOP_INTERVAL_S = 1.0

_NSH_BUILTINS = ("?", "exit", "help")
_VER_USAGE = """
### Description
Tool to print various version information

Usage: ver <command> [arguments...]
 Commands:
   hw            Hardware architecture
   mcu           MCU info
   git           git version information
   bdate         Build date and time
   gcc           Compiler info
   px4guid       PX4 GUID
   uri           Build URI
   all           Print all versions
"""
_PARAM_USAGE = """Usage: param <command> [arguments...]
 Commands:
   show          Show parameter values
     [-c]        Show only changed params (unused too)
     [-q]        quiet mode, print only param value (name needs to be exact)
     [<filter>]  Filter by param name (wildcard at end allowed, eg. sys_*)
   set           Set parameter to a value
     <param_name> <value> Parameter name and value to set
     [fail]      If provided, let the command fail if param is not found
   get           Print the value of a parameter (as show -q)
     <param_name> Parameter name
"""
_COMMANDER_USAGE = """Usage: commander <command> [arguments...]
 Commands:
   status        Print status info
   arm
     [-f]        Force arming (do not run preflight checks)
   disarm
     [-f]        Force disarming (disarm in air)
   takeoff
   land
   mode          Change flight mode
     manual|acro|offboard|stabilized|altctl|posctl|auto:mission|auto:loiter|auto:rtl|
                 auto:takeoff|auto:land
                 Flight mode
"""
_LISTENER_USAGE = """
### Description
Utility to listen on uORB topics and print the data to the console.

The listener can be exited any time by pressing Ctrl+C, Esc, or Q.

Usage: listener <command> [arguments...]
 Commands:
     <topic_name> uORB topic name
     [-i <val>]  Topic instance
                 default: 0
     [-n <val>]  Number of messages
                 default: 1
     [-r <val>]  Subscription rate (unlimited if 0)
                 default: 0
"""
_LOGGER_USAGE = """Usage: logger <command> [arguments...]
 Commands:
   status        print status info
"""

#: Each command's usage (``help CMD``).
USAGES = {
    "ver": _VER_USAGE.lstrip("\n"),
    "param": _PARAM_USAGE,
    "commander": _COMMANDER_USAGE,
    "listener": _LISTENER_USAGE.lstrip("\n"),
    "logger": _LOGGER_USAGE,
}


def log_line(level: str, module: str, text: str) -> str:
    """A line as PX4's console logs it: ``INFO  [module] text``."""
    return f"{level:<5} [{module}] {text}\n"


def severity_level(severity: Severity) -> str:
    """PX4's log level of a status text's severity."""
    if severity <= Severity.ERROR:
        return "ERROR"
    if severity == Severity.WARNING:
        return "WARN"
    return "DEBUG" if severity == Severity.DEBUG else "INFO"


@dataclass(frozen=True)
class ShellRequest:
    """``VehicleCommand.reply_to`` of a command the shell submitted: its result comes back
    to the shell (``Console.take_ack``), not to the wire."""

    number: int


class _ShellParamSet(mavlink.MAVLink_param_set_message):
    """The PARAM_SET a client would send for a value set in the shell, packed so that an
    INT32's four bytes are its value field exactly (``params.decode_value`` reads them
    from the frame)."""

    def __init__(self, name: str, value: float | int, ptype: ParamType) -> None:
        super().__init__(0, 0, name.encode("ascii"), encode_value(value, ptype), ptype.value)
        self.value = value
        self.ptype = ptype

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        if self.ptype is not ParamType.INT32:
            return super().pack(mav, force_mavlink1)
        payload = struct.pack("<iBB16sB", int(self.value), 0, 0,
                              self.param_id.encode("ascii"), self.ptype.value)  # fmt: skip
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)


class Console:
    """The commands of one vehicle's shell (see module docstring).

    ``params`` is the endpoint's parameter protocol and ``broadcast_param`` its echo to
    every link; ``clock`` the wall clock (monotonic s) as the endpoint reads it;
    ``speed_factor`` the simulated seconds per wall second lately.
    """

    def __init__(
        self,
        services: VehicleServices,
        params: ParamService,
        broadcast_param: Callable[[str], None],
        clock: Callable[[], float],
        speed_factor: Callable[[], float],
    ) -> None:
        self.services = services
        self.params = params
        self.broadcast_param = broadcast_param
        self.clock = clock
        self.speed_factor = speed_factor
        self.commands: dict[str, Callable[[list[str]], Output]] = {
            "help": self._help,
            "?": self._help,
            "ver": self._ver,
            "param": self._param,
            "commander": self._commander,
            "listener": self._listener,
            "uorb": self._uorb,
            "top": self._top,
            "logger": self._logger,
            "dmesg": self._dmesg,
        }
        #: Results of the commands submitted, by request, until their command takes them.
        self._results: dict[ShellRequest, Result] = {}
        self._waiting: set[ShellRequest] = set()
        self._requests = 0
        self._packer = mavlink.MAVLink(None)
        self._load_sample = (clock(), _cpu_s())

    # -- what the shell calls -------------------------------------------------------------

    def words(self, line: str) -> list[str]:
        """The line's words as nsh splits them (quotes group words)."""
        try:
            return shlex.split(line, comments=True)
        except ValueError:  # an unclosed quote: as typed
            return line.split()

    def run(self, words: list[str]) -> Output:
        """The output of the command ``words`` (not empty)."""
        command = self.commands.get(words[0])
        if command is None:
            return iter([f"nsh: {words[0]}: command not found\n"])
        return command(words)

    def stops_on_input(self, words: list[str]) -> bool:
        """Whether a key ends this command while it runs (``listener`` with N > 1,
        ``top``); other commands take what is typed meanwhile as the next line."""
        return words[0] in ("listener", "top")

    def take_ack(self, ack) -> bool:
        """Keep the result of a command the shell submitted; whether it was one."""
        request = ack.command.reply_to
        if not isinstance(request, ShellRequest) or request not in self._waiting:
            return False
        self._waiting.discard(request)
        self._results[request] = ack.result
        return True

    # -- help, ver ------------------------------------------------------------------------

    def _help(self, words: list[str]) -> Output:
        if len(words) > 1 and words[1] in USAGES:
            yield USAGES[words[1]]
            return
        builtins = "".join(f"{name:<12}" for name in _NSH_BUILTINS)
        apps = "".join(f"  {name}\n" for name in sorted(self.commands) if name not in
                       _NSH_BUILTINS)  # fmt: skip
        yield f"help usage:  help [-v] [<cmd>]\n\n  {builtins}\n\nBuiltin Apps:\n{apps}"

    def _ver(self, words: list[str]) -> Output:
        if len(words) < 2:
            yield "Error, not enough parameters." + _VER_USAGE
            return
        what = words[1]
        every = what == "all"
        out = []
        if every or what == "hw":
            out.append("HW arch: PX4_SITL\n")
        if every or what == "git":
            sw = self.services.software()
            out.append(f"PX4 git-hash: {sw.git_hash or '0' * 40}\n")
            v = FLIGHT_SW_VERSION
            major, minor, patch, kind = v >> 24 & 0xFF, v >> 16 & 0xFF, v >> 8 & 0xFF, v & 0xFF
            if kind == 255:
                out.append(f"PX4 version: Release {major}.{minor}.{patch} ({v})\n")
            else:
                out.append(f"PX4 version: {major}.{minor}.{patch} {kind:x} ({v})\n")
            if every and sw.git_branch:
                out.append(f"PX4 git-branch: {sw.git_branch}\n")
            if sw.version:
                out.append(f"Vendor version: {sw.name} {sw.version}\n")
            out.append(f"OS: {platform.system()}\n")
            out.append(f"OS version: Release {platform.release()}\n")
        if every or what == "bdate":
            out.append(f"Build datetime: {self.services.software().commit_time or 'unknown'}\n")
        if every or what == "uri":
            out.append("Build uri: localhost\n")
        if every:
            out.append("Build variant: default\n")
        if every or what == "gcc":
            impl = platform.python_implementation()
            out.append(f"Toolchain: {impl}, {platform.python_version()}\n")
        if every or what == "px4guid":
            sysid = int(self.services.params["MAV_SYS_ID"])
            out.append(f"PX4GUID: {0x5049444100000000 + sysid:016x}\n")  # AUTOPILOT_VERSION.uid
        if every or what == "mcu":
            out.append("UNKNOWN MCU\n")
        if not out:
            out.append(log_line("ERROR", "ver", "unknown command"))
        yield "".join(out)

    # -- param ----------------------------------------------------------------------------

    def _param(self, words: list[str]) -> Output:
        sub = words[1] if len(words) > 1 else ""
        if sub == "show":
            yield self._param_show(words[2:])
        elif sub == "set":
            if len(words) < 4:
                name = words[2] if len(words) > 2 else "PARAM_NAME"
                why = f"not enough arguments.\nTry 'param set {name} 3 [fail]'"
                yield log_line("ERROR", "param", why)
            else:
                yield self._param_set(words[2], words[3])
        elif sub == "get" and len(words) > 2:
            yield self._param_show(["-q", words[2]])
        else:
            yield _PARAM_USAGE

    def _value_text(self, name: str, value: float | int | None = None) -> str:
        registry = self.services.params
        value = registry[name] if value is None else value
        if registry.definition(name).type is ParamType.INT32:
            return str(int(value))
        return f"{float(value):4.4f}"

    def _flag(self, name: str) -> str:
        """PX4's '+' for a value that differs from the default (and is saved), else ' '."""
        registry = self.services.params
        return "+" if registry[name] != registry.definition(name).default else " "

    def _param_show(self, args: list[str]) -> str:
        registry = self.services.params
        if args[:1] == ["-q"]:
            if len(args) < 2 or args[1] not in registry:
                return ""
            return self._value_text(args[1]) + "\n"
        changed_only = args[:1] == ["-c"]
        if changed_only:
            args = args[1:]
        pattern = args[0] if args else None
        lines = ["Symbols: x = used, + = saved, * = unsaved\n"]
        for index, name in enumerate(registry):
            if pattern is not None and not _matches(pattern, name):
                continue
            if changed_only and self._flag(name) == " ":
                continue
            lines.append(f"x {self._flag(name)} {name} [{index},{index}] : "
                         f"{self._value_text(name)}\n")  # fmt: skip
        lines.append(f"\n {len(registry)}/{len(registry)} parameters used.\n")
        return "".join(lines)

    def _param_set(self, name: str, text: str) -> str:
        registry = self.services.params
        if name not in registry:
            return log_line("ERROR", "param", f"Parameter {name} not found.")
        d = registry.definition(name)
        try:
            # The registry's own checks, on a copy of this one definition.
            value = ParamRegistry([d]).set(name, text)
        except ParamError as exc:
            return log_line("ERROR", "param", f"Parameter not set: {exc}")
        old = registry[name]
        out = ""
        if value != old:
            out = (f"{self._flag(name)} {name}: curr: {self._value_text(name)} -> new: "
                   f"{self._value_text(name, value)}\n")  # fmt: skip
        message = _ShellParamSet(name, value, d.type)
        message.pack(self._packer)  # as it would arrive: with its frame
        self.params.set(message, self.broadcast_param)
        return out

    # -- commander ------------------------------------------------------------------------

    def _commander(self, words: list[str]) -> Output:
        sub = words[1] if len(words) > 1 else ""
        force = "-f" in words[2:]
        nan = math.nan
        if sub == "status":
            yield self._commander_status()
        elif sub in ("arm", "disarm"):
            yield from self._submit(sub, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                    (1.0 if sub == "arm" else 0.0,
                                     FORCE_MAGIC if force else 0.0, nan, nan))  # fmt: skip
        elif sub == "takeoff":
            yield from self._submit(sub, mavlink.MAV_CMD_NAV_TAKEOFF, (nan,) * 4)
        elif sub == "land":
            yield from self._submit(sub, mavlink.MAV_CMD_NAV_LAND, (nan,) * 4)
        elif sub == "mode":
            if len(words) < 3:
                yield log_line("ERROR", "commander", "missing argument")
                return
            mode = MODES.get(words[2])
            if mode is None:
                yield log_line("ERROR", "commander", f"argument {words[2]} unsupported.")
                return
            custom = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
            yield from self._submit(f"mode {words[2]}", mavlink.MAV_CMD_DO_SET_MODE,
                                    (custom, float(mode.main), float(mode.sub), nan))  # fmt: skip
        else:
            yield _COMMANDER_USAGE

    def _submit(self, what: str, command: int, params: tuple[float, ...]) -> Output:
        """Submit ``command`` as a COMMAND_LONG would, wait for its result, print the
        status texts said meanwhile and the outcome."""
        self._requests += 1
        request = ShellRequest(self._requests)
        outbox, topics = self.services.outbox, self.services.topics
        texts_before = outbox.sent_count
        self._waiting.add(request)
        self.services.inbox.submit(VehicleCommand(command, params, reply_to=request))
        deadline_s = topics.time_s + COMMAND_TIMEOUT_S
        try:
            while request not in self._results and topics.time_s <= deadline_s:
                yield None
        finally:  # also when the shell ends while it waits
            self._waiting.discard(request)
            result = self._results.pop(request, None)
        if result is None:
            yield log_line("ERROR", "commander", f"{what}: no answer from the vehicle")
            return
        out = [log_line(severity_level(m.severity), "commander", m.text)
               for m in _since(outbox.log_history, outbox.sent_count - texts_before)]  # fmt: skip
        level = "INFO" if result is Result.ACCEPTED else "ERROR"
        out.append(log_line(level, "commander", f"{what}: {result.name.lower()}"))
        yield "".join(out)

    def _commander_status(self) -> str:
        topics = self.services.topics
        s = topics.vehicle_status
        mode = listener.NAV_STATES.get(s.nav_state, (0, s.nav_state.name))[1]
        failures = s.health.failures()
        battery = topics.battery_status
        lines = [
            "Armed" if s.armed else "Disarmed",
            f"navigation mode: {mode}",
            f"user intended navigation mode: {mode}",
            f"in failsafe: {'yes' if int(s.system_status) >= 5 else 'no'}",
            f"landed state: {LandedState(s.landed_state).name}",
            "preflight checks: " + ("pass" if not failures else "; ".join(failures)),
            f"home: {'set' if topics.home_position is not None else 'not set'}",
            f"battery: {battery.voltage_v:.2f} V, {battery.remaining * 100:.0f} % remaining",
        ]
        return "".join(log_line("INFO", "commander", line) for line in lines)

    # -- listener, uorb -------------------------------------------------------------------

    def _listener(self, words: list[str]) -> Output:
        args = words[1:]
        if not args:
            yield _LISTENER_USAGE + self._topic_list()
            return
        name, count, instance, rate_hz = args[0], 1, 0, 0.0
        rest = args[1:]
        try:
            while rest:
                option = rest.pop(0)
                if option in ("-n", "-i", "-r") and rest:
                    value = int(rest.pop(0), 0)
                    if option == "-n":
                        count = value
                    elif option == "-i":
                        instance = value
                    else:
                        rate_hz = float(value)
                elif option.lstrip("-").isdigit():  # older PX4: listener TOPIC N
                    count = int(option)
                else:
                    raise ValueError(option)
        except ValueError:
            yield _LISTENER_USAGE
            return
        topics = self.services.topics
        try:
            fields = listener.fields_of(name, topics)
        except KeyError:
            yield f"Topic {name} did not match any known topics\n"
            return
        if fields is None or instance != 0:
            yield "never published\n"
            return
        if count <= 1:
            yield f"\nTOPIC: {name}\n" + listener.format_fields(name, fields, topics.time_s)
            return
        yield from self._listen(name, count, rate_hz)

    def _listen(self, name: str, count: int, rate_hz: float) -> Output:
        """``count`` records of ``name``, one a tick (at most ``rate_hz`` of simulated
        time), until any key."""
        topics = self.services.topics
        interval_s = 1.0 / rate_hz if rate_hz > 0 else 0.0
        last_s, last_wall = -math.inf, self.clock()
        received = 0
        while received < count:
            now_s = topics.time_s
            if now_s > last_s and now_s - last_s >= interval_s:
                fields = listener.fields_of(name, topics)
                if fields is not None:
                    received += 1
                    last_s, last_wall = now_s, self.clock()
                    yield (f"\033[2J\n\033[H\nTOPIC: {name} instance 0 #{received}\n"
                           + listener.format_fields(name, fields, now_s))  # fmt: skip
            if self.clock() - last_wall > LISTENER_TIMEOUT_S:
                yield f"Waited for {LISTENER_TIMEOUT_S:.1f} seconds without a message. Giving up.\n"
                return
            if received < count:
                yield None

    def _topic_list(self) -> str:
        names = listener.topic_names(self.services.topics)
        return "\n Topics:\n" + "".join(f"   {n}\n" for n in names)

    def _uorb(self, words: list[str]) -> Output:
        if words[1:2] not in (["status"], ["top"]):
            yield "Usage: uorb <command> [arguments...]\n Commands:\n   status\n   top\n"
            return
        topics = self.services.topics
        rows = ["TOPIC NAME                        INST #SUB #Q SIZE PATH\n"]
        for name in listener.topic_names(topics):
            rows.append(f"{name:<33} {0:>4} {1:>4} {1:>2} {'-':>4} /obj/{name}0\n")
        yield "".join(rows)

    # -- top, logger, dmesg ---------------------------------------------------------------

    def _top(self, words: list[str]) -> Output:
        once = words[1:2] == ["once"]
        while True:
            yield self._top_screen(clear=not once)
            if once:
                return
            until = self.clock() + TOP_INTERVAL_S
            while self.clock() < until:
                yield None

    def _top_screen(self, clear: bool) -> str:
        now, cpu = self.clock(), _cpu_s()
        then, cpu_then = self._load_sample
        self._load_sample = (now, cpu)
        load = (cpu - cpu_then) / (now - then) * 100.0 if now > then else 0.0
        sim_s = self.services.topics.time_s
        screen = (
            "Processes: 1 total, 1 running, 0 sleeping\n"
            f"CPU usage: {load:.2f}% tasks, 0.00% sched, {max(100.0 - load, 0.0):.2f}% idle\n"
            f"Uptime: {sim_s:.3f}s total (simulated)\n"
            f"Speed factor: {self.speed_factor():.2f} (simulated s per wall s)\n\n"
            " PID COMMAND                   CPU(ms) CPU(%)  STATE\n"
            f"{os.getpid():>4} {'pida-sitl':<24} {cpu * 1000:>8.0f} {load:>6.2f}  RUN\n"
        )
        return ("\033[2J\033[H" + screen) if clear else screen

    def _logger(self, words: list[str]) -> Output:
        if words[1:2] != ["status"]:
            yield _LOGGER_USAGE
            return
        text = self.services.logger_status()
        yield text if text.endswith("\n") else text + "\n"

    def _dmesg(self, words: list[str]) -> Output:
        history = self.services.outbox.log_history
        yield "".join(log_line(severity_level(m.severity), "vehicle", m.text) for m in history)


def _since(history, count: int) -> list[LogMessage]:
    """The last ``count`` entries of ``history`` (as many as it still holds)."""
    if count <= 0:
        return []
    return list(history)[-count:]


def _cpu_s() -> float:
    """CPU time this process has used, user and system, all threads (s)."""
    t = os.times()
    return t.user + t.system


def _matches(pattern: str, name: str) -> bool:
    """PX4's ``param show`` filter: the name in full, case-insensitive, or its start when
    the pattern ends in ``*``."""
    pattern = pattern.upper()
    if pattern.endswith("*"):
        return name.startswith(pattern[:-1])
    return name == pattern
