"""The paper's quadcopter (Eq 1-14, Table 2) as a batched 6-DOF rigid body.

State of one vehicle, a row of ``AirframeState.x`` (shape ``(N, 17)``):

====== ===================================================== =========
slice  quantity                                              unit
====== ===================================================== =========
0:3    position of the centre of mass, local NED             m
3:6    velocity, local NED                                   m/s
6:10   attitude quaternion ``[w, x, y, z]``, body FRD -> NED  -
10:13  body rates ``[p, q, r]``, FRD                          rad/s
13:17  rotor speeds ``Omega_1..4``                            rad/s
====== ===================================================== =========

Rotor layout. Eq 7 is a plus configuration; with FRD body axes its signs place rotor 1 at
the rear (-x), rotor 2 on the left (-y), rotor 3 at the front (+x) and rotor 4 on the right
(+y). Rotors 2 and 4 turn so that their drag torque yaws the body positively, 1 and 3 the
other way, which is also the sign pattern of the residual speed Omega_r = sum (-1)^i Omega_i
in the gyroscopic disturbance of Eq 14.

Translation is integrated in NED (gravity, thrust along body -z, linear drag against the
air-relative velocity). This is Eq 8-10 written in the inertial frame: the ``rv - qw`` terms
there are the transport terms of differentiating body-frame velocity, which vanish here.
Rotation follows Eq 11-13 (Euler's equations with the Eq 14 disturbance) plus a small
linear aerodynamic damping; the rotors follow a first-order lag to their commanded speed
and make thrust ``k_f Omega^2`` (the paper gives no rotor curve, so this is our choice).

Integration is classical RK4 at a fixed step (default 2 ms, 500 Hz). Fixed-step because the
lockstep scheduler and the batch runs need the same step for every vehicle and every loop;
RK4 because the stiffest mode, the 20 ms motor lag, sits at ``lambda*dt = -0.1``, far inside
RK4's stability region, and its error is 4th order. scipy's ``solve_ivp`` is the reference in
the tests; it is not used here since its per-call overhead exceeds one 2 ms step of work.
The step is a numba kernel (cached on disk) so one vehicle and a batch of thousands both
step at compiled speed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from common.compiled import kernel
from common.rotation import quat_from_euler

STATE_SIZE = 17
#: Where the mass (kg) and the three principal moments of inertia (kg m^2) sit in the
#: packed parameter vector (``AirframeParams.as_array``).
AIR_MASS, AIR_INERTIA = 0, 4
POS = slice(0, 3)
VEL = slice(3, 6)
QUAT = slice(6, 10)
RATES = slice(10, 13)
ROTORS = slice(13, 17)

#: Sign of each rotor's drag torque about body z (Eq 7's yaw row divided by c).
ROTOR_YAW_SIGN = np.array([-1.0, 1.0, -1.0, 1.0])


@dataclass(frozen=True)
class AirframeParams:
    """Physical parameters. Table 2 of the paper unless marked as our choice.

    ``yaw_moment_coefficient`` (c in Eq 4 and 7, metres: drag torque per newton of thrust)
    is our choice, 0.016 m, not Table 2's 3e-5. With 3e-5 m the whole differential thrust
    the rotors have would give 2.4e-4 N m of yaw torque, a yaw acceleration of 0.005 rad/s^2,
    and the 30 deg yaw step of the paper's own scenario would take over 20 s; Table 2 also
    gives it the unit kg m^2, so it cannot be this ratio. 0.016 m is typical of 8-10 inch
    propellers. ``AirframeParams.paper_table2()`` keeps the printed value for comparison.
    """

    mass: float = 0.8  # kg
    arm_length: float = 0.2  # m, centre of mass to rotor axis
    gravity: float = 9.81  # m/s^2
    yaw_moment_coefficient: float = 0.016  # m (our choice, see above)
    inertia: tuple[float, float, float] = (2.28e-2, 3.10e-2, 4.40e-2)  # kg m^2
    rotor_inertia: float = 8.3e-5  # kg m^2, I_m of Eq 14
    max_rotor_speed: float = 1100.0  # rad/s (our choice)
    thrust_to_weight: float = 2.0  # all rotors at full speed over weight (our choice)
    motor_time_constant: float = 0.02  # s, first-order rotor lag (our choice)
    linear_drag: tuple[float, float, float] = (0.25, 0.25, 0.35)  # N s/m, body axes
    angular_drag: float = 2.0e-3  # N m s/rad (our choice)
    ground_down: float = 0.0  # m, NED down coordinate of the flat ground

    @classmethod
    def paper_table2(cls) -> AirframeParams:
        """Table 2 exactly as printed, including c = 3e-5 (see the class docstring)."""
        return cls(yaw_moment_coefficient=3e-5)

    @property
    def weight(self) -> float:
        """m g, N."""
        return self.mass * self.gravity

    @property
    def max_rotor_thrust(self) -> float:
        """Thrust of one rotor at full speed, N."""
        return self.thrust_to_weight * self.weight / 4.0

    @property
    def thrust_coefficient(self) -> float:
        """k_f in ``F = k_f Omega^2``, N s^2/rad^2."""
        return self.max_rotor_thrust / self.max_rotor_speed**2

    @property
    def hover_rotor_speed(self) -> float:
        """Rotor speed at which four rotors carry the weight, rad/s."""
        return float(np.sqrt(self.weight / 4.0 / self.thrust_coefficient))

    def as_array(self) -> np.ndarray:
        """Packed parameter vector read by the compiled kernels (``AIR_*`` indices)."""
        return np.array(
            [
                self.mass,
                self.arm_length,
                self.gravity,
                self.yaw_moment_coefficient,
                *self.inertia,
                self.rotor_inertia,
                self.thrust_coefficient,
                self.motor_time_constant,
                *self.linear_drag,
                self.angular_drag,
                self.ground_down,
                self.max_rotor_speed,
            ],
            dtype=np.float64,
        )


def allocation_matrix(params: AirframeParams) -> np.ndarray:
    """Eq 7: ``[tau_phi, tau_theta, tau_psi, T] = M @ [F1, F2, F3, F4]`` (N m, N)."""
    arm, c = params.arm_length, params.yaw_moment_coefficient
    return np.array(
        [
            [0.0, arm, 0.0, -arm],
            [-arm, 0.0, arm, 0.0],
            [-c, c, -c, c],
            [1.0, 1.0, 1.0, 1.0],
        ]
    )


@dataclass
class AirframeState:
    """Batched state ``x`` of shape ``(N, 17)``; see the module docstring for the layout."""

    x: np.ndarray

    @property
    def batch_size(self) -> int:
        return self.x.shape[0]

    @property
    def position(self) -> np.ndarray:
        return self.x[:, POS]

    @property
    def velocity(self) -> np.ndarray:
        return self.x[:, VEL]

    @property
    def quaternion(self) -> np.ndarray:
        return self.x[:, QUAT]

    @property
    def rates(self) -> np.ndarray:
        return self.x[:, RATES]

    @property
    def rotor_speeds(self) -> np.ndarray:
        return self.x[:, ROTORS]


def initial_state(
    n: int,
    params: AirframeParams,
    position: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0),
    velocity_body: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0),
    euler: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0),
    hovering: bool = True,
) -> AirframeState:
    """``n`` vehicles at ``position`` (NED, m) with body velocity ``[u, v, w]`` (m/s).

    With ``hovering`` the rotors already spin at hover speed, as in the paper's scenario
    that starts in flight; otherwise they are stopped.
    """
    x = np.zeros((n, STATE_SIZE))
    x[:, POS] = np.broadcast_to(np.asarray(position, dtype=float), (n, 3))
    e = np.broadcast_to(np.asarray(euler, dtype=float), (n, 3))
    q = quat_from_euler(e[:, 0], e[:, 1], e[:, 2])
    x[:, QUAT] = q
    from common.rotation import rotate_to_ned

    x[:, VEL] = rotate_to_ned(q, np.broadcast_to(np.asarray(velocity_body, float), (n, 3)))
    if hovering:
        x[:, ROTORS] = params.hover_rotor_speed
    return AirframeState(x)


@dataclass
class ExternalLoads:
    """Loads on the airframe besides rotors, gravity and drag, held over one step.

    ``wind_ned`` is the air velocity (m/s, NED) the drag acts against; ``force_ned`` an extra
    force (N); ``torque_body`` an extra torque (N m, FRD), e.g. the paper's disturbance.
    """

    wind_ned: np.ndarray
    force_ned: np.ndarray
    torque_body: np.ndarray

    @classmethod
    def zeros(cls, n: int) -> ExternalLoads:
        return cls(np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)))


@kernel
def _derivative(s, wcmd, wind, fext, text, P, out):  # pragma: no cover - compiled
    """Time derivative of one vehicle's state ``s`` into ``out`` (see module docstring)."""
    m, arm, g, c = P[0], P[1], P[2], P[3]
    ixx, iyy, izz, im = P[4], P[5], P[6], P[7]
    kf, tau_m = P[8], P[9]
    qw, qx, qy, qz = s[6], s[7], s[8], s[9]
    p, q, r = s[10], s[11], s[12]
    w1, w2, w3, w4 = s[13], s[14], s[15], s[16]
    f1, f2, f3, f4 = kf * w1 * w1, kf * w2 * w2, kf * w3 * w3, kf * w4 * w4
    thrust = f1 + f2 + f3 + f4
    # Rotation body -> NED.
    r00 = 1 - 2 * (qy * qy + qz * qz)
    r01 = 2 * (qx * qy - qw * qz)
    r02 = 2 * (qx * qz + qw * qy)
    r10 = 2 * (qx * qy + qw * qz)
    r11 = 1 - 2 * (qx * qx + qz * qz)
    r12 = 2 * (qy * qz - qw * qx)
    r20 = 2 * (qx * qz - qw * qy)
    r21 = 2 * (qy * qz + qw * qx)
    r22 = 1 - 2 * (qx * qx + qy * qy)
    # Air-relative velocity in body axes; drag is linear per body axis.
    ax_ = s[3] - wind[0]
    ay_ = s[4] - wind[1]
    az_ = s[5] - wind[2]
    ub = r00 * ax_ + r10 * ay_ + r20 * az_
    vb = r01 * ax_ + r11 * ay_ + r21 * az_
    wb = r02 * ax_ + r12 * ay_ + r22 * az_
    fbx = -P[10] * ub
    fby = -P[11] * vb
    fbz = -P[12] * wb - thrust
    out[0] = s[3]
    out[1] = s[4]
    out[2] = s[5]
    out[3] = (r00 * fbx + r01 * fby + r02 * fbz + fext[0]) / m
    out[4] = (r10 * fbx + r11 * fby + r12 * fbz + fext[1]) / m
    out[5] = (r20 * fbx + r21 * fby + r22 * fbz + fext[2]) / m + g
    out[6] = 0.5 * (-qx * p - qy * q - qz * r)
    out[7] = 0.5 * (qw * p + qy * r - qz * q)
    out[8] = 0.5 * (qw * q - qx * r + qz * p)
    out[9] = 0.5 * (qw * r + qx * q - qy * p)
    # Eq 7 torques, Eq 14 gyroscopic disturbance, Eq 11-13.
    tau_phi = arm * (f2 - f4)
    tau_theta = arm * (f3 - f1)
    tau_psi = c * (-f1 + f2 - f3 + f4)
    omega_r = -w1 + w2 - w3 + w4
    kd = P[13]
    out[10] = ((iyy - izz) * q * r + tau_phi + q * im * omega_r - kd * p + text[0]) / ixx
    out[11] = ((izz - ixx) * p * r + tau_theta - p * im * omega_r - kd * q + text[1]) / iyy
    out[12] = ((ixx - iyy) * p * q + tau_psi - kd * r + text[2]) / izz
    for i in range(4):
        out[13 + i] = (wcmd[i] - s[13 + i]) / tau_m


