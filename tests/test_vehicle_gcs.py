"""``pida-gcs`` against a real vehicle: status, params, a flight, refusals, exit codes."""

from __future__ import annotations

import pytest
from gcs_runner import run_gcs as gcs

from groundstation.pytest_plugin import instance_ports, udp_port_free

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def vehicle():
    from groundstation.pytest_plugin import start_vehicle

    v = start_vehicle(speed_factor=50.0)
    yield v
    v.stop()


def test_status_and_params(vehicle):
    out = gcs(vehicle.instance, "status")
    assert out.returncode == 0, out.stderr
    assert "mode Hold" in out.stdout and "disarmed" in out.stdout
    out = gcs(vehicle.instance, "param", "set", "MIS_TAKEOFF_ALT", "4")
    assert out.returncode == 0 and out.stdout.strip() == "MIS_TAKEOFF_ALT 4"
    out = gcs(vehicle.instance, "param", "set", "COM_RCL_EXCEPT", "4")
    assert out.returncode == 0 and out.stdout.strip() == "COM_RCL_EXCEPT 4"
    out = gcs(vehicle.instance, "param", "get", "COM_RCL_EXCEPT")
    assert out.stdout.strip() == "COM_RCL_EXCEPT 4"
    out = gcs(vehicle.instance, "param", "set", "MIS_TAKEOFF_ALT", "500")
    assert out.returncode == 1 and "refused" in out.stderr
    out = gcs(vehicle.instance, "param", "list")
    assert out.returncode == 0 and "PIDA_ROLL_KP" in out.stdout
    assert len(out.stdout.splitlines()) > 50


def test_refusals_and_usage(vehicle):
    out = gcs(vehicle.instance, "mode", "mission")
    assert out.returncode == 1
    assert len(out.stderr.strip().splitlines()) == 1 and "denied" in out.stderr
    out = gcs(vehicle.instance, "goto", "1", "2")
    assert out.returncode == 2


def test_flight(vehicle):
    assert gcs(vehicle.instance, "param", "set", "RTL_RETURN_ALT", "8").returncode == 0
    # Each pida-gcs run takes a wall second or so to start, many simulated seconds at this
    # speed: keep the vehicle from disarming itself on the ground between two of them.
    assert gcs(vehicle.instance, "param", "set", "COM_DISARM_PRFLT", "-1").returncode == 0
    for args in (
        ("arm",),
        ("takeoff", "--wait"),
        ("goto", "10", "5", "6", "--wait"),
        ("rtl", "--wait"),
    ):
        out = gcs(vehicle.instance, *args)
        assert out.returncode == 0, (args, out.stderr)
    out = gcs(vehicle.instance, "status")
    assert "disarmed" in out.stdout and "on ground" in out.stdout


def test_no_vehicle_times_out():
    free = next(i for i in range(20, 40) if all(udp_port_free(p) for p in instance_ports(i)))
    out = gcs(free, "status", timeout=30)
    assert out.returncode == 3
    assert len(out.stderr.strip().splitlines()) == 1
