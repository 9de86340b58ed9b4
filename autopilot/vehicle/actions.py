"""What commands ask of a vehicle: arming, modes, takeoff, land, return, reposition, orbit,
the vision approach and follow-me, home, speed, failure injection, termination.

``VehicleActions`` is the part of ``autopilot.vehicle.vehicle.Vehicle`` that the
``command_handler`` calls: each action checks with the commander whether it may happen now,
refuses with a reason a pilot can read (also queued as a status text) or starts the mode's
flight task, and answers with an ``Outcome``. A refused action changes nothing.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.commander.commander import ACCEPTED, Outcome
from autopilot.commander.home import home_too_far
from autopilot.flight_tasks.orbit import known_yaw_behaviour, resolve_orbit
from autopilot.navigator.navigator import Phase
from common.flight_mode import FlightMode
from common.geodesy import geodetic_to_ned, valid_position
from common.records import FailureInjection, FailureType, Result, Severity

_HOLD_MODES = (FlightMode.HOLD, FlightMode.POSCTL, FlightMode.ALTCTL)
#: MAVLink FAILURE_UNIT values the vehicle simulates: sensors, battery and motors.
FAILURE_SENSOR_UNITS = {0: "gyro", 1: "accel", 2: "mag", 3: "baro", 4: "gps"}
FAILURE_UNIT_BATTERY = 100
FAILURE_UNIT_MOTOR = 101
#: MAVLink FAILURE_TYPE_OK and FAILURE_TYPE_OFF (the others are ``common.records.FailureType``).
FAILURE_OK, FAILURE_OFF = 0, 1
#: How mode APPROACH is announced when it flies follow-me (no camera).
FOLLOW_ME_MODE_NAME = "FOLLOW_TARGET (follow-me)"


def _off_the_earth(lat: float, lon: float, alt_amsl: float) -> bool:
    """A position a command gave that no vehicle can fly to: infinite, or a latitude,
    longitude or altitude out of range (NaN is not given: it keeps the current value)."""
    given = [0.0 if math.isnan(x) else x for x in (lat, lon, alt_amsl)]
    return not valid_position(*given)


class VehicleActions:
    """The actions of ``Vehicle`` (see module docstring); it holds the parts they use."""

    def arm(self, force: bool = False) -> Outcome:
        was_armed = self.commander.armed
        refusal = None if was_armed else self.safety.arming_refusal()
        if refusal is not None:
            return refusal
        if not (was_armed or force) and self.failsafes.breach and int(self.params["GF_ACTION"]):
            return self.commander.refuse(Result.DENIED, "Arming denied: outside the geofence")
        outcome = self.commander.arm(self.health(), self.land_detector.landed, force)
        if outcome.accepted and not was_armed:
            self.safety.armed()
            if bool(self.core.estimate.position_valid[0]):
                self.home_position.set_here(self.core.estimate.position_ned[0])
        return outcome

    def disarm(self, force: bool = False) -> Outcome:
        return self.commander.disarm(self.land_detector.landed, force)

    def set_mode(self, mode: FlightMode) -> Outcome:
        if mode is FlightMode.APPROACH:
            return self.start_approach() if self.approach.camera else self.start_follow_me()
        if mode is FlightMode.ORBIT:
            nan = math.nan
            return self.orbit(nan, nan, nan, nan, nan, nan)
        sp = self.inbox.offboard
        outcome = self.commander.check_mode(
            mode,
            self.health(),
            self.mission.has_mission(),
            self.offboard_ready(),
            offboard_attitude=sp is not None and sp.is_attitude,
        )
        if not outcome.accepted:
            return outcome
        # The pilot takes over: a failsafe under way no longer stands in the way of others.
        self.safety.take_over()
        self.failsafes.offboard_lost = False
        if mode is FlightMode.TAKEOFF:
            return self.takeoff(None)
        self._enter(mode)
        return ACCEPTED

    def _enter(self, mode: FlightMode) -> None:
        """Enter ``mode`` (already checked); in flight, its task starts from here."""
        flying = self.commander.armed and self.navigator.phase is not Phase.GROUND
        if mode is FlightMode.MISSION:
            self.mission.start()
        elif self.commander.mode is FlightMode.MISSION:
            self.mission.pause()
        self.commander.set_mode(mode)
        if flying and (mode in _HOLD_MODES or mode in self.tasks):
            self.task(mode).activate(self.core.estimate)

    def _take_over(self) -> None:
        """A command flies the vehicle from now on: a failsafe action under way no longer
        stands in the way of others, and a mission under way is paused (resumable)."""
        self.safety.take_over()
        if self.commander.mode is FlightMode.MISSION:
            self.mission.pause()

    def takeoff(self, altitude_amsl: float | None) -> Outcome:
        """NAV_TAKEOFF: climb to ``altitude_amsl`` (m), at least MIS_TAKEOFF_ALT above the
        vehicle's altitude now, as PX4's navigator does (``Takeoff::set_takeoff_position``):
        without an altitude it climbs to that minimum and says so; asked for a lower one
        (a client's height taken as AMSL, below home) it climbs to the minimum and warns.

        Accepted disarmed too (QGC sends takeoff, then arms): the climb starts on arming.
        """
        outcome = self.commander.check_mode(FlightMode.TAKEOFF, self.health())
        if not outcome.accepted:
            return outcome
        clearance = float(self.params["MIS_TAKEOFF_ALT"])
        home_alt = self.home_position.alt_amsl_m
        minimum = self.geodetic[2] + clearance - home_alt  # m above home
        using_minimum = f"Using minimum takeoff altitude: {clearance:.2f} m"
        if altitude_amsl is None or not math.isfinite(altitude_amsl):
            height = minimum
            self.commander.say(Severity.INFO, using_minimum)
        else:
            height = altitude_amsl - home_alt
            if height < minimum:
                if height < minimum - 0.1:  # PX4 does not complain about 10 cm
                    self.commander.say(Severity.CRITICAL, using_minimum)
                height = minimum
        self.takeoff_task.request(height)
        self.commander.set_mode(FlightMode.TAKEOFF)
        if self.commander.armed:
            self.takeoff_task.start(self.core.estimate)
        return ACCEPTED

    def land(self) -> Outcome:
        return self.set_mode(FlightMode.LAND)

    def return_to_launch(self) -> Outcome:
        return self.set_mode(FlightMode.RTL)

    def reposition(self, lat: float, lon: float, alt_amsl: float, yaw: float) -> Outcome:
        """DO_REPOSITION: fly to a point and hold there (reported as Hold, as PX4 does).

        NaN latitude/longitude keep the current horizontal position, NaN altitude the
        current altitude; all NaN means "hold here".
        """
        if not self.commander.armed or self.navigator.phase is Phase.GROUND:
            return self.commander.refuse(Result.DENIED, "Reposition denied: not flying")
        if _off_the_earth(lat, lon, alt_amsl):
            return self.commander.refuse(Result.DENIED, "Reposition denied: invalid position")
        outcome = self.commander.check_mode(FlightMode.HOLD, self.health())
        if not outcome.accepted:
            return outcome
        target = np.array(self.core.estimate.position_ned[0], dtype=float)
        if math.isfinite(lat) and math.isfinite(lon):
            target[:2] = geodetic_to_ned(lat, lon, self.origin.alt_amsl_m, self.origin)[:2]
        if math.isfinite(alt_amsl):
            target[2] = self.origin.alt_amsl_m - alt_amsl
        self.commander.set_mode(FlightMode.HOLD)
        self.hold_task.goto(self.core.estimate, target, yaw)
        return ACCEPTED

    def orbit(
        self,
        radius: float,
        speed: float,
        yaw_behaviour: float,
        lat: float,
        lon: float,
        alt_amsl: float,
    ) -> Outcome:
        """DO_ORBIT: circle a point (POSCTL.ORBIT, as PX4); the parameters as
        :mod:`autopilot.flight_tasks.orbit` reads them. Centre ``lat``/``lon`` (deg)
        and ``alt_amsl`` (m, AMSL whatever the command's frame, as PX4 reads it); NaN
        keeps the orbit under way's, else here and the current height."""
        if not self.commander.armed or self.navigator.phase is Phase.GROUND or self.landed:
            return self.commander.refuse(Result.DENIED, "Orbit denied: not flying")
        if _off_the_earth(lat, lon, alt_amsl):
            return self.commander.refuse(Result.DENIED, "Orbit denied: invalid position")
        if not known_yaw_behaviour(yaw_behaviour):
            return self.commander.refuse(
                Result.DENIED, f"Orbit denied: yaw behaviour {yaw_behaviour:g} unknown"
            )
        outcome = self.commander.check_mode(FlightMode.ORBIT, self.health())
        if not outcome.accepted:
            return outcome
        center = down = None
        if math.isfinite(lat) and math.isfinite(lon):
            center = geodetic_to_ned(lat, lon, self.origin.alt_amsl_m, self.origin)[:2]
        if math.isfinite(alt_amsl):
            down = self.origin.alt_amsl_m - alt_amsl
        est = self.core.estimate
        plan = resolve_orbit(
            self.params,
            self.orbit_task.plan if self.commander.mode is FlightMode.ORBIT else None,
            radius,
            speed,
            yaw_behaviour,
            center,
            down,
            heading=float(est.euler[0, 2]),
            default_down=float(self.navigator.setpoint.position_ned[2]),
            here_ne=np.array(est.position_ned[0][:2], dtype=float),
        )
        self._take_over()
        self.commander.set_mode(FlightMode.ORBIT)
        self.orbit_task.start(plan)
        return ACCEPTED

    def change_speed(self, speed: float) -> Outcome:
        """DO_CHANGE_SPEED (ground speed, m/s); -1 or NaN restores MPC_XY_CRUISE."""
        if not math.isfinite(speed) or speed < 0:
            self.navigator.speed_override = None
        else:
            limit = float(self.params["MPC_XY_VEL_MAX"])
            self.navigator.speed_override = min(max(speed, 0.5), limit)
        return ACCEPTED

    def set_home(self, use_current: bool, lat: float, lon: float, alt_amsl: float) -> Outcome:
        """DO_SET_HOME: home here (``use_current``) or at ``lat``/``lon`` (deg) and
        ``alt_amsl`` (m AMSL), answered as PX4's commander does: TEMPORARILY_REJECTED
        without a position estimate, DENIED for a position not finite or off the earth;
        DENIED too for one out of the vehicle's reach (``home_too_far``)."""
        if not (use_current or valid_position(lat, lon, alt_amsl)):
            return self.commander.refuse(Result.DENIED, "Set home denied: invalid position")
        est = self.core.estimate
        if not bool(est.position_valid[0]):
            return self.commander.refuse(
                Result.TEMPORARILY_REJECTED, "Set home denied: no position estimate"
            )
        here = est.position_ned[0]
        if use_current:
            self.home_position.set_here(here)
            return ACCEPTED
        distance = home_too_far(geodetic_to_ned(lat, lon, alt_amsl, self.origin), here)
        if distance is not None:
            return self.commander.refuse(
                Result.DENIED, f"Set home denied: {distance / 1000:.0f} km from the vehicle"
            )
        self.home_position.set_at(lat, lon, alt_amsl)
        return ACCEPTED

    def start_approach(self, safe_distance: float | None = None, n: float | None = None) -> Outcome:
        """Enter APPROACH: fly to ``safe_distance`` (m; PPN_SAFE_DIST if None) from the
        target the camera sees, by PPN with constant ``n`` (PPN_N if None)."""
        if not self.commander.armed or self.navigator.phase is Phase.GROUND or self.landed:
            return self.commander.refuse(Result.DENIED, "Approach denied: not flying")
        if not self.approach.camera:
            return self.commander.refuse(
                Result.DENIED, "Approach denied: no camera (pida-sitl --world)"
            )
        outcome = self.commander.check_mode(FlightMode.APPROACH, self.health())
        if not outcome.accepted:
            return outcome
        if self.commander.mode is FlightMode.APPROACH and self.approach.active:
            return ACCEPTED  # a retransmission, or already under way
        self._take_over()
        self.approach.start(self.time_s, self.core.estimate.velocity_ned[0], safe_distance, n)
        self.commander.set_mode(FlightMode.APPROACH)
        self.commander.say(Severity.INFO, "Approach: started, searching for the target")
        return ACCEPTED

    def start_follow_me(self) -> Outcome:
        """AUTO.FOLLOW_TARGET without a camera: follow FOLLOW_TARGET (see follow_me)."""
        if not self.commander.armed or self.navigator.phase is Phase.GROUND or self.landed:
            return self.commander.refuse(Result.DENIED, "Follow-me denied: not flying")
        outcome = self.commander.check_mode(FlightMode.APPROACH, self.health())
        if not outcome.accepted:
            return outcome
        if self.commander.mode is FlightMode.APPROACH and self.follow_me.active:
            return ACCEPTED
        self._take_over()
        self.follow_me.start()
        self._approach_tasks[False].activate(self.core.estimate)
        # PX4's name of the mode (AUTO.FOLLOW_TARGET): without a camera it is follow-me.
        self.commander.set_mode(FlightMode.APPROACH, FOLLOW_ME_MODE_NAME)
        if self.follow_me.latest is None:
            self.commander.say(Severity.INFO, "Follow-me: waiting for the target (FOLLOW_TARGET)")
        return ACCEPTED

    def inject_failure(self, unit: int, kind: int, instance: int = 0) -> Outcome:
        """MAV_CMD_INJECT_FAILURE: ``unit`` (FAILURE_UNIT), ``kind`` (FAILURE_TYPE, 0 restores),
        ``instance`` (0: all; motors 1-4 in Eq 7 order: rear, left, front, right).

        Refused unless SYS_FAILURE_EN is 1, as PX4 does. Simulated: gyro and accelerometer
        stuck/garbage/wrong; magnetometer, barometer and GPS off/stuck/garbage/wrong (see
        ``sim.sensor_failures``); motors off; battery off (reads empty) and wrong (reads
        the critical level, BAT_CRIT_THR). Anything else is UNSUPPORTED. Sensors and
        motors are the world's: the vehicle hands it a ``FailureInjection``.
        """
        if int(self.params["SYS_FAILURE_EN"]) != 1:
            return self.commander.refuse(
                Result.DENIED, "Failure injection disabled (SYS_FAILURE_EN=0)"
            )
        what = self._injected(unit, kind, instance)
        if what is None:
            return Outcome(Result.UNSUPPORTED, "failure not simulated")
        self.commander.say(Severity.WARNING, f"Failure injected: {what}")
        return ACCEPTED

    def _injected(self, unit: int, kind: int, instance: int) -> str | None:
        """Inject the failure; what it is, in words (None: not simulated)."""
        if unit in FAILURE_SENSOR_UNITS:
            sensor = FAILURE_SENSOR_UNITS[unit]
            try:
                failure = FailureInjection(FailureType(kind), sensor=sensor)
            except ValueError:
                return None
            if not self.core.inject(failure):
                return None
            return f"{sensor} {failure.kind.name.lower()}"
        if unit == FAILURE_UNIT_MOTOR and kind in (FAILURE_OK, FAILURE_OFF):
            if not 0 <= instance <= 4:
                return None
            rotors = tuple(range(4)) if instance == 0 else (instance - 1,)
            self.core.inject(FailureInjection(FailureType(kind), rotors=rotors))
            which = "all motors" if instance == 0 else f"motor {instance}"
            return f"{which} {'off' if kind == FAILURE_OFF else 'ok'}"
        if unit == FAILURE_UNIT_BATTERY and kind in (FAILURE_OK, FAILURE_OFF, FailureType.WRONG):
            levels = {FAILURE_OK: None, FAILURE_OFF: 0.0}
            levels[FailureType.WRONG] = float(self.params["BAT_CRIT_THR"])
            self.battery.injected_remaining = levels[kind]
            return {FAILURE_OK: "battery ok", FAILURE_OFF: "battery empty"}.get(
                kind, "battery at critical level"
            )
        return None

    def terminate(self) -> Outcome:
        """Flight termination (PX4): motors off at once, wherever the vehicle is, latched
        until the process restarts. Denied disarmed, as PX4's commander does (nothing to
        terminate); a retransmission after the termination is answered ACCEPTED again."""
        if self.safety.terminated:
            return ACCEPTED
        if not self.commander.armed:
            return self.commander.refuse(Result.DENIED, "Flight termination denied: disarmed")
        return self.safety.terminate()
