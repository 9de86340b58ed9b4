"""The paper's four PIDA loops: roll, pitch, yaw and altitude (Sec. III, Table 3).

Each channel is one PIDA (Eq 25) on its tracking error. The angle channels output body
torques (N m) directly, as in Eq 11-13 where ``u_phi, u_theta, u_psi`` are torques. The
altitude channel outputs a collective thrust correction (N) added to the hover
feed-forward ``m g / (cos phi cos theta)`` so that tilting does not make the vehicle sink;
the paper leaves the operating point implicit in its linearisation about hover.

``control_vehicle`` is one vehicle's control step as the compiled closed-loop step runs
it: optional body-rate integration (``body_rates``), the four channels (their derivative
terms on the error as Eq 25, or on the estimate alone per channel), the collective thrust
(altitude loop and climb feed-forward, or an offboard thrust), the yaw limit and the mixer
(``mixer``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.control.body_rates import integrate_body_rates_into
from autopilot.control.mixer import limit_yaw, mix_into
from autopilot.control.pida import PIDAGains, pida_terms, pida_update
from autopilot.control.vehicle_model import VehicleModel
from autopilot.params.definitions import CHANNELS, GAIN_TERMS, gain_param_name
from autopilot.params.registry import ParamRegistry
from common.compiled import kernel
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


def setpoint_steps(now: np.ndarray, before: np.ndarray) -> np.ndarray:
    """How far each channel's setpoint moved, ``(N, 4)``; yaw wrapped to [-pi, pi)."""
    step = now - before
    for b in range(step.shape[0]):
        step[b, 2] = wrap_pi_scalar(step[b, 2])  # as the compiled control step wraps it
    return step


# --- compiled: one vehicle's control step, for the closed-loop step ------------------------
# A vehicle's control inputs and outputs are one row of ``CONTROL_SIZE`` floats (``CTL_*``);
# the constants of the step are ``control_constants(...)`` (``CC_*``).

#: What the rotors do: stopped, idling on the ground, or flown by the PIDA loops on an
#: attitude and altitude setpoint, or on an attitude setpoint with a given thrust.
MODE_OFF, MODE_IDLE, MODE_ALTITUDE, MODE_THRUST = 0, 1, 2, 3
#: Control row: mode; setpoint roll, pitch, yaw (rad) and altitude above home (m); thrust
#: (fraction 0..1 of full, ``MODE_THRUST``); body rates (rad/s, FRD) integrated into the
#: attitude setpoint while ``CTL_RATE_MODE`` is set; the collective thrust feed-forward
#: (N); the last step's setpoint; out: the rotors' thrust fractions and the collective
#: thrust they make (N).
CTL_MODE, CTL_SETPOINT, CTL_THRUST, CTL_RATE_MODE, CTL_RATES, CTL_FEED_FORWARD = 0, 1, 5, 6, 7, 10
CTL_SETPOINT_PREV, CTL_FRACTIONS, CTL_COLLECTIVE, CONTROL_SIZE = 11, 15, 19, 20
#: Constants: the control step (s), weight (N), arm length (m), yaw moment coefficient (m),
#: a rotor's full thrust (N), the idle thrust fraction, how far an integrated rate setpoint
#: may lead the estimated roll/pitch (rad), then per channel whether its derivative terms
#: act on the estimate alone (1.0) or on the error as Eq 25 (0.0).
CC_DT, CC_WEIGHT, CC_ARM, CC_YAW_COEFFICIENT, CC_F_MAX, CC_IDLE, CC_LEASH = range(7)
CC_MEASURED, CC_SIZE = 7, 11


def control_constants(
    dt: float,
    model: VehicleModel,
    idle_fraction: float,
    rate_leash_rad: float,
    derivative_on_measurement: tuple[bool, bool, bool, bool],
) -> np.ndarray:
    """``control_vehicle``'s constants (``CC_*``)."""
    return np.array(
        [
            dt,
            model.weight,
            model.arm_length,
            model.yaw_moment_coefficient,
            model.max_rotor_thrust,
            idle_fraction,
            rate_leash_rad,
            *(float(m) for m in derivative_on_measurement),
        ]
    )


#: What ``pida_status_of`` gives per channel, in order.
PIDA_STATUS_FIELDS = ("setpoint", "measurement", "error", "p", "i", "d", "a", "output")


