"""The complementary-filter estimator against ground truth."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from autopilot.estimation import Estimator, EstimatorParams, estimate_from_truth
from autopilot.estimation.reference import ReferenceEstimator
from common.geodesy import GeoPoint
from common.rotation import euler_from_quat, quat_from_euler, wrap_pi
from sim.airframe import (
    STATE_SIZE,
    Airframe,
    AirframeParams,
    AirframeState,
    ExternalLoads,
    initial_state,
)
from sim.sensors import SensorParams, SensorSuite

DT = 0.002
G = 9.81


def kinematic_state(n: int, euler=(0.0, 0.0, 0.0)) -> AirframeState:
    x = np.zeros((n, STATE_SIZE))
    e = np.broadcast_to(np.asarray(euler, dtype=float), (n, 3))
    x[:, 6:10] = quat_from_euler(e[:, 0], e[:, 1], e[:, 2])
    return AirframeState(x)


def errors(est, state: AirframeState) -> dict[str, float]:
    """Worst error over the batch: angles in degrees, lengths in metres."""
    truth = euler_from_quat(state.quaternion)
    return {
        "tilt": np.degrees(np.abs(wrap_pi(est.euler[:, :2] - truth[:, :2]))).max(),
        "yaw": np.degrees(np.abs(wrap_pi(est.euler[:, 2] - truth[:, 2]))).max(),
        "xy": np.abs(est.position_ned[:, :2] - state.position[:, :2]).max(),
        "z": np.abs(est.position_ned[:, 2] - state.position[:, 2]).max(),
        "vel": np.abs(est.velocity_ned - state.velocity).max(),
        "rates": np.abs(est.rates - state.rates).max(),
    }


def fly_hover(sensor_params: SensorParams, n: int, seconds: float, seed: int = 1):
    """Open-loop hover of the real airframe; worst errors over the last half of the run."""
    airframe_params = AirframeParams()
    airframe = Airframe(airframe_params, dt=DT)
    yaw = np.linspace(-2.5, 2.5, n)
    euler = np.stack((np.zeros(n), np.zeros(n), yaw), axis=1)
    state = initial_state(n, airframe_params, position=(3.0, -4.0, -10.0), euler=euler)
    rotor_cmd = np.full((n, 4), airframe_params.hover_rotor_speed)
    loads = ExternalLoads.zeros(n)
    suite = SensorSuite(n, sensor_params, rng=np.random.default_rng(seed))
    estimator = Estimator(n)
    worst = dict.fromkeys(("tilt", "yaw", "xy", "z", "vel", "rates"), 0.0)
    steps = round(seconds / DT)
    for k in range(steps):
        accel = airframe.derivative(state, rotor_cmd, loads)[:, 3:6]
        est = estimator.update(suite.sample(k * DT, state, accel))
        if k >= steps // 2:
            for key, value in errors(est, state).items():
                worst[key] = max(worst[key], value)
        airframe.step(state, rotor_cmd, loads)
    return worst, est, suite


def test_hover_with_ideal_sensors_tracks_truth_closely():
    worst, est, _ = fly_hover(SensorParams.ideal(), n=3, seconds=4.0)
    assert worst["tilt"] < 1e-3 and worst["yaw"] < 1e-3
    assert worst["xy"] < 1e-3 and worst["z"] < 1e-3 and worst["vel"] < 1e-3
    assert worst["rates"] < 1e-9
    assert est.attitude_valid.all() and est.position_valid.all() and est.altitude_valid.all()


def test_hover_with_noisy_sensors_stays_close_to_truth():
    worst, est, suite = fly_hover(SensorParams(), n=6, seconds=24.0)
    # A horizontal accelerometer bias b is indistinguishable from a tilt of b/g: that part
    # of the tilt error no estimator removes without manoeuvres.
    floor = np.degrees(np.abs(suite.accel_bias[:, :2]).max() / G)
    assert worst["tilt"] < floor + 0.5
    assert worst["yaw"] < 3.0
    assert worst["xy"] < 0.35
    assert worst["z"] < 0.15
    assert worst["vel"] < 0.15
    assert worst["rates"] < 0.02
    np.testing.assert_allclose(est.gyro_bias, suite.gyro_bias, atol=2e-3)


def accelerate_tilted(params: EstimatorParams, seconds: float, seed: int = 3):
    """Vehicles held at 10 deg roll, accelerating sideways as that tilt of thrust makes them."""
    n, roll, yaw = 4, np.radians(10.0), 0.6
    state = kinematic_state(n, euler=(roll, 0.0, yaw))
    accel = np.tile(G * np.tan(roll) * np.array([-np.sin(yaw), np.cos(yaw), 0.0]), (n, 1))
    suite = SensorSuite(n, SensorParams(), rng=np.random.default_rng(seed))
    estimator = Estimator(n, params)
    start = np.array([0.0, 0.0, -20.0])
    rolls = []
    for k in range(round(seconds / DT)):
        t = k * DT
        state.x[:, 0:3] = start + 0.5 * accel * t * t
        state.x[:, 3:6] = accel * t
        est = estimator.update(suite.sample(t, state, accel))
        rolls.append(est.euler[:, 0])
    return np.degrees(np.array(rolls)), est, state, suite


def test_tilt_estimate_converges_in_steady_accelerated_flight():
    rolls, est, state, suite = accelerate_tilted(EstimatorParams(), seconds=20.0)
    # Initialised as if at rest, the estimate starts near level and must find the 10 deg.
    assert abs(rolls[0]).max() < 1.0
    floor = np.degrees(np.abs(suite.accel_bias[:, 1]).max() / G)
    late = rolls[round(12.0 / DT) :]
    assert np.abs(late - 10.0).max() < floor + 0.6
    assert errors(est, state)["vel"] < 0.2


def test_without_acceleration_compensation_the_tilt_reads_level():
    rolls, *_ = accelerate_tilted(EstimatorParams(accel_compensation=False), seconds=6.0)
    assert np.abs(rolls[-1]).max() < 3.0


def test_position_waits_for_gps_then_converges_to_it():
    n = 2
    state = kinematic_state(n, euler=(0.0, 0.0, 1.0))
    velocity = np.array([[2.0, -1.0, 0.0], [0.0, 0.0, -0.5]])
    start = np.array([[40.0, -25.0, -12.0], [-10.0, 5.0, -3.0]])
    suite = SensorSuite(n, SensorParams(), rng=np.random.default_rng(11))
    estimator = Estimator(n)
    zero_accel = np.zeros((n, 3))
    for k in range(round(12.0 / DT)):
        t = k * DT
        state.x[:, 0:3] = start + velocity * t
        state.x[:, 3:6] = velocity
        sample = suite.sample(t, state, zero_accel)
        if t < 1.0:
            sample = dataclasses.replace(sample, gps=None)
        est = estimator.update(sample)
        if k == round(0.9 / DT):
            assert est.attitude_valid.all() and est.altitude_valid.all()
            assert not est.position_valid.any()
            # The barometer alone already gives the height.
            assert np.abs(est.position_ned[:, 2] - state.position[:, 2]).max() < 0.3
        if k == round(1.0 / DT):
            assert est.position_valid.all()
    err = errors(est, state)
    assert err["xy"] < 0.3 and err["z"] < 0.15 and err["vel"] < 0.1


def test_position_invalid_after_gps_loss_and_per_vehicle_fix():
    n = 2
    state = kinematic_state(n)
    suite = SensorSuite(n, SensorParams.ideal(), rng=np.random.default_rng(0))
    estimator = Estimator(n)
    zero = np.zeros((n, 3))
    for k in range(round(1.0 / DT)):
        sample = suite.sample(k * DT, state, zero)
        if sample.gps is not None:
            no_fix = sample.gps.fix_type.copy()
            no_fix[1] = 0
            sample = dataclasses.replace(
                sample, gps=dataclasses.replace(sample.gps, fix_type=no_fix)
            )
        est = estimator.update(sample)
    assert est.position_valid.tolist() == [True, False]
    for k in range(round(1.0 / DT), round(2.5 / DT)):
        est = estimator.update(dataclasses.replace(suite.sample(k * DT, state, zero), gps=None))
    assert not est.position_valid.any()
    assert est.altitude_valid.all()  # the barometer still reports


def test_initial_attitude_from_accelerometer_and_magnetometer():
    euler = np.radians([[20.0, -10.0, 120.0], [-5.0, 30.0, -60.0], [0.0, 0.0, 179.0]])
    state = kinematic_state(3, euler=euler)
    suite = SensorSuite(3, SensorParams.ideal(), rng=np.random.default_rng(0))
    est = Estimator(3).update(suite.sample(0.0, state, np.zeros((3, 3))))
    assert est.attitude_valid.all() and est.heading_valid.all()
    np.testing.assert_allclose(wrap_pi(est.euler - euler), 0.0, atol=1e-9)


def test_declination_is_used_for_heading():
    state = kinematic_state(1, euler=(0.0, 0.0, 0.5))
    sensors = SensorParams.ideal(mag_declination_deg=15.0)
    suite = SensorSuite(1, sensors, rng=np.random.default_rng(0))
    sample = suite.sample(0.0, state, np.zeros((1, 3)))
    right = Estimator(1, EstimatorParams(mag_declination_deg=15.0)).update(sample)
    wrong = Estimator(1, EstimatorParams(mag_declination_deg=0.0)).update(sample)
    assert right.euler[0, 2] == pytest.approx(0.5, abs=1e-9)
    assert wrong.euler[0, 2] == pytest.approx(0.5 - np.radians(15.0), abs=1e-9)


def test_estimates_are_reproducible_and_never_change_once_returned():
    state = kinematic_state(2, euler=(0.1, 0.0, 0.0))
    results = []
    for _ in range(2):
        suite = SensorSuite(2, SensorParams(), rng=np.random.default_rng(21))
        estimator = Estimator(2, home=GeoPoint(-33.9, 151.2, 20.0))
        held = estimator.update(suite.sample(0.0, state, np.zeros((2, 3))))
        snapshot = {f.name: np.copy(getattr(held, f.name)) for f in dataclasses.fields(held)}
        for k in range(1, 400):
            est = estimator.update(suite.sample(k * DT, state, np.zeros((2, 3))))
        for name, value in snapshot.items():
            assert np.array_equal(getattr(held, name), value), name
        results.append(est)
    for f in dataclasses.fields(results[0]):
        assert np.array_equal(getattr(results[0], f.name), getattr(results[1], f.name))


def test_estimate_from_truth_matches_state():
    params = AirframeParams()
    euler = np.array([[0.1, -0.2, 0.3], [0.0, 0.5, -2.0]])
    state = initial_state(
        2, params, position=(1.0, 2.0, -3.0), velocity_body=(1, 0, 0), euler=euler
    )
    state.x[:, 10:13] = [[0.1, 0.2, 0.3], [-0.1, 0.0, 0.05]]
    accel = np.array([[0.5, 0.0, -0.1], [0.0, 0.0, 0.0]])
    est = estimate_from_truth(state, time_s=4.0, acceleration_ned=accel)
    np.testing.assert_array_equal(est.position_ned, state.position)
    np.testing.assert_array_equal(est.velocity_ned, state.velocity)
    np.testing.assert_array_equal(est.quaternion, state.quaternion)
    np.testing.assert_array_equal(est.rates, state.rates)
    np.testing.assert_array_equal(est.acceleration_ned, accel)
    np.testing.assert_allclose(est.euler, euler, atol=1e-12)
    assert est.time_s == 4.0
    assert not est.gyro_bias.any() and not est.accel_bias_down.any()
    for flag in (est.attitude_valid, est.heading_valid, est.altitude_valid, est.position_valid):
        assert flag.dtype == bool and flag.all()
    state.x[:, 0:3] = 99.0  # the estimate is a snapshot, not a view
    assert est.position_ned[0, 0] == 1.0
    assert not estimate_from_truth(state).acceleration_ned.any()


def test_tilt_tracks_a_vehicle_swinging_side_to_side():
    """2 m lateral sine at 0.2 Hz: roll swings +-18 deg as the vehicle accelerates."""
    n, amplitude, omega = 2, 2.0, 2 * np.pi * 0.2
    state = kinematic_state(n)
    suite = SensorSuite(n, SensorParams(), rng=np.random.default_rng(5))
    estimator = Estimator(n)
    worst = 0.0
    for k in range(round(20.0 / DT)):
        t = k * DT
        accel_e = -amplitude * omega**2 * np.sin(omega * t)
        jerk_e = -amplitude * omega**3 * np.cos(omega * t)
        roll = np.arctan(accel_e / G)
        state.x[:, 0:3] = [0.0, amplitude * np.sin(omega * t), -10.0]
        state.x[:, 3:6] = [0.0, amplitude * omega * np.cos(omega * t), 0.0]
        state.x[:, 6:10] = quat_from_euler(roll, 0.0, 0.0)
        state.x[:, 10] = (jerk_e / G) / (1.0 + (accel_e / G) ** 2)
        accel = np.tile([0.0, accel_e, 0.0], (n, 1))
        est = estimator.update(suite.sample(t, state, accel))
        if t > 10.0:
            worst = max(worst, errors(est, state)["tilt"])
    floor = np.degrees(np.abs(suite.accel_bias[:, :2]).max() / G)
    assert worst < floor + 1.0


def test_compiled_rows_match_the_numpy_reference_from_the_first_reading():
    """The compiled row updates, initialisation included, against the numpy reference."""
    airframe_params = AirframeParams()
    airframe = Airframe(airframe_params, dt=DT)
    n = 3
    euler = np.stack((np.full(n, 0.05), np.zeros(n), np.linspace(-2.0, 2.0, n)), axis=1)
    state = initial_state(n, airframe_params, position=(1.0, -2.0, -10.0), euler=euler)
    hover = airframe_params.hover_rotor_speed
    rotor_cmd = hover * np.array([[1.0, 1.01, 1.0, 0.99]] * n)
    loads = ExternalLoads.zeros(n)
    suite = SensorSuite(n, SensorParams(), rng=np.random.default_rng(4))
    compiled, reference = Estimator(n), ReferenceEstimator(n)
    held = None
    for k in range(1500):
        accel = airframe.derivative(state, rotor_cmd, loads)[:, 3:6]
        sample = suite.sample(k * DT, state, accel)
        a, b = compiled.update(sample), reference.update(sample)
        if k == 700:
            held = {f.name: np.copy(getattr(a, f.name)) for f in dataclasses.fields(a)}
            held_estimate = a
        for f in dataclasses.fields(a):
            x, y = getattr(a, f.name), getattr(b, f.name)
            if f.name == "time_s" or np.asarray(y).dtype == bool:
                assert np.array_equal(x, y), f.name
            else:
                np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-9, err_msg=f.name)
        airframe.step(state, rotor_cmd, loads)
    for name, value in held.items():
        assert np.array_equal(getattr(held_estimate, name), value), name
