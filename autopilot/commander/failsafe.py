"""Failsafes: low battery, ground-station link loss, offboard loss and geofence breach.

``Failsafes.update`` watches the conditions once per navigation step and returns the
``Decision`` each new one calls for, with the status text that announces it; the vehicle
carries the action out. The actions and parameters are PX4's:

- battery, by state of charge (0..1): ``BAT_LOW_THR`` warns; ``BAT_CRIT_THR`` and
  ``BAT_EMERGEN_THR`` act per ``COM_LOW_BAT_ACT`` (0 warn, 1 return, 2 land, 3 return at
  critical and land at emergency; at emergency 1 still returns, 2 and 3 land);
- ground-station link: once a ground station's HEARTBEAT has been heard, none for
  ``COM_DL_LOSS_T`` seconds acts per ``NAV_DLL_ACT`` (0 disabled, 1 hold, 2 return,
  3 land, 5 terminate, 6 disarm; 4, unused in PX4, warns); heartbeats again clear it;
- offboard: setpoints missing for ``COM_OF_LOSS_T`` act per ``COM_OBL_RC_ACT``
  (0 Position, 1 Altitude, 2 Manual, 3 return, 4 land, 5 hold, 6 terminate, 7 disarm).
  The stick modes need stick input: with MANUAL_CONTROL arriving, 0 and 2 give Position
  and 1 Altitude mode; without it they give Hold, as PX4 without RC falls back to Hold;
- geofence: on crossing out of the fence or its limits, per ``GF_ACTION`` (0 none,
  1 warn, 2 hold, 3 return, 4 terminate, 5 land).
- manual control (RC; PX4 takes MANUAL_CONTROL as RC): none for ``COM_RC_LOSS_T``
  seconds acts per ``NAV_RCL_ACT`` (as NAV_DLL_ACT; default 2, return), except in the
  modes ``COM_RCL_EXCEPT`` names (bit 0 Mission, bit 1 Hold and Takeoff, bit 2 Offboard)
  and, as PX4, not at all while it was already missing when the vehicle armed, until it
  has been seen again (a vehicle flown by MAVLink alone never had RC to lose).

Status texts stay within one STATUSTEXT (50 characters). Each trigger acts once, when the
condition appears; the pilot may take over afterwards, as PX4 allows. A milder action
never replaces a stronger one already under way (a geofence hold does not stop a battery
landing), nor a return or landing the pilot commanded that already does as much (the
vehicle checks both). Terminate is PX4's flight termination: motors off, the vehicle
falls. Timeouts are in simulated seconds, already scaled by the caller for inputs that
arrive on the wall clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum, IntEnum

from autopilot.params.registry import ParamRegistry
from common.records import BreachType, Severity


class Action(IntEnum):
    """What a failsafe does, mildest first."""

    NONE = 0
    WARN = 1
    POSCTL = 2
    ALTCTL = 3
    HOLD = 4
    RTL = 5
    LAND = 6
    TERMINATE = 7
    DISARM = 8


class BatteryLevel(IntEnum):
    """As MAVLink's MAV_BATTERY_CHARGE_STATE (OK 1, LOW 2, CRITICAL 3, EMERGENCY 4)."""

    OK = 1
    LOW = 2
    CRITICAL = 3
    EMERGENCY = 4


class Failsafe(Enum):
    BATTERY = "battery"
    DATA_LINK = "data link"
    OFFBOARD = "offboard"
    GEOFENCE = "geofence"
    MANUAL_CONTROL = "manual control"


@dataclass(frozen=True)
class Decision:
    failsafe: Failsafe
    action: Action
    severity: Severity
    text: str


_GF_ACTION = {0: Action.NONE, 1: Action.WARN, 2: Action.HOLD, 3: Action.RTL}
_GF_ACTION |= {4: Action.TERMINATE, 5: Action.LAND}
_NAV_DLL_ACT = {0: Action.NONE, 1: Action.HOLD, 2: Action.RTL, 3: Action.LAND, 4: Action.WARN}
_NAV_DLL_ACT |= {5: Action.TERMINATE, 6: Action.DISARM}
_COM_OBL_RC_ACT = {0: Action.POSCTL, 1: Action.ALTCTL, 2: Action.POSCTL, 3: Action.RTL}
_COM_OBL_RC_ACT |= {4: Action.LAND, 5: Action.HOLD, 6: Action.TERMINATE, 7: Action.DISARM}
_LOW_BAT_CRITICAL = {0: Action.WARN, 1: Action.RTL, 2: Action.LAND, 3: Action.RTL}
_LOW_BAT_EMERGENCY = {0: Action.WARN, 1: Action.RTL, 2: Action.LAND, 3: Action.LAND}

