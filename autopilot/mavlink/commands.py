"""COMMAND_LONG / COMMAND_INT: decode, act on the vehicle, answer with COMMAND_ACK.

Rules (spec section 3.1): every command addressed to this vehicle gets exactly one ACK per
copy received, sent at once to the address it came from and targeted at its sender, so a
client's retransmissions are each answered (every handler is idempotent: arming an armed
vehicle or re-entering the current mode is simply ACCEPTED). Unset parameters arrive as NaN
and mean "default". A command this vehicle does not know is UNSUPPORTED.

A handler returns the MAV_RESULT and, optionally, a follow-up callable that sends what the
command asked for (REQUEST_MESSAGE answers come after their ACK, as PX4 sends them).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from autopilot.commander.commander import Outcome, Result
from autopilot.commander.modes import FlightMode

#: MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming or disarming.
FORCE_MAGIC = 21196
#: The project's command (MAVLink's user range) for the vision approach: param1 1 starts
#: it (mode APPROACH), 0 stops it (Hold); param2 the safe distance (m) and param3 the PPN
#: constant N for this approach (NaN or 0: PPN_SAFE_DIST, PPN_N).
PIDA_CMD_APPROACH = 31010


@dataclass(frozen=True)
class Command:
    """A COMMAND_LONG or COMMAND_INT, normalised.

    ``lat``/``lon`` are degrees and ``alt`` metres (NaN if absent); for COMMAND_LONG they
    are params 5-7 as given, for COMMAND_INT x/y are degE7 converted here.
    """

    command: int
    params: tuple[float, float, float, float]
    lat: float
    lon: float
    alt: float
    frame: int | None  # COMMAND_INT frame; None for COMMAND_LONG
    confirmation: int

    @classmethod
    def from_message(cls, msg) -> Command:
        p = (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4))
        if msg.get_type() == "COMMAND_INT":
            frame = int(msg.frame)
            x, y = int(msg.x), int(msg.y)
            lat = x * 1e-7 if frame != mavlink.MAV_FRAME_MISSION else float(x)
            lon = y * 1e-7 if frame != mavlink.MAV_FRAME_MISSION else float(y)
            return cls(int(msg.command), p, lat, lon, float(msg.z), frame, 0)
        return cls(
            int(msg.command),
            p,
            float(msg.param5),
            float(msg.param6),
            float(msg.param7),
            None,
            int(msg.confirmation),
        )

    @property
    def relative_alt(self) -> bool:
        return self.frame in (
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        )


def _finite(x: float) -> bool:
    return math.isfinite(x)


FollowUp = Callable[[], None] | None


class CommandService:
    """Executes commands on the vehicle; the endpoint sends the ACK and any follow-up."""

    def __init__(self, endpoint) -> None:
        self.endpoint = endpoint
        self.vehicle = endpoint.vehicle
        self.handlers: dict[int, Callable[[Command, object], tuple[int, FollowUp]]] = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            mavlink.MAV_CMD_NAV_TAKEOFF: self._takeoff,
            mavlink.MAV_CMD_NAV_LAND: self._land,
            mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: self._rtl,
            mavlink.MAV_CMD_DO_SET_MODE: self._set_mode,
            mavlink.MAV_CMD_DO_REPOSITION: self._reposition,
            mavlink.MAV_CMD_DO_ORBIT: self._orbit,
            mavlink.MAV_CMD_DO_CHANGE_SPEED: self._change_speed,
            mavlink.MAV_CMD_DO_SET_HOME: self._set_home,
            mavlink.MAV_CMD_DO_FLIGHTTERMINATION: self._terminate,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._request_capabilities,
            mavlink.MAV_CMD_REQUEST_FLIGHT_INFORMATION: self._request_flight_information,
            mavlink.MAV_CMD_RUN_PREARM_CHECKS: self._run_prearm_checks,
            mavlink.MAV_CMD_INJECT_FAILURE: self._inject_failure,
            mavlink.MAV_CMD_MISSION_START: self._mission_start,
            mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: self._set_mission_current,
            PIDA_CMD_APPROACH: self._approach,
        }

    def execute(self, cmd: Command, link) -> tuple[int, FollowUp]:
        handler = self.handlers.get(cmd.command)
        if handler is None:
            return mavlink.MAV_RESULT_UNSUPPORTED, None
        return handler(cmd, link)

    @staticmethod
    def _result(outcome: Outcome) -> tuple[int, FollowUp]:
        return int(outcome.result), None

    # -- flight ---------------------------------------------------------------------------

    def _arm_disarm(self, cmd: Command, _link):
        arm = cmd.params[0] == 1.0
        force = cmd.params[1] == FORCE_MAGIC
        if arm:
            return self._result(self.vehicle.arm(force=force))
        return self._result(self.vehicle.disarm(force=force))

    def _takeoff(self, cmd: Command, _link):
        alt = cmd.alt
        if _finite(alt) and cmd.relative_alt:
            alt += self.endpoint.home_alt_amsl()
        return self._result(self.vehicle.takeoff(alt if _finite(alt) else None))

    def _approach(self, cmd: Command, _link):
        start, distance, n = cmd.params[0], cmd.params[1], cmd.params[2]
        if start == 1.0:
            return self._result(self.vehicle.start_approach(distance, n))
        if start == 0.0:
            if self.vehicle.mode is not FlightMode.APPROACH:
                return mavlink.MAV_RESULT_ACCEPTED, None
            return self._result(self.vehicle.set_mode(FlightMode.HOLD))
        return mavlink.MAV_RESULT_DENIED, None

    def _land(self, _cmd: Command, _link):
        return self._result(self.vehicle.land())

    def _rtl(self, _cmd: Command, _link):
        return self._result(self.vehicle.return_to_launch())

    def _set_mode(self, cmd: Command, _link):
        base, main, sub = cmd.params[0], cmd.params[1], cmd.params[2]
        if not (_finite(base) and int(base) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
            return mavlink.MAV_RESULT_UNSUPPORTED, None
        if not _finite(main):
            return mavlink.MAV_RESULT_DENIED, None
        mode = FlightMode.from_px4(int(main), int(sub) if _finite(sub) else 0)
        if mode is None:
            self.vehicle.commander.say(4, f"Unknown mode {int(main)}.{int(sub or 0)}")
            return mavlink.MAV_RESULT_UNSUPPORTED, None
        return self._result(self.vehicle.set_mode(mode))

    def _reposition(self, cmd: Command, _link):
        speed, _flags, _, yaw = cmd.params
        alt = cmd.alt
        if _finite(alt) and cmd.relative_alt:
            alt += self.endpoint.home_alt_amsl()
        lat, lon = cmd.lat, cmd.lon
        if cmd.frame is not None and int(round(lat * 1e7)) == 0 and int(round(lon * 1e7)) == 0:
            lat = lon = math.nan  # COMMAND_INT has no NaN for x/y; 0/0 means "here"
        if _finite(speed) and speed > 0:
            self.vehicle.change_speed(speed)
        return self._result(self.vehicle.reposition(lat, lon, alt, yaw))

    def _orbit(self, cmd: Command, _link):
        """MAV_CMD_DO_ORBIT: param1 radius (m, sign = direction), param2 speed (m/s),
        param3 yaw behaviour, centre lat/lon (COMMAND_INT 0/0 or NaN: see
        ``Vehicle.orbit``), altitude read as AMSL whatever the frame, as PX4 does (MAVSDK
        sends an AMSL value in a relative-altitude frame)."""
        radius, speed, yaw_behaviour, _ = cmd.params
        lat, lon = cmd.lat, cmd.lon
        if cmd.frame is not None and int(round(lat * 1e7)) == 0 and int(round(lon * 1e7)) == 0:
            lat = lon = math.nan
        return self._result(self.vehicle.orbit(radius, speed, yaw_behaviour, lat, lon, cmd.alt))

    def _change_speed(self, cmd: Command, _link):
        return self._result(self.vehicle.change_speed(cmd.params[1]))

    def _set_home(self, cmd: Command, _link):
        alt = cmd.alt
        if _finite(alt) and cmd.relative_alt:
            alt += self.endpoint.home_alt_amsl()
        return self._result(self.vehicle.set_home(cmd.params[0] == 1.0, cmd.lat, cmd.lon, alt))

    def _mission_start(self, cmd: Command, _link):
        """MAV_CMD_MISSION_START: AUTO.MISSION from item param1 (if given)."""
        first = cmd.params[0]
        if _finite(first) and first > 0 and not self.vehicle.mission.set_current(int(first)):
            return mavlink.MAV_RESULT_DENIED, None
        return self._result(self.vehicle.set_mode(FlightMode.MISSION))

    def _set_mission_current(self, cmd: Command, _link):
        """MAV_CMD_DO_SET_MISSION_CURRENT: param1 the item (-1: unchanged), param2 = 1
        resets the DO_JUMP counters; MISSION_CURRENT follows at once."""
        seq, reset = cmd.params[0], cmd.params[1]
        mission = self.vehicle.mission
        if _finite(seq) and seq >= 0 and not mission.set_current(int(seq)):
            return mavlink.MAV_RESULT_DENIED, None
        if reset == 1:
            mission.reset_jumps()
        return mavlink.MAV_RESULT_ACCEPTED, self.endpoint.send_mission_current

    def _terminate(self, cmd: Command, _link):
        if cmd.params[0] < 0.5:
            return mavlink.MAV_RESULT_ACCEPTED, None
        return self._result(self.vehicle.terminate())

    def _run_prearm_checks(self, _cmd: Command, _link):
        failures = self.vehicle.health().failures()
        for why in failures:
            self.vehicle.commander.say(4, f"Preflight fail: {why}")
        return mavlink.MAV_RESULT_ACCEPTED, None

    def _inject_failure(self, cmd: Command, _link):
        unit, kind, instance = cmd.params[0], cmd.params[1], cmd.params[2]
        if not (_finite(unit) and _finite(kind)):
            return mavlink.MAV_RESULT_DENIED, None
        instance = int(instance) if _finite(instance) else 0
        return self._result(self.vehicle.inject_failure(int(unit), int(kind), instance))

    # -- messages and streams -------------------------------------------------------------

    def _set_message_interval(self, cmd: Command, link):
        msg_id, interval = cmd.params[0], cmd.params[1]
        if not _finite(msg_id):
            return mavlink.MAV_RESULT_DENIED, None
        ok = self.endpoint.streams[link.name].set_interval(int(msg_id), interval)
        return (mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_UNSUPPORTED), None

    def _request_message(self, cmd: Command, link):
        if not _finite(cmd.params[0]):
            return mavlink.MAV_RESULT_DENIED, None
        msg_id = int(cmd.params[0])
        ep = self.endpoint
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION and self.vehicle.home is None:
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED, None
        if not ep.can_build(msg_id):
            return mavlink.MAV_RESULT_UNSUPPORTED, None
        return mavlink.MAV_RESULT_ACCEPTED, lambda: ep.send_message_id(msg_id, link)

    def _request_flight_information(self, cmd: Command, link):
        """The legacy request MAVSDK's ``info.get_flight_information()`` sends."""
        return self._legacy_request(cmd, link, mavlink.MAVLINK_MSG_ID_FLIGHT_INFORMATION)

    def _request_capabilities(self, cmd: Command, link):
        return self._legacy_request(cmd, link, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)

    def _legacy_request(self, cmd: Command, link, msg_id: int):
        """A MAV_CMD_REQUEST_<message> command: param1 = 1 asks for the message, which
        follows the ACK; anything else is acknowledged with nothing sent."""
        if cmd.params[0] != 1.0:
            return mavlink.MAV_RESULT_ACCEPTED, None
        ep = self.endpoint
        return mavlink.MAV_RESULT_ACCEPTED, lambda: ep.send_message_id(msg_id, link)


__all__ = ["Command", "CommandService", "Result"]
