"""Helpers the pymavlink-client tests share: a ground-station client on a vehicle's GCS
link, and a takeoff as a ground station flies one."""

from __future__ import annotations

import math

from groundstation.mavlink_client import MavlinkClient, mavlink


def gcs_client(vehicle) -> MavlinkClient:
    """A client that talks to ``vehicle``'s GCS link (18570+N) as QGC's system 255."""
    return MavlinkClient(
        f"udpout:127.0.0.1:{18570 + vehicle.instance}", vehicle.sysid, ids=(255, 190)
    )


def take_off(client: MavlinkClient, height: float, timeout_s: float = 120.0) -> None:
    """Wait until armable, take off to ``height`` (m above home; MIS_TAKEOFF_ALT), arm and
    wait for "Takeoff complete"; AssertionError on any refusal or timeout."""
    assert client.wait_armable(60.0) is not None, "the vehicle did not become armable"
    client.param_set("MIS_TAKEOFF_ALT", height, mavlink.MAV_PARAM_TYPE_REAL32)
    nan = math.nan
    takeoff = client.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, 0, 0, nan, nan, nan, nan)
    assert takeoff is not None and takeoff.result == mavlink.MAV_RESULT_ACCEPTED, takeoff
    arm = client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert arm is not None and arm.result == mavlink.MAV_RESULT_ACCEPTED, arm
    done = client.recv("STATUSTEXT", timeout_s, lambda m: m.text == "Takeoff complete")
    assert done is not None, "the takeoff did not complete"
