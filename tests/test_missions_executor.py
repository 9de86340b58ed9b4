"""The mission executor and the upload check, without processes: the navigator's moving
setpoint is flown by a vehicle that tracks it perfectly, so items, jumps, frames and
states can be checked tick by tick in simulated time."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.navigator.mission import MissionExecutor
from autopilot.navigator.navigator import Navigator, Phase
from autopilot.params.definitions import default_registry
from autopilot.services import mission_check as mc
from autopilot.services.mission_check import MissionResult, check_item, check_plan
from autopilot.services.mission_store import MissionItem, MissionState, MissionStore
from common.geodesy import GeoPoint, ned_to_geodetic

HOME = GeoPoint(47.397742, 8.545594, 488.0)
NAN = math.nan
DT = 0.02


def _e7(north: float, east: float) -> tuple[int, int]:
    lat, lon, _ = ned_to_geodetic(np.array([north, east, 0.0]), HOME)
    return round(float(lat) * 1e7), round(float(lon) * 1e7)


def wp(seq, north, east, z=10.0, frame=6, hold=0.0, radius=1.0, yaw=NAN) -> MissionItem:
    return MissionItem(
        seq, frame, mc.NAV_WAYPOINT, 0, 1, hold, radius, 0, yaw, *_e7(north, east), z
    )


def cmd(seq, command, p1=0.0, p2=0.0, p3=0.0, p4=0.0, frame=2) -> MissionItem:
    return MissionItem(seq, frame, command, 0, 1, p1, p2, p3, p4, 0, 0, NAN)


class Actions:
    def __init__(self) -> None:
        self.speeds: list[float] = []
        self.homes: list[tuple] = []

    def change_speed(self, speed: float) -> None:
        self.speeds.append(speed)

    def set_home(self, use_current, lat, lon, alt) -> None:
        self.homes.append((use_current, lat, lon, alt))


class Sim:
    """Executor + navigator, flown by a vehicle that is always at the setpoint."""

    def __init__(self, items: list[MissionItem]) -> None:
        self.params = default_registry()
        self.store = MissionStore()
        self.store.replace(0, items)
        self.texts: list[str] = []
        self.executor = MissionExecutor(self.store, self.params, lambda s, t: self.texts.append(t))
        self.nav = Navigator(self.params)
        self.actions = Actions()
        self.position = np.zeros(3)
        self.time_s = 0.0
        self.reached: list[int] = []
        self.nav.on_ground(self.position, 0.0)

    def step(self) -> None:
        self.executor.update(
            self.time_s, self.nav, self.position, HOME, np.zeros(3), HOME, self.actions
        )
        if self.nav.phase is not Phase.GROUND:
            sp = self.nav.update(DT, self.position)
            self.position = sp.position_ned.copy()
            if self.nav.phase.landing and self.position[2] >= 0.0:
                self.position[2] = 0.0
                self.nav.on_ground(self.position, 0.0)
        self.time_s += DT
        while self.executor.reached:
            self.reached.append(self.executor.reached.popleft())

    def run(self, until, max_s: float = 300.0) -> None:
        end = self.time_s + max_s
        while not until() and self.time_s < end:
            self.step()
        assert until(), f"not reached in {max_s} s (at {self.reached})"


def test_jump_repeats_then_the_mission_completes_on_the_ground():
    sim = Sim(
        [
            wp(0, 5, 0, 5.0),
            wp(1, 5, 5, 5.0),
            cmd(2, mc.DO_JUMP, 0, 2),  # back to 0, twice
            cmd(3, mc.DO_CHANGE_SPEED, 1, 3.0, -1),
            cmd(4, mc.NAV_LAND),
        ]
    )
    sim.executor.start()
    sim.run(lambda: sim.executor.state is MissionState.COMPLETE)
    assert sim.reached == [0, 1, 2, 0, 1, 2, 0, 1, 2, 3, 4]
    assert sim.actions.speeds == [3.0]
    assert sim.nav.phase is Phase.GROUND
    assert sim.executor.current == 4  # the last item, as PX4 reports it


def test_jump_with_negative_count_repeats_for_ever():
    sim = Sim([wp(0, 3, 0, 5.0), wp(1, 0, 3, 5.0), cmd(2, mc.DO_JUMP, 0, -1)])
    sim.executor.start()
    sim.run(lambda: sim.reached.count(2) >= 4)
    assert sim.executor.state is MissionState.ACTIVE


def test_set_current_restarts_a_completed_mission_at_that_item():
    sim = Sim([wp(0, 4, 0, 5.0), wp(1, 8, 0, 5.0)])
    sim.executor.start()
    sim.run(lambda: sim.executor.state is MissionState.COMPLETE)
    assert sim.executor.set_current(0)
    assert sim.executor.state is MissionState.ACTIVE
    sim.reached.clear()
    sim.run(lambda: sim.executor.state is MissionState.COMPLETE)
    assert sim.reached == [0, 1]
    assert not sim.executor.set_current(2)  # no such item


def test_new_mission_while_flying_one_is_flown_from_its_start():
    sim = Sim([wp(0, 30, 0, 5.0)])
    sim.executor.start()
    sim.run(lambda: sim.position[0] > 5.0)
    sim.store.replace(0, [wp(0, 0, 10, 5.0), wp(1, 0, 20, 5.0)])
    sim.run(lambda: sim.executor.state is MissionState.COMPLETE)
    assert sim.reached == [0, 1]
    assert abs(sim.position[1] - 20.0) < 1.0 and sim.position[0] < 8.0


def test_pause_keeps_the_current_item_and_resume_flies_it():
    sim = Sim([wp(0, 20, 0, 5.0), wp(1, 20, 10, 5.0)])
    sim.executor.start()
    sim.run(lambda: sim.position[0] > 3.0)
    sim.executor.pause()
    assert sim.executor.state is MissionState.PAUSED and sim.executor.current == 0
    sim.executor.start()
    sim.run(lambda: sim.executor.state is MissionState.COMPLETE)
    assert sim.reached == [0, 1]


@pytest.mark.parametrize(
    ("frame", "z", "height"),
    [(6, 12.0, 12.0), (3, 12.0, 12.0), (11, 12.0, 12.0), (10, 12.0, 12.0), (5, 500.0, 12.0),
     (0, 500.0, 12.0)],
)  # fmt: skip
def test_altitude_frames(frame, z, height):
    sim = Sim([wp(0, 0, 5, z, frame=frame, hold=1.0)])
    sim.executor.start()
    sim.run(lambda: sim.executor.state is MissionState.COMPLETE)
    assert -sim.position[2] == pytest.approx(height, abs=float(sim.params["NAV_MC_ALT_RAD"]))


def test_fly_through_keeps_speed_on_a_straight_line_and_stops_for_a_corner():
    sim = Sim([wp(0, 0, 0, 5.0), wp(1, 15, 0, 5.0, radius=2.0), wp(2, 30, 0, 5.0), wp(3, 30, 15)])
    sim.executor.start()
    speeds: dict[int, float] = {}
    while sim.executor.state is not MissionState.COMPLETE and sim.time_s < 200:
        before = sim.executor.current
        sim.step()
        v = float(np.hypot(*sim.nav.setpoint.velocity_ne))
        if sim.executor.current != before:
            speeds[before] = v  # speed at the moment the item counted as reached
    cruise = float(sim.params["MPC_XY_CRUISE"])
    assert speeds[1] > 0.8 * cruise  # straight on: flown through
    assert speeds[2] < 0.5 * cruise  # a right angle follows: braking to stop there


def test_waypoints_are_faced_unless_a_yaw_is_given():
    sim = Sim([wp(0, 0, 0, 5.0), wp(1, 0, 20, 5.0), wp(2, 0, 25, 5.0, yaw=180.0)])
    sim.executor.start()
    sim.run(lambda: sim.executor.current == 2)
    assert sim.nav.setpoint.yaw == pytest.approx(math.pi / 2, abs=0.05)  # east
    sim.run(lambda: sim.executor.state is MissionState.COMPLETE)
    assert abs(abs(sim.nav.setpoint.yaw) - math.pi) < 0.05


def _bearing_deg(sim, north: float, east: float) -> float:
    return math.degrees(math.atan2(east - sim.position[1], north - sim.position[0]))


def _yaw_error_deg(sim, want_deg: float) -> float:
    return abs((math.degrees(sim.nav.setpoint.yaw) - want_deg + 180.0) % 360.0 - 180.0)


def test_region_of_interest_turns_the_nose_until_roi_none():
    """DO_SET_ROI_LOCATION: the nose stays on the point as the vehicle flies past it, over
    the waypoints' own headings; DO_SET_ROI_NONE: waypoints are faced again."""
    roi = MissionItem(1, 6, mc.DO_SET_ROI_LOCATION, 0, 1, 0, 0, 0, 0, *_e7(20, 20), 0.0)
    sim = Sim(
        [
            wp(0, 0, 0, 5.0),
            roi,
            wp(2, 40, 0, 5.0, yaw=0.0),  # its own heading (north) loses to the ROI
            cmd(3, mc.DO_SET_ROI_NONE),
            wp(4, 40, -30, 5.0),
        ]
    )
    sim.executor.start()
    sim.run(lambda: sim.executor.current == 2)
    errors = []
    while sim.executor.current == 2:
        sim.step()
        if 10.0 < sim.position[0] < 30.0:  # passing the point: the bearing turns fast
            errors.append(_yaw_error_deg(sim, _bearing_deg(sim, 20, 20)))
    assert errors and max(errors) < 15.0
    assert sim.executor.roi_ne is None
    sim.run(lambda: sim.executor.current == 4 and sim.position[1] < -10.0)
    assert _yaw_error_deg(sim, -90.0) < 5.0  # facing the next waypoint, west
    assert any("ROI location" in t for t in sim.texts)


