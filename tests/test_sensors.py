"""Sensor suite, geodesy and disturbances of the simulated world."""

from __future__ import annotations

import numpy as np
import pytest

from common.atmosphere import isa_altitude_m, isa_pressure_pa, isa_temperature_c
from common.geodesy import (
    EARTH_RADIUS_M,
    PX4_SITL_HOME,
    GeoPoint,
    geodetic_to_ned,
    ned_point_to_geodetic,
    ned_to_geodetic,
)
from common.rotation import quat_from_euler, rotate_to_body
from sim.airframe import STATE_SIZE, AirframeParams, AirframeState
from sim.disturbance import DisturbanceParams, Disturbances
from sim.sensors import SensorParams, SensorSuite

DT = 0.002
G = 9.81


def make_state(
    n: int = 1,
    position=(0.0, 0.0, 0.0),
    velocity=(0.0, 0.0, 0.0),
    euler=(0.0, 0.0, 0.0),
    rates=(0.0, 0.0, 0.0),
) -> AirframeState:
    x = np.zeros((n, STATE_SIZE))
    x[:, 0:3] = position
    x[:, 3:6] = velocity
    e = np.broadcast_to(np.asarray(euler, dtype=float), (n, 3))
    x[:, 6:10] = quat_from_euler(e[:, 0], e[:, 1], e[:, 2])
    x[:, 10:13] = rates
    return AirframeState(x)


def run_suite(suite: SensorSuite, state: AirframeState, seconds: float, accel=None):
    accel = np.zeros((state.batch_size, 3)) if accel is None else accel
    return [suite.sample(k * DT, state, accel) for k in range(round(seconds / DT))]


# --- geodesy -----------------------------------------------------------------------------


def test_home_is_px4_sitl_default():
    assert (PX4_SITL_HOME.lat_deg, PX4_SITL_HOME.lon_deg, PX4_SITL_HOME.alt_amsl_m) == (
        47.397742,
        8.545594,
        488.0,
    )


def test_ned_geodetic_round_trip_batched():
    rng = np.random.default_rng(0)
    ned = rng.uniform(-5000.0, 5000.0, size=(7, 5, 3))
    lat, lon, alt = ned_to_geodetic(ned, PX4_SITL_HOME)
    assert lat.shape == lon.shape == alt.shape == (7, 5)
    back = geodetic_to_ned(lat, lon, alt, PX4_SITL_HOME)
    np.testing.assert_allclose(back, ned, atol=1e-6)


def test_projection_is_equidistant_from_home():
    home = GeoPoint(10.0, 20.0, 100.0)
    lat, lon, alt = ned_to_geodetic(np.array([[1000.0, 0.0, -5.0], [0.0, 0.0, 0.0]]), home)
    assert lat[0] == pytest.approx(10.0 + np.degrees(1000.0 / EARTH_RADIUS_M), abs=1e-12)
    assert lon[0] == pytest.approx(20.0, abs=1e-12)
    assert alt[0] == pytest.approx(105.0)
    assert (lat[1], lon[1], alt[1]) == (10.0, 20.0, 100.0)
    # Any direction: the great-circle distance from home equals the planar distance.
    ned = np.array([[3000.0, 4000.0, 0.0]])
    lat, lon, _ = ned_to_geodetic(ned, home)
    p1, p2 = np.radians([home.lat_deg, lat[0]])
    dl = np.radians(lon[0] - home.lon_deg)
    arc = np.arccos(np.sin(p1) * np.sin(p2) + np.cos(p1) * np.cos(p2) * np.cos(dl))
    assert arc * EARTH_RADIUS_M == pytest.approx(5000.0, abs=1e-6)


def test_geodetic_to_ned_of_home_is_origin():
    ned = geodetic_to_ned(PX4_SITL_HOME.lat_deg, PX4_SITL_HOME.lon_deg, 488.0)
    np.testing.assert_array_equal(ned, [0.0, 0.0, 0.0])


# --- schedules ---------------------------------------------------------------------------


