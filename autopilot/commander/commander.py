"""Arming state, flight mode, pre-arm checks and the auto-disarm timers.

The commander decides whether a request is allowed; the navigator carries it out. Every
refusal comes back as an ``Outcome`` with a reason a pilot can read, and the same reason is
queued as a status text (the MAVLink layer sends those as STATUSTEXT). A refused request
changes nothing: a mode is never half-entered.

PX4 behaviour imitated: arming needs attitude, position, home and battery; disarming in the
air needs force; the vehicle disarms by itself ``COM_DISARM_PRFLT`` seconds after arming
if it never takes off, and ``COM_DISARM_LAND`` seconds after landing.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from autopilot.params.registry import ParamRegistry
from common.flight_mode import FlightMode
from common.records import Health, LogMessage, Result, Severity


@dataclass(frozen=True)
class Outcome:
    result: Result
    reason: str = ""

    @property
    def accepted(self) -> bool:
        return self.result is Result.ACCEPTED


ACCEPTED = Outcome(Result.ACCEPTED)


#: Modes that need an RC transmitter this vehicle does not have.
_STICK_MODES = {FlightMode.MANUAL, FlightMode.STABILIZED, FlightMode.ACRO}


class Commander:
    """Arming and mode state of one vehicle (see module docstring)."""

    def __init__(self, params: ParamRegistry, messages: deque[LogMessage] | None = None) -> None:
        self.params = params
        self.armed = False
        self.mode = FlightMode.HOLD
        #: Status texts for the ground stations (the vehicle's outbox).
        self.messages: deque[LogMessage] = messages if messages is not None else deque(maxlen=64)
        self._armed_on_ground_s = 0.0
        self._landed_after_flight_s = 0.0
        self._has_flown = False

    def say(self, severity: Severity, text: str) -> None:
        self.messages.append(LogMessage(Severity(int(severity)), text))

    def refuse(self, result: Result, text: str) -> Outcome:
        self.say(Severity.CRITICAL if result is Result.DENIED else Severity.WARNING, text)
        return Outcome(result, text)

    # -- arming ---------------------------------------------------------------------------

    def arm(self, health: Health, landed: bool, force: bool = False) -> Outcome:
        if self.armed:
            return ACCEPTED
        if not force:
            failures = health.failures()
            if failures:
                return self.refuse(Result.DENIED, f"Arming denied: {failures[0]}")
            if not landed:
                return self.refuse(Result.DENIED, "Arming denied: not landed")
            # AUTO.MISSION may be armed in (QGC sets the mode, then arms): it then takes off.
            if self.mode in (FlightMode.LAND, FlightMode.RTL):
                return self.refuse(
                    Result.DENIED, f"Arming denied: not possible in {self.mode.name} mode"
                )
        self.armed = True
        self._armed_on_ground_s = 0.0
        self._landed_after_flight_s = 0.0
        self._has_flown = False
        self.say(Severity.INFO, "Armed by external command" + (" (forced)" if force else ""))
        return ACCEPTED

    def disarm(self, landed: bool, force: bool = False, why: str = "external command") -> Outcome:
        if not self.armed:
            return ACCEPTED
        if not landed and not force:
            return self.refuse(Result.DENIED, "Disarming denied: not landed")
        self.armed = False
        if self.mode in (FlightMode.TAKEOFF, FlightMode.LAND, FlightMode.RTL):
            self.mode = FlightMode.HOLD
        self.say(Severity.INFO, f"Disarmed by {why}")
        return ACCEPTED

    # -- modes ----------------------------------------------------------------------------

    def check_mode(
        self,
        mode: FlightMode,
        health: Health,
        has_mission: bool = False,
        offboard_ready: bool = False,
        offboard_attitude: bool = False,
    ) -> Outcome:
        """Whether ``mode`` may be entered now; refusals are also queued as status text.

        OFFBOARD needs a fresh setpoint stream, and a position estimate unless the
        setpoints are attitudes (``offboard_attitude``), which need only the attitude."""
        if mode is self.mode:
            return ACCEPTED
        name = mode.name
        if mode in _STICK_MODES:
            return self.refuse(Result.DENIED, f"Switching to {name} denied: no RC")
        if mode is FlightMode.MISSION and not has_mission:
            return self.refuse(Result.DENIED, "Switching to MISSION denied: no valid mission")
        if mode is FlightMode.OFFBOARD and not offboard_ready:
            return self.refuse(Result.DENIED, "Switching to OFFBOARD denied: no setpoints")
        if mode is FlightMode.OFFBOARD and offboard_attitude:
            if not health.attitude:
                return self.refuse(Result.DENIED, "Switching to OFFBOARD denied: no attitude")
            return ACCEPTED
        if mode is FlightMode.READY:
            return self.refuse(Result.DENIED, "Switching to READY denied")
        if mode is FlightMode.ALTCTL:
            if not (health.baro and health.attitude):
                return self.refuse(Result.DENIED, f"Switching to {name} denied: no altitude")
            return ACCEPTED
        if not health.position:
            return self.refuse(Result.DENIED, f"Switching to {name} denied: no position estimate")
        if mode is FlightMode.RTL and not health.home:
            return self.refuse(Result.DENIED, "Switching to RTL denied: no home position")
        return ACCEPTED

    def set_mode(self, mode: FlightMode, name: str | None = None) -> None:
        """Enter ``mode`` (already checked), announced as ``name`` (the mode's own if None:
        one mode number can fly two tasks)."""
        if mode is not self.mode:
            self.mode = mode
            self.say(Severity.INFO, f"Mode {mode.name if name is None else name}")

    # -- timers ---------------------------------------------------------------------------

    def update(self, dt: float, landed: bool, taking_off: bool) -> None:
        """Auto-disarm timers; call at the position-loop rate."""
        if not self.armed:
            return
        if not landed:
            self._has_flown = True
            self._landed_after_flight_s = 0.0
            return
        if self._has_flown:
            self._landed_after_flight_s += dt
            limit = float(self.params["COM_DISARM_LAND"])
            if limit > 0 and self._landed_after_flight_s >= limit:
                self.disarm(landed=True, why="auto disarm after landing")
        elif not taking_off:
            self._armed_on_ground_s += dt
            limit = float(self.params["COM_DISARM_PRFLT"])
            if limit > 0 and self._armed_on_ground_s >= limit:
                self.disarm(landed=True, why="auto disarm, no takeoff")
