"""The sampled inputs of one run, from the campaign's seed and the run's index alone.

Grid parameters are crossed in the order of their names, the last varying fastest: run
``i`` takes grid point ``i`` modulo the grid's size. Every other parameter is drawn from a
generator seeded with ``(seed, i)``, one draw each in the order of their names, so a run's
inputs do not depend on how the campaign is cut into tasks, on which machine a run flies,
or on the other runs.
"""

from __future__ import annotations

import numpy as np

from autopilot.campaign.spec import CampaignSpec


def run_inputs(spec: CampaignSpec, index: int) -> dict[str, float]:
    """The sampled parameters of run ``index`` (name -> value)."""
    out: dict[str, float] = {}
    point = index
    for s in reversed(spec.grid):
        point, k = divmod(point, len(s.values))
        out[s.name] = s.values[k]
    rng = np.random.default_rng([spec.seed, index])
    for s in spec.sampled:
        if s.distribution == "uniform":
            out[s.name] = float(rng.uniform(s.values[0], s.values[1]))
        elif s.distribution == "normal":
            out[s.name] = float(rng.normal(s.values[0], s.values[1]))
        elif s.distribution == "choice":
            out[s.name] = s.values[int(rng.integers(len(s.values)))]
    return {name: out[name] for name in sorted(out)}


def run_seed(spec: CampaignSpec, index: int) -> int:
    """The seed of run ``index``'s own random numbers (sensor noise, gusts)."""
    return int(np.random.SeedSequence([spec.seed, index, 1]).generate_state(1, np.uint32)[0])
