"""Linearisation about hover, eigenvalues and the Lyapunov certificate (Sec. IV)."""

import numpy as np
import pytest

from autopilot.control.attitude_altitude import gains_from_params
from autopilot.control.pida import PIDAGains
from autopilot.params.airframe import vehicle_registry
from autopilot.scenarios.stability import HoverClosedLoop, analyse, discrete_spectral_radius
from sim.airframe import AirframeParams


def test_hover_is_an_equilibrium_of_the_closed_loop():
    loop = HoverClosedLoop(gains_from_params(vehicle_registry()), AirframeParams())
    assert loop.equilibrium_residual() < 1e-9


def test_default_gains_are_stable_with_a_positive_definite_lyapunov_matrix():
    rep = analyse(gains_from_params(vehicle_registry()))
    assert rep.max_real_part < 0
    assert rep.certified
    np.testing.assert_allclose(rep.A.T @ rep.P + rep.P @ rep.A, -np.eye(24), atol=1e-6)
    assert np.all(np.linalg.eigvalsh(rep.P) > 0)


@pytest.mark.filterwarnings('ignore:Input "a" has an eigenvalue pair')
def test_unstable_gains_are_reported_as_such():
    g = gains_from_params(vehicle_registry()).as_matrix().copy()
    g[0, 0, :] = [-1.0, 0.0, 0.0, 0.0, 0.01]  # negative roll stiffness
    rep = analyse(PIDAGains.from_matrix(g))
    assert rep.max_real_part > 0 and not rep.stable and not rep.certified


def test_linearisation_predicts_the_nonlinear_response_to_small_perturbations():
    loop = HoverClosedLoop(gains_from_params(vehicle_registry()), AirframeParams())
    A = loop.jacobian()
    dx = np.zeros(24)
    dx[0] = 1e-6  # small roll
    err = np.linalg.norm(loop.f(loop.x_eq + dx) - A @ dx)
    assert err < 1e-2 * np.linalg.norm(A @ dx)


def test_sampled_loop_agrees_with_the_continuous_one_and_flags_slow_sampling():
    gains = gains_from_params(vehicle_registry())
    cont = analyse(gains).max_real_part
    rho = discrete_spectral_radius(gains, 0.004)
    assert rho < 1.0
    # The slowest mode barely feels the sampling: |z| = exp(s T).
    assert np.log(rho) / 0.004 == pytest.approx(cont, rel=0.05)
    # Sampling the same controller 25 times slower breaks it.
    assert discrete_spectral_radius(gains, 0.1) > 1.0
