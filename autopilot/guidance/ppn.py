"""Pure proportional navigation, Eq 36-37 of the paper, and the closing law flown with it.

Frames and units: any common right-handed frame (the vehicle uses local NED), metres,
m/s, m/s^2, rad/s. ``r`` is the relative position of the target seen from the pursuer
(target minus pursuer), as vision measures it.

- Eq 37: ``Omega_LOS = ((V_M - V_T) x R) / |R|^2``, the rotation rate of the line of sight;
- Eq 36: ``a_c = N Omega_LOS x (V_M - V_T)``, normal to the relative velocity.

``a_c`` only turns the velocity: it is zero when the pursuer is at rest (hover) and with
``N = 1`` it keeps the angle between velocity and line of sight constant rather than
driving it to zero. A hovering drone therefore needs something that gets it moving and
stops it where it should be; :func:`approach_acceleration` adds a closing term: a
first-order pull of the commanded velocity towards a braking speed profile along the
line of sight (``closing_speed``). PPN then supplies the part of the acceleration that
follows the line of sight as it turns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Below this range (m) the line of sight has no direction worth steering by.
MIN_RANGE_M = 1e-3


def los_rate(r: np.ndarray, v_m: np.ndarray, v_t: np.ndarray | None = None) -> np.ndarray:
    """Eq 37: line-of-sight rotation rate (rad/s) for relative position ``r`` (m) and
    pursuer/target velocities ``v_m``/``v_t`` (m/s; target at rest if None)."""
    r = np.asarray(r, float)
    v = np.asarray(v_m, float) - (0.0 if v_t is None else np.asarray(v_t, float))
    r2 = float(r @ r)
    if r2 < MIN_RANGE_M**2:
        return np.zeros(3)
    return np.cross(v, r) / r2


def ppn_acceleration(
    r: np.ndarray, v_m: np.ndarray, v_t: np.ndarray | None = None, n: float = 1.0
) -> np.ndarray:
    """Eq 36: PPN acceleration command ``N Omega_LOS x (V_M - V_T)`` (m/s^2)."""
    v = np.asarray(v_m, float) - (0.0 if v_t is None else np.asarray(v_t, float))
    return n * np.cross(los_rate(r, v_m, v_t), v)


def los_geometry(
    r: np.ndarray, v_m: np.ndarray, n: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The line of sight of relative positions ``r`` (m, NED, (..., 3)) seen by a pursuer
    at ``v_m`` (m/s, the target at rest), for telemetry and logs: range (m), azimuth from
    north and elevation above the horizon (rad), Eq 37's rotation rate (rad/s, (..., 3))
    and Eq 36's acceleration with navigation constant ``n`` (m/s^2, (..., 3)); as
    ``los_rate`` and ``ppn_acceleration``, row by row."""
    r = np.asarray(r, float)
    v = np.asarray(v_m, float)
    r2 = (r * r).sum(axis=-1)
    near = r2 < MIN_RANGE_M**2
    rate = np.cross(v, r) / np.where(near, 1.0, r2)[..., None]
    rate[near] = 0.0
    acc = np.asarray(n, float)[..., None] * np.cross(rate, v)
    azimuth = np.arctan2(r[..., 1], r[..., 0])
    elevation = np.arctan2(-r[..., 2], np.hypot(r[..., 0], r[..., 1]))
    return np.sqrt(r2), azimuth, elevation, rate, acc


@dataclass(frozen=True)
class ClosingLaw:
    """How fast to close along the line of sight and how hard to steer.

    ``speed_max`` (m/s) cruise; ``brake_accel`` (m/s^2) the deceleration the speed
    profile allows before the stop; ``gain_pos`` (1/s) the slope of the profile near the
    stop (speed = gain_pos * distance); ``gain_vel`` (1/s) how fast the commanded velocity
    follows the profile; ``accel_max`` (m/s^2) the limit on the total command.

    The defaults are gentle on purpose: the position loop lags its setpoint by about half
    a second, and a steeper profile near the stop (gain_pos 1/s) let the vehicle overrun
    the stop point by 0.5 m, inside the safe distance.
    """

    speed_max: float = 3.0
    brake_accel: float = 1.0
    gain_pos: float = 0.5
    gain_vel: float = 2.0
    accel_max: float = 4.0


def closing_speed(distance: float, law: ClosingLaw) -> float:
    """Speed (m/s) towards a stop ``distance`` (m) away: cruise, braking, then linear."""
    d = max(float(distance), 0.0)
    return min(law.speed_max, float(np.sqrt(2.0 * law.brake_accel * d)), law.gain_pos * d)


def approach_acceleration(
    r: np.ndarray,
    v_m: np.ndarray,
    v_cmd: np.ndarray,
    n: float,
    law: ClosingLaw,
    v_t: np.ndarray | None = None,
) -> np.ndarray:
    """Acceleration command (m/s^2) towards a stop point at relative position ``r`` (m).

    ``v_m`` is the pursuer's velocity (used by Eq 36-37; the approach flies the
    position setpoint as the pursuer, so it passes the commanded velocity), ``v_cmd`` the
    velocity command being integrated (m/s), which the closing term pulls towards
    ``closing_speed(|r|) r/|r|`` at ``gain_vel``. The sum is limited to ``accel_max``.
    """
    r = np.asarray(r, float)
    d = float(np.linalg.norm(r))
    los = r / d if d > MIN_RANGE_M else np.zeros(3)
    v_ref = closing_speed(d, law) * los
    a = ppn_acceleration(r, v_m, v_t, n) + law.gain_vel * (v_ref - np.asarray(v_cmd, float))
    norm = float(np.linalg.norm(a))
    if norm > law.accel_max:
        a *= law.accel_max / norm
    return a
