"""The paper's PIDA controller with derivative filter (Eq 23-25, 21), discretised, batched.

Continuous law (Eq 25, with L(s) = 1/(1 + Tf s) of Eq 21)::

    U(s) = [kp + ki/s + kd s L(s) + ka (s L(s))^2] E(s)

Discretisation: Tustin (bilinear, ``s -> (2/T)(z-1)/(z+1)``) of every term, so the discrete
controller is exactly the Tustin transform of Eq 25 and matches its frequency response up to
the usual warping near Nyquist. The integral is the trapezoidal sum; ``s L(s)`` is the
filtered derivative ``y[k] = a y[k-1] + b (x[k] - x[k-1])`` with ``a = (2Tf - T)/(2Tf + T)``,
``b = 2/(2Tf + T)``; the acceleration term applies that filter twice.

Setpoint weighting (optional, ``step(error, setpoint_step)``): the derivative and
acceleration terms may act on the measurement alone, ``d/dt (c r - y)`` with ``c = 0``
instead of ``d/dt (r - y)``, by subtracting the setpoint's change from the error's change
in their filter input. The loop's poles are the same; a step of the setpoint no longer
kicks the output through ``kd s`` and ``ka s^2`` (at Tf = 10 ms a 50 Hz stream of attitude
setpoints drives the rotors from stop to stop). Eq 25 as written is ``c = 1`` (no step).

Output limits clip ``u``; anti-windup is conditional integration: the integrator holds its
value on any step where the unclipped output is beyond a limit and the error pushes further
out. Tf must be at least T/2 for the filter pole ``a`` to stay non-negative (no ringing).

Every array has shape ``(N, C)``: N vehicles (or tuning candidates) by C channels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.compiled import kernel

#: Layout of the packed arrays the compiled loops step (``PIDA.packed_state``/``packed_gains``).
STATE_FIELDS = ("integral", "error_prev", "d1", "d2", "fresh")
GAIN_FIELDS = ("kp", "ki", "kd", "ka", "a", "b", "output_min", "output_max")


@dataclass
class PIDAGains:
    """Gains of Eq 25, arrays broadcastable to ``(N, C)``.

    Units depend on the channel: for an angle channel producing torque, kp is N m/rad,
    ki N m/(rad s), kd N m s/rad, ka N m s^2/rad; ``tf`` is the filter time constant, s.
    """

    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    ka: np.ndarray
    tf: np.ndarray

    @classmethod
    def from_matrix(cls, g: np.ndarray) -> PIDAGains:
        """Gains from an array ``(..., 5)`` ordered kp, ki, kd, ka, tf."""
        g = np.asarray(g, dtype=float)
        return cls(*(g[..., i] for i in range(5)))

    def as_matrix(self) -> np.ndarray:
        """Array ``(N, C, 5)`` ordered kp, ki, kd, ka, tf."""
        return np.stack(np.broadcast_arrays(self.kp, self.ki, self.kd, self.ka, self.tf), -1)


class PIDA:
    """Batched discrete PIDA with derivative filter, output limits and anti-windup."""

    def __init__(
        self,
        gains: PIDAGains,
        dt: float,
        shape: tuple[int, int],
        output_min: np.ndarray | float = -np.inf,
        output_max: np.ndarray | float = np.inf,
    ) -> None:
        self.dt = float(dt)
        self.shape = shape
        self.output_min = np.broadcast_to(np.asarray(output_min, float), shape)
        self.output_max = np.broadcast_to(np.asarray(output_max, float), shape)
        self.set_gains(gains)
        self.integral = np.zeros(shape)
        self.error_prev = np.zeros(shape)
        self.d1 = np.zeros(shape)  # s L(s) e: filtered first derivative of the error
        self.d2 = np.zeros(shape)  # (s L(s))^2 e: filtered second derivative
        self._fresh = np.ones(shape, dtype=bool)

    @classmethod
    def from_packed(cls, state: np.ndarray, gains: np.ndarray, dt: float) -> PIDA:
        """A controller with the packed ``state`` (N, C, 5) and ``gains`` (N, C, 8) of
        ``packed_state``/``packed_gains`` (the filter time constant read back from its
        coefficients)."""
        b = gains[..., 5]
        tf = (2.0 / b - dt) / 2.0
        g = PIDAGains(gains[..., 0], gains[..., 1], gains[..., 2], gains[..., 3], tf)
        pida = cls(g, dt, state.shape[:2], gains[..., 6], gains[..., 7])
        pida._a, pida._b = gains[..., 4].copy(), b.copy()
        pida._gains = np.ascontiguousarray(gains, dtype=float).copy()
        pida.load_packed_state(state)
        return pida

    def set_gains(self, gains: PIDAGains) -> None:
        """Change gains without resetting the controller state."""
        b = [
            np.broadcast_to(np.asarray(v, float), self.shape)
            for v in (gains.kp, gains.ki, gains.kd, gains.ka, gains.tf)
        ]
        self.kp, self.ki, self.kd, self.ka, tf = b
        if np.any(tf < self.dt / 2):
            raise ValueError(f"Tf must be at least dt/2 = {self.dt / 2:g} s")
        self._a = (2 * tf - self.dt) / (2 * tf + self.dt)
        self._b = 2.0 / (2 * tf + self.dt)
        self._gains = self.packed_gains()

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Clear the state (all, or the rows/entries where ``mask`` is true)."""
        m = np.ones(self.shape, bool) if mask is None else np.broadcast_to(mask, self.shape)
        for arr in (self.integral, self.error_prev, self.d1, self.d2):
            arr[m] = 0.0
        self._fresh[m] = True

    def step(self, error: np.ndarray, setpoint_step: np.ndarray | None = None) -> np.ndarray:
        """Controller output for ``error`` (shape ``(N, C)``) after one step of ``dt``.

        ``setpoint_step`` (same shape; None: zero) is how much the setpoint moved since the
        last step: the derivative and acceleration terms then see the measurement alone
        (module docstring). The first step after a reset takes its previous error equal to
        the current one and no setpoint step, so engaging the controller gives no kick.
        """
        e = np.asarray(error, dtype=float)
        if e.shape != self.shape or not e.flags.c_contiguous:
            e = np.ascontiguousarray(np.broadcast_to(e, self.shape)).copy()
        if setpoint_step is None:
            ds = np.zeros(self.shape)
        else:
            ds = np.ascontiguousarray(np.broadcast_to(setpoint_step, self.shape), dtype=float)
        # New arrays each step (the old ones may be held by a caller).
        u, integral, d1, d2 = (np.empty(self.shape) for _ in range(4))
        _pida_rows(
            e, ds, self._fresh, self.integral, self.error_prev, self.d1, self.d2, self._gains,
            self.dt, u, integral, d1, d2,
        )  # fmt: skip
        self._fresh = np.zeros(self.shape, dtype=bool)
        self.integral = integral
        self.error_prev = e
        self.d1 = d1
        self.d2 = d2
        return u

    def packed_state(self) -> np.ndarray:
        """The controller state as one array ``(N, C, 5)`` ordered as ``STATE_FIELDS``."""
        return np.stack(
            (self.integral, self.error_prev, self.d1, self.d2, self._fresh.astype(float)), -1
        )

    def load_packed_state(self, packed: np.ndarray) -> None:
        """Take the state back from ``packed_state``'s layout (after a compiled run)."""
        self.integral = packed[..., 0].copy()
        self.error_prev = packed[..., 1].copy()
        self.d1 = packed[..., 2].copy()
        self.d2 = packed[..., 3].copy()
        self._fresh = packed[..., 4] != 0.0

    def packed_gains(self) -> np.ndarray:
        """Gains, filter coefficients and limits ``(N, C, 8)`` ordered as ``GAIN_FIELDS``."""
        fields = (self.kp, self.ki, self.kd, self.ka, self._a, self._b)
        limits = (self.output_min, self.output_max)
        g = np.stack([np.broadcast_to(f, self.shape) for f in (*fields, *limits)], -1)
        return np.ascontiguousarray(g, dtype=float)


