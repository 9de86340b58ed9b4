"""The vision approach: find the target, close on it by PPN, hold at a safe distance.

Local NED (m, m/s), yaw in rad about down. The approach steps at the navigation rate
with the vehicle's estimated position and velocity; vision fixes of the target arrive
in between through :meth:`VisionApproach.observe` (perception's NED position and
covariance, computed from the estimated pose).

States, in order:

- ``SEARCHING``: no target in view: hold position and turn at ``scan_rate`` (yaw scan),
  towards the last known bearing if there is one; after ``search_timeout_s`` without a
  fix the approach ``FAILED`` (the vehicle then holds where it is). A target counts as
  found after ``confirm_fixes`` consistent *trusted* fixes in a row (a lone false
  detection, or a bad disparity, must not send the vehicle off). Trusted fixes are the
  detector's; the tracker's carry a confirmed target between detections but can drift
  off it while the camera turns, so they never start or restart a target estimate. While
  a candidate awaits confirmation (a trusted fix within ``lost_timeout_s``) the scan stops
  and the nose turns to it, rather than sweeping the camera past it.
- ``CLOSING``: fly to the *stop point*, the point at ``safe_distance`` from the target
  horizontally and at the target's height (but never lower than ``min_height_m`` above
  the local origin, home on the ground: a target estimate near the floor, wrong or not,
  must not fly the vehicle into it), on the line from the vehicle to the target.
  The relative position ``R`` = stop point - pursuer is steered by PPN (Eq 36-37, ``n``)
  plus the closing law of :mod:`autopilot.guidance.ppn`; the acceleration is integrated
  into the velocity command the position stack flies. The nose points at the target.
  The pursuer is the *reference*: the position setpoint that the vehicle's position
  loop tracks, which moves at the commanded velocity. Steering the vehicle's own
  estimate instead would leave the vehicle's lag behind its setpoint out of the loop and
  make it overshoot the stop point by that lag (about a metre at 3 m/s).
- ``HOLDING``: within ``arrive_tol_m`` of the stop point and slower than
  ``arrive_speed``: announced once; guidance goes on holding the stop point, facing the
  target.

Without a fix for ``lost_timeout_s`` while closing or holding, the vehicle stops and
searches again. Status texts for every change come back in ``ApproachCommand.events``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from autopilot.guidance.ppn import ClosingLaw, approach_acceleration
from autopilot.guidance.target_filter import TargetFilter


class ApproachState(Enum):
    SEARCHING = "searching"
    CLOSING = "closing"
    HOLDING = "holding"
    FAILED = "failed"


@dataclass(frozen=True)
class ApproachConfig:
    """Parameters (PPN_* in the registry): navigation constant ``n``, ``safe_distance``
    (m), timeouts (s), ``scan_rate`` (rad/s), arrival tolerances (m, m/s), the lowest
    stop point ``min_height_m`` (m above the local origin)."""

    n: float = 1.0
    safe_distance: float = 2.0
    law: ClosingLaw = field(default_factory=ClosingLaw)
    search_timeout_s: float = 20.0
    lost_timeout_s: float = 1.0
    scan_rate: float = math.radians(30.0)
    arrive_tol_m: float = 0.15
    arrive_speed: float = 0.25
    z_speed_max: float = 1.5  # descent/climb limit of the velocity command, m/s
    confirm_fixes: int = 3
    min_height_m: float = 1.0  # lowest stop point above the local origin (home), m


@dataclass(frozen=True)
class ApproachCommand:
    """What the position stack should fly this step: a velocity (NED m/s) and either a
    heading to turn to (rad) or a yaw rate (rad/s); ``events`` are status texts."""

    state: ApproachState
    velocity_ned: np.ndarray
    yaw: float | None
    yaw_rate: float | None
    events: tuple[str, ...] = ()


@dataclass(frozen=True)
class ApproachStatus:
    """For telemetry and logs: target estimate (NED m), distances (m), state."""

    state: ApproachState
    target_ned: np.ndarray | None
    horizontal_distance_m: float
    height_error_m: float
    last_fix_s: float | None


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class VisionApproach:
    """State machine of one approach (see module docstring)."""

    def __init__(self, config: ApproachConfig, start_time_s: float, velocity_ned) -> None:
        self.config = config
        self.state = ApproachState.SEARCHING
        self.target = TargetFilter()
        self.start_time_s = start_time_s
        self._search_since = start_time_s
        self._last_fix_s: float | None = None
        self._v_cmd = np.array(velocity_ned, float)
        #: The latest PPN step, for logs: the line of sight to the stop point (NED m), the
        #: velocity command it steered (m/s) and the acceleration command (m/s^2); None
        #: before the first.
        self.guidance: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._scan_sign = 1.0
        self._horizontal = math.nan
        self._height_error = math.nan
        self._pending: list[str] = []
        self._hits = 0  # consistent fixes in a row while searching
        self._candidate_s = -math.inf  # time of the latest fix of an unconfirmed target

    # -- inputs -----------------------------------------------------------------------------

    def observe(self, time_s: float, position_ned, covariance_ned, trusted: bool = True) -> None:
        """A vision fix of the target (NED m, 3x3 m^2 or None); ``trusted`` for the
        detector's fixes (see the module docstring)."""
        if self.state is ApproachState.FAILED:
            return
        if self.state is ApproachState.SEARCHING and self._hits < self.config.confirm_fixes:
            if not trusted:
                return
            # Not yet confirmed: a fix that disagrees starts the count again on itself.
            if not self.target.update(time_s, position_ned, covariance_ned):
                self.target.reset()
                self.target.update(time_s, position_ned, covariance_ned)
                self._hits = 0
            self._hits += 1
            self._candidate_s = time_s
            if self._hits >= self.config.confirm_fixes:
                self._last_fix_s = time_s
            return
        if self.target.update(time_s, position_ned, covariance_ned, may_restart=trusted):
            self._last_fix_s = time_s

    # -- stepping ---------------------------------------------------------------------------

    def step(
        self,
        time_s: float,
        dt: float,
        position,
        velocity,
        yaw: float,
        reference=None,
    ) -> ApproachCommand:
        """One guidance step from the estimate (NED m, m/s; yaw rad) and the position
        setpoint being tracked (``reference``, NED m; the estimate if None)."""
        c = self.config
        p = np.asarray(position, float)
        v = np.asarray(velocity, float)
        ref = p if reference is None else np.asarray(reference, float)
        seen = self._last_fix_s is not None and time_s - self._last_fix_s <= c.lost_timeout_s
        if self.state is ApproachState.FAILED:
            return self._command(np.zeros(3), None, None)
        if self.state is ApproachState.SEARCHING:
            if seen:
                rng = float(np.linalg.norm(self.target.position - p))
                self._enter(ApproachState.CLOSING, f"Approach: target found at {rng:.1f} m")
            elif time_s - self._search_since > c.search_timeout_s:
                self._enter(ApproachState.FAILED, "Approach: target not found, holding")
                return self._command(np.zeros(3), None, None)
            else:
                return self._search(dt, p, yaw, time_s)
        elif not seen:
            self._search_since = time_s
            self._hits = 0
            self._enter(ApproachState.SEARCHING, "Approach: target lost, searching")
            return self._search(dt, p, yaw, time_s)
        return self._guide(dt, p, v, ref)

    def _search(self, dt: float, p: np.ndarray, yaw: float, time_s: float) -> ApproachCommand:
        self._brake(dt)
        if self.target.position is not None:
            d = self.target.position - p
            bearing = math.atan2(d[1], d[0])
            if time_s - self._candidate_s <= self.config.lost_timeout_s:
                return self._command(self._v_cmd.copy(), bearing, None)  # look at it
            self._scan_sign = 1.0 if _wrap(bearing - yaw) >= 0 else -1.0
        return self._command(self._v_cmd.copy(), None, self._scan_sign * self.config.scan_rate)

    def _brake(self, dt: float) -> None:
        speed = float(np.linalg.norm(self._v_cmd))
        step = self.config.law.accel_max * dt
        self._v_cmd = np.zeros(3) if speed <= step else self._v_cmd * (1.0 - step / speed)

    def _stop_point(self, p: np.ndarray) -> tuple[np.ndarray, float]:
        """Stop point seen from ``p`` (NED m) and the horizontal distance to the target."""
        to_target = self.target.position - p
        horizontal = float(np.hypot(to_target[0], to_target[1]))
        if horizontal > 1e-6:
            u = np.array([to_target[0], to_target[1], 0.0]) / horizontal
        else:
            u = np.zeros(3)
        stop = self.target.position - self.config.safe_distance * u
        stop[2] = min(stop[2], -self.config.min_height_m)
        return stop, horizontal

    def _guide(self, dt: float, p: np.ndarray, v: np.ndarray, ref: np.ndarray) -> ApproachCommand:
        c = self.config
        stop, _ = self._stop_point(ref)
        a = approach_acceleration(stop - ref, self._v_cmd, self._v_cmd, c.n, c.law)
        self.guidance = (stop - ref, self._v_cmd.copy(), a)
        self._v_cmd = self._v_cmd + a * dt
        self._v_cmd[2] = min(max(self._v_cmd[2], -c.z_speed_max), c.z_speed_max)
        to_target = self.target.position - p
        stop_here, horizontal = self._stop_point(p)
        self._horizontal, self._height_error = horizontal, float(-to_target[2])
        yaw = math.atan2(to_target[1], to_target[0]) if horizontal > 0.3 else None
        if (
            self.state is ApproachState.CLOSING
            and float(np.linalg.norm(stop_here - p)) < c.arrive_tol_m
            and float(np.linalg.norm(v)) < c.arrive_speed
        ):
            self._enter(
                ApproachState.HOLDING,
                f"Approach: holding {horizontal:.1f} m from the target",
            )
        return self._command(self._v_cmd.copy(), yaw, None)

    def _enter(self, state: ApproachState, text: str) -> None:
        self.state = state
        self._pending.append(text)

    def _command(self, velocity, yaw, yaw_rate) -> ApproachCommand:
        events, self._pending = tuple(self._pending), []
        return ApproachCommand(self.state, velocity, yaw, yaw_rate, events)

    # -- reporting --------------------------------------------------------------------------

    def status(self) -> ApproachStatus:
        target = None if self.target.position is None else self.target.position.copy()
        return ApproachStatus(
            self.state, target, self._horizontal, self._height_error, self._last_fix_s
        )


def config_from_params(params, safe_distance: float | None = None, n: float | None = None):
    """An ``ApproachConfig`` from the PPN_* (and MPC_Z_VEL_MAX_DN) parameters; a finite
    ``safe_distance`` (m) or ``n`` overrides the parameter for this approach."""
    law = ClosingLaw(speed_max=float(params["PPN_SPEED"]), accel_max=float(params["PPN_ACC_MAX"]))
    ok = lambda x: x is not None and math.isfinite(x) and x > 0  # noqa: E731
    return ApproachConfig(
        n=float(n) if ok(n) else float(params["PPN_N"]),
        safe_distance=float(safe_distance) if ok(safe_distance) else float(params["PPN_SAFE_DIST"]),
        law=law,
        search_timeout_s=float(params["PPN_SEARCH_T"]),
        lost_timeout_s=float(params["PPN_LOST_T"]),
        scan_rate=math.radians(float(params["PPN_SCAN_RATE"])),
        z_speed_max=float(params["MPC_Z_VEL_MAX_DN"]),
        min_height_m=float(params["PPN_MIN_ALT"]),
    )
