"""Compiled single-vehicle steps of ``FlightCore``: the same components, without the glue.

``FlightCore`` runs its physics and its usual control path through these while nothing
needs the component objects' Python path (no sensor fault injected, the estimator
running on its packed state). They call the components' own compiled kernels
(``sim.airframe.rk4_step``, ``sim.sensors.sample_vehicle_into``, the estimator's
``update_*`` and the controllers' ``pida_update`` / ``mix_into``) in the order the Python
path calls them, so a flight is the same either way.

numba's on-disk cache does not notice edits to compiled functions imported from another
module: after changing one of those kernels, delete ``autopilot/vehicle/__pycache__``.
"""

from __future__ import annotations

import functools

import numba
import numpy as np

from autopilot.control.mixer import mix_into
from autopilot.control.pida import pida_update
from autopilot.estimation import complementary as est
from common.rotation import wrap_pi_scalar
from sim.airframe import rk4_step
from sim.sensors import noise_offsets, sample_vehicle_into, schedule_due

#: Bits of each step in ``physics_steps``'s result: ground contact after it, then which of the
#: IMU, magnetometer, barometer and GPS sampled.
CONTACT, IMU_DUE, MAG_DUE, BARO_DUE, GPS_DUE = 1, 2, 4, 8, 16

#: Layout of ``physics_steps``'s ``constants``: the physics step (s), then the airframe's,
#: the sensors' and the estimator's packed parameters, then whether the GPS has a 3-D fix.
_C_DT, _C_AIR = 0, 1
_AIR_SIZE, _SENSOR_SIZE, _EST_SIZE = 16, 15, 30
_C_SENSOR = _C_AIR + _AIR_SIZE
_C_EST = _C_SENSOR + _SENSOR_SIZE
_C_GPS_OK = _C_EST + _EST_SIZE
#: Layout of ``physics_steps``'s ``out``: kinematic acceleration (m/s^2, NED); the last
#: GPS fix: latitude, longitude (deg), altitude (m AMSL), NED velocity (m/s); the last IMU
#: reading: gyro (rad/s), specific force (m/s^2); magnetometer (gauss); barometer:
#: pressure (Pa), pressure altitude (m).
OUT_ACCEL, OUT_GPS, OUT_IMU, OUT_MAG, OUT_BARO, OUT_SIZE = 0, 3, 9, 15, 18, 20


def physics_constants(
    dt: float, air_params: np.ndarray, sensor_params: np.ndarray, est_params: np.ndarray,
    gps_ok: bool,
) -> np.ndarray:  # fmt: skip
    """``physics_steps``'s ``constants`` from the components' packed parameters."""
    sizes = (air_params.size, sensor_params.size, est_params.size)
    if sizes != (_AIR_SIZE, _SENSOR_SIZE, _EST_SIZE):
        raise ValueError(f"packed parameter sizes {sizes} do not match the kernel's layout")
    return np.concatenate([[dt], air_params, sensor_params, est_params, [float(gps_ok)]])


#: Width of one step's bits in ``physics_steps``'s result (step i's are shifted by i times it).
STEP_BITS = 5


@functools.cache
def any_step(bit: int, n_steps: int) -> int:
    """The mask of ``bit`` in any of ``n_steps`` steps of ``physics_steps``'s result."""
    return sum(bit << (i * STEP_BITS) for i in range(n_steps))


@numba.njit(cache=True)
def draws_due(sched, k0, n_steps, dt, draws):  # pragma: no cover - compiled
    """Normal draws the sensor samples of physics steps ``k0 + 1 .. k0 + n_steps`` take.

    Step k ends at ``k * dt`` (s). ``sched`` is the suite's ``(4, 4)`` schedule array (read,
    not advanced), ``draws`` its ``draws_per_sample()``.
    """
    s = sched.copy()
    total = 0
    for k in range(k0 + 1, k0 + n_steps + 1):
        t_us = np.rint(k * dt * 1e6)
        for i in range(4):
            if schedule_due(s[i], t_us):
                total += draws[i]
    return total


