"""Many vehicles in one process (``autopilot.vehicle.swarm_process``): each its own."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.vehicle.host import VehicleHost
from autopilot.vehicle.swarm import home_of
from autopilot.vehicle.swarm_process import SwarmProcess
from common.flight_mode import FlightMode
from common.geodesy import PX4_SITL_HOME
from groundstation.sitl import free_instance_run, instance_ports, udp_port_free

COUNT = 3
FAILURE_UNIT_GPS = 3  # MAV_CMD_INJECT_FAILURE units: FAILURE_UNIT_SENSOR_GPS
FAILURE_UNIT_MOTOR = 101
FAILURE_OFF = 1


def _fly(inject: bool) -> dict[int, np.ndarray]:
    """Three vehicles take off to 5 m and hold; with ``inject``, vehicle 1's motor 1 fails
    at 8 s. Each vehicle's true positions every 0.5 s, to 14 s."""
    base = free_instance_run(COUNT)
    hosts = [
        VehicleHost(instance=base + k, home=home_of(PX4_SITL_HOME, k, 3.0), seed=k)
        for k in range(COUNT)
    ]
    swarm = SwarmProcess(hosts, speed_factor=1e6)
    track: dict[int, list[np.ndarray]] = {k: [] for k in range(COUNT)}
    try:
        swarm.warm_up()
        for k, host in enumerate(hosts):
            v = host.vehicle
            v.params.set("SYS_FAILURE_EN", 1)
            swarm.scheduler.run(lambda: True, until_s=4.0 + k)  # armable, staggered
            assert v.arm().accepted and v.takeoff(v.home.alt_amsl_m + 5.0).accepted
        t = swarm.scheduler.sim_time_s
        while t < 14.0:
            t += 0.5
            swarm.scheduler.run(lambda: True, until_s=t)
            if inject and abs(t - 8.0) < 1e-9:
                assert hosts[1].vehicle.inject_failure(FAILURE_UNIT_MOTOR, FAILURE_OFF, 1).accepted
            for k, host in enumerate(hosts):
                track[k].append(host.vehicle.core.truth_position_ned)
        modes = [h.vehicle.mode for h in hosts]
    finally:
        swarm.close()
    assert not swarm.failed
    assert modes[0] is FlightMode.HOLD and modes[2] is FlightMode.HOLD
    return {k: np.array(v) for k, v in track.items()}


def test_a_failure_in_one_vehicle_leaves_the_others_trajectories_unchanged():
    calm, failed = _fly(inject=False), _fly(inject=True)
    for k in (0, 2):
        assert calm[k][-1][2] == pytest.approx(-5.0, abs=0.5)
        np.testing.assert_array_equal(calm[k], failed[k])
    # The failed vehicle's own flight changed: a quadcopter with a rotor off falls.
    assert not np.array_equal(calm[1], failed[1])
    assert failed[1][-1][2] > calm[1][-1][2] + 1.0


def test_a_vehicle_that_raises_is_stopped_alone():
    base = free_instance_run(2)
    hosts = [VehicleHost(instance=base + k, seed=k) for k in range(2)]
    swarm = SwarmProcess(hosts, speed_factor=1e6, prog="test")

    def broken() -> None:
        raise RuntimeError("boom")

    hosts[0].vehicle.navigation_tick = broken
    try:
        swarm.warm_up()
        swarm.scheduler.run(lambda: True, until_s=2.0)
        assert [h for h, _ in swarm.failed] == [hosts[0]]
        assert swarm.active == [hosts[1]]
        assert hosts[1].vehicle.time_s == pytest.approx(2.0)
        assert udp_port_free(instance_ports(base)[0])  # its links are closed
    finally:
        swarm.close()
