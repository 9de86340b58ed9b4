"""One flight stack: the ``pida-sitl`` vehicle and a headless batch fly the same step.

The vehicle's flight stack is flown in-process (no sockets) through arming, a takeoff and a
reposition; what it handed its controllers on every navigation tick (the rotors' modes and
the trajectory setpoint) is replayed through the batch path (``ClosedLoopSim``) for one
vehicle and for a thousand with the same seed (common random numbers), and the true
trajectories agree: bit for bit for one vehicle, to floating-point tolerance for a thousand
(whose position cascade runs on arrays instead of floats).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from autopilot.closed_loop import ClosedLoopSim, LoopConfig, ScheduledSetpoint
from autopilot.control.attitude_altitude import gains_from_params
from autopilot.control.position import PositionGains
from autopilot.params.definitions import derivative_on_estimate
from autopilot.vehicle.core import PHYSICS_HZ
from autopilot.vehicle.vehicle import Vehicle
from common.records import TrajectorySetpoint, TrajectorySetpoints
from sim.airframe import AirframeParams, initial_state
from sim.disturbance import DisturbanceParams

pytestmark = pytest.mark.slow

SEED = 7
TICK = 10  # physics steps per navigation tick


def _fly_vehicle():
    """The vehicle's flight: per navigation tick, what it handed its controllers and the
    true state at the tick; the flight's physics steps."""
    v = Vehicle(seed=SEED)
    v.params.set("MIS_TAKEOFF_ALT", 5.0)
    ticks: list[tuple[np.ndarray, TrajectorySetpoint]] = []
    truth: list[np.ndarray] = []

    def fly(seconds: float) -> None:
        for k in range(round(seconds * PHYSICS_HZ)):
            if k % TICK == 0:
                truth.append(v.core.state.x[0].copy())
                v.navigation_tick()
                sp = dataclasses.replace(
                    v.core.setpoint,
                    position_ned=v.core.setpoint.position_ned.copy(),
                    velocity_ne=v.core.setpoint.velocity_ne.copy(),
                )
                ticks.append((v.core.controllers.modes.copy(), sp))
            v.physics_tick()

    fly(2.0)
    assert v.arm().accepted and v.takeoff(None).accepted
    fly(7.0)
    assert v.reposition(47.397790, 8.545680, v.origin.alt_amsl_m + 8.0, 0.7).accepted
    fly(7.0)
    assert -v.core.truth_position_ned[2] > 6.0
    return v, ticks, np.array(truth)


def _replay(v: Vehicle, ticks, n: int, reference: bool = False):
    """The same flight through the batch path, ``n`` vehicles of the vehicle's seed (through
    the component objects with ``reference``)."""
    config = LoopConfig(
        common_random_numbers=True,
        disturbance=DisturbanceParams(channel=None),
        home=v.origin,
        derivative_on_estimate=derivative_on_estimate(v.params),
    )
    params = AirframeParams()
    sim = ClosedLoopSim(
        initial_state(n, params, hovering=False),
        gains_from_params(v.params),
        params,
        config,
        PositionGains.from_params(v.params),
        seed=SEED,
        reference=reference,
    )

    def setpoint(t: float) -> ScheduledSetpoint:
        modes, sp = ticks[round(t * PHYSICS_HZ) // TICK]
        return ScheduledSetpoint(np.repeat(modes, n), TrajectorySetpoints.of(sp, n))

    log = sim.run(len(ticks) * TICK / PHYSICS_HZ, setpoint)
    return log


@pytest.fixture(scope="module")
def vehicle_flight():
    return _fly_vehicle()


def test_one_batch_vehicle_flies_the_vehicle_bit_for_bit(vehicle_flight):
    v, ticks, truth = vehicle_flight
    log = _replay(v, ticks, 1)
    # The log's rows every 5 steps; the vehicle's at its ticks, every 10.
    np.testing.assert_array_equal(log.position[0, :-1:2], truth[:, 0:3])
    np.testing.assert_array_equal(log.velocity[0, :-1:2], truth[:, 3:6])
    np.testing.assert_array_equal(log.rotor_speed[0, :-1:2], truth[:, 13:17])


def test_a_thousand_batch_vehicles_fly_the_vehicle(vehicle_flight):
    v, ticks, truth = vehicle_flight
    log = _replay(v, ticks, 1000)
    for b in (0, 499, 999):
        np.testing.assert_allclose(log.position[b, :-1:2], truth[:, 0:3], rtol=0, atol=1e-6)
        np.testing.assert_allclose(log.velocity[b, :-1:2], truth[:, 3:6], rtol=0, atol=1e-6)
    spread = np.abs(log.position - log.position[:1]).max()
    assert spread < 1e-6


def test_the_component_objects_fly_the_same_flight(vehicle_flight):
    """The compiled step against the reference path, on the ground, idling, taking off."""
    v, ticks, truth = vehicle_flight
    log = _replay(v, ticks, 2, reference=True)
    for b in range(2):
        np.testing.assert_allclose(log.position[b, :-1:2], truth[:, 0:3], rtol=0, atol=1e-6)
        np.testing.assert_allclose(log.rotor_speed[b, :-1:2], truth[:, 13:17], rtol=0, atol=1e-3)
