"""The airframe model: equilibria, free fall, allocation, integration accuracy, ground."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from common.rotation import euler_from_quat, quat_from_euler
from sim.airframe import (
    Airframe,
    AirframeParams,
    ExternalLoads,
    allocation_matrix,
    initial_state,
)

PARAMS = AirframeParams()


def test_hover_thrust_equals_weight_and_hover_is_an_equilibrium():
    p = PARAMS
    assert 4 * p.thrust_coefficient * p.hover_rotor_speed**2 == pytest.approx(p.mass * p.gravity)
    af = Airframe(p)
    s = initial_state(3, p, position=(0.0, 0.0, -10.0))
    af.step(s, np.full((3, 4), p.hover_rotor_speed), n_steps=5000)  # 10 s
    np.testing.assert_allclose(s.position, [[0.0, 0.0, -10.0]] * 3, atol=1e-9)
    np.testing.assert_allclose(s.velocity, 0.0, atol=1e-9)
    np.testing.assert_allclose(s.rates, 0.0, atol=1e-12)


def test_free_fall_with_rotors_stopped_follows_gravity_and_drag():
    p = AirframeParams(linear_drag=(0.0, 0.0, 0.0))
    af = Airframe(p)
    s = initial_state(1, p, position=(0.0, 0.0, -100.0), hovering=False)
    af.step(s, np.zeros((1, 4)), n_steps=1000)  # 2 s
    assert s.velocity[0, 2] == pytest.approx(p.gravity * 2.0, rel=1e-9)
    assert s.position[0, 2] == pytest.approx(-100.0 + 0.5 * p.gravity * 4.0, rel=1e-9)
    # With drag the fall speed tends to m g / k_z.
    pd = AirframeParams()
    afd = Airframe(pd)
    s = initial_state(1, pd, position=(0.0, 0.0, -5000.0), hovering=False)
    afd.step(s, np.zeros((1, 4)), n_steps=50000)
    assert s.velocity[0, 2] == pytest.approx(pd.mass * pd.gravity / pd.linear_drag[2], rel=1e-3)


def test_allocation_round_trip_and_torque_signs():
    M = allocation_matrix(PARAMS)
    forces = np.array([1.0, 2.0, 3.0, 4.0])
    np.testing.assert_allclose(np.linalg.solve(M, M @ forces), forces)
    af = Airframe(PARAMS)
    s = initial_state(1, PARAMS, position=(0, 0, -10), hovering=False)
    w = PARAMS.hover_rotor_speed
    # Rotor 2 (left) faster rolls right (positive p); rotor 3 (front) faster pitches up.
    for rotor, axis in ((1, 0), (2, 1)):
        s.x[0, 13:17] = w
        s.x[0, 13 + rotor] = 1.1 * w
        d = af.derivative(s, s.x[:, 13:17], ExternalLoads.zeros(1))
        assert d[0, 10 + axis] > 0
        assert abs(d[0, 10 + (1 - axis)]) < 1e-12  # and leaves the other tilt axis alone
    # Rotors 2 and 4 faster yaw positively (clockwise seen from above).
    s.x[0, 13:17] = [w, 1.1 * w, w, 1.1 * w]
    d = af.derivative(s, s.x[:, 13:17], ExternalLoads.zeros(1))
    assert d[0, 12] > 0


def test_gyroscopic_disturbance_of_eq14():
    p = PARAMS
    af = Airframe(p)
    s = initial_state(1, p, position=(0, 0, -10), hovering=False)
    w = p.hover_rotor_speed
    s.x[0, 13:17] = [w, w + 10, w, w + 10]  # residual speed Omega_r = +20 rad/s
    s.x[0, 10:13] = [0.0, 0.5, 0.0]  # pitch rate q
    d = af.derivative(s, s.x[:, 13:17], ExternalLoads.zeros(1))
    # p_dot = (q I_m Omega_r + (Iyy-Izz) q r - k p) / Ixx with r = p = 0.
    assert d[0, 10] == pytest.approx(0.5 * p.rotor_inertia * 20.0 / p.inertia[0])


def test_rk4_matches_scipy_reference_on_a_tumbling_flight():
    p = PARAMS
    af = Airframe(p)
    s = initial_state(
        1, p, position=(0, 0, -50), velocity_body=(1.0, 1.0, 0.0), euler=(0.2, -0.1, 0.5)
    )
    s.x[0, 10:13] = [0.3, -0.2, 0.1]
    cmd = np.array([[700.0, 820.0, 760.0, 790.0]])
    loads = ExternalLoads.zeros(1)
    x0 = s.x[0].copy()

    def rhs(_t, x):
        from sim.airframe import AirframeState

        return af.derivative(AirframeState(x[None, :].copy()), cmd, loads)[0]

    ref = solve_ivp(rhs, (0.0, 2.0), x0, method="DOP853", rtol=1e-11, atol=1e-11).y[:, -1]
    af.step(s, cmd, n_steps=1000)
    ref_q = ref[6:10] / np.linalg.norm(ref[6:10])
    np.testing.assert_allclose(s.x[0, :6], ref[:6], atol=1e-6)
    np.testing.assert_allclose(np.abs(s.x[0, 6:10] @ ref_q), 1.0, atol=1e-9)
    np.testing.assert_allclose(s.x[0, 10:], ref[10:], atol=1e-6)


def test_no_gimbal_lock_through_vertical_pitch():
    p = PARAMS
    af = Airframe(p)
    s = initial_state(1, p, position=(0, 0, -100), hovering=False)
    s.x[0, 11] = 2.0  # pitch rate 2 rad/s: passes pitch = 90 deg after ~0.8 s
    af.step(s, np.zeros((1, 4)), n_steps=1000)
    assert np.linalg.norm(s.quaternion) == pytest.approx(1.0)
    assert np.all(np.isfinite(s.x))


def test_vehicle_rests_on_the_ground_and_does_not_fall_through():
    p = PARAMS
    af = Airframe(p)
    s = initial_state(2, p, position=(0, 0, -2.0), euler=(0.1, 0.0, 0.7), hovering=False)
    contact = af.step(s, np.zeros((2, 4)), n_steps=2000)
    assert np.all(contact)
    np.testing.assert_allclose(s.position[:, 2], 0.0)
    np.testing.assert_allclose(s.velocity, 0.0)
    e = euler_from_quat(s.quaternion)
    np.testing.assert_allclose(e[:, :2], 0.0, atol=1e-12)
    np.testing.assert_allclose(e[:, 2], 0.7, atol=1e-12)
    # Full thrust lifts it off again.
    contact = af.step(s, np.full((2, 4), p.max_rotor_speed), n_steps=200)
    assert not np.any(contact)
    assert np.all(s.position[:, 2] < -0.1)


def test_batch_rows_are_independent_and_match_single_runs():
    p = PARAMS
    af = Airframe(p)
    rng = np.random.default_rng(3)
    cmds = rng.uniform(700, 850, size=(5, 4))
    batch = initial_state(5, p, position=(0, 0, -30))
    af.step(batch, cmds, n_steps=300)
    for i in range(5):
        one = initial_state(1, p, position=(0, 0, -30))
        af.step(one, cmds[i : i + 1], n_steps=300)
        np.testing.assert_array_equal(one.x[0], batch.x[i])


def test_paper_table2_yaw_coefficient_gives_almost_no_yaw_authority():
    """Why the default c is not Table 2's (see AirframeParams)."""
    p = AirframeParams.paper_table2()
    f_swing = p.weight / 4
    yaw_acc = 4 * p.yaw_moment_coefficient * f_swing / p.inertia[2]
    assert yaw_acc < 0.01  # rad/s^2
    assert 4 * AirframeParams().yaw_moment_coefficient * f_swing / p.inertia[2] > 1.0


def test_quaternion_round_trip():
    e = np.array([[0.3, -0.4, 2.5], [-1.0, 1.2, -3.0]])
    q = quat_from_euler(e[:, 0], e[:, 1], e[:, 2])
    np.testing.assert_allclose(euler_from_quat(q), e, atol=1e-12)
