"""One vehicle: flight core, battery, land detector, commander and navigator wired together.

``Vehicle`` is what the MAVLink layer talks to. Its three ``*_tick`` methods are the loops
the lockstep scheduler runs (physics 500 Hz, control 250 Hz, navigation 50 Hz); its action
methods (``arm``, ``set_mode``, ``takeoff``, ...) are the commands a ground station can
give, each answered with an ``Outcome``; its properties are what telemetry reports.

Frames: the estimator's local NED origin is the ``--home`` point the process was started
with; the vehicle's home (HOME_POSITION, where RTL returns to) is set from the position
estimate when it first becomes valid and again at every arming, as PX4 does.

Failsafes (``autopilot.commander.failsafe``: battery, ground-station link, offboard loss,
geofence) are checked every navigation step and carried out here; failures injected with
MAV_CMD_INJECT_FAILURE act on the simulated sensors, motors and battery.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from autopilot.commander.commander import ACCEPTED, Commander, Outcome
from autopilot.commander.failsafe import Action, BatteryLevel, Decision, Failsafes
from autopilot.commander.geofence import Geofence, check_breach
from autopilot.commander.land_detector import LandDetector
from autopilot.guidance.approach import ApproachState
from autopilot.navigator.mission import MissionExecutor
from autopilot.navigator.navigator import Navigator, Phase
from autopilot.params.definitions import default_registry
from autopilot.params.registry import ParamRegistry
from autopilot.services.mission_store import MissionStore
from autopilot.services.vehicle_link import VehicleInbox, VehicleOutbox
from autopilot.vehicle.approach_mode import ApproachMode
from autopilot.vehicle.battery import Battery
from autopilot.vehicle.command_handler import handle_command
from autopilot.vehicle.core import HOVER_THRUST, AttitudeTarget, FlightCore, Motors
from autopilot.vehicle.follow_me import FollowMe, TargetFix
from autopilot.vehicle.orbit_command import known_yaw_behaviour, resolve_orbit
from common.flight_mode import FlightMode
from common.geodesy import PX4_SITL_HOME, GeoPoint, geodetic_to_ned, ned_to_geodetic, valid_position
from common.records import (
    BreachType,
    FailureInjection,
    FailureType,
    Health,
    LandedState,
    ManualControlSetpoint,
    OffboardSetpoint,
    Result,
    Severity,
    SystemStatus,
)

_HOLD_MODES = (FlightMode.HOLD, FlightMode.POSCTL, FlightMode.ALTCTL)
#: What a mode already does, as a failsafe action: a milder action does not replace it.
_MODE_ACTIONS = {FlightMode.RTL: Action.RTL, FlightMode.LAND: Action.LAND}
#: MAVLink FAILURE_UNIT values the vehicle simulates: sensors, battery and motors.
FAILURE_SENSOR_UNITS = {0: "gyro", 1: "accel", 2: "mag", 3: "baro", 4: "gps"}
FAILURE_UNIT_BATTERY = 100
FAILURE_UNIT_MOTOR = 101
#: MAVLink FAILURE_TYPE_OK and FAILURE_TYPE_OFF (the others are ``common.records.FailureType``).
FAILURE_OK, FAILURE_OFF = 0, 1
#: Tilt (rad) beyond which the attitude counts as lost (PX4's FD_FAIL_R / FD_FAIL_P).
ATTITUDE_FAILURE_TILT = math.radians(60.0)
_FAILSAFE_MODES = {
    Action.POSCTL: FlightMode.POSCTL,
    Action.ALTCTL: FlightMode.ALTCTL,
    Action.HOLD: FlightMode.HOLD,
    Action.RTL: FlightMode.RTL,
    Action.LAND: FlightMode.LAND,
}

#: Airframe defaults applied over the registry's (see the file's header).
AIRFRAME_PARAMS = Path(__file__).with_name("airframes") / "pida_quad.params"


def _off_the_earth(lat: float, lon: float, alt_amsl: float) -> bool:
    """A position a command gave that no vehicle can fly to: infinite, or a latitude,
    longitude or altitude out of range (NaN is not given: it keeps the current value)."""
    given = [0.0 if math.isnan(x) else x for x in (lat, lon, alt_amsl)]
    return not valid_position(*given)


def vehicle_registry(params_file: Path | None = None) -> ParamRegistry:
    """Registry defaults, then the airframe file, then ``params_file`` if given.

    Raises ``ParamError`` (with a one-line reason) for an unreadable or invalid file.
    """
    params = default_registry()
    params.load(AIRFRAME_PARAMS)
    if params_file is not None:
        params.load(params_file)
    return params


#: Stick travel below this is ignored.
STICK_DEADBAND = 0.05
#: Full stick: horizontal speed (m/s) and yaw rate (rad/s) in Position/Altitude mode.
MANUAL_SPEED = 5.0
MANUAL_YAW_RATE = math.radians(45.0)
#: Largest offboard acceleration setpoint flown, m/s^2 per axis (what the tilt limit allows).
ACCEL_SETPOINT_MAX = 10.0
#: Sticks older than this (s of wall clock, scaled like offboard) count as released.
MANUAL_TIMEOUT_S = 0.5


class Vehicle:
    """The flight stack of one simulated quadcopter (see module docstring)."""

    def __init__(
        self,
        origin: GeoPoint = PX4_SITL_HOME,
        seed: int = 0,
        params: ParamRegistry | None = None,
    ) -> None:
        self.params = params if params is not None else vehicle_registry()
        self.origin = origin
        #: What the MAVLink side left for the vehicle, and what the vehicle has for it.
        self.inbox = VehicleInbox()
        self.outbox = VehicleOutbox()
        self.core = FlightCore(self.params, origin, seed=seed)
        self.battery = Battery()
        self.commander = Commander(self.params, self.outbox.log_messages)
        self.navigator = Navigator(self.params)
        self.land_detector = LandDetector()
        self.missions = MissionStore()
        self.mission = MissionExecutor(self.missions, self.params, say=self.commander.say)
        self.outbox.items_reached = self.mission.reached
        #: The vision approach (mode APPROACH); it needs a camera task (pida-sitl --world).
        self.approach = ApproachMode(self.params)
        #: PX4's follow-me, the same mode on a vehicle without a camera.
        self.follow_me = FollowMe(self.params)
        self.home: GeoPoint | None = None
        self.home_ned = np.zeros(3)
        #: Incremented whenever home changes, so telemetry can re-send HOME_POSITION.
        self.home_version = 0
        self._takeoff_height: float | None = None  # m above home, for a pending takeoff
        self._accel_velocity: np.ndarray | None = None  # integrated acceleration setpoint
        self.failsafes = Failsafes(self.params)
        self._failsafe_action: Action | None = None  # the action now under way, if any
        self._position_failsafe = False
        self._attitude_failure = False
        self.terminated = False
        self._fence_items: object = None
        self._fence = Geofence()
        self._rally_items: object = None
        #: FLIGHT_INFORMATION: this boot's flights so far (one per arming) and when the
        #: current one armed and left the ground (s of simulated time; None: not yet).
        self.flight_count = 0
        self.arming_time_s: float | None = None
        self.takeoff_time_s: float | None = None
        self._sticks_active = False
        self._was_landed = True
        #: Simulated seconds per wall second the process achieves (set by the process):
        #: offboard setpoints arrive at a wall-clock rate, so their timeout scales with it.
        self.time_scale = 1.0
        self._geodetic_of: object = None  # the estimate _geodetic was computed from
        self._geodetic = (origin.lat_deg, origin.lon_deg, origin.alt_amsl_m)

    # -- state the MAVLink layer reports --------------------------------------------------

    @property
    def time_s(self) -> float:
        return self.core.time_s

    @property
    def time_boot_ms(self) -> int:
        return int(self.core.time_s * 1000.0)

    @property
    def estimate(self):
        return self.core.estimate

    @property
    def armed(self) -> bool:
        return self.commander.armed

    @property
    def mode(self) -> FlightMode:
        return self.commander.mode

    @property
    def landed(self) -> bool:
        return self.land_detector.landed

    @property
    def messages(self):
        """Status texts not yet sent: a deque of ``LogMessage`` (severity, text), consumed
        by the MAVLink side."""
        return self.outbox.log_messages

    @property
    def landed_state(self) -> LandedState:
        if self.land_detector.landed:
            return LandedState.ON_GROUND
        if self.navigator.phase is Phase.TAKEOFF:
            return LandedState.TAKEOFF
        if self.navigator.phase.landing:
            return LandedState.LANDING
        return LandedState.IN_AIR

    @property
    def geodetic(self) -> tuple[float, float, float]:
        """Estimated latitude, longitude (deg) and altitude AMSL (m)."""
        est = self.core.estimate
        if est is not self._geodetic_of:
            pos = est.position_ned[0]
            self._geodetic = tuple(float(v) for v in ned_to_geodetic(pos, self.origin))
            self._geodetic_of = est
        return self._geodetic

    @property
    def throttle(self) -> float:
        """Mean rotor thrust command, 0..1."""
        return float(np.mean(self.core.thrust_fraction))

    @property
    def system_status(self) -> SystemStatus:
        """HEARTBEAT.system_status: critical while a failsafe holds, emergency when the
        attitude is lost or the battery is at its emergency level, as PX4 reports them."""
        if self.terminated:
            return SystemStatus.FLIGHT_TERMINATION
        if not self.commander.armed:
            return SystemStatus.STANDBY
        if self._attitude_failure or self.failsafes.battery is BatteryLevel.EMERGENCY:
            return SystemStatus.EMERGENCY
        if self.failsafes.active or self._position_failsafe:
            return SystemStatus.CRITICAL
        return SystemStatus.ACTIVE

    @property
    def geofence(self) -> Geofence:
        """The fence uploaded as mission type 1 (empty if none)."""
        items = self.missions.items(1)
        if items is not self._fence_items:
            self._fence_items = items
            self._fence = Geofence.from_items(items, self.origin)
        return self._fence

    def _note_flight_times(self, landed: bool) -> None:
        """Arming and takeoff times of the flight under way (FLIGHT_INFORMATION)."""
        if not self.commander.armed:
            self.arming_time_s = self.takeoff_time_s = None
            return
        if self.arming_time_s is None:
            self.arming_time_s = self.time_s
            self.flight_count += 1
        if self.takeoff_time_s is None and not landed:
            self.takeoff_time_s = self.time_s

    def _sync_rally_points(self) -> None:
        """Hand the rally plan (mission type 2) to the navigator, in local metres."""
        items = self.missions.items(2)
        if items is self._rally_items:
            return
        self._rally_items = items
        self.navigator.rally_points_ne = [i.local_ne(self.origin) for i in items if i.has_position]

    @property
    def fence_enabled(self) -> bool:
        """A fence is uploaded or a GF_MAX_* distance limit is set."""
        p = self.params
        return bool(self.geofence) or bool(p["GF_MAX_HOR_DIST"]) or bool(p["GF_MAX_VER_DIST"])

    @property
    def fence_breach(self) -> BreachType:
        return self.failsafes.breach

    def health(self) -> Health:
        est = self.core.estimate
        gps = self.core.last_gps
        gps_ok = (
            gps is not None and int(gps.fix_type[0]) >= 3 and int(gps.satellites_visible[0]) >= 6
        )
        return Health(
            gyro=bool(est.attitude_valid[0]),
            accel=bool(est.attitude_valid[0]),
            mag=bool(est.heading_valid[0]),
            baro=bool(est.altitude_valid[0]),
            gps=gps_ok,
            attitude=bool(est.attitude_valid[0] and est.heading_valid[0]),
            position=bool(est.position_valid[0]),
            home=self.home is not None,
            battery=self.battery.remaining > float(self.params["BAT_LOW_THR"]),
        )

    # -- the loops ------------------------------------------------------------------------

    def physics_tick(self) -> None:
        """One physics step (500 Hz), with the PIDA loops and mixer on their ticks."""
        self.core.advance(1)

    def physics_ticks(self, n: int) -> None:
        """``n`` physics ticks in a row (the compiled step takes them at once)."""
        self.core.advance(n)

    def take_inbox(self) -> None:
        """What the MAVLink side received since the last tick: commands (each answered in
        the outbox), ground-station heartbeats, follow-me fixes. The latest offboard and
        manual setpoints are read from the inbox where they are used."""
        inbox = self.inbox
        while inbox.commands:
            self.outbox.acks.append(handle_command(self, inbox.commands.popleft()))
        if inbox.gcs_heartbeats:
            inbox.gcs_heartbeats = 0
            self.gcs_heartbeat()
        while inbox.follow_targets:
            fix = inbox.follow_targets.popleft()
            self.follow_target_fix(fix.lat_deg, fix.lon_deg, fix.alt_amsl_m, fix.velocity_ned,
                                   fix.time_s)  # fmt: skip

    def navigation_tick(self) -> None:
        """The inbox, land detector, home, commander timers, navigator and position loop
        (50 Hz)."""
        self.take_inbox()
        core = self.core
        dt = core.position_dt
        self.battery.update(dt, core.collective_thrust_n)
        est = core.estimate
        pos = est.position_ned[0]
        vel = est.velocity_ned[0]
        if not (self.commander.armed and self.commander.mode is FlightMode.OFFBOARD):
            core.attitude_target = None
        if core.attitude_target is not None:
            # Thrust below hover is the attitude setpoint's way of pushing down.
            below = 1.0 if core.attitude_target.thrust < HOVER_THRUST else 0.0
        else:
            below = float(core.setpoint.position_ned[2] - pos[2])
        landed = self.land_detector.update(
            dt,
            self.commander.armed,
            float(pos[2]),
            (float(vel[0]), float(vel[1]), float(vel[2])),
            core.collective_thrust_n,
            core.weight_n,
            setpoint_below_m=below,
            horizontal_valid=bool(est.position_valid[0]),
        )
        if self.home is None and not self.commander.armed and bool(est.position_valid[0]):
            self._set_home_here()
        nav = self.navigator
        self._sync_rally_points()
        self._note_flight_times(landed)
        if (
            self.commander.armed
            and not landed
            and not bool(est.position_valid[0])
            and self.commander.mode is not FlightMode.LAND
        ):
            # Failsafe, as PX4 without a position estimate: land where it is.
            self.commander.say(Severity.CRITICAL, "Position estimate lost: landing")
            self.commander.set_mode(FlightMode.LAND)
            self._position_failsafe = True
            self._failsafe_action = Action.LAND
            nav.land(pos)
        self._check_failsafes(pos, landed)
        touched_down = landed and not self._was_landed
        self._was_landed = landed
        if not self.commander.armed:
            nav.on_ground(pos, float(est.euler[0, 2]))
        elif landed and (nav.phase.landing or (touched_down and nav.phase is Phase.OFFBOARD)):
            nav.on_ground(pos, float(est.euler[0, 2]))
            self.commander.say(Severity.INFO, "Landing detected")
        elif nav.phase is Phase.GROUND and self.commander.mode is FlightMode.TAKEOFF:
            self._start_takeoff()
        if self.commander.armed and self.commander.mode is FlightMode.OFFBOARD:
            self._follow_offboard(pos)
        if self.commander.armed and self.commander.mode in (FlightMode.POSCTL, FlightMode.ALTCTL):
            self._follow_sticks(pos, float(est.euler[0, 2]))
        if self.commander.armed and self.commander.mode is FlightMode.MISSION and self.home:
            self.mission.update(self.time_s, nav, pos, self.home, self.home_ned, self.origin, self)
        elif self.mission.engaged and self.commander.mode is not FlightMode.MISSION:
            self.mission.pause()  # left AUTO.MISSION other than by a mode command (failsafe)
        if self.commander.armed and self.commander.mode is FlightMode.APPROACH:
            self._follow_approach(pos)
            self._follow_target(pos)
        else:
            if self.approach.active:
                self.approach.stop()
            if self.follow_me.active:
                self.follow_me.stop()
        self.commander.update(dt, landed, taking_off=nav.phase is Phase.TAKEOFF)
        if not self.commander.armed:
            core.motors = Motors.OFF
            return
        if nav.phase is Phase.GROUND:
            core.motors = Motors.IDLE
            return
        core.setpoint = nav.update(dt, pos)
        core.setpoint.horizontal = bool(est.position_valid[0])
        core.motors = Motors.FLYING
        if self.commander.mode is FlightMode.TAKEOFF and nav.takeoff_done:
            self.commander.say(Severity.INFO, "Takeoff complete")
            self.commander.set_mode(FlightMode.HOLD)
        core.step_position()

    # -- failsafes ------------------------------------------------------------------------

    def gcs_heartbeat(self) -> None:
        """A ground station's HEARTBEAT arrived (the data-link failsafe watches these)."""
        self.failsafes.gcs_heartbeat(self.time_s)

    def _check_failsafes(self, pos: np.ndarray, landed: bool) -> None:
        est = self.core.estimate
        armed = self.commander.armed
        if self.fence_enabled:
            breach = check_breach(
                self.geofence,
                pos,
                self.home_ned if self.home is not None else None,
                float(self.params["GF_MAX_HOR_DIST"]),
                float(self.params["GF_MAX_VER_DIST"]),
            )
            if not bool(est.position_valid[0]):
                breach = self.failsafes.breach  # nothing new to judge by
        else:
            breach = BreachType.NONE
        decisions = self.failsafes.update(
            self.time_s,
            armed,
            self.battery.remaining,
            breach,
            self.time_scale,
            rc_lost=self._manual_control_lost(),
            rc_exempt=self._rc_loss_exempt(),
        )
        for decision in decisions:
            self._apply_failsafe(decision, pos)
        roll, pitch = float(est.euler[0, 0]), float(est.euler[0, 1])
        tilted = max(abs(roll), abs(pitch)) > ATTITUDE_FAILURE_TILT
        if armed and not landed and tilted and not self._attitude_failure:
            self.commander.say(Severity.EMERGENCY, "Attitude failure detected")
        self._attitude_failure = armed and (self._attitude_failure or (tilted and not landed))
        if not armed:
            self._failsafe_action = None
            self._position_failsafe = False
        elif bool(est.position_valid[0]) and self.commander.mode is not FlightMode.LAND:
            self._position_failsafe = False

    def _manual_control_lost(self) -> bool:
        """No MANUAL_CONTROL for COM_RC_LOSS_T (wall clock, scaled like offboard's)."""
        m = self.inbox.manual
        timeout = float(self.params["COM_RC_LOSS_T"]) * max(self.time_scale, 1.0)
        return m is None or self.time_s - m.time_s > max(timeout, MANUAL_TIMEOUT_S)

    def _rc_loss_exempt(self) -> bool:
        """The current mode is one COM_RCL_EXCEPT excepts from the RC-loss failsafe."""
        mode = self.commander.mode
        bits = int(self.params["COM_RCL_EXCEPT"])
        return bool(
            (mode is FlightMode.MISSION and bits & 1)
            or (mode in (FlightMode.HOLD, FlightMode.TAKEOFF) and bits & 2)
            or (mode is FlightMode.OFFBOARD and bits & 4)
        )

    def _apply_failsafe(self, decision: Decision, pos: np.ndarray) -> None:
        """Announce ``decision`` and carry out its action, unless a stronger one is under
        way (see ``autopilot.commander.failsafe``)."""
        self.commander.say(decision.severity, decision.text)
        action = decision.action
        if action <= Action.WARN or not self.commander.armed:
            return
        under_way = self._failsafe_action
        if under_way is not None and action <= under_way:
            return
        if action <= _MODE_ACTIONS.get(self.commander.mode, Action.NONE):
            return  # a return or landing already under way does as much
        self._failsafe_action = action
        if action is Action.TERMINATE:
            self.terminate()
        elif action is Action.DISARM:
            self.commander.disarm(landed=True, force=True, why="failsafe")
        else:
            mode = _FAILSAFE_MODES[action]
            if mode is FlightMode.RTL and self.home is None:
                mode = FlightMode.LAND
            if mode is not FlightMode.ALTCTL and not bool(self.core.estimate.position_valid[0]):
                mode = FlightMode.LAND
            self._enter(mode)

    def terminate(self) -> Outcome:
        """Flight termination (PX4): motors off at once, wherever the vehicle is."""
        self.commander.say(Severity.EMERGENCY, "Flight termination")
        self.terminated = True
        return self.commander.disarm(landed=True, force=True, why="flight termination")

    # -- offboard -------------------------------------------------------------------------

    def offboard_setpoint(self, setpoint: OffboardSetpoint) -> None:
        """A SET_POSITION_TARGET_* / SET_ATTITUDE_TARGET arrived (any mode, as PX4)."""
        self.inbox.offboard = setpoint

    @property
    def latest_offboard_setpoint(self) -> OffboardSetpoint | None:
        return self.inbox.offboard

    def offboard_ready(self) -> bool:
        """A setpoint arrived within COM_OF_LOSS_T (scaled to the speed factor)."""
        sp = self.inbox.offboard
        if sp is None:
            return False
        timeout = float(self.params["COM_OF_LOSS_T"]) * max(self.time_scale, 1.0)
        return self.time_s - sp.time_s <= max(timeout, 0.1)

    def _follow_offboard(self, pos: np.ndarray) -> None:
        nav = self.navigator
        if not self.offboard_ready():
            self.core.attitude_target = None
            self._apply_failsafe(self.failsafes.offboard_loss(self.rc_available), pos)
            if self.commander.mode is FlightMode.OFFBOARD:
                # The action was milder than one under way: at least stop following.
                self._enter(FlightMode.HOLD)
            return
        sp = self.inbox.offboard
        if sp.is_attitude:
            self._follow_attitude(sp, pos)
            return
        self.core.attitude_target = None
        velocity = None if sp.velocity is None else self._limit_velocity(sp.velocity)
        if sp.acceleration is not None and velocity is None:
            velocity = self._integrate_acceleration(sp.acceleration)
        else:
            self._accel_velocity = None
        target = sp.position
        if target is not None and not np.isfinite(target).any():
            target = None
        if target is not None and sp.velocity is None:
            velocity = None  # a position with an acceleration alone is flown as a position
        if nav.phase is Phase.GROUND:
            climb = (
                target is not None and math.isfinite(target[2]) and target[2] < pos[2] - 0.3
            ) or (velocity is not None and velocity[2] < -0.1)
            if not climb:
                return
        nav.offboard(pos, target, velocity, sp.yaw)
        if sp.yaw is None and sp.yaw_rate is not None and math.isfinite(sp.yaw_rate):
            step = sp.yaw_rate * self.core.position_dt
            nav.yaw_target = float((nav.setpoint.yaw + step + math.pi) % (2 * math.pi) - math.pi)

    def _integrate_acceleration(self, accel: np.ndarray) -> np.ndarray:
        """Acceleration setpoint (NED, m/s^2) -> the velocity it builds up, within the
        MPC_* speed limits, starting from the estimated velocity."""
        if self._accel_velocity is None:
            self._accel_velocity = np.array(self.core.estimate.velocity_ned[0], dtype=float)
        a = np.clip(np.nan_to_num(accel), -ACCEL_SETPOINT_MAX, ACCEL_SETPOINT_MAX)
        v = self._limit_velocity(self._accel_velocity + a * self.core.position_dt)
        self._accel_velocity = v
        return v

    def _limit_velocity(self, velocity: np.ndarray) -> np.ndarray:
        """An offboard velocity (NED, m/s) within MPC_XY_VEL_MAX horizontally and
        MPC_Z_VEL_MAX_UP / _DN vertically, as PX4 limits it; NaN components stay NaN."""
        v = np.array(velocity, dtype=float)
        v_xy_max = float(self.params["MPC_XY_VEL_MAX"])
        horizontal = v[:2]
        finite = np.isfinite(horizontal)
        speed = float(np.hypot(*np.where(finite, horizontal, 0.0)))
        if speed > v_xy_max:
            v[:2] = np.where(finite, horizontal * (v_xy_max / speed), horizontal)
        up, down = float(self.params["MPC_Z_VEL_MAX_UP"]), float(self.params["MPC_Z_VEL_MAX_DN"])
        if math.isfinite(v[2]):
            v[2] = min(max(v[2], -up), down)
        return v

    def _follow_attitude(self, sp: OffboardSetpoint, pos: np.ndarray) -> None:
        """SET_ATTITUDE_TARGET: the attitude loops fly it; on the ground the vehicle stays
        at idle until the thrust exceeds hover."""
        core, nav = self.core, self.navigator
        thrust = float(sp.thrust)
        if nav.phase is Phase.GROUND:
            if thrust <= HOVER_THRUST:
                core.attitude_target = None
                return
            nav.offboard(pos, pos, None, None)  # airborne; its setpoint is not flown
        target = core.attitude_target
        if sp.body_rates is not None:
            if target is None or target.body_rates is None:
                euler = np.array(core.estimate.euler[0], dtype=float)
            else:
                euler = target.euler
            core.attitude_target = AttitudeTarget(euler, thrust, np.array(sp.body_rates))
        else:
            euler = np.array(sp.attitude, dtype=float)
            if not math.isfinite(euler[2]):
                euler[2] = float(core.estimate.euler[0, 2])
            core.attitude_target = AttitudeTarget(euler, thrust)

    # -- vision approach ------------------------------------------------------------------

    def _take_over(self) -> None:
        """A command flies the vehicle from now on: a failsafe action under way no longer
        stands in the way of others, and a mission under way is paused (resumable)."""
        self._failsafe_action = None
        if self.commander.mode is FlightMode.MISSION:
            self.mission.pause()

    def start_approach(self, safe_distance: float | None = None, n: float | None = None) -> Outcome:
        """Enter APPROACH: fly to ``safe_distance`` (m; PPN_SAFE_DIST if None) from the
        target the camera sees, by PPN with constant ``n`` (PPN_N if None)."""
        if not self.commander.armed or self.navigator.phase is Phase.GROUND or self.landed:
            return self.commander._refuse(Result.DENIED, "Approach denied: not flying")
        if not self.approach.camera:
            return self.commander._refuse(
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

    def _follow_approach(self, pos: np.ndarray) -> None:
        nav = self.navigator
        if nav.phase is Phase.GROUND or not self.approach.active:
            return
        cmd = self.approach.step(
            self.time_s, self.core.position_dt, self.core.estimate, nav.setpoint.position_ned
        )
        for text in cmd.events:
            bad = cmd.state is ApproachState.FAILED or "lost" in text
            self.commander.say(Severity.WARNING if bad else Severity.INFO, text)
        if cmd.state is ApproachState.FAILED:
            self.approach.stop()
            self._enter(FlightMode.HOLD)
            return
        nav.offboard(pos, None, cmd.velocity_ned, cmd.yaw)
        if cmd.yaw_rate is not None:
            step = cmd.yaw_rate * self.core.position_dt
            nav.yaw_target = float((nav.setpoint.yaw + step + math.pi) % (2 * math.pi) - math.pi)

    # -- follow-me ------------------------------------------------------------------------

    def follow_target_fix(
        self, lat: float, lon: float, alt_amsl: float, velocity_ned, time_s: float | None = None
    ) -> None:
        """A FOLLOW_TARGET arrived (at ``time_s``, s; None: now): the target at
        ``lat``/``lon`` (deg), ``alt_amsl`` (m), moving at ``velocity_ned`` (m/s, None if
        unknown)."""
        if not valid_position(lat, lon, alt_amsl):
            return
        ned = geodetic_to_ned(lat, lon, alt_amsl, self.origin)
        vel = None if velocity_ned is None else np.asarray(velocity_ned, float)
        when = self.time_s if time_s is None else time_s
        self.follow_me.target_fix(TargetFix(when, np.asarray(ned, float), vel))

    def start_follow_me(self) -> Outcome:
        """AUTO.FOLLOW_TARGET without a camera: follow FOLLOW_TARGET (see follow_me)."""
        if not self.commander.armed or self.navigator.phase is Phase.GROUND or self.landed:
            return self.commander._refuse(Result.DENIED, "Follow-me denied: not flying")
        outcome = self.commander.check_mode(FlightMode.APPROACH, self.health())
        if not outcome.accepted:
            return outcome
        if self.commander.mode is FlightMode.APPROACH and self.follow_me.active:
            return ACCEPTED
        self._take_over()
        self.follow_me.start()
        self.navigator.hold(self.core.estimate.position_ned[0])
        self.commander.set_mode(FlightMode.APPROACH)
        if self.follow_me.latest is None:
            self.commander.say(Severity.INFO, "Follow-me: waiting for the target (FOLLOW_TARGET)")
        return ACCEPTED

    def _follow_target(self, pos: np.ndarray) -> None:
        if not self.follow_me.active or self.navigator.phase is Phase.GROUND:
            return
        cmd = self.follow_me.step(self.time_s, pos, self.home_ned)
        for text in cmd.events:
            self.commander.say(Severity.WARNING if "lost" in text else Severity.INFO, text)
        if cmd.point_ned is not None:
            limit = min(float(self.params["FLW_TGT_MAX_VEL"]), float(self.params["MPC_XY_VEL_MAX"]))
            self.navigator.goto(
                cmd.point_ned, cmd.yaw, pass_speed=min(cmd.speed, limit), speed=limit
            )

    # -- manual input ---------------------------------------------------------------------

    def manual_input(self, sticks: ManualControlSetpoint) -> None:
        """A MANUAL_CONTROL arrived (PX4 treats it as RC input)."""
        self.inbox.manual = sticks

    @property
    def sticks(self) -> ManualControlSetpoint | None:
        """The latest MANUAL_CONTROL while it arrives, None otherwise."""
        return self._fresh_sticks()

    @property
    def rc_available(self) -> bool:
        """MANUAL_CONTROL is arriving (reported as the RC receiver, as PX4 does)."""
        return self._fresh_sticks() is not None

    def _fresh_sticks(self) -> ManualControlSetpoint | None:
        m = self.inbox.manual
        if m is None or self.time_s - m.time_s > MANUAL_TIMEOUT_S * max(self.time_scale, 1.0):
            return None
        return m

    def _follow_sticks(self, pos: np.ndarray, yaw: float) -> None:
        """Position/Altitude mode: sticks command velocity and yaw rate; centred sticks
        hold where the vehicle is; no sticks at all is the same as centred."""
        nav = self.navigator
        m = self._fresh_sticks()
        if m is None:
            if self._sticks_active and nav.phase is not Phase.GROUND:
                nav.hold(pos)
            self._sticks_active = False
            return

        def stick(v: float) -> float:
            return 0.0 if abs(v) < STICK_DEADBAND else max(-1.0, min(1.0, v))

        fwd, right, turn = stick(m.x), stick(m.y), stick(m.r)
        up = stick(2.0 * m.z - 1.0)
        climb = (
            float(self.params["MPC_Z_VEL_MAX_UP"])
            if up > 0
            else float(self.params["MPC_Z_VEL_MAX_DN"])
        )
        c, s = math.cos(yaw), math.sin(yaw)
        v = np.array(
            [
                MANUAL_SPEED * (c * fwd - s * right),
                MANUAL_SPEED * (s * fwd + c * right),
                -climb * up,
            ]
        )
        if nav.phase is Phase.GROUND and up <= 0.2:
            return  # on the ground until the throttle is raised
        if not (fwd or right or turn or up) and not self._sticks_active:
            return  # centred and nothing moved yet: keep holding
        self._sticks_active = True
        yaw_target = yaw + turn * MANUAL_YAW_RATE * 0.1 if turn else None
        nav.offboard(pos, None, v, yaw_target)

    # -- home -----------------------------------------------------------------------------

    def _set_home_here(self) -> None:
        est = self.core.estimate
        self.home_ned = np.array(est.position_ned[0], dtype=float)
        lat, lon, alt = (float(v) for v in ned_to_geodetic(self.home_ned, self.origin))
        self.home = GeoPoint(lat, lon, alt)
        self.home_version += 1

    def set_home(self, use_current: bool, lat: float, lon: float, alt_amsl: float) -> Outcome:
        if use_current:
            if not bool(self.core.estimate.position_valid[0]):
                return Outcome(Result.DENIED, "Set home denied: no position estimate")
            self._set_home_here()
            return ACCEPTED
        if not valid_position(lat, lon, alt_amsl):
            return Outcome(Result.DENIED, "Set home denied: invalid position")
        self.home = GeoPoint(lat, lon, alt_amsl)
        self.home_ned = geodetic_to_ned(lat, lon, alt_amsl, self.origin)
        self.home_version += 1
        return ACCEPTED

    # -- actions --------------------------------------------------------------------------

    def arm(self, force: bool = False) -> Outcome:
        was_armed = self.commander.armed
        if not (was_armed or force) and self.failsafes.breach and int(self.params["GF_ACTION"]):
            return self.commander._refuse(Result.DENIED, "Arming denied: outside the geofence")
        outcome = self.commander.arm(self.health(), self.land_detector.landed, force)
        if outcome.accepted and not was_armed:
            self.terminated = False
            self._attitude_failure = False
            if bool(self.core.estimate.position_valid[0]):
                self._set_home_here()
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
        self._failsafe_action = None
        self.failsafes.offboard_lost = False
        if mode is FlightMode.TAKEOFF:
            return self.takeoff(None)
        self._enter(mode)
        return ACCEPTED

    def _enter(self, mode: FlightMode) -> None:
        pos = self.core.estimate.position_ned[0]
        flying = self.commander.armed and self.navigator.phase is not Phase.GROUND
        if mode is FlightMode.MISSION:
            self.mission.start()
        elif self.commander.mode is FlightMode.MISSION:
            self.mission.pause()
        self.commander.set_mode(mode)
        if not flying:
            return
        if mode in _HOLD_MODES:
            self.navigator.hold(pos)
        elif mode is FlightMode.LAND:
            self.navigator.land(pos)
        elif mode is FlightMode.RTL:
            nav = self.navigator
            nav.return_to_launch(pos, self.home_ned)
            if nav.rtl_rally_index is not None:
                distance = float(np.hypot(*(nav.rtl_destination_ne - pos[:2])))
                self.commander.say(
                    Severity.INFO,
                    f"RTL: return to rally point {nav.rtl_rally_index + 1}, {distance:.0f} m away",
                )
        elif mode is FlightMode.OFFBOARD:
            self._follow_offboard(pos)

    def takeoff(self, altitude_amsl: float | None) -> Outcome:
        """NAV_TAKEOFF: climb to ``altitude_amsl`` (m), or MIS_TAKEOFF_ALT above home if None.

        Accepted disarmed too (QGC sends takeoff, then arms): the climb starts on arming.
        """
        outcome = self.commander.check_mode(FlightMode.TAKEOFF, self.health())
        if not outcome.accepted:
            return outcome
        home_alt = self.home.alt_amsl_m if self.home is not None else self.origin.alt_amsl_m
        if altitude_amsl is None or not math.isfinite(altitude_amsl):
            height = float(self.params["MIS_TAKEOFF_ALT"])
        else:
            height = altitude_amsl - home_alt
        if height < 1.0:
            return self.commander._refuse(
                Result.DENIED, f"Takeoff denied: altitude {height:.1f} m above home too low"
            )
        self._takeoff_height = height
        self.commander.set_mode(FlightMode.TAKEOFF)
        if self.commander.armed:
            self._start_takeoff()
        return ACCEPTED

    def _start_takeoff(self) -> None:
        height = self._takeoff_height
        if height is None:
            height = float(self.params["MIS_TAKEOFF_ALT"])
        pos = self.core.estimate.position_ned[0]
        self.navigator.takeoff(pos, float(self.home_ned[2]) - height)
        self._takeoff_height = None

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
            return self.commander._refuse(Result.DENIED, "Reposition denied: not flying")
        if _off_the_earth(lat, lon, alt_amsl):
            return self.commander._refuse(Result.DENIED, "Reposition denied: invalid position")
        outcome = self.commander.check_mode(FlightMode.HOLD, self.health())
        if not outcome.accepted:
            return outcome
        pos = self.core.estimate.position_ned[0]
        target = np.array(pos, dtype=float)
        if math.isfinite(lat) and math.isfinite(lon):
            target[:2] = geodetic_to_ned(lat, lon, self.origin.alt_amsl_m, self.origin)[:2]
        if math.isfinite(alt_amsl):
            target[2] = self.origin.alt_amsl_m - alt_amsl
        self.commander.set_mode(FlightMode.HOLD)
        if np.allclose(target, pos):
            self.navigator.hold(pos)
        else:
            self.navigator.goto(target, yaw)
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
        :mod:`autopilot.vehicle.orbit_command` reads them. Centre ``lat``/``lon`` (deg)
        and ``alt_amsl`` (m, AMSL whatever the command's frame, as PX4 reads it); NaN
        keeps the orbit under way's, else here and the current height."""
        if not self.commander.armed or self.navigator.phase is Phase.GROUND or self.landed:
            return self.commander._refuse(Result.DENIED, "Orbit denied: not flying")
        if _off_the_earth(lat, lon, alt_amsl):
            return self.commander._refuse(Result.DENIED, "Orbit denied: invalid position")
        if not known_yaw_behaviour(yaw_behaviour):
            return self.commander._refuse(
                Result.DENIED, f"Orbit denied: yaw behaviour {yaw_behaviour:g} unknown"
            )
        outcome = self.commander.check_mode(FlightMode.ORBIT, self.health())
        if not outcome.accepted:
            return outcome
        nav = self.navigator
        center = down = None
        if math.isfinite(lat) and math.isfinite(lon):
            center = geodetic_to_ned(lat, lon, self.origin.alt_amsl_m, self.origin)[:2]
        if math.isfinite(alt_amsl):
            down = self.origin.alt_amsl_m - alt_amsl
        plan = resolve_orbit(
            self.params,
            nav.orbit_plan if self.commander.mode is FlightMode.ORBIT else None,
            radius,
            speed,
            yaw_behaviour,
            center,
            down,
            heading=float(self.core.estimate.euler[0, 2]),
            default_down=float(nav.setpoint.position_ned[2]),
            here_ne=np.array(self.core.estimate.position_ned[0][:2], dtype=float),
        )
        self._take_over()
        self.commander.set_mode(FlightMode.ORBIT)
        nav.orbit(plan)
        return ACCEPTED

    def change_speed(self, speed: float) -> Outcome:
        """DO_CHANGE_SPEED (ground speed, m/s); -1 or NaN restores MPC_XY_CRUISE."""
        if not math.isfinite(speed) or speed < 0:
            self.navigator.speed_override = None
        else:
            limit = float(self.params["MPC_XY_VEL_MAX"])
            self.navigator.speed_override = min(max(speed, 0.5), limit)
        return ACCEPTED

    def inject_failure(self, unit: int, kind: int, instance: int = 0) -> Outcome:
        """MAV_CMD_INJECT_FAILURE: ``unit`` (FAILURE_UNIT), ``kind`` (FAILURE_TYPE, 0 restores),
        ``instance`` (0: all; motors 1-4 in Eq 7 order: rear, left, front, right).

        Refused unless SYS_FAILURE_EN is 1, as PX4 does. Simulated: gyro and accelerometer
        stuck/garbage/wrong; magnetometer, barometer and GPS off/stuck/garbage/wrong (see
        ``sim.sensor_failures``); motors off; battery off (reads empty) and wrong (reads
        the critical level, BAT_CRIT_THR). Anything else is UNSUPPORTED.
        """
        if int(self.params["SYS_FAILURE_EN"]) != 1:
            return self.commander._refuse(
                Result.DENIED, "Failure injection disabled (SYS_FAILURE_EN=0)"
            )
        unsupported = Outcome(Result.UNSUPPORTED, "failure not simulated")
        if unit in FAILURE_SENSOR_UNITS:
            sensor = FAILURE_SENSOR_UNITS[unit]
            try:
                failure = FailureInjection(FailureType(kind), sensor=sensor)
            except ValueError:
                return unsupported
            if not self.core.inject(failure):
                return unsupported
            what = f"{sensor} {failure.kind.name.lower()}"
        elif unit == FAILURE_UNIT_MOTOR and kind in (FAILURE_OK, FAILURE_OFF):
            if not 0 <= instance <= 4:
                return unsupported
            rotors = tuple(range(4)) if instance == 0 else (instance - 1,)
            self.core.inject(FailureInjection(FailureType(kind), rotors=rotors))
            which = "all motors" if instance == 0 else f"motor {instance}"
            what = f"{which} {'off' if kind == FAILURE_OFF else 'ok'}"
        elif unit == FAILURE_UNIT_BATTERY and kind in (FAILURE_OK, FAILURE_OFF, FailureType.WRONG):
            levels = {FAILURE_OK: None, FAILURE_OFF: 0.0}
            levels[FailureType.WRONG] = float(self.params["BAT_CRIT_THR"])
            self.battery.injected_remaining = levels[kind]
            what = {FAILURE_OK: "battery ok", FAILURE_OFF: "battery empty"}.get(
                kind, "battery at critical level"
            )
        else:
            return unsupported
        self.commander.say(Severity.WARNING, f"Failure injected: {what}")
        return ACCEPTED

    def on_param_changed(self, name: str) -> None:
        """Apply a parameter that a ground station changed."""
        if name.startswith(("PIDA_", "MPC_XY_", "MPC_TILTMAX")):
            self.core.reload_gains()
