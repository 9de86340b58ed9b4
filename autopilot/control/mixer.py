"""Control allocation: the inverse of Eq 7, with saturation where attitude wins over thrust.

Given torques and collective thrust, the rotor forces are ``F = M^-1 [tau; T]``. When they
do not fit in ``[0, F_max]``, priorities follow PX4's multicopter mixer: roll and pitch are
kept whole if they fit at all (otherwise scaled down together), then as much yaw as still
fits, and the collective thrust is shifted last, so attitude is held at the cost of climb.

Yaw has the lowest priority of all (``limit_yaw``): the yaw torque is first cut to what
the rotors can add on top of the thrust and the roll/pitch torques. A quadcopter's yaw
authority is small (drag torque only); left unlimited, a heading change takes all the
rotors' headroom and the mixer then cuts the collective thrust, so the vehicle sinks while
it turns. PX4's control allocation gives yaw the same place.
"""

from __future__ import annotations

import numpy as np

from autopilot.control.vehicle_model import VehicleModel
from common.compiled import kernel


class Mixer:
    """Maps ``(torque (N,3) N m, thrust (N,) N)`` to rotor thrust fractions ``(N,4)``."""

    def __init__(self, model: VehicleModel) -> None:
        self.model = model
        self._inv = np.ascontiguousarray(np.linalg.inv(model.allocation()))
        self._f_max = model.max_rotor_thrust

    def forces(self, torque: np.ndarray, thrust: np.ndarray) -> np.ndarray:
        """Rotor forces ``(N, 4)`` in N within ``[0, F_max]``."""
        torque = np.ascontiguousarray(torque, dtype=float)
        n = torque.shape[0]
        thrust = np.asarray(thrust, dtype=float)
        if thrust.shape != (n,) or not thrust.flags.c_contiguous:
            thrust = np.ascontiguousarray(np.broadcast_to(thrust, (n,)))
        out = np.empty((n, 4))
        _forces_rows(torque, thrust, self._inv, self._f_max, out)
        return out

    @property
    def inverse_allocation(self) -> np.ndarray:
        """``M^-1`` of Eq 7 (4, 4), for compiled loops (``mix_into``)."""
        return self._inv

    def mix(self, torque: np.ndarray, thrust: np.ndarray) -> np.ndarray:
        """Rotor thrust fractions ``(N, 4)`` in [0, 1] (the motor command)."""
        return self.forces(torque, thrust) / self._f_max

    def limit_yaw(self, torque: np.ndarray, thrust: np.ndarray) -> np.ndarray:
        """``torque`` ``(N, 3)`` with its yaw cut as ``limit_yaw`` cuts it (a copy)."""
        m = self.model
        out = np.array(torque, dtype=float)
        thrust = np.broadcast_to(np.asarray(thrust, dtype=float), (out.shape[0],))
        for b in range(out.shape[0]):
            out[b, 2] = limit_yaw(
                out[b, 0], out[b, 1], out[b, 2], thrust[b], m.arm_length,
                m.yaw_moment_coefficient, m.max_rotor_thrust,
            )  # fmt: skip
        return out


_FLOAT_MAX = np.finfo(np.float64).max


@kernel
def _finite(v):  # pragma: no cover - compiled
    """``np.nan_to_num`` of one float."""
    if np.isnan(v):
        return 0.0
    if v == np.inf:
        return _FLOAT_MAX
    if v == -np.inf:
        return -_FLOAT_MAX
    return v


@kernel(inline="always")
def _min_max4(a):  # pragma: no cover - compiled
    """The smallest and the largest of ``a`` (4,) (a loop: ``a.min()`` and ``a.max()``
    compile numba's general reductions, seconds of every cold start)."""
    low = high = a[0]
    for i in range(1, 4):
        low = min(low, a[i])
        high = max(high, a[i])
    return low, high


@kernel
def forces_into(torque, thrust, inv, f_max, out):  # pragma: no cover - compiled
    """``Mixer.forces`` of one vehicle: rotor forces (4,) in N into ``out``.

    ``torque`` (3,) N m and ``thrust`` N as in ``Mixer.forces``; ``inv`` is ``Mixer._inv``
    (4, 4), ``f_max`` a rotor's full thrust (N).
    """
    t0, t1, t2 = _finite(torque[0]), _finite(torque[1]), _finite(torque[2])
    thrust = _finite(thrust)
    rp = np.empty(4)
    yw = np.empty(4)
    # Roll and pitch, scaled down together if their spread exceeds F_max.
    for i in range(4):
        rp[i] = t0 * inv[i, 0] + t1 * inv[i, 1]
    low, high = _min_max4(rp)
    spread = high - low
    if spread > f_max:
        scale = f_max / spread
        for i in range(4):
            rp[i] *= scale
    for i in range(4):
        yw[i] = t2 * inv[i, 2]
    # Then the largest share of yaw that keeps every pair of rotors within F_max.
    bound = np.inf
    for i in range(4):
        for j in range(4):
            if i != j:
                de = yw[i] - yw[j]
                if de > 1e-12:
                    bound = min(bound, (f_max - (rp[i] - rp[j])) / de)
    s = min(max(bound, 0.0), 1.0)
    for i in range(4):
        rp[i] = rp[i] + s * yw[i]
    # Collective thrust last, shifted to fit.
    per_rotor = thrust / 4.0
    low, high = _min_max4(rp)
    lo = -low
    hi = f_max - high
    per_rotor = min(max(per_rotor, lo), hi)
    for i in range(4):
        out[i] = min(max(rp[i] + per_rotor, 0.0), f_max)


@kernel
def _forces_rows(torque, thrust, inv, f_max, out):  # pragma: no cover - compiled
    for b in range(torque.shape[0]):
        forces_into(torque[b], thrust[b], inv, f_max, out[b])


@kernel
def mix_into(torque, thrust, inv, f_max, out):  # pragma: no cover - compiled
    """``Mixer.mix`` of one vehicle, for compiled loops: thrust fractions (4,) into ``out``."""
    forces_into(torque, thrust, inv, f_max, out)
    for i in range(4):
        out[i] = out[i] / f_max


@kernel(inline="always")
def limit_yaw(roll, pitch, yaw, thrust, arm, yaw_coefficient, f_max):  # pragma: no cover
    """The yaw torque (N m) cut to what the rotors can add on top of collective ``thrust``
    (N) and the ``roll``/``pitch`` torques (N m): ``4 c`` times the smaller headroom of the
    most loaded rotor pair (``arm`` m, ``yaw_coefficient`` c in m, ``f_max`` N)."""
    per_rotor = thrust / 4.0
    a_roll, a_pitch = abs(roll), abs(pitch)
    rp = (a_pitch if a_pitch > a_roll else a_roll) / (2.0 * arm)
    hi = f_max - per_rotor - rp
    lo = per_rotor - rp
    m = lo if lo < hi else hi
    swing = m if m > 0.0 else 0.0
    limit = 4.0 * yaw_coefficient * swing
    if not abs(yaw) <= limit:
        return limit if yaw > 0 else -limit
    return yaw