def test_sensor_rates_count_exactly():
    suite = SensorSuite(1, SensorParams(), rng=np.random.default_rng(0))
    samples = run_suite(suite, make_state(), 10.0)
    counts = {
        name: sum(getattr(s, name) is not None for s in samples)
        for name in ("gyro", "accel", "mag", "baro", "gps")
    }
    assert counts == {"gyro": 2500, "accel": 2500, "mag": 500, "baro": 500, "gps": 100}
    first_second = samples[:500]
    assert sum(s.gps is not None for s in first_second) == 10
    assert all((s.gyro is None) == (s.accel is None) for s in samples)


def test_rates_hold_with_accumulated_float_time_and_odd_rates():
    params = SensorParams(imu_rate_hz=300.0, gps_rate_hz=7.0, baro_rate_hz=0.0)
    suite = SensorSuite(1, params, rng=np.random.default_rng(0))
    state, accel = make_state(), np.zeros((1, 3))
    t, imu, gps, baro = 0.0, 0, 0, 0
    for _ in range(5000):  # 10 s, time summed the way a naive loop would
        s = suite.sample(t, state, accel)
        imu += s.gyro is not None
        gps += s.gps is not None
        baro += s.baro is not None
        t += DT
    assert abs(imu - 3000) <= 1
    assert abs(gps - 70) <= 1
    assert baro == 0


# --- readings ----------------------------------------------------------------------------


def test_accelerometer_at_rest_reads_minus_g():
    suite = SensorSuite(3, SensorParams.ideal(), rng=np.random.default_rng(0))
    s = suite.sample(0.0, make_state(3, euler=(0.0, 0.0, 1.0)), np.zeros((3, 3)))
    np.testing.assert_allclose(s.accel, np.tile([0.0, 0.0, -G], (3, 1)), atol=1e-12)
    noisy = SensorSuite(200, SensorParams(), rng=np.random.default_rng(1))
    samples = run_suite(noisy, make_state(200), 0.2)
    accel = np.array([s.accel for s in samples if s.accel is not None])
    mean = accel.mean(axis=(0, 1))
    assert mean == pytest.approx([0.0, 0.0, -G], abs=0.02)
    # Per vehicle the error is the constant turn-on bias plus white noise.
    np.testing.assert_allclose(
        accel.mean(axis=0), noisy.accel_bias + np.array([0.0, 0.0, -G]), atol=0.02
    )
    assert accel.std(axis=0).mean() == pytest.approx(SensorParams().accel_noise_std, rel=0.1)


def test_ideal_sensors_are_exact():
    euler = np.array([[0.3, -0.2, 2.0], [-0.1, 0.4, -1.0]])
    state = make_state(
        2,
        position=(120.0, -40.0, -30.0),
        velocity=(3.0, -1.0, 0.5),
        euler=euler,
        rates=(0.1, -0.2, 0.3),
    )
    accel_ned = np.array([[1.0, 2.0, -0.5], [0.0, -1.0, 0.3]])
    params = SensorParams.ideal()
    s = SensorSuite(2, params, rng=np.random.default_rng(0)).sample(0.0, state, accel_ned)
    np.testing.assert_array_equal(s.gyro, state.rates)
    q = state.quaternion
    np.testing.assert_allclose(s.accel, rotate_to_body(q, accel_ned - [0, 0, G]), atol=1e-12)
    field = np.tile(params.earth_field_ned, (2, 1))
    np.testing.assert_allclose(s.mag, rotate_to_body(q, field), atol=1e-15)
    np.testing.assert_allclose(s.baro.altitude_amsl_m, 518.0, atol=1e-7)
    np.testing.assert_array_equal(s.gps.vel_ned, state.velocity)
    np.testing.assert_allclose(
        geodetic_to_ned(s.gps.lat_deg, s.gps.lon_deg, s.gps.alt_amsl_m), state.position, atol=1e-6
    )
    assert s.gps.fix_type.tolist() == [3, 3]
    assert s.gps.satellites_visible.tolist() == [10, 10]