_ACTION_WORDS = {
    Action.NONE: "",
    Action.WARN: "",
    Action.POSCTL: "Position mode",
    Action.ALTCTL: "Altitude mode",
    Action.HOLD: "holding",
    Action.RTL: "returning",
    Action.LAND: "landing",
    Action.TERMINATE: "terminating flight",
    Action.DISARM: "disarming",
}


def describe(what: str, action: Action) -> str:
    words = _ACTION_WORDS[action]
    return f"{what}: {words}" if words else what


def battery_level(remaining: float, params: ParamRegistry) -> BatteryLevel:
    """Charge state of a pack at ``remaining`` (0..1) against the BAT_*_THR thresholds."""
    if remaining <= float(params["BAT_EMERGEN_THR"]):
        return BatteryLevel.EMERGENCY
    if remaining <= float(params["BAT_CRIT_THR"]):
        return BatteryLevel.CRITICAL
    if remaining <= float(params["BAT_LOW_THR"]):
        return BatteryLevel.LOW
    return BatteryLevel.OK


def offboard_loss_action(params: ParamRegistry, sticks: bool) -> Action:
    """COM_OBL_RC_ACT, with the stick modes falling back to Hold without stick input."""
    action = _COM_OBL_RC_ACT.get(int(params["COM_OBL_RC_ACT"]), Action.HOLD)
    if action in (Action.POSCTL, Action.ALTCTL) and not sticks:
        return Action.HOLD
    return action


