"""The tuner's flight objective: deterministic under common random numbers, rejecting
candidates without the stability margin, and measuring what its terms name."""

from __future__ import annotations

import numpy as np

from autopilot.control.attitude_altitude import gains_from_params
from autopilot.params.airframe import vehicle_registry
from autopilot.tuning import flight_cases
from autopilot.tuning.objective import REJECTED, FlightObjective, stability_margin

HAND = gains_from_params(vehicle_registry("hand-design")).as_matrix()[0]
SETPOINT_WEIGHTED = (True, True, True, False)
STEP_1M = flight_cases.CASES[0]


def _objective(**kw) -> FlightObjective:
    return FlightObjective(vehicle_registry(), SETPOINT_WEIGHTED, seeds=(1,), **kw)


def test_candidates_are_scored_on_equal_terms_whatever_the_batch():
    objective = _objective(cases=(STEP_1M,))
    alone = objective.evaluate(HAND[None])
    softer = HAND.copy()
    softer[:, 0] *= 0.7
    together = objective.evaluate(np.stack([softer, HAND, HAND]))
    assert together.total[1] == together.total[2] == alone.total[0]
    assert together.total[0] != together.total[1]
    assert set(alone.terms) == {
        "paper-steps/eq22",
        "position-1m/tracking",
        "position-1m/overshoot",
        "position-1m/settling",
        "motor-noise",
        "saturation",
    }


def test_a_candidate_without_the_stability_margin_is_rejected_unflown():
    no_integral = HAND.copy()
    no_integral[:, 1] = 0.0  # integrators neutral: an eigenvalue at 0
    assert stability_margin(no_integral) < 0.05 < stability_margin(HAND)
    objective = _objective(cases=(STEP_1M,))
    ev = objective.evaluate(np.stack([no_integral, HAND]))
    assert ev.rejected.tolist() == [True, False]
    assert ev.total[0] == REJECTED and ev.total[1] < REJECTED
    assert np.isnan(ev.raw["motor-noise"][0])  # never flown


def test_more_derivative_gain_passes_more_sensor_noise_to_the_motors():
    objective = _objective(cases=())
    sharper = HAND.copy()
    sharper[:3, 2] *= 3.0
    ev = objective.evaluate(np.stack([HAND, sharper]))
    noise = ev.raw["motor-noise"]
    assert noise[1] > 1.5 * noise[0]
    assert ev.terms["motor-noise"][1] > ev.terms["motor-noise"][0]


def test_the_reference_is_the_navigators_moving_setpoint():
    ref = flight_cases.reference(flight_cases.CASES[2], vehicle_registry())  # 60 m leg
    speed = np.linalg.norm(ref.velocity_ne, axis=1)
    assert 10.0 < speed.max() <= 12.0  # 12 m/s asked, braking at 2 m/s^2 caps it
    assert np.allclose(ref.position[-1], [60.0, 0.0, -10.0])
    assert 1.0 < ref.arrival_s < 20.0
