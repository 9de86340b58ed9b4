"""The closed-loop step: world, sensors, estimator, PIDA loops and mixer of N vehicles, compiled.

Every run flies this one function: the ``pida-sitl`` vehicle (N = 1, called between the
ticks where its Python has work), the paper's scenarios, the tuner and the benchmarks
(hundreds or thousands of vehicles at once). Per physics step ``k`` (``dt``, 500 Hz):

1. on the control ticks (every ``control_every`` steps, 250 Hz), each vehicle's control step
   (``autopilot.control.attitude_altitude.control_vehicle``: PIDA, yaw limit, mixer) turns
   its estimate and control row into thrust fractions, which the world turns into rotor
   speed commands (a failed rotor stops);
2. the world: each vehicle's disturbance loads (``sim.disturbance.loads_into``) and one RK4
   airframe step (``sim.airframe.rk4_step``) with ground contact;
3. at the step's end time, the sensors that are due (``sim.sensors.sample_vehicle_into``;
   ``sense_faulty_vehicle`` for a vehicle with a sensor fault injected), and each vehicle's
   estimator row fuses what they delivered
   (``autopilot.estimation.complementary.update_vehicle``).

With ideal sensors (``IDEAL``) the controllers read the true state and steps 3 is skipped.
Random numbers come in from the caller (``sim.vehicles.SimulatedVehicles.draw_noise``), as
many as the steps take, consumed in order through ``cursors``.

A log (``log_every`` > 0) takes one row per vehicle every ``log_every`` steps, before
that step's control (``LOG_*`` columns).

A flight whose setpoints are a schedule (scenario 1, the tuner's cases, campaign cases) is
one call of ``fly_schedule``: on each navigation tick it hands that tick's row of the
schedule to the controllers (``SCHEDULE_*`` kinds: the paper's attitude/altitude
setpoint, or rotor modes and a trajectory setpoint for the compiled position cascade,
``autopilot.control.position.track_vehicle``, on the estimate), then flies ``fly_steps``
to the next tick.

numba's on-disk cache does not notice edits to compiled functions imported from another
module: after changing one of them, delete the ``__pycache__`` folders (``make clean``).
"""

from __future__ import annotations

import numpy as np

from autopilot.control.attitude_altitude import (
    CTL_FEED_FORWARD,
    CTL_FRACTIONS,
    CTL_MODE,
    CTL_RATE_MODE,
    CTL_SETPOINT,
    MODE_ALTITUDE,
    control_vehicle,
)
from autopilot.control.position import POS_FRESH, POS_INTEGRAL, track_vehicle
from autopilot.estimation.complementary import (
    PACKED_EULER,
    PACKED_POSITION,
    PACKED_VELOCITY,
    update_vehicle,
)
from common.compiled import kernel
from common.rotation import euler_from_quat_into
from sim.airframe import rk4_step, rotor_commands_into
from sim.disturbance import loads_into, step_draws, step_loads
from sim.sensors import (
    READING_ACCEL,
    READING_BARO,
    READING_GEO,
    READING_GPS_VEL,
    READING_GYRO,
    READING_MAG,
    READING_ROWS,
    fault_noise_bases,
    noise_offsets,
    sample_vehicle_into,
    schedule_due,
    sense_faulty_vehicle,
)

#: Columns of a log row: true Euler angles, estimated Euler angles, body rates, position,
#: velocity, rotor speeds, the attitude/altitude setpoint the PIDA loops flew, the rotors'
#: commanded thrust fractions (``actuator_motors``, from the last control tick).
LOG_EULER, LOG_EULER_EST, LOG_RATES, LOG_POS, LOG_VEL, LOG_ROTORS = 0, 3, 6, 9, 12, 15
LOG_SETPOINT, LOG_FRACTIONS, LOG_WIDTH = 19, 23, 27
#: Cursors into the noise arrays (sensor, disturbance, fault) and the next log row.
CURSOR_SENSOR, CURSOR_DIST, CURSOR_FAULT, CURSOR_LOG = range(4)
#: Options of the step: the control ticks' spacing (steps), the physics step (s), whether
#: the controllers read the true state, whether the receivers report a 3-D fix, and which
#: part of a batch the arrays hold: the noise row of their first vehicle and the batch's
#: vehicles (the noise is drawn for the whole batch; a part of it flies in a thread).
OPT_CONTROL_EVERY, OPT_DT, OPT_IDEAL, OPT_GPS_OK, OPT_FIRST_ROW, OPT_ALL_ROWS, OPT_SIZE = range(7)
#: What a schedule's rows hold: ``[roll, pitch, yaw, altitude]`` (rad, m) for the PIDA
#: loops, or a rotor mode (``MODE_*``; negative: unchanged) and a trajectory setpoint row
#: (``autopilot.control.position.SP_*``) for the position cascade.
SCHEDULE_ATTITUDE_ALTITUDE, SCHEDULE_TRAJECTORY = 0, 1


