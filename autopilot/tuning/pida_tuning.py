"""Tuning the four PIDA channels with SDSA (Sec. V, VIII) on one of two objectives.

Each channel's five numbers ``(kp, ki, kd, ka, Tf)`` are tuned in turn (roll, pitch, yaw,
altitude), the other channels holding their current gains.

``objective="flight"`` (the default, what the shipped gains come from) scores every
candidate on ``autopilot.tuning.objective.FlightObjective``: Eq 22 on scenario 1 plus the
flights the vehicle meets, through the full stack with the position cascade, with
saturation and motor-noise terms, a stability-margin rejection and common random numbers
over several seeds. One pass over the channels, each channel's candidates flying as one
batch per SDSA phase, for the derivative form asked (``PIDA_D_ON_EST``).

``objective="paper-steps"`` is the paper's own objective alone, in two passes:

1. ``isolated``: the candidate flies the paper's scenario 1 with only its own channel
   stepped (6 s for the angles, 12 s for altitude), which finds the basin quickly;
2. ``coupled``: starting from pass 1, the candidate is scored on its channel's response in
   the full scenario 1, all four steps at once, so the cross-coupling the paper's claim is
   about is part of the objective.

There every flight has the same start, the same roll disturbance and the same noisy
sensors, with common random numbers (one seed for every candidate), and candidates whose
closed loop linearised about hover (Sec. IV) is not asymptotically stable are rejected
before they fly. Eq 22 is read as intended (its printed form subtracts a term from
itself): a squared distance of the achieved overshoot ``M_s`` and settling time ``t_s``
from ``M_os = 5 %`` and ``t_s* = 2 s``, each normalised by its design value; a response
that has not settled by the end of the window is scored with the window length as its
settling time plus 10; a run that diverges, or an unstable candidate, scores 1e6.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from autopilot.control.pida import PIDAGains
from autopilot.params.definitions import CHANNELS, GAIN_RANGES
from autopilot.scenarios import paper_steps
from autopilot.tuning.objective import FlightObjective, stability_margin
from autopilot.tuning.sdsa import minimize_sdsa

DESIRED_OVERSHOOT_PCT = 5.0
DESIRED_SETTLING_S = 2.0
UNSETTLED_PENALTY = 10.0
DIVERGED_SCORE = 1e6
#: Flight length per channel in the isolated pass: long enough to see the channel settle.
ISOLATED_DURATION_S = {"roll": 6.0, "pitch": 6.0, "yaw": 6.0, "altitude": 12.0}
PASSES = ("isolated", "coupled")
#: Simplexes searched side by side: each SDSA phase flies this many candidates as one batch
#: (fewer on the flight objective, whose evaluations cost 30 times more: more iterations).
N_SIMPLEXES = {"paper-steps": 8, "flight": 4}
OBJECTIVES = ("flight", "paper-steps")
#: On the flight objective each gain is searched within its starting value divided and
#: multiplied by this (inside GAIN_RANGES): the start sets each gain's scale, where the
#: registry's ranges span up to three decades and a simplex edge of a tenth of them
#: (Table 1's a_max) would throw the search far from any gain that flies.
SEARCH_SPAN = 3.0


def objective_value(
    overshoot_pct: np.ndarray, settling_s: np.ndarray, settled: np.ndarray
) -> np.ndarray:
    """Eq 22 as intended, with the penalties of the module docstring; arrays ``(B,)``."""
    f = ((overshoot_pct - DESIRED_OVERSHOOT_PCT) / DESIRED_OVERSHOOT_PCT) ** 2 + (
        (settling_s - DESIRED_SETTLING_S) / DESIRED_SETTLING_S
    ) ** 2
    f = np.where(settled, f, f + UNSETTLED_PENALTY)
    return np.where(np.isfinite(f), f, DIVERGED_SCORE)


@dataclass
class ChannelObjective:
    """Batched objective of one channel: candidate rows ``(B, 5)`` -> scores ``(B,)``."""

    channel: str
    base_gains: np.ndarray  # (4, 5): the other channels' gains
    seed: int = 1
    ideal_sensors: bool = False
    noise_sigma: float = 1.0
    coupled: bool = True
    evaluations: int = 0
    last_metrics: dict = field(default_factory=dict)

    def scenario(self) -> paper_steps.StepScenario:
        c = CHANNELS.index(self.channel)
        isolated = (
            {}
            if self.coupled
            else {
                "stepped": tuple(i == c for i in range(4)),
                "duration_s": ISOLATED_DURATION_S[self.channel],
            }
        )
        return paper_steps.StepScenario(
            **isolated,
            noise_sigma=self.noise_sigma,
            ideal_sensors=self.ideal_sensors,
            common_random_numbers=True,
        )

    def gains_for(self, candidates: np.ndarray) -> PIDAGains:
        g = np.repeat(self.base_gains[None, :, :], len(candidates), axis=0)
        g[:, CHANNELS.index(self.channel), :] = candidates
        return PIDAGains.from_matrix(g)

    def __call__(self, candidates: np.ndarray) -> np.ndarray:
        candidates = np.atleast_2d(candidates)
        self.evaluations += len(candidates)
        scenario = self.scenario()
        with np.errstate(all="ignore"):
            log = paper_steps.fly(
                self.gains_for(candidates), len(candidates), scenario, seed=self.seed
            )
            per_vehicle = paper_steps.metrics(log, scenario)
        m = [v[self.channel] for v in per_vehicle]
        overshoot = np.array([x["overshoot_pct"] for x in m])
        settling = np.array([x["settling_time_s"] for x in m])
        settled = np.array([x["settled"] for x in m])
        self.last_metrics = {"overshoot_pct": overshoot, "settling_time_s": settling}
        stable = np.array([linearly_stable(g) for g in self.gains_for(candidates).as_matrix()])
        return np.where(stable, objective_value(overshoot, settling, settled), DIVERGED_SCORE)


@dataclass
class FlightChannelObjective:
    """``FlightObjective`` seen by one channel: candidate rows ``(B, 5)`` -> totals ``(B,)``."""

    objective: FlightObjective
    channel: str
    base_gains: np.ndarray  # (4, 5): the other channels' gains
    evaluations: int = 0

    def __call__(self, candidates: np.ndarray) -> np.ndarray:
        candidates = np.atleast_2d(candidates)
        self.evaluations += len(candidates)
        g = np.repeat(self.base_gains[None, :, :], len(candidates), axis=0)
        g[:, CHANNELS.index(self.channel), :] = candidates
        return self.objective(g)


def search_box(
    start: np.ndarray, allowed: Sequence[tuple[float, float]], span: float
) -> list[tuple[float, float]]:
    """Per gain, ``[g / span, g * span]`` inside its ``allowed`` range (a gain at 0 gets
    the lowest tenth of its range)."""
    box = []
    for g, (lo, hi) in zip(start, allowed, strict=True):
        box.append(
            (lo, lo + 0.1 * (hi - lo)) if g <= 0.0 else (max(lo, g / span), min(hi, g * span))
        )
    return box


def linearly_stable(gains: np.ndarray) -> bool:
    """Whether gains ``(4, 5)`` make the closed loop about hover asymptotically stable."""
    return stability_margin(gains) > 0.0


@dataclass
class ChannelResult:
    channel: str
    pass_name: str
    gains: np.ndarray  # (5,)
    objective: float
    evaluations: int
    history: list[float]


def tune(
    initial_gains: np.ndarray,
    channels: Sequence[str] = CHANNELS,
    budget_per_channel: int = 400,
    seed: int = 1,
    ideal_sensors: bool = False,
    noise_sigma: float = 1.0,
    progress: Callable[[str], object] | None = None,
    passes: Sequence[str] = PASSES,
    flight_objective: FlightObjective | None = None,
) -> tuple[np.ndarray, list[ChannelResult]]:
    """Tune ``channels`` in order, pass by pass, starting from ``initial_gains`` ``(4, 5)``.

    With ``flight_objective`` every channel is tuned once on it (``passes`` is ignored);
    otherwise on the paper's scenario 1 in ``passes`` (``ideal_sensors`` and
    ``noise_sigma`` set its conditions). ``budget_per_channel`` objective evaluations are
    spent on each channel in each pass. ``progress(label)`` may return a tqdm-like bar
    (``update(n)``, ``close()``) that advances with objective evaluations. Returns the new
    ``(4, 5)`` gains and one result per pass and channel.
    """
    gains = np.array(initial_gains, dtype=float).reshape(4, 5)
    if flight_objective is not None:
        passes = ("flight",)
    results = []
    for p, pass_name in enumerate(passes):
        if pass_name not in (*PASSES, "flight"):
            raise ValueError(f"unknown tuning pass {pass_name!r}")
        for k, ch in enumerate(channels):
            c = CHANNELS.index(ch)
            if flight_objective is not None:
                objective = FlightChannelObjective(flight_objective, ch, gains.copy())
            else:
                objective = ChannelObjective(
                    ch,
                    gains.copy(),
                    seed=seed,
                    ideal_sensors=ideal_sensors,
                    noise_sigma=noise_sigma,
                    coupled=pass_name == "coupled",
                )
            bar = progress(f"{pass_name} {ch}") if progress else None
            bounds = (
                search_box(gains[c], GAIN_RANGES[ch], SEARCH_SPAN)
                if flight_objective is not None
                else GAIN_RANGES[ch]
            )
            res = minimize_sdsa(
                objective,
                bounds,
                x0=gains[c],
                seed=seed + 1000 * k + 100 * p,
                maxfev=budget_per_channel,
                n_simplexes=N_SIMPLEXES["flight" if flight_objective else "paper-steps"],
                vectorized=True,
                progress=bar,
            )
            if bar is not None:
                bar.close()
            start = float(objective(gains[c][None, :])[0])
            if res.fun <= start:  # keep the starting gains if the search found nothing better
                gains[c] = res.x
            results.append(
                ChannelResult(
                    ch,
                    pass_name,
                    gains[c].copy(),
                    float(min(res.fun, start)),
                    int(res.nfev),
                    [float(v) for v in res.history],
                )
            )
    return gains, results
