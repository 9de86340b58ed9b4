"""One vehicle's flight stack: estimate -> commander -> flight task -> position loop -> PIDA.

``Vehicle`` wires the parts of one quadcopter together and runs them once per navigation
step (``navigation_tick``, 50 Hz), in PX4's order:

1. what the MAVLink side left in the inbox: commands (``command_handler``), follow-me
   fixes, ground-station heartbeats;
2. the vehicle's state: battery, land detector, home, the rally plan, this flight's times;
3. the commander: failsafe decisions and their execution (``autopilot.commander.safety``),
   touchdown, auto-disarm;
4. the flight task of the mode (``autopilot.flight_tasks``): the setpoint to fly;
5. the flight core (``core``): the position loop at this rate, then the compiled closed
   loop of PIDA, mixer, airframe, sensors and estimator (``physics_tick``) until the next.

Its actions (``autopilot.vehicle.actions``: ``arm``, ``set_mode``, ``takeoff``, ...) are
what commands ask for, each answered with an ``Outcome``; what it publishes for the MAVLink
side is ``autopilot.vehicle.topics``. Frames: the estimator's local NED origin is the ``--home``
point the process was started with; the vehicle's home (HOME_POSITION) is set from the
position estimate when it first becomes valid and again at every arming, as PX4 does.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from autopilot.commander.commander import Commander
from autopilot.commander.failsafe import Failsafes
from autopilot.commander.geofence import Geofence, check_breach
from autopilot.commander.home import Home
from autopilot.commander.land_detector import LandDetector
from autopilot.commander.safety import Safety
from autopilot.flight_tasks import FlightTask, TaskContext
from autopilot.flight_tasks.approach import ApproachMode, ApproachTask
from autopilot.flight_tasks.follow_me import FollowMe, FollowMeTask, TargetFix, fix_problem
from autopilot.flight_tasks.hold import HoldTask
from autopilot.flight_tasks.land import LandTask
from autopilot.flight_tasks.manual import ManualTask
from autopilot.flight_tasks.mission import MissionTask
from autopilot.flight_tasks.offboard import OffboardTask
from autopilot.flight_tasks.orbit import OrbitTask
from autopilot.flight_tasks.rtl import RtlTask
from autopilot.flight_tasks.takeoff import TakeoffTask
from autopilot.navigator.mission import MissionExecutor
from autopilot.navigator.navigator import Navigator, Phase
from autopilot.params.airframe import vehicle_registry
from autopilot.params.registry import ParamRegistry
from autopilot.services.mission_store import MissionStore
from autopilot.services.vehicle_link import VehicleInbox, VehicleOutbox
from autopilot.vehicle.actions import VehicleActions
from autopilot.vehicle.autotune import AUTOTUNE_COMMAND, Autotune
from autopilot.vehicle.battery import Battery
from autopilot.vehicle.command_handler import handle_command
from autopilot.vehicle.core import HOVER_THRUST, FlightCore, Motors
from autopilot.vehicle.gimbal_control import GimbalControl
from common.flight_mode import FlightMode
from common.geodesy import PX4_SITL_HOME, GeoPoint, geodetic_to_ned, ned_point_to_geodetic
from common.records import (
    BreachType,
    Health,
    LandedState,
    ManualControlSetpoint,
    MissionResult,
    OffboardSetpoint,
    Severity,
    SystemStatus,
    TrajectorySetpoint,
)
from sim.disturbance import DisturbanceParams

__all__ = ["OffboardSetpoint", "Vehicle", "vehicle_registry"]

#: Sticks older than this (s of wall clock, scaled like offboard) count as released.
MANUAL_TIMEOUT_S = 0.5


class Vehicle(VehicleActions):
    """The flight stack of one simulated quadcopter (see module docstring)."""

    def __init__(
        self,
        origin: GeoPoint = PX4_SITL_HOME,
        seed: int = 0,
        params: ParamRegistry | None = None,
        disturbance: DisturbanceParams | None = None,
    ) -> None:
        """``disturbance``: the world's wind, gusts and disturbance torque (default calm)."""
        self.params = params if params is not None else vehicle_registry()
        self.origin = origin
        #: What the MAVLink side left for the vehicle, and what the vehicle has for it.
        self.inbox = VehicleInbox()
        self.outbox = VehicleOutbox()
        self.core = FlightCore(self.params, origin, seed=seed, disturbance=disturbance)
        #: A gain parameter changed since the last navigation tick.
        self._gains_changed = False
        self.battery = Battery()
        self.commander = Commander(self.params, self.outbox.log_messages)
        self.failsafes = Failsafes(self.params)
        self.safety = Safety(self.commander, self.failsafes, self._enter)
        self.navigator = Navigator(self.params)
        self.land_detector = LandDetector()
        self.home_position = Home(origin)
        self.missions = MissionStore()
        self.mission = MissionExecutor(self.missions, self.params, say=self.commander.say)
        self.outbox.items_reached = self.mission.reached
        #: The vision approach (mode APPROACH); it needs a camera task (pida-sitl --world).
        self.approach = ApproachMode(self.params)
        #: PX4's follow-me, the same mode on a vehicle without a camera.
        self.follow_me = FollowMe(self.params)
        #: The camera's gimbal manager (``autopilot.vehicle.gimbal_control``); None for a
        #: vehicle without a camera (the host gives one to a vehicle in a world).
        self.gimbal: GimbalControl | None = None
        self._fence_items: object = None
        self._fence = Geofence()
        self._rally_items: object = None
        #: FLIGHT_INFORMATION: this boot's flights so far (one per arming) and when the
        #: current one armed and left the ground (s of simulated time; None: not yet).
        self.flight_count = 0
        self.arming_time_s: float | None = None
        self.takeoff_time_s: float | None = None
        self._was_landed = True
        #: Simulated seconds per wall second the process achieves (set by the process):
        #: offboard setpoints arrive at a wall-clock rate, so their timeout scales with it.
        self.time_scale = 1.0
        #: Writes the parameters to the vehicle's file (set by the process that has one).
        self.save_params: Callable[[], None] = lambda: None
        #: The in-flight autotune (MAV_CMD_DO_AUTOTUNE_ENABLE).
        self.autotune = Autotune(self)
        self._geodetic_of: object = None  # the estimate _geodetic was computed from
        self._geodetic = (origin.lat_deg, origin.lon_deg, origin.alt_amsl_m)
        self._build_tasks()

    def _build_tasks(self) -> None:
        """One flight task per mode (``autopilot.flight_tasks``)."""
        ctx = TaskContext(
            navigator=self.navigator,
            params=self.params,
            say=self.commander.say,
            origin=self.origin,
            now=lambda: self.time_s,
            home=lambda: (self.home, self.home_ned),
            time_scale=lambda: self.time_scale,
            position_dt=self.core.position_dt,
        )
        hold = HoldTask(ctx)
        manual = ManualTask(ctx, self._fresh_sticks)
        self.hold_task, self.takeoff_task, self.orbit_task = hold, TakeoffTask(ctx), OrbitTask(ctx)
        self.offboard_task = OffboardTask(
            ctx, lambda: self.inbox.offboard if self.offboard_ready() else None, HOVER_THRUST
        )
        follow = FollowMeTask(ctx, self.follow_me)
        approach = ApproachTask(ctx, self.approach, self._enter)
        self.tasks: dict[FlightMode, FlightTask] = {
            FlightMode.HOLD: hold,
            FlightMode.POSCTL: manual,
            FlightMode.ALTCTL: manual,
            FlightMode.TAKEOFF: self.takeoff_task,
            FlightMode.LAND: LandTask(ctx),
            FlightMode.RTL: RtlTask(ctx),
            FlightMode.ORBIT: self.orbit_task,
            FlightMode.MISSION: MissionTask(ctx, self.mission, self),
            FlightMode.OFFBOARD: self.offboard_task,
        }
        self._approach_tasks = {True: approach, False: follow}

    def task(self, mode: FlightMode) -> FlightTask:
        """The flight task of ``mode`` (Hold for modes this vehicle cannot fly)."""
        if mode is FlightMode.APPROACH:
            return self._approach_tasks[self.approach.camera]
        return self.tasks.get(mode, self.hold_task)

    # -- state ----------------------------------------------------------------------------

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
    def home(self) -> GeoPoint | None:
        return self.home_position.point

    @property
    def home_ned(self) -> np.ndarray:
        return self.home_position.ned

    @property
    def home_version(self) -> int:
        return self.home_position.version

    @property
    def terminated(self) -> bool:
        return self.safety.terminated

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
            n, e, d = est.position_ned[0].tolist()
            self._geodetic = ned_point_to_geodetic(n, e, d, self.origin)
            self._geodetic_of = est
        return self._geodetic

    @property
    def system_status(self) -> SystemStatus:
        """HEARTBEAT.system_status (``autopilot.commander.safety``)."""
        return self.safety.system_status

    @property
    def geofence(self) -> Geofence:
        """The fence uploaded as mission type 1 (empty if none)."""
        items = self.missions.items(1)
        if items is not self._fence_items:
            self._fence_items = items
            self._fence = Geofence.from_items(items, self.origin)
        return self._fence

    @property
    def fence_enabled(self) -> bool:
        """A fence is uploaded or a GF_MAX_* distance limit is set."""
        p = self.params
        return bool(self.geofence) or bool(p["GF_MAX_HOR_DIST"]) or bool(p["GF_MAX_VER_DIST"])

    @property
    def mission_result(self) -> MissionResult:
        """The mission's state now (``mission_result``)."""
        m = self.mission
        m.has_mission()  # bring the state up to date with the store
        return MissionResult(m.current, m.total, int(m.state), self.mode is FlightMode.MISSION)

    @property
    def fence_breach(self) -> BreachType:
        return self.failsafes.breach

    def health(self) -> Health:
        est = self.core.estimate
        gps = self.core.last_gps  # the same record until the next fix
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

    @property
    def armable(self) -> bool:
        """``health()`` reports no failure (the same checks, without the record) and no
        flight termination is latched."""
        if self.safety.terminated:
            return False
        est = self.core.estimate
        if not (
            est.attitude_valid[0]
            and est.heading_valid[0]
            and est.altitude_valid[0]
            and est.position_valid[0]
        ):
            return False
        gps = self.core.last_gps
        if gps is None or int(gps.fix_type[0]) < 3 or int(gps.satellites_visible[0]) < 6:
            return False
        return self.home is not None and self.battery.remaining > float(self.params["BAT_LOW_THR"])

    # -- the loops ------------------------------------------------------------------------

    def physics_tick(self) -> None:
        """One physics step (500 Hz), with the PIDA loops and mixer on their ticks."""
        self.core.advance(1)

    def physics_ticks(self, n: int) -> None:
        """``n`` physics ticks in a row (the compiled step takes them at once)."""
        self.core.advance(n)

    def navigation_tick(self) -> None:
        """One navigation step (50 Hz), in the order of the module docstring."""
        if self._gains_changed:
            self._gains_changed = False
            self.core.reload_gains()
        self.take_inbox()
        landed = self._update_state()
        self._run_commander(landed)
        self.autotune.tick()
        core = self.core
        out = None
        if self.commander.armed:
            out = self.task(self.commander.mode).update(core.estimate, core.position_dt)
        self.commander.update(
            core.position_dt, landed, taking_off=self.navigator.phase is Phase.TAKEOFF
        )
        self._fly(out)
        if self.gimbal is not None:
            self._step_gimbal()

    def _step_gimbal(self) -> None:
        """The gimbal over this navigation step, on the airframe's true attitude; a
        mission's region of interest points it while the mission flies."""
        gimbal, state = self.gimbal, self.core.state
        if self.approach.approach is None and gimbal.approach_pitch_rad is not None:
            gimbal.follow_line_of_sight(None)  # the approach ended
        if self.commander.mode is FlightMode.MISSION and self.mission.roi_ned is not None:
            gimbal.set_roi(self.mission.roi_ned)
        elif gimbal.roi_from_mission:
            gimbal.set_roi(None)
        gimbal.roi_from_mission = (
            self.commander.mode is FlightMode.MISSION and self.mission.roi_ned is not None
        )
        gimbal.step(self.core.position_dt, self.time_s, state.position[0], state.quaternion[0])

    def take_inbox(self) -> None:
        """What the MAVLink side received since the last tick: commands (each answered in
        the outbox), ground-station heartbeats, follow-me fixes. The latest offboard and
        manual setpoints are read from the inbox where they are used."""
        inbox = self.inbox
        while inbox.commands:
            cmd = inbox.commands.popleft()
            if cmd.command != AUTOTUNE_COMMAND:
                self.autotune.operator_command()
            self.outbox.acks.append(handle_command(self, cmd))
        if inbox.gcs_heartbeats:
            inbox.gcs_heartbeats = 0
            self.gcs_heartbeat()
        while inbox.follow_targets:
            fix = inbox.follow_targets.popleft()
            self.follow_target_fix(fix.lat_deg, fix.lon_deg, fix.alt_amsl_m, fix.velocity_ned,
                                   fix.time_s)  # fmt: skip
        while inbox.gimbal_setpoints:
            setpoint = inbox.gimbal_setpoints.popleft()
            if self.gimbal is not None:
                self.gimbal.take_setpoint(setpoint)

    def _update_state(self) -> bool:
        """Battery, land detector, home, the rally plan and the flight's times; whether the
        vehicle is landed."""
        core = self.core
        dt = core.position_dt
        self.battery.update(dt, core.collective_thrust_n)
        est = core.estimate
        pos, vel = est.position_ned[0], est.velocity_ned[0]
        target = core.attitude_target if self.mode is FlightMode.OFFBOARD else None
        if target is not None:
            # Thrust below hover is the attitude setpoint's way of pushing down.
            below = 1.0 if target.thrust < HOVER_THRUST else 0.0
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
            self.home_position.set_here(pos)
        self._sync_rally_points()
        self._note_flight_times(landed)
        return landed

    def _run_commander(self, landed: bool) -> None:
        """Failsafes and their execution, touchdown and the start of a takeoff; the modes'
        engagements that end with leaving the mode."""
        est = self.core.estimate
        position_valid = bool(est.position_valid[0])
        self.safety.check_position(landed, position_valid)
        self._check_failsafes(landed)
        self.safety.check_attitude(est.euler[0], landed)
        self.safety.settle(position_valid)
        touched_down = landed and not self._was_landed
        self._was_landed = landed
        nav, pos, yaw = self.navigator, est.position_ned[0], float(est.euler[0, 2])
        if not self.commander.armed:
            nav.on_ground(pos, yaw)
        elif landed and (nav.phase.landing or (touched_down and nav.phase is Phase.OFFBOARD)):
            nav.on_ground(pos, yaw)
            self.commander.say(Severity.INFO, "Landing detected")
        offboard = self.commander.armed and self.commander.mode is FlightMode.OFFBOARD
        if offboard and not self.offboard_ready():
            self._offboard_lost()
        elif not offboard:
            self.offboard_task.stop()
        if self.mission.engaged and self.commander.mode is not FlightMode.MISSION:
            self.mission.pause()  # left AUTO.MISSION other than by a mode command (failsafe)
        if not (self.commander.armed and self.commander.mode is FlightMode.APPROACH):
            if self.approach.active:
                self.approach.stop()
            if self.follow_me.active:
                self.follow_me.stop()

    def _fly(self, out) -> None:
        """The rotors' state and the setpoint the core flies."""
        core = self.core
        core.attitude_target = None if isinstance(out, TrajectorySetpoint) else out
        if not self.commander.armed:
            core.motors = Motors.OFF
            return
        if self.navigator.phase is Phase.GROUND:
            core.motors = Motors.IDLE
            return
        core.setpoint = self.navigator.setpoint
        core.setpoint.horizontal = bool(core.estimate.position_valid[0])
        core.motors = Motors.FLYING
        if self.commander.mode is FlightMode.TAKEOFF and self.takeoff_task.done:
            self.commander.say(Severity.INFO, "Takeoff complete")
            self.commander.set_mode(FlightMode.HOLD)
        core.step_position()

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

    # -- failsafes ------------------------------------------------------------------------

    def gcs_heartbeat(self) -> None:
        """A ground station's HEARTBEAT arrived (the data-link failsafe watches these)."""
        self.failsafes.gcs_heartbeat(self.time_s)

    def _check_failsafes(self, landed: bool) -> None:
        est = self.core.estimate
        pos = est.position_ned[0]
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
            self.commander.armed,
            self.battery.remaining,
            breach,
            self.time_scale,
            rc_lost=self._manual_control_lost(),
            rc_exempt=self._rc_loss_exempt(),
        )
        for decision in decisions:
            self._apply_failsafe(decision)

    def _apply_failsafe(self, decision) -> None:
        position_valid = bool(self.core.estimate.position_valid[0])
        self.safety.apply(decision, position_valid, self.home is not None)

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

    def _offboard_lost(self) -> None:
        """The offboard setpoints stopped: COM_OBL_RC_ACT, and at least stop following."""
        self.offboard_task.stop()
        self._apply_failsafe(self.failsafes.offboard_loss(self.rc_available))
        if self.commander.mode is FlightMode.OFFBOARD:
            # The action was milder than one under way: at least stop following.
            self._enter(FlightMode.HOLD)

    # -- inputs from the wire ---------------------------------------------------------------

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

    def follow_target_fix(
        self, lat: float, lon: float, alt_amsl: float, velocity_ned, time_s: float | None = None
    ) -> None:
        """A FOLLOW_TARGET arrived (at ``time_s``, s; None: now): the target at
        ``lat``/``lon`` (deg), ``alt_amsl`` (m), moving at ``velocity_ned`` (m/s, None if
        unknown). An invalid one is ignored (``follow_me.fix_problem``) and announced, at
        most every ``follow_me.REJECT_NOTICE_S``."""
        when = self.time_s if time_s is None else time_s
        problem = fix_problem(lat, lon, alt_amsl, velocity_ned)
        if problem is not None:
            if self.follow_me.reject(when):
                self.commander.say(Severity.WARNING, f"Follow-me: target fix ignored, {problem}")
            return
        ned = geodetic_to_ned(lat, lon, alt_amsl, self.origin)
        vel = None if velocity_ned is None else np.asarray(velocity_ned, float)
        self.follow_me.target_fix(TargetFix(when, np.asarray(ned, float), vel))

    def on_param_changed(self, name: str) -> None:
        """Apply a parameter that a ground station changed (gains at the next navigation
        tick, once for all changes since the last: as PX4's loops take a parameter update
        once per iteration, and a flood of sets costs one reload a tick)."""
        if name.startswith(("PIDA_", "MPC_XY_", "MPC_TILTMAX")):
            self._gains_changed = True
