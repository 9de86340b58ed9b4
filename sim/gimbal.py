"""A two-axis (pitch, yaw) camera gimbal: angle and rate limits, a first-order response.

Angles follow PX4 / MAVLink: ``pitch`` about the body's right axis, positive up (so a
camera looking down has negative pitch); ``yaw`` about the body's down axis, positive to
the right, relative to the vehicle's heading. The gimbal's own frame is the body frame
turned by yaw, then pitch (the camera's forward axis is body x at zero angles). Roll is
held level with the body (a two-axis gimbal has none).

Each axis follows its target as a first-order lag of time constant ``tau_s``, its rate
limited to ``max_rate_rad_s`` and its angle to the axis's range; yaw's range is a full
turn by default and wraps the short way round. Stepped with the vehicle's simulated time
(``step(dt)``); nothing here knows the vehicle.

Use::

    gimbal = Gimbal()
    gimbal.set_target(pitch_rad=-0.5, yaw_rad=0.0)
    gimbal.step(0.02)
    gimbal.pitch_rad, gimbal.yaw_rad, gimbal.rates_rad_s
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GimbalLimits:
    """Angle ranges (rad), the largest rate of each axis (rad/s) and the time constant
    of the response (s)."""

    pitch_min_rad: float = np.radians(-90.0)
    pitch_max_rad: float = np.radians(30.0)
    yaw_min_rad: float = -np.pi
    yaw_max_rad: float = np.pi
    max_rate_rad_s: float = np.radians(180.0)
    tau_s: float = 0.15

    @property
    def yaw_wraps(self) -> bool:
        """Yaw covers a full turn, so it takes the short way round."""
        return self.yaw_max_rad - self.yaw_min_rad >= 2 * np.pi - 1e-9


def wrap_pi(angle: float) -> float:
    """``angle`` in [-pi, pi) (rad)."""
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


class Gimbal:
    """The gimbal's state and dynamics (see the module docstring)."""

    def __init__(self, limits: GimbalLimits | None = None, pitch_rad: float = 0.0) -> None:
        self.limits = limits or GimbalLimits()
        self.pitch_rad = self._clip_pitch(pitch_rad)
        self.yaw_rad = 0.0
        self.target_pitch_rad = self.pitch_rad
        self.target_yaw_rad = 0.0
        #: Pitch and yaw rates of the last step (rad/s).
        self.rates_rad_s = np.zeros(2)

    def _clip_pitch(self, pitch: float) -> float:
        lim = self.limits
        return float(np.clip(pitch, lim.pitch_min_rad, lim.pitch_max_rad))

    def _clip_yaw(self, yaw: float) -> float:
        lim = self.limits
        if lim.yaw_wraps:
            return wrap_pi(yaw)
        return float(np.clip(yaw, lim.yaw_min_rad, lim.yaw_max_rad))

    def set_target(self, pitch_rad: float | None = None, yaw_rad: float | None = None) -> None:
        """Aim at these angles (rad, body-relative), each clipped to its range; None or
        NaN leaves an axis's target as it is."""
        if pitch_rad is not None and np.isfinite(pitch_rad):
            self.target_pitch_rad = self._clip_pitch(pitch_rad)
        if yaw_rad is not None and np.isfinite(yaw_rad):
            self.target_yaw_rad = self._clip_yaw(yaw_rad)

    def step(self, dt: float) -> None:
        """Advance ``dt`` seconds (simulated): each axis closes ``dt / tau`` of its error
        (exactly, as a first-order lag), at most ``max_rate * dt``."""
        if not dt > 0:
            return
        lim = self.limits
        gain = 1.0 - np.exp(-dt / lim.tau_s)
        most = lim.max_rate_rad_s * dt
        pitch_err = self.target_pitch_rad - self.pitch_rad
        yaw_err = self.target_yaw_rad - self.yaw_rad
        if lim.yaw_wraps:
            yaw_err = wrap_pi(yaw_err)
        d_pitch = float(np.clip(gain * pitch_err, -most, most))
        d_yaw = float(np.clip(gain * yaw_err, -most, most))
        self.pitch_rad = self._clip_pitch(self.pitch_rad + d_pitch)
        self.yaw_rad = self._clip_yaw(self.yaw_rad + d_yaw)
        self.rates_rad_s = np.array([d_pitch, d_yaw]) / dt

    def body_to_gimbal(self) -> np.ndarray:
        """Rotation (3, 3) taking gimbal-frame vectors (x along the camera's forward axis,
        y right, z down) to the body frame (FRD)."""
        return gimbal_rotation(self.pitch_rad, self.yaw_rad)


def gimbal_rotation(pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Gimbal frame to body frame (FRD) for a gimbal at ``pitch`` (positive up) and
    ``yaw`` (positive right), both rad: yaw about body z, then pitch about the turned y."""
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    yaw = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    # Positive pitch raises the forward axis: x gains a -z (up) component.
    pitch = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    return yaw @ pitch