@kernel
def _rk4_steps(x, wcmd, wind, fext, text, P, dt, n_steps, contact):  # pragma: no cover
    """Advance every row of ``x`` by ``n_steps`` RK4 steps of ``dt`` with held inputs."""
    n = x.shape[0]
    k1 = np.empty(17)
    k2 = np.empty(17)
    k3 = np.empty(17)
    k4 = np.empty(17)
    tmp = np.empty(17)
    for _ in range(n_steps):
        for b in range(n):
            contact[b] = rk4_step(
                x[b], wcmd[b], wind[b], fext[b], text[b], P, dt, k1, k2, k3, k4, tmp
            )


@kernel
def rk4_step(s, wcmd, wind, fext, text, P, dt, k1, k2, k3, k4, tmp):  # pragma: no cover
    """One RK4 step of one vehicle's state ``s`` in place, with ground contact.

    ``k1`` .. ``tmp`` are scratch arrays of 17. Returns whether the vehicle touches the
    ground after the step. Compiled code elsewhere (the fused closed loop) calls this too.
    """
    ground = P[14]
    g = P[2]
    m = P[0]
    kf = P[8]
    _derivative(s, wcmd, wind, fext, text, P, k1)
    for j in range(17):
        tmp[j] = s[j] + 0.5 * dt * k1[j]
    _derivative(tmp, wcmd, wind, fext, text, P, k2)
    for j in range(17):
        tmp[j] = s[j] + 0.5 * dt * k2[j]
    _derivative(tmp, wcmd, wind, fext, text, P, k3)
    for j in range(17):
        tmp[j] = s[j] + dt * k3[j]
    _derivative(tmp, wcmd, wind, fext, text, P, k4)
    for j in range(17):
        s[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    qn = np.sqrt(s[6] ** 2 + s[7] ** 2 + s[8] ** 2 + s[9] ** 2)
    for j in range(6, 10):
        s[j] /= qn
    if not s[2] >= ground:
        return False
    # The ground pushes back: no penetration, no downward speed.
    s[2] = ground
    if s[5] > 0.0:
        s[5] = 0.0
    thrust = kf * (s[13] ** 2 + s[14] ** 2 + s[15] ** 2 + s[16] ** 2)
    if thrust < m * g:
        # Resting on its legs: friction stops it and it sits level, keeping yaw.
        yaw = np.arctan2(2 * (s[6] * s[9] + s[7] * s[8]), 1 - 2 * (s[8] ** 2 + s[9] ** 2))
        s[3] = 0.0
        s[4] = 0.0
        s[5] = 0.0
        s[6] = np.cos(yaw / 2)
        s[7] = 0.0
        s[8] = 0.0
        s[9] = np.sin(yaw / 2)
        s[10] = 0.0
        s[11] = 0.0
        s[12] = 0.0
    return True


@kernel
def _speeds_from_fractions(u, max_speed, out):  # pragma: no cover - compiled
    """``max_speed * sqrt(u)`` with ``u`` clipped to [0, 1] (NaN taken as 0)."""
    for i in range(u.size):
        f = u[i]
        if not f > 0.0:  # also NaN
            f = 0.0
        elif f > 1.0:
            f = 1.0
        out[i] = max_speed * np.sqrt(f)


@kernel
def rotor_commands_into(fractions, failed, P, out):  # pragma: no cover - compiled
    """One vehicle's rotor speed commands (rad/s, (4,)) for thrust ``fractions`` (4,) in
    [0, 1] (``Airframe.motor_command_to_speed``): a ``failed`` rotor gets none."""
    _speeds_from_fractions(fractions, P[15], out)
    for i in range(4):
        if failed[i]:
            out[i] = 0.0


@kernel
def _derivatives(x, wcmd, wind, fext, text, P, out):  # pragma: no cover - compiled
    for b in range(x.shape[0]):
        _derivative(x[b], wcmd[b], wind[b], fext[b], text[b], P, out[b])


@dataclass
class Airframe:
    """N quadcopters stepped together in one call.

    ``step`` takes rotor speed commands; ``motor_command_to_speed`` maps the normalised
    thrust commands that cross the autopilot boundary (0..1 of a rotor's full thrust) to
    them, so steady-state thrust is linear in the command.
    """

    params: AirframeParams = field(default_factory=AirframeParams)
    dt: float = 0.002  # s

    def __post_init__(self) -> None:
        self._p = self.params.as_array()

    @property
    def packed_params(self) -> np.ndarray:
        """``AirframeParams.as_array()``, the parameter vector compiled loops read."""
        return self._p

    def motor_command_to_speed(self, thrust_fraction: np.ndarray) -> np.ndarray:
        """Rotor speed command (rad/s) for thrust fractions ``(N, 4)`` in [0, 1]."""
        u = np.ascontiguousarray(thrust_fraction, dtype=float)
        out = np.empty(u.shape)
        _speeds_from_fractions(u.reshape(-1), self.params.max_rotor_speed, out.reshape(-1))
        return out

    def derivative(
        self, state: AirframeState, rotor_speed_cmd: np.ndarray, loads: ExternalLoads
    ) -> np.ndarray:
        """``dx/dt`` of shape ``(N, 17)`` (no ground contact), for tests and linearisation."""
        out = np.empty_like(state.x)
        _derivatives(
            np.ascontiguousarray(state.x),
            *self._inputs(state.batch_size, rotor_speed_cmd, loads),
            self._p,
            out,
        )
        return out

    def step(
        self,
        state: AirframeState,
        rotor_speed_cmd: np.ndarray,
        loads: ExternalLoads | None = None,
        n_steps: int = 1,
    ) -> np.ndarray:
        """Advance ``state`` in place by ``n_steps * dt`` seconds with inputs held.

        Returns a boolean ``(N,)`` array: which vehicles touch the ground after the step.
        """
        n = state.batch_size
        if loads is None:
            loads = ExternalLoads.zeros(n)
        contact = np.empty(n, dtype=np.bool_)
        _rk4_steps(
            state.x, *self._inputs(n, rotor_speed_cmd, loads), self._p, self.dt, n_steps, contact
        )
        return contact

    @staticmethod
    def _inputs(n: int, rotor_speed_cmd: np.ndarray, loads: ExternalLoads):
        return (
            _as_rows(rotor_speed_cmd, n, 4),
            _as_rows(loads.wind_ned, n, 3),
            _as_rows(loads.force_ned, n, 3),
            _as_rows(loads.torque_body, n, 3),
        )


def _as_rows(a, n: int, width: int) -> np.ndarray:
    """``a`` as the C-contiguous float array ``(n, width)`` the kernels read."""
    if (
        isinstance(a, np.ndarray)
        and a.shape == (n, width)
        and a.dtype == np.float64
        and a.flags.c_contiguous
    ):
        return a
    return np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=float), (n, width)))