def test_earth_field_is_zurichs():
    b = SensorParams().earth_field_ned
    assert np.linalg.norm(b) == pytest.approx(0.48)
    assert np.degrees(np.arctan2(b[2], np.hypot(b[0], b[1]))) == pytest.approx(63.0)
    assert np.degrees(np.arctan2(b[1], b[0])) == pytest.approx(2.5)


@pytest.mark.parametrize("yaw_deg", [-170.0, -45.0, 0.0, 30.0, 135.0])
def test_magnetometer_heading_matches_yaw(yaw_deg):
    params = SensorParams.ideal()
    suite = SensorSuite(1, params, rng=np.random.default_rng(0))
    s = suite.sample(0.0, make_state(euler=(0.0, 0.0, np.radians(yaw_deg))), np.zeros((1, 3)))
    heading = params.mag_declination_deg - np.degrees(np.arctan2(s.mag[0, 1], s.mag[0, 0]))
    assert (heading - yaw_deg + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=1e-9)
    assert s.mag[0, 2] > 0.0  # the field points down in the northern hemisphere


def test_barometer_follows_isa_altitude():
    assert isa_pressure_pa(0.0) == pytest.approx(101325.0)
    assert isa_pressure_pa(11000.0) == pytest.approx(22632.0, rel=1e-3)
    assert isa_temperature_c(0.0) == pytest.approx(15.0)
    assert isa_altitude_m(isa_pressure_pa(488.0)) == pytest.approx(488.0, abs=1e-9)
    params = SensorParams()
    suite = SensorSuite(500, params, rng=np.random.default_rng(2))
    s = suite.sample(0.0, make_state(500, position=(0.0, 0.0, -50.0)), np.zeros((500, 3)))
    assert s.baro.altitude_amsl_m.mean() == pytest.approx(538.0, abs=0.02)
    metres_per_pa = 50.0 / (isa_pressure_pa(488.0) - isa_pressure_pa(538.0))
    assert s.baro.altitude_amsl_m.std() == pytest.approx(
        params.baro_noise_std * metres_per_pa, rel=0.15
    )
    assert s.baro.temperature_c[0] == pytest.approx(15.0 - 6.5 * 0.538)


def test_gps_noise_and_round_trip():
    params = SensorParams()
    suite = SensorSuite(2000, params, rng=np.random.default_rng(4))
    state = make_state(2000, position=(250.0, -80.0, -40.0), velocity=(2.0, 1.0, 0.0))
    s = suite.sample(0.0, state, np.zeros((2000, 3)))
    ned = geodetic_to_ned(s.gps.lat_deg, s.gps.lon_deg, s.gps.alt_amsl_m, suite.home)
    err = ned - state.position
    assert np.abs(err.mean(axis=0)).max() < 0.05
    assert err[:, :2].std() == pytest.approx(params.gps_horizontal_noise_std, rel=0.1)
    assert err[:, 2].std() == pytest.approx(params.gps_vertical_noise_std, rel=0.1)
    verr = s.gps.vel_ned - state.velocity
    assert verr.std() == pytest.approx(params.gps_velocity_noise_std, rel=0.1)
    assert np.all(s.gps.eph_m == params.gps_eph_m)


def test_same_seed_same_samples_bit_for_bit():
    state = make_state(3, position=(5.0, 6.0, -7.0), euler=(0.1, 0.2, 0.3), rates=(0.1, 0, 0))
    runs = []
    for seed in (7, 7, 8):
        suite = SensorSuite(3, SensorParams(), rng=np.random.default_rng(seed))
        runs.append(run_suite(suite, state, 0.3))
    same = different = True
    for a, b, c in zip(*runs, strict=True):
        for name in ("gyro", "accel", "mag"):
            if getattr(a, name) is not None:
                same &= np.array_equal(getattr(a, name), getattr(b, name))
                different &= not np.array_equal(getattr(a, name), getattr(c, name))
        if a.gps is not None:
            same &= np.array_equal(a.gps.lat_deg, b.gps.lat_deg)
            same &= np.array_equal(a.gps.vel_ned, b.gps.vel_ned)
        if a.baro is not None:
            same &= np.array_equal(a.baro.pressure_pa, b.baro.pressure_pa)
    assert same
    assert different


