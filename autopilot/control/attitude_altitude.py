"""The paper's four PIDA loops: roll, pitch, yaw and altitude (Sec. III, Table 3).

Each channel is one PIDA (Eq 25) on its tracking error. The angle channels output body
torques (N m) directly, as in Eq 11-13 where ``u_phi, u_theta, u_psi`` are torques. The
altitude channel outputs a collective thrust correction (N) added to the hover
feed-forward ``m g / (cos phi cos theta)`` so that tilting does not make the vehicle sink;
the paper leaves the operating point implicit in its linearisation about hover.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from autopilot.control.pida import PIDA, PIDAGains
from autopilot.control.vehicle_model import VehicleModel
from autopilot.params.definitions import CHANNELS, GAIN_TERMS, gain_param_name
from autopilot.params.registry import ParamRegistry
from common.rotation import wrap_pi_scalar


@dataclass
class AttitudeAltitudeSetpoint:
    """Commanded roll, pitch, yaw (rad, Z-Y-X Euler) and altitude above home (m, up)."""

    roll: np.ndarray
    pitch: np.ndarray
    yaw: np.ndarray
    altitude: np.ndarray


def gains_from_params(params: ParamRegistry) -> PIDAGains:
    """The four channels' gains ``(1, 4)`` from the ``PIDA_*`` parameters."""
    g = np.array([[params[gain_param_name(ch, t)] for t in GAIN_TERMS] for ch in CHANNELS])
    return PIDAGains.from_matrix(g[None, :, :])


class AttitudeAltitudeController:
    """Four PIDA channels for N vehicles: setpoint and estimate in, torque and thrust out."""

    def __init__(
        self,
        n: int,
        gains: PIDAGains,
        model: VehicleModel,
        dt: float,
        derivative_on_measurement: tuple[bool, bool, bool, bool] = (False,) * 4,
    ) -> None:
        """``derivative_on_measurement`` per channel (roll, pitch, yaw, altitude): the
        derivative and acceleration terms act on the estimate alone (setpoint weight 0,
        see ``autopilot.control.pida``), so that a setpoint stream that moves in steps does
        not kick the rotors; False is Eq 25."""
        self.model = model
        torque_max = model.torque_limits()
        thrust_max = 4 * model.max_rotor_thrust
        out_max = np.array([*torque_max, thrust_max - model.weight])
        out_min = np.array([*(-torque_max), -model.weight])
        self.pida = PIDA(gains, dt, (n, len(CHANNELS)), out_min, out_max)
        self.derivative_on_measurement = np.array(derivative_on_measurement, dtype=bool)
        #: The setpoint of the last step, ``(N, 4)`` [roll, pitch, yaw, altitude].
        self.setpoint_prev = np.zeros((n, len(CHANNELS)))

    def set_gains(self, gains: PIDAGains) -> None:
        self.pida.set_gains(gains)

    def reset(self, mask: np.ndarray | None = None) -> None:
        self.pida.reset(None if mask is None else np.asarray(mask)[:, None])

    def errors(
        self, sp: AttitudeAltitudeSetpoint, euler: np.ndarray, altitude: np.ndarray
    ) -> np.ndarray:
        """Tracking errors ``(N, 4)``: rad for the angles (yaw wrapped), m for altitude."""
        e, _ = self._errors_and_hover_thrust(sp, euler, altitude)
        return e

    def step(
        self, sp: AttitudeAltitudeSetpoint, euler: np.ndarray, altitude: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Body torques ``(N, 3)`` N m and collective thrust ``(N,)`` N.

        ``euler`` is the estimated ``[roll, pitch, yaw]`` (rad), ``altitude`` the estimated
        height above home (m).
        """
        e, hover = self._errors_and_hover_thrust(sp, euler, altitude)
        step = None
        if self.derivative_on_measurement.any():
            now = np.stack(np.broadcast_arrays(sp.roll, sp.pitch, sp.yaw, sp.altitude), -1)
            now = now.reshape(self.setpoint_prev.shape)
            step = np.where(
                self.derivative_on_measurement, setpoint_steps(now, self.setpoint_prev), 0.0
            )
            self.setpoint_prev = now
        u = self.pida.step(e, step)
        return u[:, :3], hover + u[:, 3]

    def _errors_and_hover_thrust(self, sp, euler, altitude) -> tuple[np.ndarray, np.ndarray]:
        n = self.pida.shape[0]
        setpoint = np.empty((4, n))
        setpoint[0] = sp.roll
        setpoint[1] = sp.pitch
        setpoint[2] = sp.yaw
        setpoint[3] = sp.altitude
        euler = np.asarray(euler, dtype=float)
        altitude = np.asarray(altitude, dtype=float)
        if altitude.shape != (n,):
            altitude = np.broadcast_to(altitude, (n,))
        e = np.empty((n, 4))
        hover = np.empty(n)
        _errors_and_hover_rows(setpoint, euler, altitude, self.model.weight, e, hover)
        return e, hover


def setpoint_steps(now: np.ndarray, before: np.ndarray) -> np.ndarray:
    """How far each channel's setpoint moved, ``(N, 4)``; yaw wrapped to [-pi, pi)."""
    step = now - before
    for b in range(step.shape[0]):
        step[b, 2] = wrap_pi_scalar(step[b, 2])  # as the compiled control step wraps it
    return step


@numba.njit(cache=True)
def _errors_and_hover_rows(setpoint, euler, altitude, weight, e, hover):  # pragma: no cover
    """Tracking errors (yaw wrapped) and the hover thrust ``m g / (cos phi cos theta)``.

    The tilt factor is held in [0.5, 1] so that a steep tilt does not demand runaway thrust.
    """
    for b in range(e.shape[0]):
        roll, pitch = euler[b, 0], euler[b, 1]
        e[b, 0] = setpoint[0, b] - roll
        e[b, 1] = setpoint[1, b] - pitch
        e[b, 2] = wrap_pi_scalar(setpoint[2, b] - euler[b, 2])
        e[b, 3] = setpoint[3, b] - altitude[b]
        tilt = np.cos(roll) * np.cos(pitch)
        if tilt < 0.5:
            tilt = 0.5
        elif tilt > 1.0:
            tilt = 1.0
        hover[b] = weight / tilt
