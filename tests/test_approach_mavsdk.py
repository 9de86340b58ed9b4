"""MAVSDK's native binding reaches the vision approach through its Follow Me plugin:
``follow_me.start()`` enters it (reported as FOLLOW_ME), the vehicle announces that it
holds at the safe distance, ``follow_me.stop()`` returns to Hold."""

from __future__ import annotations

import math

import pytest
from mavsdk_helpers import native_system
from mavsdk_helpers import wait_for as _wait

pytestmark = pytest.mark.slow

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.follow_me import FollowMe  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, Telemetry  # noqa: E402

#: The paper's target face in the vehicle's local frame (paper-room, start below [0 0 -5]).
TARGET_NED = (4.926, 4.926, -1.8)


def test_follow_me_starts_and_stops_the_approach(sitl_factory):
    vehicle = sitl_factory(speed_factor=100.0, extra=["--world", "paper-room"])
    with native_system(vehicle.url) as system:
        telemetry, action, follow_me = Telemetry(system), Action(system), FollowMe(system)
        _wait(lambda: telemetry.health().is_armable, 30, "armable")
        action.set_takeoff_altitude(5.0)
        action.arm()
        action.takeoff()
        _wait(lambda: telemetry.position().relative_altitude_m > 4.8, 60, "5 m")
        _wait(lambda: telemetry.flight_mode() == FlightMode.HOLD, 30, "Hold")
        follow_me.start()
        _wait(lambda: telemetry.flight_mode() == FlightMode.FOLLOW_ME, 10, "FOLLOW_ME")
        _wait(lambda: "holding" in telemetry.status_text().text, 60, "holding")
        p = telemetry.position_velocity_ned().position
        horizontal = math.hypot(TARGET_NED[0] - p.north_m, TARGET_NED[1] - p.east_m)
        assert horizontal == pytest.approx(2.0, abs=0.25)
        assert p.down_m == pytest.approx(TARGET_NED[2], abs=0.25)
        follow_me.stop()
        _wait(lambda: telemetry.flight_mode() == FlightMode.HOLD, 10, "Hold after stop")
        action.land()
        _wait(lambda: not telemetry.armed(), 60, "disarmed")