@kernel
def fly_steps(k0, n_steps, options, world, sensing, estimation, control, noise, log):
    """Advance N vehicles by ``n_steps`` physics steps from step ``k0``, in place.

    - ``world`` = (x (N, 17), accel (N, 3), rotor_cmd (N, 4), failed_rotors (N, 4),
      contact (N,), airframe parameters (N, 16), dist_params, gust (N, 3), mean wind
      (N, 3), gust drive (N, 3));
    - ``sensing`` = (schedules (4, 4), biases (N, 6), sensor parameters (N, 15), draw_flags,
      readings (N, 6, 3), faults (N, 5), faulty (N,), held (N, 22), gps_time_s (N,),
      garbage (5,));
    - ``estimation`` = (rows (N, 66), params);
    - ``control`` = (rows (N, 20), pida_state (N, 4, 5), pida_gains (N, 4, 8), constants,
      inverse allocation (4, 4));
    - ``noise`` = (sensor, disturbance, fault noise, cursors (4,));
    - ``log`` = (rows (N, L, LOG_WIDTH), log_every); ``options`` (``OPT_*``).
    """  # pragma: no cover - compiled
    control_every = int(options[OPT_CONTROL_EVERY])
    dt = options[OPT_DT]
    ideal = options[OPT_IDEAL] != 0.0
    log_rows, log_every = log
    cursors = noise[3]
    # Scratch space for every step, allocated once: for one vehicle, allocating it per
    # step would be a third of the step's cost.
    rk4 = (np.empty(17), np.empty(17), np.empty(17), np.empty(17), np.empty(17))
    loads = (np.empty(3), np.zeros(3), np.zeros(3))
    control_work = (np.empty(3), np.empty(4))
    sensing_work = _sensing_work()
    for step in range(n_steps):
        k = k0 + step
        if log_every > 0 and k % log_every == 0:
            write_log_row(world, estimation, control, ideal, log_rows, cursors[CURSOR_LOG])
            cursors[CURSOR_LOG] += 1
        if k % control_every == 0:
            _control(world, estimation, control, ideal, control_work)
        _physics(k * dt, dt, int(options[OPT_FIRST_ROW]), world, noise, rk4, loads)
        if not ideal:
            _sense_and_estimate(
                (k + 1) * dt, options, world, sensing, estimation, noise, sensing_work
            )


