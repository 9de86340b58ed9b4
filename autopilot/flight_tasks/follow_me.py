"""PX4's follow-me: AUTO.FOLLOW_TARGET on a vehicle without a camera follows the position
a ground station sends in FOLLOW_TARGET (MAVSDK's ``follow_me.set_target_location``).

``FollowMe`` keeps the target estimate and picks the follow point; ``FollowMeTask`` flies
to it. With a camera (``pida-sitl --world``) the same mode is the vision approach instead
(see :mod:`autopilot.flight_tasks.approach`).

The follow point is ``FLW_TGT_DST`` (m) from the target, horizontally, at ``FLW_TGT_FA``
(deg) from the target's course (0 in front, 90 right, 180 behind); its height is
``FLW_TGT_HT`` above home (``FLW_TGT_ALT_M`` 0 and 1: this world has no terrain) or above
the target (2), never lower than ``MIN_HEIGHT_M`` above home, as PX4 keeps a minimum
safety altitude. The nose points at the target. Each fix is blended into the target
estimate as ``estimate = RS * estimate + (1 - RS) * fix`` with ``RS`` = ``FLW_TGT_RS``
(PX4: lower is more responsive), then carried forward to the present with the fix's
velocity; the vehicle keeps the target's speed as it reaches the follow point, so a
walking target is followed without falling behind. The target's course is that of its
velocity when it moves faster than ``COURSE_SPEED_MIN``; a target that has not moved yet
gets the course that puts the follow point on the vehicle's side of it, so following
starts without a detour. Without a fix for ``TARGET_TIMEOUT_S`` the vehicle holds at the
last follow point; the fixes come at a ground station's wall-clock pace, so the timeout
stretches with the speed factor, as the offboard one does.

A fix that cannot be a target's is ignored (``fix_problem``): a position off the earth,
an altitude no ground lies at, a velocity not finite or beyond ``TARGET_SPEED_MAX``. The
vehicle follows on with the last valid fix, or holds once that is ``TARGET_TIMEOUT_S`` old.
PX4's target estimator likewise fuses only finite measurements (TargetEstimator.cpp,
``measurement_can_be_fused``); the bounds are this project's, as finite is not enough to
keep 1e30 m/s out.

The vehicle flies to the follow point at up to ``FLW_TGT_MAX_VEL`` (and ``MPC_XY_VEL_MAX``).

Frames: local NED about the estimator's origin, metres, m/s; times in simulated seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.estimation.complementary import VehicleEstimate
from autopilot.flight_tasks import Setpoint, TaskContext, here
from autopilot.navigator.navigator import Phase
from common.geodesy import valid_position
from common.records import Severity

#: A target not heard from for this long (s) is lost; the vehicle holds.
TARGET_TIMEOUT_S = 3.0
#: Lowest follow height above home (m), whatever the target's altitude.
MIN_HEIGHT_M = 1.0
#: Below this speed (m/s) the target's course is not updated from its velocity.
COURSE_SPEED_MIN = 0.5
#: Fastest target (m/s) a fix may report: well above anything a multicopter follows
#: (PX4 caps FLW_TGT_MAX_VEL at 20 m/s), far below a corrupt value.
TARGET_SPEED_MAX = 100.0
#: Altitudes (m AMSL) a target may be at: the earth's surface lies between the shore of
#: the Dead Sea (-430 m) and the top of Everest (8849 m).
TARGET_ALT_RANGE_M = (-500.0, 9000.0)
#: Invalid fixes are announced at most once in this long (s), however many arrive.
REJECT_NOTICE_S = 10.0


def fix_problem(lat_deg: float, lon_deg: float, alt_amsl_m: float, velocity_ned) -> str | None:
    """Why a FOLLOW_TARGET at ``lat_deg``/``lon_deg`` (deg), ``alt_amsl_m`` (m AMSL),
    moving at ``velocity_ned`` (NED m/s, None: not given) cannot be a target's; None if it
    can."""
    if not valid_position(lat_deg, lon_deg, alt_amsl_m):
        return "position off the earth"
    low, high = TARGET_ALT_RANGE_M
    if not low <= alt_amsl_m <= high:
        return f"altitude {alt_amsl_m:.0f} m"
    if velocity_ned is not None:
        v = np.asarray(velocity_ned, dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            return "velocity not finite"
        if float(np.linalg.norm(v)) > TARGET_SPEED_MAX:
            return f"velocity {float(np.linalg.norm(v)):.3g} m/s"
    return None


@dataclass(frozen=True)
class TargetFix:
    """One FOLLOW_TARGET: when it arrived (s), target position (NED m), velocity (NED m/s;
    None when the sender says it has none)."""

    time_s: float
    position_ned: np.ndarray
    velocity_ned: np.ndarray | None


@dataclass(frozen=True)
class FollowCommand:
    """Where to fly (NED m) and the heading to take (rad), or None for both: hold; the
    target's horizontal speed (m/s), to keep on reaching the point."""

    point_ned: np.ndarray | None
    yaw: float | None
    events: tuple[str, ...] = ()
    speed: float = 0.0


