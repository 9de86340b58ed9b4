"""Body-rate setpoints flown as attitude setpoints: the rates integrated into Euler angles.

An offboard SET_ATTITUDE_TARGET with body rates asks the vehicle to turn at those rates.
The PIDA loops of the paper track angles, so the rates are integrated into the attitude
setpoint at the control rate, through the Euler-angle kinematics at the estimated attitude.
Roll and pitch stay within a leash of the estimate, so a vehicle that cannot turn as fast
as asked does not wind the setpoint up.
"""

from __future__ import annotations

import numpy as np

from common.compiled import kernel
from common.rotation import wrap_pi_scalar


@kernel
def integrate_body_rates_into(target, estimate, rates, dt, leash):  # pragma: no cover
    """Advance Z-Y-X Euler ``target`` (rad, its first three entries) in place by body
    ``rates`` (rad/s, FRD) for ``dt`` s, the Euler rates taken at ``estimate`` (rad);
    roll and pitch held within ``leash`` (rad) of the estimate, yaw wrapped."""
    roll, pitch = estimate[0], estimate[1]
    p, q, r = rates[0], rates[1], rates[2]
    cr, sr = np.cos(roll), np.sin(roll)
    cp = max(np.cos(pitch), 0.1)
    tp = np.sin(pitch) / cp
    d_roll = p + (q * sr + r * cr) * tp
    d_pitch = q * cr - r * sr
    d_yaw = (q * sr + r * cr) / cp
    target[0] = min(max(target[0] + d_roll * dt, roll - leash), roll + leash)
    target[1] = min(max(target[1] + d_pitch * dt, pitch - leash), pitch + leash)
    target[2] = wrap_pi_scalar(target[2] + d_yaw * dt)


def integrate_body_rates(
    target: np.ndarray, estimate: np.ndarray, rates: np.ndarray, dt: float, leash: float
) -> np.ndarray:
    """``integrate_body_rates_into`` on a copy of ``target`` (3,), returned."""
    out = np.array(target, dtype=float)
    integrate_body_rates_into(
        out, np.asarray(estimate, dtype=float), np.asarray(rates, dtype=float), dt, leash
    )
    return out
