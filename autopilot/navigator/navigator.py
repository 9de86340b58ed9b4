"""Navigator: turns what the vehicle is doing into a position setpoint, 50 times a second.

One ``Phase`` at a time: on the ground, taking off, holding a point (Hold, Position, the
end of a goto), landing, the three legs of a return (climb, fly to home or the closest rally
point, land), offboard,
and an orbit (DO_ORBIT: out to the circle, then round it; see :class:`OrbitPlan`). The
setpoint does not jump to the target: it moves towards it at PX4's speed limits
(``MPC_XY_CRUISE`` or the speed of the last DO_CHANGE_SPEED horizontally,
``MPC_Z_VEL_MAX_UP`` / ``MPC_Z_V_AUTO_DN`` vertically, ``MPC_LAND_SPEED`` near the
ground), on a leash so it never runs far ahead of the vehicle, and it carries its own
velocity as a feed-forward for the horizontal cascade.

Everything is local NED about the estimator's origin, SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum, IntEnum

import numpy as np

from autopilot.params.registry import ParamRegistry
from common.records import TrajectorySetpoint

#: How far the moving setpoint may lead the estimate, m (horizontal, vertical).
LEASH_XY_M = 4.0
LEASH_Z_M = 1.5
#: An offboard position with a velocity is tracked directly (the velocity its
#: feed-forward) once the moving setpoint is this close to it horizontally, m; further
#: away the setpoint moves to it as to a position alone, so a distant first setpoint is
#: not one step of the whole distance.
TRACK_XY_M = 2.0
#: Distance at which a leg counts as reached, m (horizontal, vertical).
REACHED_XY_M = 1.0
REACHED_Z_M = 0.3
#: Deceleration of the moving setpoint as it nears the target, m/s^2.
ACCEL_XY = 2.0
ACCEL_Z = 1.0
#: Fastest heading change of the setpoint, rad/s.
YAW_RATE = np.radians(45.0)
#: Below this height above home a landing slows to MPC_LAND_SPEED, m.
LAND_SLOW_HEIGHT_M = 10.0


class Phase(Enum):
    GROUND = "ground"
    TAKEOFF = "takeoff"
    HOLD = "hold"
    LAND = "land"
    RTL_CLIMB = "rtl climb"
    RTL_RETURN = "rtl return"
    RTL_LAND = "rtl land"
    OFFBOARD = "offboard"
    ORBIT = "orbit"

    @property
    def landing(self) -> bool:
        return self in (Phase.LAND, Phase.RTL_LAND)


class OrbitYaw(IntEnum):
    """MAVLink's ORBIT_YAW_BEHAVIOUR: where the nose points while orbiting."""

    FRONT_TO_CENTER = 0
    INITIAL_HEADING = 1
    UNCONTROLLED = 2
    FRONT_TANGENT = 3
    RC_CONTROLLED = 4  # no sticks here: as UNCONTROLLED


@dataclass(frozen=True)
class OrbitPlan:
    """A circle to fly round: ``center_ne`` (m, local north/east), ``radius`` (m, > 0),
    ``speed`` (m/s along the circle; positive clockwise seen from above, as MAVLink's
    DO_ORBIT), ``down`` (m, local NED height of the circle), nose per ``yaw``, and the
    heading (rad) to keep for ``OrbitYaw.INITIAL_HEADING``."""

    center_ne: np.ndarray
    radius: float
    speed: float
    down: float
    yaw: OrbitYaw = OrbitYaw.FRONT_TO_CENTER
    initial_heading: float = 0.0


