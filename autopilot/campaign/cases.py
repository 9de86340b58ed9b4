"""What a campaign's runs fly: each headless case flies K runs at once as one batch.

A case names its settings (fixed for the whole campaign, with defaults), the parameters
a run may sample, and the metrics it reports per run; ``fly(settings, inputs, seeds,
threads)`` flies one batch, a vehicle per entry of ``inputs``, each drawing its random
numbers from its own seed (so a run is the same flight in any batch), on ``threads``
threads (the batch's parts, the same flight however many), and returns a metrics row per
run.

- ``hover-wind``: the vehicle holds a point ``altitude_m`` above home under its position
  cascade for ``duration_s``, noisy sensors and the estimator, in a mean wind of its own
  (``wind_north_mps``, ``wind_east_mps``, ``wind_down_mps``) with gusts of its own strength
  (``gust_std_mps``, each NED axis); metrics are the true position's horizontal error
  (RMS, largest, final) and altitude error (largest) after ``settle_s``, and ``crashed`` (1
  if it came within 0.3 m of the ground).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from autopilot.closed_loop import ClosedLoopSim, LoopConfig, PositionSetpoint
from autopilot.control.attitude_altitude import gains_from_params
from autopilot.params.definitions import default_registry
from sim.airframe import AirframeParams, initial_state
from sim.disturbance import DisturbanceParams

#: Height above the ground below which a run counts as crashed, m.
CRASH_HEIGHT_M = 0.3


@dataclass(frozen=True)
class Case:
    """A headless case (see the module docstring)."""

    name: str
    settings: dict[str, float]
    parameters: dict[str, float]
    metrics: tuple[str, ...]
    fly: Callable[
        [dict[str, float], list[dict[str, float]], list[int], int], list[dict[str, float]]
    ]


def _fly_hover_wind(
    settings: dict[str, float], inputs: list[dict[str, float]], seeds: list[int], threads: int = 1
) -> list[dict[str, float]]:
    """``hover-wind`` for one batch (module docstring)."""
    n = len(inputs)
    s = {**HOVER_WIND.settings, **settings}
    p = {name: np.array([run.get(name, default) for run in inputs])
         for name, default in HOVER_WIND.parameters.items()}  # fmt: skip
    wind = np.stack((p["wind_north_mps"], p["wind_east_mps"], p["wind_down_mps"]), axis=1)
    gusts = np.repeat(p["gust_std_mps"][:, None], 3, axis=1)
    airframe = AirframeParams()
    altitude = s["altitude_m"]
    config = LoopConfig(
        warm_start_estimator=True,
        disturbance=DisturbanceParams(channel=None, wind_ned=wind, gust_std=gusts),
    )
    start = initial_state(n, airframe, position=(0.0, 0.0, -altitude))
    gains = gains_from_params(default_registry())
    sim = ClosedLoopSim(start, gains, airframe, config, threads=threads, vehicle_seeds=seeds)
    hold = PositionSetpoint(np.tile([[0.0, 0.0, -altitude]], (n, 1)), np.zeros(n))
    log = sim.run(s["duration_s"], lambda t: hold)
    after = log.time_s >= min(s["settle_s"], s["duration_s"])
    horizontal = np.hypot(log.position[:, after, 0], log.position[:, after, 1])
    altitude_error = np.abs(-log.position[:, after, 2] - altitude)
    crashed = (-log.position[..., 2]).min(axis=1) < CRASH_HEIGHT_M
    rows = []
    for b in range(n):
        rows.append({
            "rms_horizontal_error_m": float(np.sqrt(np.mean(horizontal[b] ** 2))),
            "max_horizontal_error_m": float(horizontal[b].max()),
            "final_horizontal_error_m": float(horizontal[b, -1]),
            "max_altitude_error_m": float(altitude_error[b].max()),
            "crashed": float(crashed[b]),
        })  # fmt: skip
    return rows


HOVER_WIND = Case(
    name="hover-wind",
    settings={"duration_s": 20.0, "altitude_m": 10.0, "settle_s": 2.0},
    parameters={
        "wind_north_mps": 0.0,
        "wind_east_mps": 0.0,
        "wind_down_mps": 0.0,
        "gust_std_mps": 0.0,
    },
    metrics=(
        "rms_horizontal_error_m",
        "max_horizontal_error_m",
        "final_horizontal_error_m",
        "max_altitude_error_m",
        "crashed",
    ),
    fly=_fly_hover_wind,
)

#: Every case by name.
CASES: dict[str, Case] = {case.name: case for case in (HOVER_WIND,)}
