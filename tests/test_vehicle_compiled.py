"""The vehicle's compiled physics and control steps fly exactly as the component objects."""

from __future__ import annotations

import numpy as np

from autopilot.vehicle.vehicle import Vehicle


def _fly(vehicle: Vehicle, seconds: float, batched: bool) -> None:
    """Lockstep as the process runs it: navigation 50 Hz, control 250 Hz, physics 500 Hz."""
    for k in range(0, int(round(seconds * 500)), 2):
        if k % 10 == 0:
            vehicle.navigation_tick()
        vehicle.control_tick()
        if batched:
            vehicle.physics_ticks(2)
        else:
            vehicle.physics_tick()
            vehicle.physics_tick()


def _takeoff_and_move(batched: bool, python_path: bool) -> Vehicle:
    v = Vehicle(seed=3)
    if python_path:
        # Without the packed estimator state the core steps the component objects.
        v.core.estimator.packed_state_view = lambda: None
    v.params.set("MIS_TAKEOFF_ALT", 5.0)
    _fly(v, 3.0, batched)
    assert v.arm().accepted and v.takeoff(None).accepted
    _fly(v, 8.0, batched)
    assert v.reposition(float("nan"), float("nan"), v.origin.alt_amsl_m + 8.0, 0.5).accepted
    _fly(v, 6.0, batched)
    return v


def test_compiled_steps_fly_bit_for_bit_as_the_components():
    compiled = _takeoff_and_move(batched=True, python_path=False)
    reference = _takeoff_and_move(batched=False, python_path=True)
    assert compiled.core.estimator.packed_state_view() is not None
    np.testing.assert_array_equal(compiled.core.state.x, reference.core.state.x)
    np.testing.assert_array_equal(compiled.estimate.position_ned, reference.estimate.position_ned)
    np.testing.assert_array_equal(compiled.estimate.euler, reference.estimate.euler)
    np.testing.assert_array_equal(compiled.core.thrust_fraction, reference.core.thrust_fraction)
    assert compiled.core.last_gps.lat_deg == reference.core.last_gps.lat_deg
    assert -compiled.core.truth_position_ned[2] > 6.0
