"""pytest plugin: start real ``pida-sitl`` vehicle processes for integration tests.

Fixtures:

- ``sitl_factory``: call it (``sitl_factory(speed_factor=20)``) to start a vehicle; every
  vehicle started is stopped when the test ends.
- ``sitl_vehicle``: one vehicle at speed factor 10, started for the test.

Each vehicle gets a free SITL instance number: instances 1..9 are tried from a random
start, skipping any whose vehicle ports (14580+N, 18570+N) or client port (14540+N) are
taken, so test runs side by side (or a developer's own SITL on instance 0) do not collide;
if the vehicle still loses a race for a port it is started on the next instance.
Use it from a ``conftest.py`` with ``pytest_plugins = ["groundstation.pytest_plugin"]``.
"""

from __future__ import annotations

import pytest

from groundstation.sitl import (  # noqa: F401 - re-exported for tests
    SitlVehicle,
    instance_ports,
    start_vehicle,
    udp_port_free,
)


@pytest.fixture
def sitl_factory():
    started: list[SitlVehicle] = []

    def factory(speed_factor: float = 10.0, extra: list[str] | None = None) -> SitlVehicle:
        vehicle = start_vehicle(speed_factor, extra)
        started.append(vehicle)
        return vehicle

    yield factory
    for vehicle in started:
        vehicle.stop()


@pytest.fixture
def sitl_vehicle(sitl_factory) -> SitlVehicle:
    return sitl_factory()
