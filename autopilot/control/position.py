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

``track_vehicle`` is the compiled form of one vehicle's trajectory tracking (the cascade and
the control row it writes, ``autopilot.control.controllers.VehicleControllers.
track_trajectories``): the vehicle's navigation tick and the headless schedule flights of
``autopilot.closed_loop`` both run it, so that they fly the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.control.attitude_altitude import (
    CTL_FEED_FORWARD,
    CTL_RATE_MODE,
    CTL_SETPOINT,
)
from autopilot.params.registry import ParamRegistry
from common.compiled import kernel

#: A vehicle's cascade state row: velocity-error integral (north, east), the previous
#: velocity error (north, east), and 1 while its next step has no previous error.
POS_INTEGRAL, POS_PREV_ERROR, POS_FRESH, POS_STATE_SIZE = 0, 2, 4, 5
#: The cascade's packed gains and constants (``PositionGains.packed``).
PG_POS_P, PG_VEL_P, PG_VEL_I, PG_VEL_D, PG_VEL_MAX, PG_ACC_MAX, PG_GRAVITY = range(7)
PG_DT, PG_MASS, PG_DRAG, PG_SIZE = 7, 8, 9, 10
#: A trajectory setpoint as one row (``track_vehicle``): position (m, NED), yaw (rad),
#: horizontal velocity and acceleration feed-forwards (north/east), vertical velocity and
#: acceleration (down), and 1 where the horizontal position is flown.
SP_POSITION, SP_YAW, SP_VELOCITY_NE, SP_ACCEL_NE = 0, 3, 4, 6
SP_VELOCITY_DOWN, SP_ACCEL_DOWN, SP_HORIZONTAL, SP_SIZE = 8, 9, 10, 11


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

    def packed(self, gravity: float, dt: float, mass: float, vertical_drag: float) -> np.ndarray:
        """The gains with the cascade's constants for ``track_vehicle`` (``PG_*``): the
        acceleration limit of the tilt limit, ``dt`` (s), mass (kg) and vertical drag."""
        return np.array(
            [self.pos_p, self.vel_p, self.vel_i, self.vel_d, self.vel_max,
             float(gravity * np.tan(self.tilt_max)), gravity, dt, mass, vertical_drag]
        )  # fmt: skip


