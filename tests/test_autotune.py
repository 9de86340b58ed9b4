"""The in-flight autotune: MAV_CMD_DO_AUTOTUNE_ENABLE as QGroundControl sends it to PX4."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.params.airframe import vehicle_registry
from autopilot.params.definitions import CHANNELS, gain_param_name
from autopilot.params.registry import read_param_file
from autopilot.vehicle.autotune import PROGRESS_BANDS, Stage
from autopilot.vehicle.vehicle import Vehicle
from common.records import Result, VehicleCommand
from groundstation.mavlink_client import MavlinkClient, px4_mode

pytestmark = pytest.mark.slow

HOLD = px4_mode(4, 3)
AUTOTUNE = mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE
KP = [gain_param_name(ch, "KP") for ch in CHANNELS]
#: Manoeuvres per channel in these tests (the fewest the vehicle accepts is 6).
EVALS = 8


def _poor_gains_file(path) -> dict[str, float]:
    """A parameter file with every kp of the vehicle's gains halved."""
    shipped = vehicle_registry()
    poor = {name: shipped[name] / 2 for name in KP}
    path.write_text("".join(f"{n} {v}\n" for n, v in {**poor, "PIDA_AT_EVALS": EVALS}.items()))
    return poor


def _hover(c: MavlinkClient) -> None:
    assert c.wait_armable() is not None
    ack = c.command(mavlink.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, math.nan, math.nan, math.nan, math.nan)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert c.wait_heartbeat(lambda m: m.custom_mode == HOLD, timeout=60) is not None
    c.wait_sim(3.0)


def _true_position(msg) -> np.ndarray:
    """HIL_STATE_QUATERNION's position as local north/east (m, about the first fix) and
    altitude (m)."""
    return np.array([msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3])


def _poll_until_done(c: MavlinkClient, truth: list, timeout_sim_s: float = 900.0):
    """Poll DO_AUTOTUNE_ENABLE as QGroundControl does until the tune ends; the true
    positions seen meanwhile go to ``truth``. Returns the last ACK."""
    start = c.sim_s
    while c.sim_s - start < timeout_sim_s:
        for _ in range(20):
            msg = c.recv("HIL_STATE_QUATERNION", 0.05)
            if msg is not None:
                truth.append(_true_position(msg))
        ack = None
        for _ in range(5):
            ack = c.command(AUTOTUNE, 1)
            if ack is not None:
                break
        assert ack is not None, "the vehicle stopped answering"
        if ack.result != mavlink.MAV_RESULT_IN_PROGRESS:
            return ack
    raise AssertionError("the autotune did not finish")


def test_poor_gains_are_autotuned_in_flight_and_the_result_persists(tmp_path, sitl_factory):
    params_file = tmp_path / "instance.params"
    poor = _poor_gains_file(params_file)
    vehicle = sitl_factory(speed_factor=10.0, extra=["--params", str(params_file)])
    c = MavlinkClient(vehicle.pymavlink_url, vehicle.sysid)
    _hover(c)
    c.command(
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 2e4
    )
    hover = c.recv("HIL_STATE_QUATERNION", 3.0)
    assert hover is not None

    ack = c.command(AUTOTUNE, 1)
    assert ack.result == mavlink.MAV_RESULT_IN_PROGRESS and ack.progress < 20
    truth: list[np.ndarray] = []
    ack = _poll_until_done(c, truth)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ack.progress == 100
    assert "Autotune done: gains applied and saved" in c.texts
    # Its objective (the offline objective's terms on the live manoeuvres, channel by
    # channel): "Autotune roll: score 12.3 -> 8.1", never worse, better in all.
    scores = [t for t in c.texts if t.startswith("Autotune ") and " score " in t]
    assert len(scores) == 4
    pairs = [tuple(float(v) for v in t.split("score ")[1].split(" -> ")) for t in scores]
    assert all(end <= start for start, end in pairs)
    assert sum(end for _, end in pairs) < sum(start for start, _ in pairs)

    # Inside a 2 m box round the hover point all along (true position, as streamed).
    origin = _true_position(hover)
    metres = np.array([111_320.0, 111_320.0 * math.cos(math.radians(origin[0])), 1.0])
    offsets = (np.array(truth) - origin) * metres
    assert len(offsets) > 100
    worst = np.abs(offsets).max(axis=0)
    assert worst.max() < 2.0, f"left the box: north, east, up {worst}"

    # Saved to the instance's file and kept on restart.
    saved = read_param_file(params_file)
    assert any(abs(saved[n] - poor[n]) > 1e-6 for n in KP)
    c.close()
    vehicle.stop()
    again = sitl_factory(speed_factor=10.0, extra=["--params", str(params_file)])
    c = MavlinkClient(again.pymavlink_url, again.sysid)
    for name in KP:
        assert c.param_get(name).param_value == pytest.approx(saved[name], rel=1e-6)
    c.close()


