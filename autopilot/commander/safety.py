"""Failsafe execution: the commander carries out what the failsafes decide.

``Failsafes`` (``autopilot.commander.failsafe``) says which condition calls for which
action; ``Safety`` carries the actions out through the commander: the mode of the action
(entered through ``enter``, which also starts the mode's flight task), flight termination
(motors off at once) or a forced disarm. A milder action never replaces a stronger one
already under way, nor a return or landing that already does as much. Besides the
decisions of ``Failsafes``, ``Safety`` watches two conditions of its own, as PX4 does:

- the position estimate lost in flight: land where the vehicle is;
- the attitude lost (roll or pitch beyond ``ATTITUDE_FAILURE_TILT``): reported as
  EMERGENCY in HEARTBEAT.system_status until disarmed.

``system_status`` is HEARTBEAT.system_status: CRITICAL while a failsafe holds, EMERGENCY
with the attitude lost or the battery at its emergency level, FLIGHT_TERMINATION after a
termination.

A flight termination is latched until the process restarts (PX4: "permanent until after
reboot", docs flight_termination.md; ``failsafe/framework.cpp``: "Terminate never
clears"): every arming after it is refused (``arming_refusal``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from autopilot.commander.commander import Commander, Outcome
from autopilot.commander.failsafe import Action, BatteryLevel, Decision, Failsafes
from common.flight_mode import FlightMode
from common.records import Result, Severity, SystemStatus

#: Tilt (rad) beyond which the attitude counts as lost (PX4's FD_FAIL_R / FD_FAIL_P).
ATTITUDE_FAILURE_TILT = math.radians(60.0)
#: The arming check that fails once a termination is latched (PX4's systemCheck.cpp).
TERMINATION_ACTIVE = "Preflight Fail: Flight termination active"
#: What a mode already does, as a failsafe action: a milder action does not replace it.
_MODE_ACTIONS = {FlightMode.RTL: Action.RTL, FlightMode.LAND: Action.LAND}
_FAILSAFE_MODES = {
    Action.POSCTL: FlightMode.POSCTL,
    Action.ALTCTL: FlightMode.ALTCTL,
    Action.HOLD: FlightMode.HOLD,
    Action.RTL: FlightMode.RTL,
    Action.LAND: FlightMode.LAND,
}


class Safety:
    """Carries out the failsafes of one vehicle (see module docstring).

    ``enter`` enters a mode and starts its flight task.
    """

    def __init__(
        self, commander: Commander, failsafes: Failsafes, enter: Callable[[FlightMode], None]
    ) -> None:
        self.commander = commander
        self.failsafes = failsafes
        self._enter = enter
        #: The failsafe action under way, if any.
        self.action: Action | None = None
        self.position_failsafe = False
        self.attitude_failure = False
        self.terminated = False

    @property
    def system_status(self) -> SystemStatus:
        if self.terminated:
            return SystemStatus.FLIGHT_TERMINATION
        if not self.commander.armed:
            return SystemStatus.STANDBY
        if self.attitude_failure or self.failsafes.battery is BatteryLevel.EMERGENCY:
            return SystemStatus.EMERGENCY
        if self.failsafes.active or self.position_failsafe:
            return SystemStatus.CRITICAL
        return SystemStatus.ACTIVE

    def armed(self) -> None:
        """The vehicle was armed: an attitude failure of before is over."""
        self.attitude_failure = False

    def arming_refusal(self) -> Outcome | None:
        """Why arming is refused now (a latched termination: even forced, as PX4 runs the
        arming checks for every external command), queued as a status text; None if not.

        PX4's commander answers an arming its checks refuse TEMPORARILY_REJECTED."""
        if not self.terminated:
            return None
        self.commander.say(Severity.CRITICAL, TERMINATION_ACTIVE)
        return Outcome(Result.TEMPORARILY_REJECTED, TERMINATION_ACTIVE)

    def take_over(self) -> None:
        """A pilot's command flies the vehicle from now on: a failsafe action under way no
        longer stands in the way of others."""
        self.action = None

    def check_position(self, landed: bool, position_valid: bool) -> None:
        """Without a position estimate in flight, land where the vehicle is (as PX4)."""
        c = self.commander
        if c.armed and not landed and not position_valid and c.mode is not FlightMode.LAND:
            c.say(Severity.CRITICAL, "Position estimate lost: landing")
            self._enter(FlightMode.LAND)
            self.position_failsafe = True
            self.action = Action.LAND

    def check_attitude(self, euler: np.ndarray, landed: bool) -> None:
        """Roll or pitch beyond ATTITUDE_FAILURE_TILT in flight: the attitude is lost."""
        armed = self.commander.armed
        tilted = max(abs(float(euler[0])), abs(float(euler[1]))) > ATTITUDE_FAILURE_TILT
        if armed and not landed and tilted and not self.attitude_failure:
            self.commander.say(Severity.EMERGENCY, "Attitude failure detected")
        self.attitude_failure = armed and (self.attitude_failure or (tilted and not landed))

    def settle(self, position_valid: bool) -> None:
        """After the checks: disarmed, nothing is under way; a position regained ends the
        position failsafe (unless the landing goes on)."""
        if not self.commander.armed:
            self.action = None
            self.position_failsafe = False
        elif position_valid and self.commander.mode is not FlightMode.LAND:
            self.position_failsafe = False

    def apply(self, decision: Decision, position_valid: bool, home_known: bool) -> None:
        """Announce ``decision`` and carry out its action, unless a stronger one is under
        way (see ``autopilot.commander.failsafe``)."""
        c = self.commander
        c.say(decision.severity, decision.text)
        action = decision.action
        if action <= Action.WARN or not c.armed:
            return
        if self.action is not None and action <= self.action:
            return
        if action <= _MODE_ACTIONS.get(c.mode, Action.NONE):
            return  # a return or landing already under way does as much
        self.action = action
        if action is Action.TERMINATE:
            self.terminate()
        elif action is Action.DISARM:
            c.disarm(landed=True, force=True, why="failsafe")
        else:
            mode = _FAILSAFE_MODES[action]
            if mode is FlightMode.RTL and not home_known:
                mode = FlightMode.LAND
            if mode is not FlightMode.ALTCTL and not position_valid:
                mode = FlightMode.LAND
            self._enter(mode)

    def terminate(self) -> Outcome:
        """Flight termination (PX4): motors off at once, wherever the vehicle is; latched
        (see module docstring)."""
        self.commander.say(Severity.EMERGENCY, "Flight termination")
        self.terminated = True
        return self.commander.disarm(landed=True, force=True, why="flight termination")
