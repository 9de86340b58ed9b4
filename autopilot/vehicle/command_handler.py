"""The flight stack's side of ``vehicle_command``: what each command asks of the vehicle.

The MAVLink side queues every command that is not about the link itself
(``autopilot.mavlink.commands``); at each navigation tick the vehicle takes them in order
and ``handle_command`` carries each out and says how it went (``VehicleCommandAck``). Every
handler is idempotent, so a client's retransmission is answered the same way. Unset
parameters arrive as NaN and mean "default"; a command the vehicle does not know is
UNSUPPORTED.

Frames (MAVLink MAV_FRAME): altitudes in a relative frame are metres above home; in
COMMAND_INT a position of 0/0 means "here" (x and y have no NaN).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from autopilot.commander.commander import ACCEPTED, Outcome
from autopilot.commander.safety import TERMINATION_ACTIVE
from common.flight_mode import FlightMode
from common.geodesy import geodetic_to_ned
from common.records import Result, Severity, VehicleCommand, VehicleCommandAck

if TYPE_CHECKING:
    from autopilot.vehicle.vehicle import Vehicle

#: MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming or disarming.
FORCE_MAGIC = 21196
#: The project's command (MAVLink's user range) for the vision approach: param1 1 starts
#: it (mode APPROACH), 0 stops it (Hold); param2 the safe distance (m) and param3 the PPN
#: constant N for this approach (NaN or 0: PPN_SAFE_DIST, PPN_N).
PIDA_CMD_APPROACH = 31010

_RELATIVE_FRAMES = (
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
)

Handler = Callable[["Vehicle", VehicleCommand], "Outcome | VehicleCommandAck"]
#: Commands whose handler once raised (reported once on stderr).
_FAILED_ONCE: set[int] = set()


def handle_command(vehicle: Vehicle, cmd: VehicleCommand) -> VehicleCommandAck:
    """Carry out ``cmd`` on ``vehicle`` and say how it went."""
    handler = _HANDLERS.get(cmd.command)
    if handler is None:
        return VehicleCommandAck(cmd, Result.UNSUPPORTED)
    try:
        done = handler(vehicle, cmd)
    except (ArithmeticError, ValueError, TypeError) as exc:
        # Parameters no handler foresaw: this command fails, the vehicle flies on.
        if cmd.command not in _FAILED_ONCE:
            _FAILED_ONCE.add(cmd.command)
            print(f"pida-sitl: command {cmd.command} failed: {exc!r}", file=sys.stderr)
        return VehicleCommandAck(cmd, Result.FAILED)
    if isinstance(done, VehicleCommandAck):
        return done
    return VehicleCommandAck(cmd, done.result)


def _altitude_amsl(vehicle: Vehicle, cmd: VehicleCommand) -> float:
    """The command's altitude in metres AMSL (NaN if not given)."""
    alt = cmd.alt
    if math.isfinite(alt) and cmd.frame in _RELATIVE_FRAMES:
        home = vehicle.home if vehicle.home is not None else vehicle.origin
        alt += home.alt_amsl_m
    return alt


def _position_or_here(cmd: VehicleCommand) -> tuple[float, float]:
    """Latitude and longitude (deg), NaN for "here" (COMMAND_INT's 0/0)."""
    lat, lon = cmd.lat, cmd.lon
    if cmd.frame is not None and int(round(lat * 1e7)) == 0 and int(round(lon * 1e7)) == 0:
        return math.nan, math.nan
    return lat, lon


def _deny() -> Outcome:
    return Outcome(Result.DENIED)


# -- flight ---------------------------------------------------------------------------------


def _arm_disarm(v: Vehicle, cmd: VehicleCommand) -> Outcome:
    force = cmd.params[1] == FORCE_MAGIC
    return v.arm(force=force) if cmd.params[0] == 1.0 else v.disarm(force=force)


def _takeoff(v: Vehicle, cmd: VehicleCommand) -> Outcome:
    alt = _altitude_amsl(v, cmd)
    return v.takeoff(alt if math.isfinite(alt) else None)


