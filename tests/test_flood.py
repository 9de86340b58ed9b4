"""Floods of any kind neither stall the simulation nor pause its heartbeats; bounded work."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from groundstation.flood import KINDS, Flood, VehicleWatch
from groundstation.mavlink_client import MavlinkClient
from groundstation.sitl import instance_ports

pytestmark = pytest.mark.slow

SPEED = 10.0
#: The aim: under 1000 messages a second the vehicle keeps this share of its speed factor.
KEPT = 0.9
LONGEST_HEARTBEAT_GAP_S = 1.5


@pytest.fixture
def watched(sitl_factory):
    vehicle = sitl_factory(speed_factor=SPEED)
    watch = VehicleWatch(instance_ports(vehicle.instance)[2], vehicle.sysid)
    try:
        deadline = time.monotonic() + 10.0
        while len(watch.clock) < 20 and time.monotonic() < deadline:
            time.sleep(0.1)  # the vehicle has found the listener (its probe, twice a second)
        yield vehicle, watch
    finally:
        watch.close()


def test_a_flood_of_every_kind_keeps_the_speed_factor_and_the_heartbeats(watched):
    vehicle, watch = watched
    gcs = ("127.0.0.1", instance_ports(vehicle.instance)[1])
    for kind in KINDS:
        with Flood(gcs, vehicle.sysid, kind, rate_hz=1000.0, seed=3) as flood:
            time.sleep(0.5)
            start = time.monotonic()
            time.sleep(2.0)
            end = time.monotonic()
        assert flood.sent >= 2000, kind
        speed = watch.speed_factor(start, end)
        gap = watch.longest_heartbeat_gap(start, end)
        assert speed >= KEPT * SPEED, f"{kind}: speed factor {speed:.1f} of {SPEED:g}"
        assert gap <= LONGEST_HEARTBEAT_GAP_S, f"{kind}: heartbeats paused {gap:.2f} s"
    assert vehicle.alive()
    client = MavlinkClient(f"udpout:127.0.0.1:{gcs[1]}", vehicle.sysid, ids=(250, 190))
    try:
        assert client.param_get("MIS_TAKEOFF_ALT") is not None, "the vehicle still answers"
    finally:
        client.close()


def _count(client: MavlinkClient, kind: str, seconds: float) -> list:
    got = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        m = client.conn.recv_match(type=kind, blocking=True, timeout=0.1)
        if m is not None:
            got.append(m)
    return got


def test_repeated_list_requests_give_one_list_and_replies_go_to_the_requester(sitl_factory):
    vehicle = sitl_factory(speed_factor=1.0)
    port = instance_ports(vehicle.instance)[1]
    asker = MavlinkClient(f"udpout:127.0.0.1:{port}", vehicle.sysid, ids=(250, 190))
    bystander = MavlinkClient(f"udpout:127.0.0.1:{port}", vehicle.sysid, ids=(251, 190))
    try:
        for _ in range(10):
            asker.conn.mav.param_request_list_send(vehicle.sysid, 1)
        values = _count(asker, "PARAM_VALUE", 2.0)
        count = values[0].param_count
        # PX4 restarts its list: ten requests give one list's worth, not ten.
        assert count <= len(values) < 2 * count
        assert {v.param_index for v in values} == set(range(count))
        assert _count(bystander, "PARAM_VALUE", 0.2) == [], "a list goes to its requester"

        asker.conn.mav.command_long_send(
            vehicle.sysid, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0,
        )  # fmt: skip
        assert _count(asker, "AUTOPILOT_VERSION", 1.0)
        assert _count(bystander, "AUTOPILOT_VERSION", 0.3) == []
    finally:
        asker.close()
        bystander.close()