@numba.njit(cache=True)
def physics_steps(
    n_steps, k0, x, rotor_cmd, loads, constants, sched, biases, noise, draw_flags, z, shared,
    out,
):  # fmt: skip  # pragma: no cover - compiled
    """``n_steps`` physics steps from step ``k0``: each an airframe step to ``k * dt`` (s),
    then the sensors and the estimator at that time.

    ``FlightCore.step_physics`` for one vehicle: ``x`` (1, 17) and the estimator's packed
    ``z``, ``shared`` and the sensor schedules ``sched`` are advanced in place. ``loads``
    (3, 3) holds the wind (m/s, NED), force (N, NED) and torque (N m, FRD) rows, held over
    the steps; ``constants`` is ``physics_constants(...)``, ``noise`` exactly the draws of
    these steps' samples (``draws_due``), in order. ``out`` (``OUT_SIZE``) gets the last
    step's kinematic acceleration and the last readings of each sensor due. Returns, per
    step i, the bits ``CONTACT`` | ``*_DUE`` shifted left by ``i * STEP_BITS``.
    """
    dt = constants[_C_DT]
    air_params = constants[_C_AIR : _C_AIR + _AIR_SIZE]
    sensor_params = constants[_C_SENSOR : _C_SENSOR + _SENSOR_SIZE]
    est_params = constants[_C_EST : _C_EST + _EST_SIZE]
    gps_ok = constants[_C_GPS_OK] != 0.0
    accel = out[OUT_ACCEL : OUT_ACCEL + 3]
    k1 = np.empty(17)
    k2 = np.empty(17)
    k3 = np.empty(17)
    k4 = np.empty(17)
    tmp = np.empty(17)
    due = np.zeros(4, dtype=np.bool_)
    offsets = np.empty(7, dtype=np.int64)
    gyro = np.zeros(3)
    specific = np.zeros(3)
    mag = np.zeros(3)
    baro = np.zeros(3)
    geo = np.zeros(3)
    vel = np.zeros(3)
    r = np.empty(9)
    s = x[0]
    result = 0
    cursor = 0
    for step in range(n_steps):
        t = (k0 + step + 1) * dt
        v0, v1, v2 = s[3], s[4], s[5]
        contact = rk4_step(
            s, rotor_cmd[0], loads[0], loads[1], loads[2], air_params, dt, k1, k2, k3, k4, tmp
        )
        accel[0] = (s[3] - v0) / dt
        accel[1] = (s[4] - v1) / dt
        accel[2] = (s[5] - v2) / dt
        bits = CONTACT if contact else 0
        t_us = np.rint(t * 1e6)
        for i in range(4):
            due[i] = schedule_due(sched[i], t_us)
        if due[0] or due[1] or due[2] or due[3]:
            cursor = noise_offsets(due, draw_flags, cursor, offsets)
            sample_vehicle_into(
                s, accel, biases[0], sensor_params, noise, due, offsets, 0, gyro, specific,
                mag, baro, geo, vel, r,
            )  # fmt: skip
            timing = est.update_begin(shared, t, due)
            est.update_vehicle(
                z[0], t, due, timing, gyro, specific, mag, baro[1], geo, vel, gps_ok, est_params
            )
            est.update_end(z, shared, t, due, est_params)
            if due[0]:
                for j in range(3):
                    out[OUT_IMU + j] = gyro[j]
                    out[OUT_IMU + 3 + j] = specific[j]
            if due[1]:
                for j in range(3):
                    out[OUT_MAG + j] = mag[j]
            if due[2]:
                out[OUT_BARO] = baro[0]
                out[OUT_BARO + 1] = baro[1]
            if due[3]:
                for j in range(3):
                    out[OUT_GPS + j] = geo[j]
                    out[OUT_GPS + 3 + j] = vel[j]
            for i in range(4):
                if due[i]:
                    bits |= IMU_DUE << i
        result |= bits << (step * STEP_BITS)
    return result


def control_constants(
    dt: float, weight: float, arm: float, yaw_coefficient: float, f_max: float, max_speed: float
) -> np.ndarray:
    """``control_step``'s ``constants``: the control step (s), the weight (N), the arm
    length (m), the yaw moment coefficient (m), a rotor's full thrust (N) and speed (rad/s)."""
    return np.array([dt, weight, arm, yaw_coefficient, f_max, max_speed], dtype=float)


