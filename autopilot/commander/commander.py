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
from enum import Enum, IntEnum

from autopilot.commander.modes import FlightMode
from autopilot.params.registry import ParamRegistry


class Result(IntEnum):
    """Outcome of a request, numbered as MAVLink's MAV_RESULT."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


@dataclass(frozen=True)
class Outcome:
    result: Result
    reason: str = ""

    @property
    def accepted(self) -> bool:
        return self.result is Result.ACCEPTED


ACCEPTED = Outcome(Result.ACCEPTED)


class Severity(IntEnum):
    """Status text severity, numbered as MAVLink's MAV_SEVERITY."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


@dataclass(frozen=True)
class Health:
    """What the pre-arm checks and SYS_STATUS read: each sensor/estimate is usable."""

    gyro: bool
    accel: bool
    mag: bool
    baro: bool
    gps: bool
    attitude: bool
    position: bool
    home: bool
    battery: bool

    def failures(self) -> list[str]:
        """Reasons arming is not possible now, most basic first."""
        checks = (
            (self.gyro and self.accel, "gyro/accelerometer not ready"),
            (self.mag, "magnetometer not ready"),
            (self.baro, "barometer not ready"),
            (self.attitude, "attitude estimate not ready"),
            (self.gps, "no GPS fix"),
            (self.position, "no position estimate"),
            (self.home, "home position not set"),
            (self.battery, "battery low"),
        )
        return [why for ok, why in checks if not ok]


class LandedState(Enum):
    """As MAVLink's MAV_LANDED_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


#: Modes that need an RC transmitter this vehicle does not have.
_STICK_MODES = {FlightMode.MANUAL, FlightMode.STABILIZED, FlightMode.ACRO}


class Commander:
    """Arming and mode state of one vehicle (see module docstring)."""

    def __init__(self, params: ParamRegistry) -> None:
        self.params = params
        self.armed = False
        self.mode = FlightMode.HOLD
        self.messages: deque[tuple[Severity, str]] = deque(maxlen=64)
        self._armed_on_ground_s = 0.0
        self._landed_after_flight_s = 0.0
        self._has_flown = False

    def say(self, severity: Severity, text: str) -> None:
        self.messages.append((severity, text))

    def _refuse(self, result: Result, text: str) -> Outcome:
        self.say(Severity.CRITICAL if result is Result.DENIED else Severity.WARNING, text)
        return Outcome(result, text)

    # -- arming ---------------------------------------------------------------------------

    def arm(self, health: Health, landed: bool, force: bool = False) -> Outcome:
        if self.armed:
            return ACCEPTED
        if not force:
            failures = health.failures()
            if failures:
                return self._refuse(Result.DENIED, f"Arming denied: {failures[0]}")
            if not landed:
                return self._refuse(Result.DENIED, "Arming denied: not landed")
            # AUTO.MISSION may be armed in (QGC sets the mode, then arms): it then takes off.
            if self.mode in (FlightMode.LAND, FlightMode.RTL):
                return self._refuse(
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
            return self._refuse(Result.DENIED, "Disarming denied: not landed")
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
            return self._refuse(Result.DENIED, f"Switching to {name} denied: no RC")
        if mode is FlightMode.MISSION and not has_mission:
            return self._refuse(Result.DENIED, "Switching to MISSION denied: no valid mission")
        if mode is FlightMode.OFFBOARD and not offboard_ready:
            return self._refuse(Result.DENIED, "Switching to OFFBOARD denied: no setpoints")
        if mode is FlightMode.OFFBOARD and offboard_attitude:
            if not health.attitude:
                return self._refuse(Result.DENIED, "Switching to OFFBOARD denied: no attitude")
            return ACCEPTED
        if mode is FlightMode.READY:
            return self._refuse(Result.DENIED, "Switching to READY denied")
        if mode is FlightMode.ALTCTL:
            if not (health.baro and health.attitude):
                return self._refuse(Result.DENIED, f"Switching to {name} denied: no altitude")
            return ACCEPTED
        if not health.position:
            return self._refuse(Result.DENIED, f"Switching to {name} denied: no position estimate")
        if mode is FlightMode.RTL and not health.home:
            return self._refuse(Result.DENIED, "Switching to RTL denied: no home position")
        return ACCEPTED

    def set_mode(self, mode: FlightMode) -> None:
        """Enter ``mode`` (already checked)."""
        if mode is not self.mode:
            self.mode = mode
            self.say(Severity.INFO, f"Mode {mode.name}")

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