def test_an_operator_command_aborts_the_tune_and_the_old_gains_stay(tmp_path, sitl_factory):
    params_file = tmp_path / "instance.params"
    params_file.write_text(f"PIDA_AT_EVALS {EVALS}\n")
    vehicle = sitl_factory(speed_factor=10.0, extra=["--params", str(params_file)])
    c = MavlinkClient(vehicle.pymavlink_url, vehicle.sysid)
    _hover(c)
    kp = {name: c.param_get(name).param_value for name in KP}
    assert c.command(AUTOTUNE, 1).result == mavlink.MAV_RESULT_IN_PROGRESS
    while (ack := c.command(AUTOTUNE, 1)) is None or ack.progress < PROGRESS_BANDS["roll"][0] + 2:
        assert ack is None or ack.result == mavlink.MAV_RESULT_IN_PROGRESS
        c.wait_sim(2.0)
    # The operator asks for Hold again: any command ends the tune.
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3).result == 0
    assert c.recv("STATUSTEXT", 5.0, lambda m: m.text.startswith("Autotune aborted")) is not None
    assert c.command(AUTOTUNE, 1).result == mavlink.MAV_RESULT_FAILED
    assert {name: c.param_get(name).param_value for name in KP} == kp
    assert read_param_file(params_file) == {"PIDA_AT_EVALS": EVALS}
    c.close()


class _InProcess:
    """A vehicle flown in this process, 50 navigation ticks a second of simulated time."""

    def __init__(self) -> None:
        params = vehicle_registry()
        params.set("PIDA_AT_EVALS", EVALS)
        self.v = Vehicle(params=params)

    def command(self, command: int, *params: float, alt: float = math.nan):
        """The command through the vehicle's inbox, as the MAVLink side queues it; its ack."""
        p = (*params, *([math.nan] * (4 - len(params))))
        self.v.inbox.commands.append(
            VehicleCommand(command, p[:4], math.nan, math.nan, alt, None, None, None)
        )
        self.fly(0.02)
        return self.v.outbox.acks.pop()

    def fly(self, seconds: float) -> None:
        for _ in range(round(seconds * 50)):
            self.v.navigation_tick()
            self.v.physics_ticks(10)

    def hover(self) -> None:
        self.fly(1.0)
        self.command(mavlink.MAV_CMD_NAV_TAKEOFF, -1, alt=self.v.origin.alt_amsl_m + 5.0)
        self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        self.fly(12.0)

    def flown_gains(self) -> np.ndarray:
        return self.v.core.controllers.pida_gains.copy()


def test_an_abort_puts_back_the_gains_that_flew_before():
    sim = _InProcess()
    sim.hover()
    before = sim.flown_gains()
    ack = sim.command(AUTOTUNE, 1)
    assert ack.result is Result.IN_PROGRESS
    sim.fly(15.0)  # into the roll channel: candidates fly
    assert sim.v.autotune.stage is Stage.FLYING
    assert not np.array_equal(sim.flown_gains(), before)
    sim.command(mavlink.MAV_CMD_DO_REPOSITION, *[math.nan] * 4)
    assert sim.v.autotune.stage is Stage.FAILED
    np.testing.assert_array_equal(sim.flown_gains(), before)
    assert sim.command(AUTOTUNE, 1).result is Result.FAILED


def test_a_candidate_that_leaves_the_envelope_is_reverted():
    sim = _InProcess()
    sim.v.params.set("PIDA_AT_STEP_XY", 1.0)
    sim.v.params.set("PIDA_AT_ENVELOPE", 0.5)  # half the step: every step leaves it
    sim.hover()
    good = sim.flown_gains()
    sim.command(AUTOTUNE, 1)
    sim.fly(2.5)  # settled, first candidate (the start gains) flying
    while sim.v.autotune.stage is Stage.FLYING:
        sim.fly(0.02)
    assert sim.v.autotune.stage is Stage.RECOVERING
    assert "candidate reverted" in sim.v.messages[-1].text
    np.testing.assert_array_equal(sim.flown_gains(), good)


def test_autotune_is_refused_on_the_ground():
    sim = _InProcess()
    sim.fly(1.0)
    assert sim.command(AUTOTUNE, 1).result is Result.DENIED
    assert sim.command(AUTOTUNE, 2).result is Result.DENIED