class Navigator:
    """Phase and moving setpoint of one vehicle (see module docstring)."""

    def __init__(self, params: ParamRegistry) -> None:
        self.params = params
        self.phase = Phase.GROUND
        self.target = np.zeros(3)
        self.setpoint = TrajectorySetpoint(np.zeros(3), 0.0)
        self.home_ned = np.zeros(3)
        #: Horizontal speed of DO_CHANGE_SPEED, m/s; None = MPC_XY_CRUISE.
        self.speed_override: float | None = None
        #: Horizontal speed of the current goto alone (follow-me's), m/s; None: as above.
        self.leg_speed: float | None = None
        #: Heading to turn to (rad), None when there is none.
        self.yaw_target: float | None = None
        #: Offboard velocity setpoint (NED, m/s), None for position setpoints.
        self.offboard_velocity: np.ndarray | None = None
        #: The offboard setpoint has a position and a velocity: track the one with the
        #: other as its feed-forward.
        self.offboard_tracking = False
        #: Horizontal speed (m/s) to keep on reaching the target: a mission waypoint that
        #: is flown through rather than stopped at.
        self.pass_speed = 0.0
        #: The orbit being flown (Phase.ORBIT); its angle on the circle (rad from north,
        #: None while still flying out to it) and the speed reached along it (m/s).
        self.orbit_plan: OrbitPlan | None = None
        self.orbit_angle: float | None = None
        self._orbit_speed = 0.0
        #: Rally points (local north/east, m): safe points a return may land at instead of
        #: home, as RTL_TYPE says (see :meth:`return_destination`).
        self.rally_points_ne: list[np.ndarray] = []
        #: Where the return under way lands (north/east, m) and which rally point that is
        #: (None: home).
        self.rtl_destination_ne = np.zeros(2)
        self.rtl_rally_index: int | None = None

    # -- starting phases ------------------------------------------------------------------

    def _start(self, phase: Phase, position: np.ndarray, target: np.ndarray) -> None:
        if self.phase is Phase.GROUND:
            self.setpoint.position_ned = np.array(position, dtype=float)
        self.phase = phase
        self.target = np.array(target, dtype=float)
        self.pass_speed = 0.0
        self.leg_speed = None

    def on_ground(self, position: np.ndarray, yaw: float) -> None:
        self.phase = Phase.GROUND
        self.yaw_target = None
        self.setpoint = TrajectorySetpoint(np.array(position, dtype=float), yaw)
        self.target = self.setpoint.position_ned.copy()

    def takeoff(self, position: np.ndarray, down_target: float) -> None:
        self._start(Phase.TAKEOFF, position, [position[0], position[1], down_target])

    def hold(self, position: np.ndarray) -> None:
        """Stop and hold here (Hold, Position and Altitude modes)."""
        self._start(Phase.HOLD, position, position)
        self.setpoint.position_ned = np.array(position, dtype=float)

    def goto(
        self,
        target: np.ndarray,
        yaw: float | None = None,
        pass_speed: float = 0.0,
        speed: float | None = None,
    ) -> None:
        """Fly to ``target`` (NED, m) and hold there; ``pass_speed`` (m/s) is the speed to
        arrive with when another target follows at once (0: stop there); ``speed`` (m/s)
        the horizontal speed of this leg (None: DO_CHANGE_SPEED's or MPC_XY_CRUISE)."""
        self._start(Phase.HOLD, self.setpoint.position_ned, target)
        self.pass_speed = max(float(pass_speed), 0.0)
        self.leg_speed = None if speed is None else max(float(speed), 0.1)
        if yaw is not None and np.isfinite(yaw):
            self.yaw_target = float(yaw)

    def orbit(self, plan: OrbitPlan) -> None:
        """Fly out to the nearest point of ``plan``'s circle at its height (at the usual
        limits), then round it, speeding up to ``plan.speed`` at ACCEL_XY."""
        start = self.setpoint.position_ned
        out = np.asarray(start[:2], float) - plan.center_ne
        dist = float(np.hypot(out[0], out[1]))
        unit = out / dist if dist > 1e-6 else np.array([1.0, 0.0])
        entry = plan.center_ne + plan.radius * unit
        self._start(Phase.ORBIT, start, [entry[0], entry[1], plan.down])
        self.orbit_plan = plan
        self.orbit_angle = None
        self._orbit_speed = 0.0

    def land(self, position: np.ndarray) -> None:
        self._start(Phase.LAND, position, position)
        self.setpoint.position_ned = np.array(position, dtype=float)

    def return_destination(self, position: np.ndarray) -> tuple[np.ndarray, int | None]:
        """Where a return from ``position`` lands (north/east, m) and the rally point's
        index (None: home), by RTL_TYPE as PX4's multicopter: 0 and 3 the closest of home
        and the rally points, 1 the closest rally point (home if there is none); the
        mission-path types (2, 4, 5, 6) are not modelled and return home directly."""
        home = self.home_ned[:2]
        rtl_type = int(self.params["RTL_TYPE"])
        if rtl_type not in (0, 1, 3) or not self.rally_points_ne:
            return np.array(home, dtype=float), None
        here = np.asarray(position[:2], dtype=float)
        distances = [float(np.hypot(*(p - here))) for p in self.rally_points_ne]
        index = int(np.argmin(distances))
        if rtl_type != 1 and float(np.hypot(*(home - here))) <= distances[index]:
            return np.array(home, dtype=float), None
        return np.array(self.rally_points_ne[index], dtype=float), index

    def return_to_launch(self, position: np.ndarray, home_ned: np.ndarray) -> None:
        """RTL: climb to RTL_RETURN_ALT above home if lower, fly to the destination
        :meth:`return_destination` picks, land there."""
        self.home_ned = np.array(home_ned, dtype=float)
        self.rtl_destination_ne, self.rtl_rally_index = self.return_destination(position)
        climb_down = self.home_ned[2] - float(self.params["RTL_RETURN_ALT"])
        if position[2] > climb_down:
            self._start(Phase.RTL_CLIMB, position, [position[0], position[1], climb_down])
        else:
            self._start(Phase.RTL_RETURN, position, [*self.rtl_destination_ne, position[2]])
        self.setpoint.position_ned = np.array(position, dtype=float)

    def offboard(
        self,
        position: np.ndarray,
        target: np.ndarray | None,
        velocity: np.ndarray | None,
        yaw: float | None,
    ) -> None:
        """Follow an offboard setpoint: a position (moved to at the usual limits), or a
        velocity (NED, m/s; the setpoint position integrates it), or both (the position
        tracked with the velocity as its feed-forward, as PX4's position controller takes
        them). NaN components of ``target`` keep the current setpoint there."""
        if self.phase is not Phase.OFFBOARD:
            self._start(Phase.OFFBOARD, position, position)
            self.setpoint.position_ned = np.array(position, dtype=float)
            self.target = np.array(position, dtype=float)
        self.offboard_velocity = None if velocity is None else np.nan_to_num(velocity)
        self.offboard_tracking = target is not None and velocity is not None
        if target is not None:
            self.target = np.where(np.isfinite(target), target, self.target)
        elif self.offboard_velocity is not None:
            self.target = self.setpoint.position_ned.copy()
        if yaw is not None and np.isfinite(yaw):
            self.yaw_target = float(yaw)

    # -- stepping -------------------------------------------------------------------------

    @property
    def cruise_speed(self) -> float:
        if self.leg_speed is not None:
            return self.leg_speed
        if self.speed_override is not None:
            return self.speed_override
        return float(self.params["MPC_XY_CRUISE"])

    def update(self, dt: float, position: np.ndarray) -> TrajectorySetpoint:
        """Advance the phase and the moving setpoint; ``position`` is the estimate (NED, m)."""
        if self.phase is Phase.GROUND:
            return self.setpoint
        self.setpoint.accel_ne = None
        if self.phase.landing:
            self.target[2] = position[2] + LEASH_Z_M
        if self.phase is Phase.OFFBOARD and self.offboard_velocity is not None:
            if self.offboard_tracking:
                self._follow_track(dt, position)
            else:
                self._follow_velocity(dt, position)
            self._turn(dt)
            return self.setpoint
        if self.phase is Phase.ORBIT:
            self._follow_orbit(dt, position)
            self._turn(dt)
            return self.setpoint
        self._move_setpoint(dt, position)
        self._turn(dt)
        self._advance_phase(position)
        return self.setpoint

    def _turn(self, dt: float) -> None:
        """Yaw towards ``yaw_target`` at no more than YAW_RATE (PX4's MPC_YAWRAUTO_MAX)."""
        if self.yaw_target is None:
            return
        err = (self.yaw_target - self.setpoint.yaw + np.pi) % (2 * np.pi) - np.pi
        step = float(min(max(err, -YAW_RATE * dt), YAW_RATE * dt))
        self.setpoint.yaw = float((self.setpoint.yaw + step + np.pi) % (2 * np.pi) - np.pi)
        if abs(err) <= YAW_RATE * dt:
            self.yaw_target = None

    def _move_setpoint(self, dt: float, position: np.ndarray) -> None:
        sp = self.setpoint.position_ned
        # Horizontal: towards the target at cruise speed, speeding up and braking at
        # ACCEL_XY, not beyond the leash. North and east as floats: numpy's per-call
        # overhead would be most of the cost.
        s_n, s_e = float(sp[0]), float(sp[1])
        d_n, d_e = float(self.target[0]) - s_n, float(self.target[1]) - s_e
        dist = float(np.hypot(d_n, d_e))
        speed = _braking_speed(self.cruise_speed, dist, ACCEL_XY, self.pass_speed)
        w_n, w_e = (d_n / dist * speed, d_e / dist * speed) if dist > 1e-9 else (0.0, 0.0)
        v_prev = self.setpoint.velocity_ne
        p_n, p_e = float(v_prev[0]), float(v_prev[1])
        dv_n, dv_e = w_n - p_n, w_e - p_e
        dv_norm = float(np.hypot(dv_n, dv_e))
        if dv_norm > ACCEL_XY * dt:
            k = ACCEL_XY * dt / dv_norm
            dv_n, dv_e = dv_n * k, dv_e * k
        v_n, v_e = p_n + dv_n, p_e + dv_e
        m_n, m_e = v_n * dt, v_e * dt
        if float(np.hypot(m_n, m_e)) >= dist:
            # At the target: stop, unless passing through (the next target follows).
            m_n, m_e = d_n, d_e
            if not self.pass_speed > 0:
                v_n, v_e = 0.0, 0.0
        lead = np.hypot((s_n + m_n) - float(position[0]), (s_e + m_e) - float(position[1]))
        if float(lead) > LEASH_XY_M:
            m_n, m_e, v_n, v_e = 0.0, 0.0, 0.0, 0.0
        sp[0] = s_n + m_n
        sp[1] = s_e + m_e
        self.setpoint.velocity_ne = np.array([v_n, v_e])
        self._move_vertical(dt, position)

    def _move_vertical(self, dt: float, position: np.ndarray) -> None:
        """The setpoint's height towards the target's: a velocity that ramps up and brakes
        at ACCEL_Z, so that the thrust feed-forward of its acceleration stays small and
        smooth."""
        p = self.params
        sp = self.setpoint.position_ned
        d_z = self.target[2] - sp[2]
        if d_z < 0:
            takeoff = self.phase is Phase.TAKEOFF
            v_max = float(p["MPC_TKO_SPEED"] if takeoff else p["MPC_Z_VEL_MAX_UP"])
        else:
            height = self.home_ned[2] - position[2]
            slow = self.phase.landing and height < LAND_SLOW_HEIGHT_M
            v_max = float(p["MPC_LAND_SPEED"] if slow else p["MPC_Z_V_AUTO_DN"])
        v_want = float(np.sign(d_z)) * _braking_speed(v_max, abs(d_z), ACCEL_Z)
        vz_prev = self.setpoint.velocity_down
        vz = float(min(max(v_want, vz_prev - ACCEL_Z * dt), vz_prev + ACCEL_Z * dt))
        step_z = vz * dt
        if abs(step_z) >= abs(d_z):
            step_z, vz, vz_prev = d_z, 0.0, 0.0
        lead_after = abs(sp[2] + step_z - position[2])
        if lead_after > LEASH_Z_M and lead_after > abs(sp[2] - position[2]):
            step_z, vz, vz_prev = 0.0, 0.0, 0.0
        sp[2] += step_z
        self.setpoint.velocity_down = vz
        self.setpoint.accel_down = (vz - vz_prev) / dt

    def _follow_orbit(self, dt: float, position: np.ndarray) -> None:
        """Out to the circle as a goto, then round it: the setpoint moves along the circle
        at the speed reached so far (its velocity and centripetal acceleration the
        feed-forwards), not while it leads
        the vehicle by more than the leash; the height goes on towards the circle's."""
        plan = self.orbit_plan
        sp = self.setpoint.position_ned
        if self.orbit_angle is None:
            self._move_setpoint(dt, position)
            if float(np.hypot(sp[0] - self.target[0], sp[1] - self.target[1])) < 1e-6:
                self.orbit_angle = math.atan2(sp[1] - plan.center_ne[1], sp[0] - plan.center_ne[0])
        else:
            step = ACCEL_XY * dt
            self._orbit_speed += min(max(plan.speed - self._orbit_speed, -step), step)
            lead = float(np.hypot(sp[0] - position[0], sp[1] - position[1]))
            speed = self._orbit_speed if lead <= LEASH_XY_M else 0.0
            self.orbit_angle += speed / plan.radius * dt
            c, s = math.cos(self.orbit_angle), math.sin(self.orbit_angle)
            sp[0] = plan.center_ne[0] + plan.radius * c
            sp[1] = plan.center_ne[1] + plan.radius * s
            self.setpoint.velocity_ne = np.array([-s * speed, c * speed])
            # Centripetal, towards the centre: without it the vehicle drifts outwards.
            inward = speed * speed / plan.radius
            self.setpoint.accel_ne = np.array([-c * inward, -s * inward])
            self.target[:2] = sp[:2]
            self._move_vertical(dt, position)
        self.yaw_target = self._orbit_heading(plan, position)

    def _orbit_heading(self, plan: OrbitPlan, position: np.ndarray) -> float | None:
        """The heading ``plan.yaw`` asks for, seen from the vehicle's ``position``."""
        to_center = plan.center_ne - np.asarray(position[:2], float)
        if plan.yaw is OrbitYaw.FRONT_TO_CENTER:
            if float(np.hypot(*to_center)) < 0.5:
                return self.yaw_target
            return math.atan2(to_center[1], to_center[0])
        if plan.yaw is OrbitYaw.INITIAL_HEADING:
            return plan.initial_heading
        if plan.yaw is OrbitYaw.FRONT_TANGENT and self.orbit_angle is not None:
            # Clockwise (speed > 0) the tangent is the radius turned 90 deg right.
            sign = 1.0 if plan.speed >= 0 else -1.0
            return math.atan2(-sign * to_center[0], sign * to_center[1])
        return self.yaw_target

    def _follow_velocity(self, dt: float, position: np.ndarray) -> None:
        """Offboard velocity: the setpoint moves at the commanded velocity (reached at
        ACCEL_XY horizontally), on the leash."""
        v = np.array(self.offboard_velocity, dtype=float)
        v_prev = self.setpoint.velocity_ne
        dv = v[:2] - v_prev
        dv_norm = float(np.hypot(*dv))
        if dv_norm > ACCEL_XY * dt:
            v[:2] = v_prev + dv * (ACCEL_XY * dt / dv_norm)
        sp = self.setpoint.position_ned
        step = v * dt
        new = sp + step
        if float(np.hypot(*(new[:2] - position[:2]))) > LEASH_XY_M:
            step[:2] = 0.0
        if abs(new[2] - position[2]) > LEASH_Z_M and abs(new[2] - position[2]) > abs(
            sp[2] - position[2]
        ):
            step[2] = 0.0
        sp += step
        self.target = sp.copy()
        if step[0] or step[1]:
            # The velocity's change is the acceleration feed-forward; not while leashed.
            self.setpoint.accel_ne = (v[:2] - v_prev) / dt
        self.setpoint.velocity_ne = v[:2].copy()
        self._feed_vertical(float(v[2]), dt)

    def _follow_track(self, dt: float, position: np.ndarray) -> None:
        """Offboard position and velocity: within TRACK_XY_M horizontally (LEASH_Z_M
        vertically) the setpoint is the commanded position and carries the commanded
        velocity as its feed-forward; further away it moves there as for a position alone."""
        sp = self.setpoint.position_ned
        if float(np.hypot(*(self.target[:2] - sp[:2]))) > TRACK_XY_M:
            self._move_setpoint(dt, position)
            return
        v = self.offboard_velocity
        sp[:2] = self.target[:2]
        self.setpoint.velocity_ne = np.array(v[:2], dtype=float)
        if abs(self.target[2] - sp[2]) > LEASH_Z_M:
            self._move_vertical(dt, position)
            return
        sp[2] = self.target[2]
        self._feed_vertical(float(v[2]), dt)

    def _feed_vertical(self, v_down: float, dt: float) -> None:
        """Carry a commanded vertical velocity (m/s, down) as the setpoint's feed-forward,
        with its change as the vertical acceleration (within ACCEL_Z)."""
        vz_prev = self.setpoint.velocity_down
        self.setpoint.velocity_down = v_down
        self.setpoint.accel_down = float(np.clip((v_down - vz_prev) / dt, -ACCEL_Z, ACCEL_Z))

    def _reached(self, position: np.ndarray) -> bool:
        return (
            float(np.hypot(*(self.target[:2] - position[:2]))) < REACHED_XY_M
            and abs(self.target[2] - position[2]) < REACHED_Z_M
            and bool(np.allclose(self.setpoint.position_ned, self.target))
        )

    def _advance_phase(self, position: np.ndarray) -> None:
        if self.phase is Phase.TAKEOFF and self._reached(position):
            self.phase = Phase.HOLD
        elif self.phase is Phase.RTL_CLIMB and self._reached(position):
            self.phase = Phase.RTL_RETURN
            self.target = np.array([*self.rtl_destination_ne, self.target[2]])
        elif self.phase is Phase.RTL_RETURN and self._reached(position):
            self.phase = Phase.RTL_LAND
            self.target = np.array([*self.rtl_destination_ne, position[2]])

    @property
    def takeoff_done(self) -> bool:
        return self.phase is not Phase.TAKEOFF


def _braking_speed(v_max: float, distance: float, accel: float, end_speed: float = 0.0) -> float:
    """Speed from which ``accel`` slows to ``end_speed`` in ``distance``, at most ``v_max``."""
    return min(v_max, float(np.sqrt(end_speed**2 + 2.0 * accel * distance)))
