"""Stability of the closed loop about hover (Sec. IV): linearisation, eigenvalues, Lyapunov.

The linearised model is Eq 17 closed with the continuous PIDA of Eq 25 on all four
channels. Its state is the paper's ``[phi, theta, psi, p, q, r, w]`` plus what a full
airframe and controller add: the down position ``z`` (altitude is a controlled channel),
the four rotor speeds (first-order lag, in units of the hover speed so that the matrix is
well conditioned) and three states per PIDA channel (the integral and
the two derivative-filter states ``L e`` and ``L^2 e``); 24 states in all. Horizontal
position and velocity are left out: in attitude/altitude flight nothing feeds them back
(they are neutral, eigenvalues 0 and ``-drag/m``) and at hover they do not act on the rest.

Jacobians are central differences of the nonlinear airframe (the same compiled derivative
the simulator integrates), with ideal measurements and an unsaturated mixer. The Lyapunov
equation ``A^T P + P A = -Q`` (Eq 29) is solved with scipy for ``Q = I``; ``P > 0`` certifies
asymptotic stability, and exists exactly when every eigenvalue lies in the open left
half-plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from autopilot.control.pida import PIDAGains, pida_transfer_function
from autopilot.control.vehicle_model import VehicleModel
from sim.airframe import Airframe, AirframeParams, ExternalLoads, initial_state

STATE_NAMES = (
    ["phi", "theta", "psi", "p", "q", "r", "z", "w"]
    + [f"Omega{i}" for i in range(1, 5)]
    + [f"{ch}_{s}" for ch in ("roll", "pitch", "yaw", "alt") for s in ("int", "L", "L2")]
)


@dataclass
class StabilityReport:
    """Eigenvalues of the linearised closed loop and its Lyapunov certificate."""

    A: np.ndarray
    eigenvalues: np.ndarray
    max_real_part: float
    P: np.ndarray
    P_min_eigenvalue: float
    lyapunov_residual: float

    @property
    def stable(self) -> bool:
        return self.max_real_part < 0.0

    @property
    def certified(self) -> bool:
        """P is symmetric positive definite and solves Eq 29."""
        return self.stable and self.P_min_eigenvalue > 0.0 and self.lyapunov_residual < 1e-6

    def as_dict(self) -> dict:
        return {
            "max_real_part": self.max_real_part,
            "stable": self.stable,
            "lyapunov_P_min_eigenvalue": self.P_min_eigenvalue,
            "lyapunov_certified": self.certified,
            "eigenvalues": [[float(e.real), float(e.imag)] for e in self.eigenvalues],
        }


class HoverClosedLoop:
    """Continuous-time closed loop ``dX/dt = f(X)`` about hover at altitude ``h0``."""

    def __init__(self, gains: PIDAGains, airframe: AirframeParams, altitude: float = 50.0) -> None:
        m = gains.as_matrix().reshape(4, 5)
        self.kp, self.ki, self.kd, self.ka, self.tf = (m[:, i] for i in range(5))
        self.airframe = Airframe(airframe)
        self.params = airframe
        self.model = VehicleModel.from_airframe(airframe)
        self._alloc_inv = np.linalg.inv(self.model.allocation())
        self.altitude = altitude
        self.x_eq = np.zeros(24)
        self.x_eq[6] = -altitude
        self.x_eq[8:12] = 1.0  # rotor speeds over the hover speed
        self._w_hover = airframe.hover_rotor_speed

    def plant(self, xp: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Airframe part ``dxp/dt`` (12 states) for PIDA outputs ``u`` (3 torques N m, thrust
        correction N), through the hover feed-forward and an unsaturated mixer."""
        phi, theta, psi, p, q, r, z, w = xp[:8]
        thrust = self.model.weight / (np.cos(phi) * np.cos(theta)) + u[3]
        forces = self._alloc_inv @ np.array([u[0], u[1], u[2], thrust])
        w_cmd = np.sqrt(np.maximum(forces, 0.0) / self.params.thrust_coefficient)
        s = initial_state(
            1, self.params, position=(0.0, 0.0, z), euler=(phi, theta, psi), hovering=False
        )
        s.x[0, 3:6] = (0.0, 0.0, w)
        s.x[0, 10:13] = (p, q, r)
        s.x[0, 13:17] = xp[8:12] * self._w_hover
        dx = self.airframe.derivative(s, w_cmd[None, :], ExternalLoads.zeros(1))[0]
        # Euler-angle rates from body rates (inverse of Eq 1).
        sp, cp, tt, ct = np.sin(phi), np.cos(phi), np.tan(theta), np.cos(theta)
        euler_dot = np.array([p + (q * sp + r * cp) * tt, q * cp - r * sp, (q * sp + r * cp) / ct])
        return np.concatenate((euler_dot, dx[10:13], [w, dx[5]], dx[13:17] / self._w_hover))

    def errors(self, xp: np.ndarray) -> np.ndarray:
        """Tracking errors of the four channels for the level-hover setpoint at ``h0``."""
        return np.array([-xp[0], -xp[1], -xp[2], self.altitude + xp[6]])

    def f(self, X: np.ndarray) -> np.ndarray:
        """``dX/dt`` of the closed loop with the continuous PIDA of Eq 25."""
        ctrl = X[12:24].reshape(4, 3)  # per channel: integral, L e, L^2 e
        e = self.errors(X[:12])
        zi, z1, z2 = ctrl[:, 0], ctrl[:, 1], ctrl[:, 2]
        d1 = (e - z1) / self.tf  # s L e
        d2 = (e - 2 * z1 + z2) / self.tf**2  # (s L)^2 e
        u = self.kp * e + self.ki * zi + self.kd * d1 + self.ka * d2
        ctrl_dot = np.stack((e, (e - z1) / self.tf, (z1 - z2) / self.tf), axis=-1)
        return np.concatenate((self.plant(X[:12], u), ctrl_dot.ravel()))

    def plant_jacobians(self, rel_step: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
        """``(A_p, B_p)`` of the airframe part at hover by central differences."""
        x0, u0 = self.x_eq[:12], np.zeros(4)
        A = np.empty((12, 12))
        B = np.empty((12, 4))
        for j in range(12):
            h = rel_step * max(1.0, abs(x0[j]))
            d = np.zeros(12)
            d[j] = h
            A[:, j] = (self.plant(x0 + d, u0) - self.plant(x0 - d, u0)) / (2 * h)
        for j in range(4):
            d = np.zeros(4)
            d[j] = rel_step
            B[:, j] = (self.plant(x0, u0 + d) - self.plant(x0, u0 - d)) / (2 * rel_step)
        return A, B

    def discrete_closed_loop(self, control_dt: float) -> np.ndarray:
        """State matrix of the loop as flown: the airframe held over each control period
        (zero-order hold) and the Tustin PIDA of ``autopilot.control.pida`` at
        ``control_dt``. Stable when every eigenvalue lies inside the unit circle."""
        from scipy import signal  # two seconds to import: only this analysis needs it

        A, B = self.plant_jacobians()
        Ad, Bd, *_ = signal.cont2discrete(
            (A, B, np.eye(12), np.zeros((12, 4))), control_dt, method="zoh"
        )
        E = np.zeros((4, 12))  # d(error)/d(xp)
        E[0, 0] = E[1, 1] = E[2, 2] = -1.0
        E[3, 6] = 1.0
        blocks = []
        for c in range(4):
            num, den = pida_transfer_function(
                self.kp[c], self.ki[c], self.kd[c], self.ka[c], self.tf[c]
            )
            numd, dend, _ = signal.cont2discrete((num, den), control_dt, method="bilinear")
            blocks.append(signal.tf2ss(np.ravel(numd), np.ravel(dend)))
        Ac = scipy.linalg.block_diag(*(b[0] for b in blocks))
        Bc = scipy.linalg.block_diag(*(b[1] for b in blocks))
        Cc = scipy.linalg.block_diag(*(b[2] for b in blocks))
        Dc = scipy.linalg.block_diag(*(b[3] for b in blocks))
        top = np.hstack((Ad + Bd @ Dc @ E, Bd @ Cc))
        bottom = np.hstack((Bc @ E, Ac))
        return np.vstack((top, bottom))

    def equilibrium_residual(self) -> float:
        """``|f(X_eq)|``: zero when hover is an equilibrium."""
        return float(np.linalg.norm(self.f(self.x_eq)))

    def jacobian(self, rel_step: float = 1e-6) -> np.ndarray:
        """``A = df/dX`` at hover by central differences."""
        n = self.x_eq.size
        A = np.empty((n, n))
        for j in range(n):
            h = rel_step * max(1.0, abs(self.x_eq[j]))
            xp, xm = self.x_eq.copy(), self.x_eq.copy()
            xp[j] += h
            xm[j] -= h
            A[:, j] = (self.f(xp) - self.f(xm)) / (2 * h)
        return A


def discrete_spectral_radius(
    gains: PIDAGains,
    control_dt: float = 0.004,
    airframe: AirframeParams | None = None,
    altitude: float = 50.0,
) -> float:
    """Largest eigenvalue magnitude of the sampled closed loop (< 1: stable as flown)."""
    loop = HoverClosedLoop(gains, airframe or AirframeParams(), altitude)
    return float(np.abs(np.linalg.eigvals(loop.discrete_closed_loop(control_dt))).max())


def analyse(
    gains: PIDAGains, airframe: AirframeParams | None = None, altitude: float = 50.0
) -> StabilityReport:
    """Linearise about hover, take the eigenvalues and solve Eq 29 with Q = I."""
    loop = HoverClosedLoop(gains, airframe or AirframeParams(), altitude)
    A = loop.jacobian()
    eig = np.linalg.eigvals(A)
    eig = eig[np.argsort(-eig.real)]
    Q = np.eye(A.shape[0])
    P = scipy.linalg.solve_continuous_lyapunov(A.T, -Q)
    P = 0.5 * (P + P.T)
    # Relative to the size of the terms that cancel, so that it measures solver accuracy.
    scale = 2 * np.linalg.norm(A) * np.linalg.norm(P) + np.linalg.norm(Q)
    residual = float(np.linalg.norm(A.T @ P + P @ A + Q) / scale)
    return StabilityReport(
        A=A,
        eigenvalues=eig,
        max_real_part=float(eig.real.max()),
        P=P,
        P_min_eigenvalue=float(np.linalg.eigvalsh(P).min()),
        lyapunov_residual=residual,
    )
