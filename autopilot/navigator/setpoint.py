"""The record the navigator hands to the flight core."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class FlightSetpoint:
    """Where to be: NED position (m, about the local origin) and yaw (rad); for a setpoint
    that moves, its horizontal velocity (m/s, north/east), its horizontal acceleration
    where it turns (m/s^2, north/east; None: none) and its vertical velocity and
    acceleration (m/s, m/s^2, down) as feed-forwards."""

    position_ned: np.ndarray
    yaw: float
    velocity_ne: np.ndarray = field(default_factory=lambda: np.zeros(2))
    accel_ne: np.ndarray | None = None
    velocity_down: float = 0.0
    accel_down: float = 0.0
    #: False: hold the attitude level instead of the horizontal position (no position
    #: estimate, as PX4's descend).
    horizontal: bool = True