def pida_status_of(ctl: np.ndarray, pida_state: np.ndarray, pida_gains: np.ndarray) -> np.ndarray:
    """The four PIDA loops at their last control step, ``(..., 4, 8)``: per channel (roll,
    pitch, yaw, altitude) ``PIDA_STATUS_FIELDS``, from control rows ``ctl`` (..., ``CONTROL_SIZE``)
    and the packed PIDA state (..., 4, 5) and gains (..., 4, 8): the setpoint the step flew
    and the measurement it compared it with (rad; altitude m above home), the error, the
    P, I, D, A terms (``autopilot.control.pida.pida_terms``) and their sum within the
    output limits (N m; altitude N beyond the hover thrust)."""
    setpoint = ctl[..., CTL_SETPOINT_PREV : CTL_SETPOINT_PREV + 4]
    error = pida_state[..., 1]
    measurement = setpoint - error
    measurement[..., 2] = (measurement[..., 2] + np.pi) % (2 * np.pi) - np.pi
    terms = pida_terms(pida_state, pida_gains)
    output = np.clip(terms.sum(axis=-1), pida_gains[..., 6], pida_gains[..., 7])
    return np.concatenate(
        (setpoint[..., None], measurement[..., None], error[..., None], terms, output[..., None]),
        axis=-1,
    )


@kernel
def control_vehicle(ctl, euler, altitude, pida_state, gains, cc, inv, u):  # pragma: no cover
    """One control step of one vehicle: PIDA loops, yaw limit and mixer, into ``ctl``.

    ``ctl`` is the vehicle's control row (``CTL_*``), ``euler`` its estimated
    ``[roll, pitch, yaw]`` (rad), ``altitude`` its estimated height above home (m);
    ``pida_state`` (4, 5) and ``gains`` (4, 8) its four channels' PIDA state and gains
    (``autopilot.control.pida``), ``cc`` ``control_constants(...)``, ``inv`` the mixer's
    inverse allocation (4, 4), ``u`` (4,) scratch space. Writes the thrust fractions and the
    collective thrust.
    """
    mode = int(ctl[CTL_MODE])
    out = ctl[CTL_FRACTIONS : CTL_FRACTIONS + 4]
    if mode < MODE_ALTITUDE:  # off or idle
        level = 0.0 if mode == MODE_OFF else cc[CC_IDLE]
        for i in range(4):
            out[i] = level
        ctl[CTL_COLLECTIVE] = 4.0 * level * cc[CC_F_MAX]
        return
    sp = ctl[CTL_SETPOINT : CTL_SETPOINT + 4]
    if ctl[CTL_RATE_MODE] != 0.0:
        integrate_body_rates_into(
            sp, euler, ctl[CTL_RATES : CTL_RATES + 3], cc[CC_DT], cc[CC_LEASH]
        )
    if mode == MODE_THRUST:
        sp[3] = altitude  # the thrust is given: the altitude channel holds (zero error)
    _pida_channels(sp, ctl[CTL_SETPOINT_PREV : CTL_SETPOINT_PREV + 4], euler, altitude,
                   pida_state, gains, cc, u)  # fmt: skip
    if mode == MODE_THRUST:
        thrust = min(max(ctl[CTL_THRUST], 0.0), 1.0) * 4.0 * cc[CC_F_MAX]
    else:
        tilt = np.cos(euler[0]) * np.cos(euler[1])
        tilt = min(max(tilt, 0.5), 1.0)
        thrust = (cc[CC_WEIGHT] / tilt + u[3]) + ctl[CTL_FEED_FORWARD]
    u[2] = limit_yaw(u[0], u[1], u[2], thrust, cc[CC_ARM], cc[CC_YAW_COEFFICIENT], cc[CC_F_MAX])
    mix_into(u[:3], thrust, inv, cc[CC_F_MAX], out)
    for i in range(4):
        f = out[i]
        if not f > 0.0:  # also NaN
            f = 0.0
        elif f > 1.0:
            f = 1.0
        out[i] = f
    ctl[CTL_COLLECTIVE] = (((out[0] + out[1]) + out[2]) + out[3]) * cc[CC_F_MAX]


@kernel(inline="always")
def _pida_channels(sp, sp_prev, euler, altitude, pida_state, gains, cc, u):  # pragma: no cover
    """The four PIDA channels on the errors of setpoint ``sp``; ``sp_prev`` becomes ``sp``.

    A channel flagged in ``cc[CC_MEASURED:]`` takes its derivative terms on the estimate
    alone: the setpoint's step since the last control step is taken out of the error's.
    """
    errors = (
        sp[0] - euler[0],
        sp[1] - euler[1],
        wrap_pi_scalar(sp[2] - euler[2]),
        sp[3] - altitude,
    )
    for c in range(4):
        step = 0.0
        if cc[CC_MEASURED + c] != 0.0:
            step = sp[c] - sp_prev[c]
            if c == 2:
                step = wrap_pi_scalar(step)
        sp_prev[c] = sp[c]
        u[c] = pida_update(errors[c], step, pida_state[c], gains[c], cc[CC_DT])