def test_set_home_and_payload_items():
    sim = Sim(
        [
            wp(0, 5, 0, 5.0),
            cmd(1, mc.DO_SET_HOME, 1),
            MissionItem(2, 6, mc.DO_SET_HOME, 0, 1, 0, 0, 0, 0, *_e7(10, 0), 3.0),
            cmd(3, 206, 5.0, 0, 1),  # camera trigger distance
            cmd(4, 1000, -45.0, 0.0, NAN, NAN),  # gimbal pitch/yaw
        ]
    )
    sim.executor.start()
    sim.run(lambda: sim.executor.state is MissionState.COMPLETE)
    assert sim.actions.homes[0][0] is True
    use_current, lat, lon, alt = sim.actions.homes[1]
    assert not use_current and alt == pytest.approx(HOME.alt_amsl_m + 3.0)
    assert (round(lat * 1e7), round(lon * 1e7)) == _e7(10, 0)
    assert any("camera trigger distance (5, 0, 1)" in t for t in sim.texts)
    assert any("gimbal pitch/yaw (-45, 0)" in t for t in sim.texts)


def test_loiter_time_and_delay_wait_their_seconds():
    sim = Sim(
        [
            wp(0, 0, 0, 5.0),
            MissionItem(1, 6, mc.NAV_LOITER_TIME, 0, 1, 4.0, 0, 0, NAN, *_e7(5, 0), 5.0),
            cmd(2, mc.NAV_DELAY, 3.0, -1, -1, -1),
        ]
    )
    sim.executor.start()
    sim.run(lambda: sim.executor.current == 1)
    sim.run(lambda: 1 in sim.reached)
    # Arrived, then waited.
    arrived = sim.time_s
    sim.run(lambda: 2 in sim.reached)
    assert sim.time_s - arrived == pytest.approx(3.0, abs=2 * DT)