class FollowMe:
    """Target estimate and follow point of one vehicle (see the module docstring)."""

    def __init__(self, params) -> None:
        self.params = params
        self.active = False
        self.latest: TargetFix | None = None
        self._estimate: np.ndarray | None = None
        self._course: float | None = None
        self._used: TargetFix | None = None
        self._lost = False
        self._last_point: np.ndarray | None = None
        self._last_notice_s = -math.inf

    def target_fix(self, fix: TargetFix) -> None:
        """A FOLLOW_TARGET arrived (kept while not following, as PX4 does)."""
        v = fix.velocity_ned
        if np.all(np.isfinite(fix.position_ned)) and (v is None or np.all(np.isfinite(v))):
            self.latest = fix

    def reject(self, time_s: float) -> bool:
        """An invalid FOLLOW_TARGET (see ``fix_problem``) arrived at ``time_s`` (s): whether
        to announce it (none was in the last ``REJECT_NOTICE_S``)."""
        if time_s - self._last_notice_s < REJECT_NOTICE_S:
            return False
        self._last_notice_s = time_s
        return True

    def start(self) -> None:
        self.active = True
        self._estimate = None
        self._course = None
        self._used = None
        self._lost = False
        self._last_point = None

    def stop(self) -> None:
        self.active = False

    def step(
        self, time_s: float, position_ned, home_ned, timeout_s: float = TARGET_TIMEOUT_S
    ) -> FollowCommand:
        """The follow point for the vehicle at ``position_ned`` (NED m), home at
        ``home_ned`` (NED m); a fix older than ``timeout_s`` (s) is lost."""
        fix = self.latest
        fresh = fix is not None and time_s - fix.time_s <= timeout_s
        if not fresh:
            if self._estimate is None or self._lost:
                return FollowCommand(self._last_point, None)
            self._lost = True
            return FollowCommand(self._last_point, None, ("Follow-me: target lost, holding",))
        events = ()
        if self._lost or self._estimate is None:
            events = ("Follow-me: following the target",)
        self._lost = False
        if fix is not self._used:
            self._blend(fix, position_ned)
            self._used = fix
        # Where the target is now, from its last fix and velocity.
        target, speed = self._estimate.copy(), 0.0
        v = fix.velocity_ned
        if v is not None and np.all(np.isfinite(v)):
            target += np.asarray(v, float) * (time_s - fix.time_s)
            speed = math.hypot(v[0], v[1])
        point = self._follow_point(target, home_ned)
        self._last_point = point
        to_target = target[:2] - np.asarray(position_ned[:2], float)
        yaw = math.atan2(to_target[1], to_target[0]) if np.hypot(*to_target) > 0.5 else None
        return FollowCommand(point, yaw, events, speed)

    def _blend(self, fix: TargetFix, position_ned) -> None:
        rs = min(max(float(self.params["FLW_TGT_RS"]), 0.0), 1.0)
        new = np.asarray(fix.position_ned, float)
        if self._estimate is None:
            self._estimate = new.copy()
        else:
            self._estimate = rs * self._estimate + (1.0 - rs) * new
        v = fix.velocity_ned
        if v is not None and np.all(np.isfinite(v)) and math.hypot(v[0], v[1]) > COURSE_SPEED_MIN:
            self._course = math.atan2(v[1], v[0])
        elif self._course is None:
            away = np.asarray(position_ned[:2], float) - self._estimate[:2]
            bearing = math.atan2(away[1], away[0]) if np.hypot(*away) > 1e-3 else 0.0
            self._course = bearing - math.radians(float(self.params["FLW_TGT_FA"]))

    def _follow_point(self, target: np.ndarray, home_ned) -> np.ndarray:
        p = self.params
        side = self._course + math.radians(float(p["FLW_TGT_FA"]))
        distance = float(p["FLW_TGT_DST"])
        point = target.copy()
        point[0] += distance * math.cos(side)
        point[1] += distance * math.sin(side)
        height = float(p["FLW_TGT_HT"])
        home_down = float(home_ned[2])
        if int(p["FLW_TGT_ALT_M"]) == 2:
            point[2] = target[2] - height
        else:
            point[2] = home_down - height
        point[2] = min(point[2], home_down - MIN_HEIGHT_M)
        return point


class FollowMeTask:
    """Flies to ``follow_me``'s follow point at up to FLW_TGT_MAX_VEL (and MPC_XY_VEL_MAX),
    keeping the target's speed on arrival, nose on the target."""

    def __init__(self, ctx: TaskContext, follow_me: FollowMe) -> None:
        self.ctx = ctx
        self.navigator = ctx.navigator
        self.follow_me = follow_me

    def activate(self, estimate: VehicleEstimate) -> None:
        self.navigator.hold(here(estimate))

    def update(self, estimate: VehicleEstimate, dt: float) -> Setpoint:
        pos = here(estimate)
        if self.follow_me.active and self.navigator.phase is not Phase.GROUND:
            self._follow(pos)
        return self.navigator.update(dt, pos)

    def _follow(self, pos: np.ndarray) -> None:
        ctx = self.ctx
        _, home_ned = ctx.home()
        timeout = TARGET_TIMEOUT_S * max(ctx.time_scale(), 1.0)
        cmd = self.follow_me.step(ctx.now(), pos, home_ned, timeout)
        for text in cmd.events:
            ctx.say(Severity.WARNING if "lost" in text else Severity.INFO, text)
        if cmd.point_ned is not None:
            p = ctx.params
            limit = min(float(p["FLW_TGT_MAX_VEL"]), float(p["MPC_XY_VEL_MAX"]))
            self.navigator.goto(
                cmd.point_ned, cmd.yaw, pass_speed=min(cmd.speed, limit), speed=limit
            )
