"""Horizontal position and velocity cascade producing roll and pitch setpoints.

The paper flies attitude and altitude only; to hold and move to positions the vehicle adds
an outer cascade in the spirit of PX4's ``mc_pos_control``:

1. position P (``MPC_XY_P``) -> horizontal velocity setpoint plus feed-forward, its norm
   limited to ``MPC_XY_VEL_MAX``;
2. velocity PID (``MPC_XY_VEL_P_ACC``, ``_I_ACC``, ``_D_ACC``) -> horizontal acceleration
   setpoint plus feed-forward, its norm limited by the tilt limit ``MPC_TILTMAX_AIR``
   (``|a| <= g tan(tilt_max)``); the integrator stops growing while that limit is active;
3. acceleration -> attitude: rotated into the heading frame, pitch = -atan(a_fwd / g) and
   roll = atan(a_right cos(pitch) / g), for the PIDA roll and pitch loops.

Altitude stays with the paper's altitude PIDA: the cascade passes the altitude setpoint on.
All quantities are local NED, SI units; arrays are batched ``(N, ...)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.params.registry import ParamRegistry


@dataclass
class PositionGains:
    """PX4-named cascade gains and limits (SI units; tilt in rad)."""

    pos_p: float = 0.95
    vel_p: float = 1.8
    vel_i: float = 0.4
    vel_d: float = 0.2
    vel_max: float = 12.0
    tilt_max: float = np.radians(45.0)

    @classmethod
    def from_params(cls, params: ParamRegistry) -> PositionGains:
        return cls(
            pos_p=params["MPC_XY_P"],
            vel_p=params["MPC_XY_VEL_P_ACC"],
            vel_i=params["MPC_XY_VEL_I_ACC"],
            vel_d=params["MPC_XY_VEL_D_ACC"],
            vel_max=params["MPC_XY_VEL_MAX"],
            tilt_max=np.radians(params["MPC_TILTMAX_AIR"]),
        )


def _limit_norm(v: np.ndarray, limit: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scale rows of ``v`` down to at most ``limit`` in norm; also return which were cut."""
    norm = np.linalg.norm(v, axis=-1)
    limit = np.broadcast_to(limit, norm.shape)
    cut = norm > limit
    scale = np.where(cut, limit / np.maximum(norm, 1e-12), 1.0)
    return v * scale[..., None], cut