@kernel
def fly_schedule(k0, n_steps, options, world, sensing, estimation, control, noise, log, plan):
    """``fly_steps`` from step ``k0`` for ``n_steps``, with the controllers' setpoints
    from a schedule: ``plan`` = (kind ``SCHEDULE_*``, rows (T, N, W) one per navigation
    tick, the tick's spacing (steps), the step of row 0, the cascade's state (N, 5) and
    packed gains). Row ``i`` is handed over at step ``first + i * every``.
    """  # pragma: no cover - compiled
    kind, rows, every, first, position_state, position_gains = plan
    ideal = options[OPT_IDEAL] != 0.0
    k, end = k0, k0 + n_steps
    while k < end:
        if k % every == 0:
            tick = (k - first) // every
            if kind == SCHEDULE_ATTITUDE_ALTITUDE:
                _hold_attitude_altitude(control[0], rows[tick])
            else:
                _track_schedule(world, estimation, control, ideal, rows[tick],
                                position_state, position_gains)  # fmt: skip
        stop = min((k // every + 1) * every, end)
        fly_steps(k, stop - k, options, world, sensing, estimation, control, noise, log)
        k = stop


@kernel
def _hold_attitude_altitude(ctl, rows):  # pragma: no cover - compiled
    """The PIDA setpoint of every vehicle from its ``[roll, pitch, yaw, altitude]`` row
    (``VehicleControllers.track_attitude_altitude``)."""
    for b in range(ctl.shape[0]):
        for j in range(4):
            ctl[b, CTL_SETPOINT + j] = rows[b, j]
        ctl[b, CTL_FEED_FORWARD] = 0.0


@kernel
def _track_schedule(world, estimation, control, ideal, rows, state, pg):  # pragma: no cover
    """Each vehicle's rotor mode (as ``VehicleControllers.set_modes``: a vehicle that starts
    to fly has its loops cleared) and trajectory tracking on its estimate."""
    x, z = world[0], estimation[0]
    ctl, pida_state = control[0], control[1]
    est, euler = np.empty(5), np.empty(3)
    for b in range(ctl.shape[0]):
        mode = rows[b, 0]
        if mode >= 0.0:
            old = ctl[b, CTL_MODE]
            if mode >= MODE_ALTITUDE and old < MODE_ALTITUDE:
                for c in range(pida_state.shape[1]):
                    for j in range(4):
                        pida_state[b, c, j] = 0.0
                    pida_state[b, c, 4] = 1.0
                state[b, POS_INTEGRAL] = 0.0
                state[b, POS_INTEGRAL + 1] = 0.0
                state[b, POS_FRESH] = 1.0
            if mode < MODE_ALTITUDE:
                ctl[b, CTL_RATE_MODE] = 0.0
            ctl[b, CTL_MODE] = mode
        if ideal:
            euler_from_quat_into(x[b, 6:10], euler)
            est[0], est[1], est[2], est[3], est[4] = x[b, 0], x[b, 1], x[b, 3], x[b, 4], euler[2]
        else:
            est[0], est[1] = z[b, PACKED_POSITION], z[b, PACKED_POSITION + 1]
            est[2], est[3] = z[b, PACKED_VELOCITY], z[b, PACKED_VELOCITY + 1]
            est[4] = z[b, PACKED_EULER + 2]
        track_vehicle(ctl[b], state[b], pg, est, rows[b, 1:])


@kernel
def _control(world, estimation, control, ideal, work):  # pragma: no cover - compiled
    """Every vehicle's control step, and the rotor speed commands of its thrust fractions
    (``work``: scratch arrays of 3 and 4)."""
    x, rotor_cmd, failed, air_params = world[0], world[2], world[3], world[5]
    z = estimation[0]
    ctl, pida_state, pida_gains, constants, inv = control
    euler, u = work
    for b in range(x.shape[0]):
        if ideal:
            euler_from_quat_into(x[b, 6:10], euler)
            altitude = -x[b, 2]
        else:
            for j in range(3):
                euler[j] = z[b, PACKED_EULER + j]
            altitude = -z[b, PACKED_POSITION + 2]
        control_vehicle(ctl[b], euler, altitude, pida_state[b], pida_gains[b], constants, inv, u)
        fractions = ctl[b, CTL_FRACTIONS : CTL_FRACTIONS + 4]
        rotor_commands_into(fractions, failed[b], air_params[b], rotor_cmd[b])


@kernel
def _physics(t, dt, first_row, world, noise, rk4, work):  # pragma: no cover - compiled
    """One airframe step from ``t`` (s) of every vehicle under its disturbance loads; the
    kinematic acceleration over the step goes to ``accel`` (what the accelerometer feels).
    Vehicle ``b`` reads noise row ``first_row + b``. ``rk4`` and ``work`` are scratch
    arrays (five of 17; wind, torque and force)."""
    x, accel, rotor_cmd, _, contact, air_params, dist_params, gust, wind_mean, drive = world
    dist_noise, cursors = noise[1], noise[3]
    c_torque, c_gust, cursors[CURSOR_DIST] = step_draws(t, dist_params, cursors[CURSOR_DIST])
    loads = step_loads(dist_params)
    air = (gust, wind_mean, drive)
    k1, k2, k3, k4, tmp = rk4
    wind, torque, force = work
    torque[:] = 0.0
    force[:] = 0.0
    for b in range(x.shape[0]):
        loads_into(b, first_row + b, loads, air, dist_noise, c_torque, c_gust, wind, torque)
        s = x[b]
        v0, v1, v2 = s[3], s[4], s[5]
        contact[b] = rk4_step(
            s, rotor_cmd[b], wind, force, torque, air_params[b], dt, k1, k2, k3, k4, tmp
        )
        accel[b, 0] = (s[3] - v0) / dt
        accel[b, 1] = (s[4] - v1) / dt
        accel[b, 2] = (s[5] - v2) / dt


@kernel
def _sensing_work():  # pragma: no cover - compiled
    """Scratch arrays of ``_sense_and_estimate``."""
    return (
        np.zeros(4, dtype=np.bool_), np.empty(7, dtype=np.int64), np.empty(5, dtype=np.int64),
        np.zeros(4, dtype=np.bool_), np.zeros((READING_ROWS, 3)), np.empty(9),
        np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3),
    )  # fmt: skip


@kernel
def _sense_and_estimate(t, options, world, sensing, estimation, noise, work):  # pragma: no cover
    """The sensors due at ``t`` (s), then each vehicle's estimator on what they delivered
    (``work``: ``_sensing_work()``)."""
    x, accel = world[0], world[1]
    sched, biases, sensor_params, draw_flags, readings, faults, faulty, held, gps_time, garbage = (
        sensing
    )
    z, est_params = estimation
    sensor_noise, fault_noise, cursors = noise[0], noise[2], noise[3]
    due, offsets, bases, delivered, scratch, r, gyro, specific, mag, baro, geo, vel = work
    t_us = np.rint(t * 1e6)
    for i in range(4):
        due[i] = schedule_due(sched[i], t_us)
    if not (due[0] or due[1] or due[2] or due[3]):
        return
    first, n = int(options[OPT_FIRST_ROW]), int(options[OPT_ALL_ROWS])
    cursors[CURSOR_SENSOR] = noise_offsets(due, draw_flags, cursors[CURSOR_SENSOR], offsets)
    cursors[CURSOR_FAULT] = fault_noise_bases(due, garbage, n, cursors[CURSOR_FAULT], bases)
    shared_noise = draw_flags[7] == 1
    gps_ok = options[OPT_GPS_OK] != 0.0
    # One vehicle's readings at a time in arrays of their own (``work``): slicing the
    # batch's arrays per vehicle would cost a reference count each, a large part of this
    # loop. They start from zeros each call, as fresh arrays would.
    delivered[:] = False
    scratch[:] = 0.0
    for a in (gyro, specific, mag, baro, geo, vel):
        a[:] = 0.0
    for b in range(x.shape[0]):
        row = 0 if shared_noise else first + b
        got = due
        if faulty[b]:
            sense_faulty_vehicle(
                x[b], accel[b], biases[b], sensor_params[b], sensor_noise, due, offsets, row,
                faults[b], held[b], fault_noise, bases, n, readings[b], delivered, scratch, r,
            )  # fmt: skip
            got = delivered
            _load_reading(readings, b, gyro, specific, mag, baro, geo, vel)
        else:
            sample_vehicle_into(
                x[b], accel[b], biases[b], sensor_params[b], sensor_noise, due, offsets, row,
                gyro, specific, mag, baro, geo, vel, r,
            )  # fmt: skip
            _keep_reading(readings, b, due, gyro, specific, mag, baro, geo, vel)
        if got[3]:
            gps_time[b] = t
        update_vehicle(z[b], t, got, gyro, specific, mag, baro[1], geo, vel, gps_ok, est_params)


@kernel(inline="always")
def _keep_reading(readings, b, due, gyro, specific, mag, baro, geo, vel):  # pragma: no cover
    """Store vehicle ``b``'s ``due`` readings as its latest (``sim.sensors.READING_*``)."""
    for j in range(3):
        if due[0]:
            readings[b, READING_GYRO, j] = gyro[j]
            readings[b, READING_ACCEL, j] = specific[j]
        if due[1]:
            readings[b, READING_MAG, j] = mag[j]
        if due[2]:
            readings[b, READING_BARO, j] = baro[j]
        if due[3]:
            readings[b, READING_GEO, j] = geo[j]
            readings[b, READING_GPS_VEL, j] = vel[j]


@kernel(inline="always")
def _load_reading(readings, b, gyro, specific, mag, baro, geo, vel):  # pragma: no cover
    """Vehicle ``b``'s latest readings into the arrays the estimator reads."""
    for j in range(3):
        gyro[j] = readings[b, READING_GYRO, j]
        specific[j] = readings[b, READING_ACCEL, j]
        mag[j] = readings[b, READING_MAG, j]
        baro[j] = readings[b, READING_BARO, j]
        geo[j] = readings[b, READING_GEO, j]
        vel[j] = readings[b, READING_GPS_VEL, j]


@kernel
def write_log_row(world, estimation, control, ideal, log_rows, index):  # pragma: no cover
    """One log row per vehicle at ``log_rows[:, index]`` (``LOG_*`` columns)."""
    x = world[0]
    z = estimation[0]
    ctl = control[0]
    euler = np.empty(3)
    for b in range(x.shape[0]):
        row = log_rows[b, index]
        euler_from_quat_into(x[b, 6:10], euler)
        for j in range(3):
            row[LOG_EULER + j] = euler[j]
            row[LOG_EULER_EST + j] = euler[j] if ideal else z[b, PACKED_EULER + j]
            row[LOG_RATES + j] = x[b, 10 + j]
            row[LOG_POS + j] = x[b, j]
            row[LOG_VEL + j] = x[b, 3 + j]
        for j in range(4):
            row[LOG_ROTORS + j] = x[b, 13 + j]
            row[LOG_SETPOINT + j] = ctl[b, CTL_SETPOINT + j]
            row[LOG_FRACTIONS + j] = ctl[b, CTL_FRACTIONS + j]
