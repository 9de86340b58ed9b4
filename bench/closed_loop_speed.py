"""Closed-loop speed: airframe + sensors + estimator + PIDA + mixer, measured in one run.

Prints simulated seconds per wall second (the real-time factor) for one vehicle, and
vehicle-steps per second (physics steps of 2 ms times vehicles) for a batch of 1000 (flown
in one part per core, ``autopilot.closed_loop.loop.default_threads``), each with noisy
sensors and the estimator and with ideal sensors. Each row is the best of
``REPEATS`` flights after a short warm-up flight (which also loads the compiled kernels),
so that other work on the machine disturbs the numbers less.
"""

from __future__ import annotations

import time

from autopilot.control.attitude_altitude import gains_from_params
from autopilot.params.definitions import default_registry
from autopilot.scenarios import paper_steps

REPEATS = 3


def _time_flight(n: int, duration_s: float, ideal: bool) -> float:
    gains = gains_from_params(default_registry())
    scenario = paper_steps.StepScenario(duration_s=duration_s, ideal_sensors=ideal)
    paper_steps.fly(gains, n, paper_steps.StepScenario(duration_s=0.1, ideal_sensors=ideal))
    best = float("inf")
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        paper_steps.fly(gains, n, scenario)
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    rows = []
    for n, duration in ((1, 12.0), (1000, 1.0)):
        for ideal in (False, True):
            wall = _time_flight(n, duration, ideal)
            steps = duration / 0.002
            rows.append(
                (
                    n,
                    "ideal" if ideal else "noisy + estimator",
                    duration,
                    wall,
                    duration / wall,
                    n * steps / wall,
                )
            )
    print("Closed-loop speed (scenario 1 flight, physics 500 Hz, PIDA 250 Hz)\n")
    print("| vehicles | sensors | simulated s | wall s | sim s / wall s | vehicle-steps/s |")
    print("|---:|---|---:|---:|---:|---:|")
    for n, kind, dur, wall, rtf, vps in rows:
        print(f"| {n} | {kind} | {dur:.1f} | {wall:.2f} | {rtf:.1f} | {vps:,.0f} |")


if __name__ == "__main__":
    main()