class HorizontalPositionController:
    """Position -> velocity -> acceleration -> roll/pitch for N vehicles."""

    def __init__(self, n: int, gains: PositionGains, gravity: float = 9.81) -> None:
        self.gains = gains
        self.gravity = gravity
        self.vel_integral = np.zeros((n, 2))
        self.vel_error_prev = np.zeros((n, 2))
        #: Vehicles whose next step has no previous velocity error (no derivative kick).
        self.fresh = np.ones(n, dtype=bool)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Clear the loops of the vehicles in ``mask`` (bool (N,); all if None)."""
        rows = slice(None) if mask is None else mask
        self.vel_integral[rows] = 0.0
        self.fresh[rows] = True

    def step(
        self,
        dt: float,
        position_ne: np.ndarray,
        velocity_ne: np.ndarray,
        yaw: np.ndarray,
        position_sp: np.ndarray | None,
        velocity_ff: np.ndarray | None = None,
        accel_ff: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Roll and pitch setpoints (rad) for horizontal setpoints ``(N, 2)`` (m, m/s, m/s^2).

        With ``position_sp`` None the position loop is off and ``velocity_ff`` is the
        velocity setpoint (velocity control).
        """
        if self.vel_integral.shape[0] == 1:
            return self._step_one(
                dt, position_ne, velocity_ne, yaw, position_sp, velocity_ff, accel_ff
            )
        g = self.gains
        vel_sp = np.zeros_like(velocity_ne) if velocity_ff is None else np.array(velocity_ff)
        if position_sp is not None:
            vel_sp = vel_sp + g.pos_p * (position_sp - position_ne)
        vel_sp, _ = _limit_norm(vel_sp, g.vel_max)
        err = vel_sp - velocity_ne
        derr = np.where(self.fresh[:, None], 0.0, (err - self.vel_error_prev) / dt)
        self.vel_error_prev = err
        self.fresh[:] = False
        acc = g.vel_p * err + g.vel_i * self.vel_integral + g.vel_d * derr
        if accel_ff is not None:
            acc = acc + accel_ff
        acc, saturated = _limit_norm(acc, self.gravity * np.tan(g.tilt_max))
        self.vel_integral += np.where(saturated[:, None], 0.0, err * dt)
        c, s = np.cos(yaw), np.sin(yaw)
        a_fwd = c * acc[:, 0] + s * acc[:, 1]
        a_right = -s * acc[:, 0] + c * acc[:, 1]
        pitch = -np.arctan2(a_fwd, self.gravity)
        roll = np.arctan2(a_right * np.cos(pitch), self.gravity)
        return roll, pitch

    def _step_one(self, dt, position_ne, velocity_ne, yaw, position_sp, velocity_ff, accel_ff):
        """``step`` of a single vehicle: the same operations, in the same order, on floats.

        numpy's per-call overhead is most of the cost for one vehicle. The transcendental
        functions stay numpy's, which may round differently from ``math``'s.
        """
        g = self.gains
        p_n, p_e = _pair(position_ne)
        v_n, v_e = _pair(velocity_ne)
        sp_n, sp_e = (0.0, 0.0) if velocity_ff is None else _pair(velocity_ff)
        if position_sp is not None:
            t_n, t_e = _pair(position_sp)
            sp_n = sp_n + g.pos_p * (t_n - p_n)
            sp_e = sp_e + g.pos_p * (t_e - p_e)
        sp_n, sp_e, _ = _limit_norm_one(sp_n, sp_e, g.vel_max)
        err_n, err_e = sp_n - v_n, sp_e - v_e
        prev = self.vel_error_prev
        if self.fresh[0]:
            d_n = d_e = 0.0
        else:
            d_n = (err_n - float(prev[0, 0])) / dt
            d_e = (err_e - float(prev[0, 1])) / dt
        prev[0, 0], prev[0, 1] = err_n, err_e
        self.fresh[0] = False
        integral = self.vel_integral
        i_n, i_e = float(integral[0, 0]), float(integral[0, 1])
        a_n = g.vel_p * err_n + g.vel_i * i_n + g.vel_d * d_n
        a_e = g.vel_p * err_e + g.vel_i * i_e + g.vel_d * d_e
        if accel_ff is not None:
            ff_n, ff_e = _pair(accel_ff)
            a_n, a_e = a_n + ff_n, a_e + ff_e
        a_n, a_e, saturated = _limit_norm_one(a_n, a_e, float(self.gravity * np.tan(g.tilt_max)))
        integral[0, 0] = i_n + (0.0 if saturated else err_n * dt)
        integral[0, 1] = i_e + (0.0 if saturated else err_e * dt)
        psi = float(np.asarray(yaw).reshape(-1)[0])
        c, s = float(np.cos(psi)), float(np.sin(psi))
        a_fwd = c * a_n + s * a_e
        a_right = -s * a_n + c * a_e
        pitch = -np.arctan2(a_fwd, self.gravity)
        roll = np.arctan2(a_right * np.cos(pitch), self.gravity)
        return np.array([roll]), np.array([pitch])


def _pair(a) -> tuple[float, float]:
    """The two components of a single vehicle's ``(1, 2)`` (or ``(2,)``) array."""
    if not (isinstance(a, np.ndarray) and a.dtype == np.float64):
        a = np.asarray(a, dtype=float)
    return a.item(0), a.item(1)


def _limit_norm_one(x: float, y: float, limit: float) -> tuple[float, float, bool]:
    """``_limit_norm`` of one 2-vector: ``(x, y)`` scaled to at most ``limit``; whether cut."""
    norm = math.sqrt(x * x + y * y)
    if not norm > limit:
        return x, y, False
    scale = limit / max(norm, 1e-12)
    return x * scale, y * scale, True
