"""PPN (Eq 36-37) against its equations, the closing law and the approach state machine."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.guidance.approach import ApproachConfig, ApproachState, VisionApproach
from autopilot.guidance.ppn import (
    ClosingLaw,
    approach_acceleration,
    closing_speed,
    los_rate,
    ppn_acceleration,
)
from autopilot.guidance.target_filter import TargetFilter

RNG = np.random.default_rng(3)


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return math.acos(float(a @ b) / float(np.linalg.norm(a) * np.linalg.norm(b)))


@pytest.mark.parametrize("trial", range(20))
def test_los_rate_is_eq37_and_the_rate_of_the_line_of_sight(trial: int) -> None:
    r, vm, vt = RNG.normal(size=(3, 3)) * [[5.0], [2.0], [1.0]]
    omega = los_rate(r, vm, vt)
    np.testing.assert_allclose(omega, np.cross(vm - vt, r) / (r @ r))
    # The unit line of sight turns at omega: d(r/|r|)/dt = omega x r/|r|, with dr/dt = vt - vm.
    dt = 1e-6
    r2 = r + (vt - vm) * dt
    du = (r2 / np.linalg.norm(r2) - r / np.linalg.norm(r)) / dt
    np.testing.assert_allclose(du, np.cross(omega, r / np.linalg.norm(r)), atol=1e-5)


@pytest.mark.parametrize("n", [1.0, 3.0])
def test_ppn_is_eq36_normal_to_the_velocity_and_turns_towards_the_target(n: float) -> None:
    for _ in range(20):
        r, vm = RNG.normal(size=(2, 3)) * [[5.0], [2.0]]
        a = ppn_acceleration(r, vm, None, n)
        np.testing.assert_allclose(a, n * np.cross(los_rate(r, vm), vm))
        assert abs(a @ vm) < 1e-9 * max(1.0, np.linalg.norm(a) * np.linalg.norm(vm))
        lam = _angle(vm, r)
        speed = np.linalg.norm(vm)
        assert np.linalg.norm(a) == pytest.approx(n * speed**2 * math.sin(lam) / np.linalg.norm(r))
        r_perp = r - vm * (r @ vm) / (vm @ vm)
        assert a @ r_perp > 0  # towards the side the target is on


def test_ppn_is_zero_at_hover_and_on_the_line_of_sight() -> None:
    r = np.array([5.0, 5.0, 3.2])
    assert not ppn_acceleration(r, np.zeros(3)).any()
    np.testing.assert_allclose(ppn_acceleration(r, 0.7 * r), 0.0, atol=1e-12)


def test_n1_keeps_the_heading_error_constant() -> None:
    """With N = 1 the velocity turns exactly as fast as the line of sight (known PPN result)."""
    p, v = np.zeros(3), np.array([2.0, 0.0, 0.0])
    target = np.array([10.0, 6.0, 0.0])
    start = _angle(v, target - p)
    dt = 1e-3
    for _ in range(1500):
        v = v + ppn_acceleration(target - p, v, None, 1.0) * dt
        p = p + v * dt
    assert np.linalg.norm(v) == pytest.approx(2.0, rel=1e-3)
    assert _angle(v, target - p) == pytest.approx(start, abs=2e-3)


def test_closing_speed_cruises_brakes_and_stops() -> None:
    law = ClosingLaw(speed_max=3.0, brake_accel=1.5, gain_pos=2.0)
    assert closing_speed(20.0, law) == 3.0
    assert closing_speed(2.0, law) == pytest.approx(math.sqrt(6.0))
    assert closing_speed(0.5, law) == pytest.approx(1.0)
    assert closing_speed(0.0, law) == 0.0
    a = approach_acceleration(np.array([50.0, 0, 0]), np.zeros(3), np.zeros(3), 1.0, law)
    assert np.linalg.norm(a) == pytest.approx(law.accel_max)


def _fly(config: ApproachConfig, target: np.ndarray, seen, p0=(0.0, 0.0, -5.0), t_end=20.0):
    """A point mass whose velocity follows the command with a 0.3 s lag; fixes at 10 Hz."""
    ap = VisionApproach(config, 0.0, np.zeros(3))
    p, v, yaw = np.array(p0), np.zeros(3), 0.0
    dt, events, states = 0.02, [], []
    for k in range(int(t_end / dt)):
        t = k * dt
        if k % 5 == 0 and seen(t, p, yaw):
            ap.observe(t, target + RNG.normal(0, 0.05, 3), np.eye(3) * 0.05**2)
        cmd = ap.step(t, dt, p, v, yaw)
        events += cmd.events
        states.append(cmd.state)
        v = v + (cmd.velocity_ned - v) * dt / 0.3
        p = p + v * dt
        if cmd.yaw_rate is not None:
            yaw += cmd.yaw_rate * dt
        elif cmd.yaw is not None:
            yaw = cmd.yaw
    return p, v, yaw, events, states


def test_approach_stops_at_the_safe_distance_at_the_targets_height() -> None:
    target = np.array([4.93, 4.93, -1.8])
    p, v, yaw, events, states = _fly(ApproachConfig(), target, lambda *_: True)
    d = target - p
    assert math.hypot(d[0], d[1]) == pytest.approx(2.0, abs=0.05)
    assert d[2] == pytest.approx(0.0, abs=0.05)
    assert np.linalg.norm(v) < 0.05
    assert yaw == pytest.approx(math.radians(45.0), abs=0.05)
    assert events[0].startswith("Approach: target found")
    assert events[-1].startswith("Approach: holding") and events[-1].endswith("m from the target")
    assert states[-1] is ApproachState.HOLDING


def test_search_turns_until_the_target_is_in_view() -> None:
    target = np.array([-5.0, 0.0, -5.0])  # behind the vehicle

    def in_view(_t, p, yaw):
        d = target - p
        return abs((math.atan2(d[1], d[0]) - yaw + math.pi) % (2 * math.pi) - math.pi) < 0.5

    p, _, _, _, states = _fly(ApproachConfig(), target, in_view)
    assert states[0] is ApproachState.SEARCHING
    assert states[-1] is ApproachState.HOLDING
    assert math.dist(p[:2], target[:2]) == pytest.approx(2.0, abs=0.05)


def test_search_times_out_and_a_lost_target_is_searched_for() -> None:
    config = ApproachConfig(search_timeout_s=3.0)
    _, v, _, events, states = _fly(config, np.zeros(3), lambda *_: False, t_end=5.0)
    assert states[-1] is ApproachState.FAILED
    assert events == ["Approach: target not found, holding"]
    assert not v.any()
    _, _, _, events, states = _fly(config, np.array([8.0, 0, -5]), lambda t, *_: t < 1.0)
    assert events[0].startswith("Approach: target found at 8.")
    assert events[1] == "Approach: target lost, searching"
    assert states[-1] is ApproachState.FAILED


def test_target_filter_averages_fixes_and_gates_outliers() -> None:
    f = TargetFilter()
    truth = np.array([5.0, 5.0, -1.8])
    for k in range(50):
        assert f.update(0.1 * k, truth + RNG.normal(0, 0.3, 3), np.eye(3) * 0.09)
    assert np.linalg.norm(f.position - truth) < 0.25
    before = f.position.copy()
    assert not f.update(5.1, truth + np.array([10.0, 0, 0]), np.eye(3) * 0.09)
    np.testing.assert_array_equal(f.position, before)