@numba.njit(cache=True)
def control_step(
    z, setpoint, setpoint_prev, measured, feed_forward, pida_state, fresh, gains, constants,
    inv, fractions, rotor_cmd,
):  # fmt: skip  # pragma: no cover - compiled
    """The PIDA loops, the yaw limit and the mixer on the packed estimate ``z`` (1, ...).

    ``FlightCore.step_control`` while the position stack flies: ``setpoint`` is
    ``[roll, pitch, yaw (rad), altitude (m above home)]``; ``setpoint_prev`` (4,) the last
    step's, replaced by it; in the channels ``measured`` (4,) flags the derivative terms
    act on the estimate alone (the setpoint's step is taken out, as the controller's
    ``derivative_on_measurement``); ``feed_forward`` the extra
    collective thrust (N). ``pida_state`` is the controller's ``integral``, ``error_prev``,
    ``d1`` and ``d2`` arrays (each (1, 4), updated in place) and ``fresh`` its (1, 4) flags.
    ``constants`` is ``control_constants(...)``, ``inv`` the mixer's inverse allocation.
    Writes the thrust fractions (4,) and the rotor speed commands (1, 4) (rad/s); returns
    the fractions' sum, added in order as ``numpy.sum`` adds four.
    """
    dt, weight, arm = constants[0], constants[1], constants[2]
    yaw_coefficient, f_max, max_speed = constants[3], constants[4], constants[5]
    roll = z[0, est.PACKED_EULER]
    pitch = z[0, est.PACKED_EULER + 1]
    yaw = z[0, est.PACKED_EULER + 2]
    altitude = -z[0, est.PACKED_POSITION + 2]
    errors = (
        setpoint[0] - roll,
        setpoint[1] - pitch,
        wrap_pi_scalar(setpoint[2] - yaw),
        setpoint[3] - altitude,
    )
    tilt = np.cos(roll) * np.cos(pitch)
    if tilt < 0.5:
        tilt = 0.5
    elif tilt > 1.0:
        tilt = 1.0
    hover = weight / tilt
    u = np.empty(4)
    state = np.empty(5)
    integral, error_prev, d1, d2 = pida_state
    for c in range(4):
        state[0] = integral[0, c]
        state[1] = error_prev[0, c]
        state[2] = d1[0, c]
        state[3] = d2[0, c]
        state[4] = 1.0 if fresh[0, c] else 0.0
        step = 0.0
        if measured[c]:
            step = setpoint[c] - setpoint_prev[c]
            if c == 2:
                step = wrap_pi_scalar(step)
        setpoint_prev[c] = setpoint[c]
        u[c] = pida_update(errors[c], step, state, gains[0, c], dt)
        integral[0, c] = state[0]
        error_prev[0, c] = errors[c]
        d1[0, c] = state[2]
        d2[0, c] = state[3]
        fresh[0, c] = False
    thrust = (hover + u[3]) + feed_forward
    # FlightCore._yaw_last, with Python's min/max semantics.
    per_rotor = thrust / 4.0
    a_roll, a_pitch = abs(u[0]), abs(u[1])
    rp = (a_pitch if a_pitch > a_roll else a_roll) / (2.0 * arm)
    hi = f_max - per_rotor - rp
    lo = per_rotor - rp
    m = lo if lo < hi else hi
    swing = m if m > 0.0 else 0.0
    limit = 4.0 * yaw_coefficient * swing
    if not abs(u[2]) <= limit:
        u[2] = limit if u[2] > 0 else -limit
    mix_into(u[:3], thrust, inv, f_max, fractions)
    for i in range(4):
        f = fractions[i]
        if not f > 0.0:  # also NaN
            f = 0.0
        elif f > 1.0:
            f = 1.0
        rotor_cmd[0, i] = max_speed * np.sqrt(f)
    return ((fractions[0] + fractions[1]) + fractions[2]) + fractions[3]