# --- disturbances ------------------------------------------------------------------------


def test_disturbance_off_by_default():
    dist = Disturbances(4, DisturbanceParams(), AirframeParams(), np.random.default_rng(0))
    loads = dist.loads(5.0, DT)
    assert not loads.torque_body.any() and not loads.wind_ned.any() and not loads.force_ned.any()


@pytest.mark.parametrize(("channel", "axis"), [("roll", 0), ("pitch", 1), ("yaw", 2)])
def test_white_noise_torque_statistics(channel, axis):
    airframe = AirframeParams()
    params = DisturbanceParams(channel=channel, sigma=1.0, start_time_s=1.0)
    dist = Disturbances(2000, params, airframe, np.random.default_rng(5))
    before = [dist.loads(k * DT, DT).torque_body for k in range(500)]  # 0 .. 0.998 s
    assert not np.any(before)
    after = np.array([dist.loads(1.0 + k * DT, DT).torque_body for k in range(20)])
    inertia = airframe.inertia[axis]
    assert after[..., axis].std() == pytest.approx(inertia, rel=0.02)
    assert abs(after[..., axis].mean()) < 0.02 * inertia
    others = [i for i in range(3) if i != axis]
    assert not after[..., others].any()
    # Redrawn every step: consecutive steps are uncorrelated.
    corr = np.corrcoef(after[:-1, :, axis].ravel(), after[1:, :, axis].ravel())[0, 1]
    assert abs(corr) < 0.02


def test_paper_scenario_disturbance():
    p = DisturbanceParams.paper_scenario()
    assert (p.channel, p.mean, p.sigma, p.start_time_s) == ("roll", 0.0, 1.0, 1.0)
    with pytest.raises(ValueError):
        DisturbanceParams(channel="sideways")


def test_wind_mean_and_gusts():
    params = DisturbanceParams(wind_ned=(3.0, -2.0, 0.0), gust_std=(1.0, 1.0, 0.5))
    dist = Disturbances(4000, params, AirframeParams(), np.random.default_rng(6))
    dt = 0.01
    first = dist.loads(0.0, dt).wind_ned
    for k in range(1, 200):  # 2 s = one gust time constant
        last = dist.loads(k * dt, dt).wind_ned
    for w in (first, last):
        np.testing.assert_allclose(w.mean(axis=0), [3.0, -2.0, 0.0], atol=0.05)
        np.testing.assert_allclose(w.std(axis=0), [1.0, 1.0, 0.5], rtol=0.05)
    gust0, gust1 = first - params.wind_ned, last - params.wind_ned
    corr = np.corrcoef(gust0[:, 0], gust1[:, 0])[0, 1]
    assert corr == pytest.approx(np.exp(-199 * dt / params.gust_time_constant_s), abs=0.05)


def test_disturbances_seeded():
    params = DisturbanceParams(start_time_s=0.0, gust_std=1.0)
    a = Disturbances(3, params, AirframeParams(), np.random.default_rng(9))
    b = Disturbances(3, params, AirframeParams(), np.random.default_rng(9))
    for k in range(10):
        la, lb = a.loads(k * DT, DT), b.loads(k * DT, DT)
        assert np.array_equal(la.torque_body, lb.torque_body)
        assert np.array_equal(la.wind_ned, lb.wind_ned)


def test_one_point_geodetic_agrees_with_the_batched_projection():
    home = GeoPoint(47.397742, 179.9999, 488.0)  # east across the antimeridian too
    for ned in ([0.0, 0.0, 0.0], [120.5, -33.25, -40.0], [-2500.0, 1800.0, 12.0], [0, 50, 0]):
        one = ned_point_to_geodetic(*ned, home)
        lat, lon, alt = ned_to_geodetic(np.array(ned, float), home)
        assert one == pytest.approx((float(lat), float(lon), float(alt)), abs=1e-9)