@dataclass
class Failsafes:
    """The failsafe state of one vehicle (see module docstring)."""

    params: ParamRegistry
    battery: BatteryLevel = BatteryLevel.OK
    link_lost: bool = False
    breach: BreachType = BreachType.NONE
    offboard_lost: bool = False
    #: Geofence breaches so far and the simulated time (s) of the last one (FENCE_STATUS).
    breach_count: int = 0
    breach_time_s: float = 0.0
    _last_gcs_s: float | None = None
    #: No manual control now; missing when the vehicle armed (PX4's rule: ignored until
    #: seen again); the failsafe's condition at the last step.
    rc_lost: bool = True
    _rc_lost_at_arming: bool = True
    _was_armed: bool = False
    _rc_failsafe: bool = False

    def gcs_heartbeat(self, time_s: float) -> None:
        """A ground station's HEARTBEAT arrived at simulated time ``time_s``."""
        self._last_gcs_s = time_s

    def update(
        self,
        time_s: float,
        armed: bool,
        battery_remaining: float,
        breach: BreachType,
        link_timeout_scale: float = 1.0,
        rc_lost: bool = True,
        rc_exempt: bool = False,
    ) -> list[Decision]:
        """New decisions at simulated time ``time_s`` (s).

        ``battery_remaining`` is the reported state of charge (0..1), ``breach`` the
        geofence check of the current position, ``link_timeout_scale`` the factor by which
        COM_DL_LOSS_T is stretched (heartbeats arrive on the wall clock); ``rc_lost``
        whether manual control has been missing for COM_RC_LOSS_T, ``rc_exempt`` whether
        the current mode is excepted from its failsafe.
        """
        decisions = [*self._battery(battery_remaining, armed)]
        decisions += self._data_link(time_s, armed, link_timeout_scale)
        decisions += self._geofence(time_s, breach, armed)
        decisions += self._manual_control(armed, rc_lost, rc_exempt)
        return decisions

    @property
    def active(self) -> set[Failsafe]:
        """Failsafes whose condition holds now and whose parameter asks for more than a
        warning (what HEARTBEAT.system_status reports as critical)."""
        p = self.params
        return {
            f
            for f, on in (
                (
                    Failsafe.BATTERY,
                    self.battery >= BatteryLevel.CRITICAL and int(p["COM_LOW_BAT_ACT"]) != 0,
                ),
                (Failsafe.DATA_LINK, self.link_lost and int(p["NAV_DLL_ACT"]) not in (0, 4)),
                (Failsafe.GEOFENCE, bool(self.breach) and int(p["GF_ACTION"]) >= 2),
                (Failsafe.OFFBOARD, self.offboard_lost),
                (
                    Failsafe.MANUAL_CONTROL,
                    self._rc_failsafe and int(p["NAV_RCL_ACT"]) not in (0, 4),
                ),
            )
            if on
        }

    def offboard_loss(self, sticks: bool) -> Decision:
        """Offboard setpoints stopped (the vehicle decides when)."""
        self.offboard_lost = True
        action = offboard_loss_action(self.params, sticks)
        return Decision(
            Failsafe.OFFBOARD,
            action,
            Severity.CRITICAL,
            describe("Offboard control lost", action),
        )

    def _battery(self, remaining: float, armed: bool) -> list[Decision]:
        level = battery_level(remaining, self.params)
        previous, self.battery = self.battery, level
        if level <= previous or level is BatteryLevel.OK:
            return []
        pct = f"{remaining * 100:.0f}%"
        if level is BatteryLevel.LOW:
            text = f"Low battery: {pct} remaining"
            return [Decision(Failsafe.BATTERY, Action.WARN, Severity.WARNING, text)]
        act = int(self.params["COM_LOW_BAT_ACT"])
        if level is BatteryLevel.CRITICAL:
            action = _LOW_BAT_CRITICAL.get(act, Action.WARN)
            what, severity = f"battery critical ({pct})", Severity.CRITICAL
        else:
            action = _LOW_BAT_EMERGENCY.get(act, Action.WARN)
            what, severity = f"battery emergency ({pct})", Severity.EMERGENCY
        if not armed:
            action = Action.WARN
        return [Decision(Failsafe.BATTERY, action, severity, describe(f"Failsafe: {what}", action))]

    def _data_link(self, time_s: float, armed: bool, scale: float) -> list[Decision]:
        if self._last_gcs_s is None:
            return []
        timeout = float(self.params["COM_DL_LOSS_T"]) * max(scale, 1.0)
        lost = time_s - self._last_gcs_s > timeout
        if lost == self.link_lost:
            return []
        self.link_lost = lost
        if not lost:
            return [Decision(Failsafe.DATA_LINK, Action.NONE, Severity.INFO, "Data link regained")]
        action = _NAV_DLL_ACT.get(int(self.params["NAV_DLL_ACT"]), Action.WARN)
        if action is Action.NONE:
            return [Decision(Failsafe.DATA_LINK, action, Severity.WARNING, "Data link lost")]
        if not armed:
            action = Action.WARN
        text = describe("Failsafe: data link lost", action)
        return [Decision(Failsafe.DATA_LINK, action, Severity.CRITICAL, text)]

    def _geofence(self, time_s: float, breach: BreachType, armed: bool) -> list[Decision]:
        previous, self.breach = self.breach, breach
        if breach is BreachType.NONE or previous is not BreachType.NONE:
            return []
        self.breach_count += 1
        self.breach_time_s = time_s
        action = _GF_ACTION.get(int(self.params["GF_ACTION"]), Action.WARN)
        if action is Action.NONE:
            return []
        if not armed:
            action = Action.WARN
        what = "altitude" if breach is BreachType.MAXALT else "boundary"
        text = describe(f"Geofence {what} breached", action)
        return [Decision(Failsafe.GEOFENCE, action, Severity.CRITICAL, text)]

    def _manual_control(self, armed: bool, rc_lost: bool, exempt: bool) -> list[Decision]:
        if not armed or not self._was_armed:
            self._rc_lost_at_arming = rc_lost
        self._was_armed = armed
        if not rc_lost:
            self._rc_lost_at_arming = False
        regained = self.rc_lost and not rc_lost
        self.rc_lost = rc_lost
        action = _NAV_DLL_ACT.get(int(self.params["NAV_RCL_ACT"]), Action.WARN)
        condition = (
            armed and rc_lost and not exempt and not self._rc_lost_at_arming
        ) and action is not Action.NONE
        rising, was = condition and not self._rc_failsafe, self._rc_failsafe
        self._rc_failsafe = condition
        if rising:
            text = describe("Failsafe: manual control lost", action)
            return [Decision(Failsafe.MANUAL_CONTROL, action, Severity.CRITICAL, text)]
        if regained and was:
            return [
                Decision(
                    Failsafe.MANUAL_CONTROL, Action.NONE, Severity.INFO, "Manual control regained"
                )
            ]
        return []
