"""The lockstep scheduler: task order and rates, and batched runs that change nothing."""

from __future__ import annotations

import pytest

from autopilot.vehicle.scheduler import LockstepScheduler


def _scheduler(log: list[str], batch: bool) -> LockstepScheduler:
    s = LockstepScheduler(500.0, speed_factor=1e9, wait=lambda _: None, pace_every=4)
    s.every("nav", 50.0, lambda: log.append("nav"))
    s.every("control", 250.0, lambda: log.append("control"))
    s.every(
        "physics",
        500.0,
        lambda: log.append("physics"),
        batch=(lambda n: log.extend(["physics"] * n)) if batch else None,
    )
    s.every("mavlink", 50.0, lambda: log.append("mavlink"))
    return s


def test_tasks_run_at_their_rates_in_registration_order():
    log: list[str] = []
    s = _scheduler(log, batch=False)
    for _ in range(3):
        s.step()
    assert log == ["nav", "control", "physics", "mavlink", "physics", "control", "physics"]


def test_batched_runs_give_the_same_sequence_and_time():
    plain: list[str] = []
    batched: list[str] = []
    a, b = _scheduler(plain, batch=False), _scheduler(batched, batch=True)
    for s in (a, b):
        s.step()
        s.run(lambda: True, until_s=0.1)
    assert batched == plain
    assert a.step_count == b.step_count == 50


def test_batch_is_used_only_where_nothing_runs_between():
    calls: list[int] = []
    s = LockstepScheduler(500.0, speed_factor=1e9, wait=lambda _: None, pace_every=4)
    s.every("control", 250.0, lambda: None)
    s.every("physics", 500.0, lambda: calls.append(1), batch=calls.append)
    s.every("mavlink", 50.0, lambda: None)
    s.step()
    s.run(lambda: True, until_s=0.02)
    # Steps 0 and 1 alone (MAVLink runs after step 0), then pairs (2, 3) ... (8, 9).
    assert calls == [1, 1, 2, 2, 2, 2]


def test_rate_must_divide_the_physics_rate():
    s = LockstepScheduler(500.0)
    with pytest.raises(ValueError):
        s.every("odd", 300.0, lambda: None)