@kernel(inline="always")
def pida_update(error, setpoint_step, state, gains, dt):  # pragma: no cover - compiled
    """``PIDA.step`` for one channel of one vehicle, for compiled loops.

    ``setpoint_step`` is the setpoint's change since the last step (0.0: Eq 25 as
    written), ``state`` (5,) is updated in place (``STATE_FIELDS``), ``gains`` (8,) is
    ``GAIN_FIELDS``; returns the clipped output.
    """
    e = error
    fresh = state[4] != 0.0
    e_prev = e if fresh else state[1]
    change = e - e_prev
    if not fresh:
        change = change - setpoint_step
    state[4] = 0.0
    a, b = gains[4], gains[5]
    ki = gains[1]
    lo, hi = gains[6], gains[7]
    d1 = a * state[2] + b * change
    d2 = a * state[3] + b * (d1 - state[2])
    integral = state[0] + 0.5 * dt * (e + e_prev)
    u = gains[0] * e + ki * integral + gains[2] * d1 + gains[3] * d2
    winding = (u > hi and e * ki > 0) or (u < lo and e * ki < 0)
    if not winding:
        state[0] = integral
    state[1] = e
    state[2] = d1
    state[3] = d2
    if u > hi:
        return hi
    if u < lo:
        return lo
    return u