class HorizontalPositionController:
    """The cascade's gains and state for N vehicles (one ``POS_*`` row each); the steps
    are ``track_vehicle``'s."""

    def __init__(self, n: int, gains: PositionGains, gravity: float = 9.81) -> None:
        self.gains = gains
        self.gravity = gravity
        #: One ``POS_*`` row per vehicle.
        self.state = np.zeros((n, POS_STATE_SIZE))
        self.state[:, POS_FRESH] = 1.0

    @property
    def vel_integral(self) -> np.ndarray:
        """The velocity-error integrals (N, 2), m."""
        return self.state[:, POS_INTEGRAL : POS_INTEGRAL + 2]

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Clear the loops of the vehicles in ``mask`` (bool (N,); all if None)."""
        rows = slice(None) if mask is None else mask
        self.state[rows, POS_INTEGRAL : POS_INTEGRAL + 2] = 0.0
        self.state[rows, POS_FRESH] = 1.0


@kernel
def cascade_vehicle(state, pg, p_n, p_e, v_n, v_e, yaw, t_n, t_e, ff_vn, ff_ve, ff_an, ff_ae):
    """One step of one vehicle's cascade (``HorizontalPositionController._step_one``'s
    operations in its order): position ``p``, velocity ``v`` (m, m/s, north/east) and yaw
    (rad) estimated, target ``t`` (m) with its velocity and acceleration feed-forwards;
    ``state`` its ``POS_*`` row, ``pg`` the ``PG_*`` gains. Returns (roll, pitch), rad.
    """  # pragma: no cover - compiled
    dt = pg[PG_DT]
    sp_n = ff_vn + pg[PG_POS_P] * (t_n - p_n)
    sp_e = ff_ve + pg[PG_POS_P] * (t_e - p_e)
    norm = np.sqrt(sp_n * sp_n + sp_e * sp_e)
    limit = pg[PG_VEL_MAX]
    if norm > limit:
        scale = limit / max(norm, 1e-12)
        sp_n, sp_e = sp_n * scale, sp_e * scale
    err_n, err_e = sp_n - v_n, sp_e - v_e
    if state[POS_FRESH] != 0.0:
        d_n = d_e = 0.0
    else:
        d_n = (err_n - state[POS_PREV_ERROR]) / dt
        d_e = (err_e - state[POS_PREV_ERROR + 1]) / dt
    state[POS_PREV_ERROR] = err_n
    state[POS_PREV_ERROR + 1] = err_e
    state[POS_FRESH] = 0.0
    i_n, i_e = state[POS_INTEGRAL], state[POS_INTEGRAL + 1]
    a_n = pg[PG_VEL_P] * err_n + pg[PG_VEL_I] * i_n + pg[PG_VEL_D] * d_n
    a_e = pg[PG_VEL_P] * err_e + pg[PG_VEL_I] * i_e + pg[PG_VEL_D] * d_e
    a_n, a_e = a_n + ff_an, a_e + ff_ae
    norm = np.sqrt(a_n * a_n + a_e * a_e)
    limit = pg[PG_ACC_MAX]
    saturated = norm > limit
    if saturated:
        scale = limit / max(norm, 1e-12)
        a_n, a_e = a_n * scale, a_e * scale
    state[POS_INTEGRAL] = i_n + (0.0 if saturated else err_n * dt)
    state[POS_INTEGRAL + 1] = i_e + (0.0 if saturated else err_e * dt)
    c, s = np.cos(yaw), np.sin(yaw)
    a_fwd = c * a_n + s * a_e
    a_right = -s * a_n + c * a_e
    g = pg[PG_GRAVITY]
    pitch = -np.arctan2(a_fwd, g)
    roll = np.arctan2(a_right * np.cos(pitch), g)
    return roll, pitch


@kernel
def track_vehicle(ctl, state, pg, est, sp):  # pragma: no cover - compiled
    """One vehicle's trajectory tracking into its control row ``ctl`` (``CTL_*``): the
    cascade (``cascade_vehicle``) towards setpoint ``sp`` (``SP_*``) from estimate ``est``
    (``[p_n, p_e, v_n, v_e, yaw]``), or, for a setpoint that is not horizontal, the
    attitude held level and the cascade reset; then yaw, altitude and the climb's thrust
    feed-forward (``controllers.vertical_feed_forward``)."""
    if sp[SP_HORIZONTAL] != 0.0:
        roll, pitch = cascade_vehicle(
            state, pg, est[0], est[1], est[2], est[3], est[4], sp[SP_POSITION],
            sp[SP_POSITION + 1], sp[SP_VELOCITY_NE], sp[SP_VELOCITY_NE + 1],
            sp[SP_ACCEL_NE], sp[SP_ACCEL_NE + 1],
        )  # fmt: skip
    else:
        state[POS_INTEGRAL] = 0.0
        state[POS_INTEGRAL + 1] = 0.0
        state[POS_FRESH] = 1.0
        roll = pitch = 0.0
    ctl[CTL_SETPOINT] = roll
    ctl[CTL_SETPOINT + 1] = pitch
    ctl[CTL_SETPOINT + 2] = sp[SP_YAW]
    ctl[CTL_SETPOINT + 3] = -sp[SP_POSITION + 2]
    ctl[CTL_FEED_FORWARD] = pg[PG_MASS] * -sp[SP_ACCEL_DOWN] + pg[PG_DRAG] * -sp[SP_VELOCITY_DOWN]
    ctl[CTL_RATE_MODE] = 0.0