# -- the upload check ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("item", "mission_type", "result"),
    [
        (wp(0, 1, 1), 0, None),
        (wp(0, 1, 1, frame=1), 0, MissionResult.UNSUPPORTED_FRAME),
        (wp(0, 1, 1, frame=2), 0, MissionResult.UNSUPPORTED_FRAME),
        (wp(0, 1, 1, z=NAN), 0, MissionResult.INVALID_PARAM7),
        (wp(0, 1, 1, hold=-1), 0, MissionResult.INVALID_PARAM1),
        (wp(0, 1, 1, hold=math.inf), 0, MissionResult.INVALID_PARAM1),  # corrupt, not for ever
        (wp(0, 1, 1, z=1e30), 0, MissionResult.INVALID_PARAM7),
        (wp(0, 1, 1, radius=-1e30), 0, MissionResult.INVALID_PARAM2),
        (cmd(0, mc.DO_CHANGE_SPEED, 1, 1e30), 0, MissionResult.INVALID_PARAM2),
        (cmd(0, 3000, 4), 0, MissionResult.UNSUPPORTED),
        (cmd(0, 183, 1, 1500), 0, MissionResult.UNSUPPORTED),  # DO_SET_SERVO
        (cmd(0, mc.NAV_RALLY_POINT), 0, MissionResult.UNSUPPORTED),
        (cmd(0, mc.DO_CHANGE_SPEED, 1, NAN), 0, MissionResult.INVALID_PARAM2),
        (cmd(0, 2000, 0, 0, 1), 0, None),
        (MissionItem(0, 0, 5003, 0, 1, -1.0, 0, 0, 0, *_e7(0, 0), 0.0), 1,
         MissionResult.INVALID_PARAM1),  # a circle of negative radius (0 is stored, as PX4)
        (wp(0, 1, 1), 1, MissionResult.UNSUPPORTED),
        (wp(0, 1, 1), 7, MissionResult.UNSUPPORTED),
    ],
)  # fmt: skip
def test_check_item(item, mission_type, result):
    rejection = check_item(item, mission_type)
    assert (rejection.result if rejection else None) == result


def test_check_plan_jump_targets_and_polygons():
    assert check_plan([wp(0, 1, 1), cmd(1, mc.DO_JUMP, 0, 1)], 0) is None
    assert check_plan([wp(0, 1, 1), cmd(1, mc.DO_JUMP, 5, 1)], 0).seq == 1
    assert check_plan([wp(0, 1, 1), cmd(1, mc.DO_JUMP, 1, 1)], 0).seq == 1  # itself

    def vertex(seq, n):
        return MissionItem(seq, 0, 5001, 0, 1, float(n), 0, 0, 0, *_e7(seq, 0), 0.0, 1)

    assert check_plan([vertex(s, 3) for s in range(3)], 1) is None
    assert check_plan([vertex(s, 4) for s in range(3)], 1).result is MissionResult.INVALID_PARAM1