def _approach(v: Vehicle, cmd: VehicleCommand) -> Outcome:
    start, distance, n = cmd.params[0], cmd.params[1], cmd.params[2]
    if start == 1.0:
        return v.start_approach(distance, n)
    if start == 0.0:
        return ACCEPTED if v.mode is not FlightMode.APPROACH else v.set_mode(FlightMode.HOLD)
    return _deny()


def _set_mode(v: Vehicle, cmd: VehicleCommand) -> Outcome:
    base, main, sub = cmd.params[0], cmd.params[1], cmd.params[2]
    if not (math.isfinite(base) and int(base) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
        return Outcome(Result.UNSUPPORTED)
    if not math.isfinite(main):
        return _deny()
    sub_mode = int(sub) if math.isfinite(sub) else 0
    mode = FlightMode.from_px4(int(main), sub_mode)
    if mode is None:
        v.commander.say(Severity.WARNING, f"Unknown mode {int(main)}.{sub_mode}")
        return Outcome(Result.UNSUPPORTED)
    return v.set_mode(mode)


def _reposition(v: Vehicle, cmd: VehicleCommand) -> Outcome:
    speed, _flags, _, yaw = cmd.params
    lat, lon = _position_or_here(cmd)
    if math.isfinite(speed) and speed > 0:
        v.change_speed(speed)
    return v.reposition(lat, lon, _altitude_amsl(v, cmd), yaw)


# -- gimbal ---------------------------------------------------------------------------------


def _gimbal(handle: Callable[[Vehicle, VehicleCommand], Result]) -> Handler:
    """A gimbal command: UNSUPPORTED on a vehicle without a gimbal, as PX4 without one."""

    def handler(v: Vehicle, cmd: VehicleCommand) -> Outcome:
        if v.gimbal is None:
            return Outcome(Result.UNSUPPORTED)
        return Outcome(handle(v, cmd))

    return handler


def _roi_location(v: Vehicle, cmd: VehicleCommand) -> Result:
    """MAV_CMD_DO_SET_ROI_LOCATION: param1 the gimbal device (0: all), the location in
    lat/lon (deg) and altitude read as AMSL (m) whatever the frame, as PX4's gimbal reads
    it (MAVSDK's ``set_roi_location`` sends AMSL in its default relative frame); the gimbal
    points at it."""
    if not (math.isfinite(cmd.lat) and math.isfinite(cmd.lon)):
        return Result.DENIED
    alt = cmd.alt
    if not math.isfinite(alt):
        alt = (v.home if v.home is not None else v.origin).alt_amsl_m
    v.gimbal.set_roi(geodetic_to_ned(cmd.lat, cmd.lon, alt, v.origin))
    return Result.ACCEPTED


def _roi_none(v: Vehicle, _cmd: VehicleCommand) -> Result:
    v.gimbal.set_roi(None)
    return Result.ACCEPTED


def _orbit(v: Vehicle, cmd: VehicleCommand) -> Outcome:
    """MAV_CMD_DO_ORBIT: param1 radius (m, sign = direction), param2 speed (m/s), param3
    yaw behaviour, centre lat/lon (0/0 or NaN: see ``Vehicle.orbit``), altitude read as
    AMSL whatever the frame, as PX4 does (MAVSDK sends an AMSL value in a relative
    frame)."""
    radius, speed, yaw_behaviour, _ = cmd.params
    lat, lon = _position_or_here(cmd)
    return v.orbit(radius, speed, yaw_behaviour, lat, lon, cmd.alt)


def _set_home(v: Vehicle, cmd: VehicleCommand) -> Outcome:
    """MAV_CMD_DO_SET_HOME: param1 > 0.5 (as PX4 reads it) here, else at the position."""
    return v.set_home(cmd.params[0] > 0.5, cmd.lat, cmd.lon, _altitude_amsl(v, cmd))


def _mission_start(v: Vehicle, cmd: VehicleCommand) -> Outcome:
    """MAV_CMD_MISSION_START: AUTO.MISSION from item param1 (if given)."""
    first = cmd.params[0]
    if math.isfinite(first) and first > 0 and not v.mission.set_current(int(first)):
        return _deny()
    return v.set_mode(FlightMode.MISSION)


def _set_mission_current(v: Vehicle, cmd: VehicleCommand) -> VehicleCommandAck:
    """MAV_CMD_DO_SET_MISSION_CURRENT (also MISSION_SET_CURRENT): param1 the item (-1:
    unchanged), param2 = 1 resets the DO_JUMP counters; MISSION_CURRENT follows at once."""
    seq, reset = cmd.params[0], cmd.params[1]
    mission = v.mission
    result = Result.ACCEPTED
    if math.isfinite(seq) and seq >= 0 and not mission.set_current(int(seq)):
        v.commander.say(Severity.WARNING, f"Mission set current {int(seq)} refused: no such item")
        result = Result.DENIED
    elif reset == 1:
        mission.reset_jumps()
    return VehicleCommandAck(cmd, result, mission=v.mission_result)


def _terminate(v: Vehicle, cmd: VehicleCommand) -> Outcome:
    """MAV_CMD_DO_FLIGHTTERMINATION: param1 > 0.5 terminates; anything else is DENIED, as
    PX4's commander answers it (a termination, once latched, cannot be lifted)."""
    return v.terminate() if cmd.params[0] > 0.5 else _deny()


def _run_prearm_checks(v: Vehicle, _cmd: VehicleCommand) -> Outcome:
    for why in v.health().failures():
        v.commander.say(Severity.WARNING, f"Preflight fail: {why}")
    if v.terminated:
        v.commander.say(Severity.CRITICAL, TERMINATION_ACTIVE)
    return ACCEPTED


def _inject_failure(v: Vehicle, cmd: VehicleCommand) -> Outcome:
    unit, kind, instance = cmd.params[0], cmd.params[1], cmd.params[2]
    if not (math.isfinite(unit) and math.isfinite(kind)):
        return _deny()
    instance = int(instance) if math.isfinite(instance) else 0
    return v.inject_failure(int(unit), int(kind), instance)


def _autotune(v: Vehicle, cmd: VehicleCommand) -> VehicleCommandAck:
    """DO_AUTOTUNE_ENABLE: start the in-flight autotune, or say how far it is."""
    result, progress = v.autotune.command(cmd.params[0])
    return VehicleCommandAck(cmd, result, progress=progress)


_HANDLERS: dict[int, Handler] = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: _arm_disarm,
    mavlink.MAV_CMD_NAV_TAKEOFF: _takeoff,
    mavlink.MAV_CMD_NAV_LAND: lambda v, _cmd: v.land(),
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda v, _cmd: v.return_to_launch(),
    mavlink.MAV_CMD_DO_SET_MODE: _set_mode,
    mavlink.MAV_CMD_DO_REPOSITION: _reposition,
    mavlink.MAV_CMD_DO_ORBIT: _orbit,
    mavlink.MAV_CMD_DO_CHANGE_SPEED: lambda v, cmd: v.change_speed(cmd.params[1]),
    mavlink.MAV_CMD_DO_SET_HOME: _set_home,
    mavlink.MAV_CMD_DO_FLIGHTTERMINATION: _terminate,
    mavlink.MAV_CMD_RUN_PREARM_CHECKS: _run_prearm_checks,
    mavlink.MAV_CMD_INJECT_FAILURE: _inject_failure,
    mavlink.MAV_CMD_MISSION_START: _mission_start,
    mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: _set_mission_current,
    PIDA_CMD_APPROACH: _approach,
    mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE: _autotune,
    mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE: _gimbal(lambda v, cmd: v.gimbal.configure(cmd)),
    mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW: _gimbal(
        lambda v, cmd: v.gimbal.pitch_yaw_command(cmd)
    ),
    mavlink.MAV_CMD_DO_SET_ROI_LOCATION: _gimbal(_roi_location),
    mavlink.MAV_CMD_DO_SET_ROI_NONE: _gimbal(_roi_none),
}