def pida_terms(state: np.ndarray, gains: np.ndarray) -> np.ndarray:
    """The P, I, D and A terms of Eq 25 at the last step, ``(..., 4)``, from a packed
    ``state`` ``(..., 5)`` (``STATE_FIELDS``) and ``gains`` ``(..., 8)`` (``GAIN_FIELDS``):
    ``kp e``, ``ki`` times the integral, ``kd`` times the filtered derivative and ``ka``
    times the filtered second derivative, in the output's unit. Their sum clipped to the
    output limits is the step's output (while the integrator holds for anti-windup the
    sum holds the integral as it stayed, beyond the limit it was clipped to either way).
    """
    return np.stack(
        (
            gains[..., 0] * state[..., 1],
            gains[..., 1] * state[..., 0],
            gains[..., 2] * state[..., 2],
            gains[..., 3] * state[..., 3],
        ),
        axis=-1,
    )


def pida_transfer_function(kp: float, ki: float, kd: float, ka: float, tf: float):
    """Numerator and denominator (descending powers of s) of Eq 25, for scipy.signal.

    ``C(s) = kp + ki/s + kd s/(1+Tf s) + ka s^2/(1+Tf s)^2``, brought over the common
    denominator ``s (1 + Tf s)^2``.
    """
    den_l = np.array([tf, 1.0])  # 1 + Tf s
    den_l2 = np.polymul(den_l, den_l)
    s = np.array([1.0, 0.0])
    den = np.polymul(s, den_l2)
    num = np.polyadd(kp * den, ki * den_l2)
    num = np.polyadd(num, kd * np.polymul(np.polymul(s, s), den_l))
    num = np.polyadd(num, ka * np.polymul(np.polymul(s, s), s))
    return num, den


@kernel
def _pida_rows(
    e, ds, fresh, integral, error_prev, d1, d2, gains, dt, u, integral_out, d1_out, d2_out
):  # pragma: no cover - compiled
    """``PIDA.step`` over ``(N, C)`` arrays into the ``*_out`` arrays and ``u``."""
    state = np.empty(5)
    for b in range(e.shape[0]):
        for c in range(e.shape[1]):
            state[0] = integral[b, c]
            state[1] = error_prev[b, c]
            state[2] = d1[b, c]
            state[3] = d2[b, c]
            state[4] = 1.0 if fresh[b, c] else 0.0
            u[b, c] = pida_update(e[b, c], ds[b, c], state, gains[b, c], dt)
            integral_out[b, c] = state[0]
            d1_out[b, c] = state[2]
            d2_out[b, c] = state[3]
