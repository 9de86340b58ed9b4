"""SDSA's candidates evaluated on Ray: the flight objective with its flights in tasks.

``EngineFlightObjective`` is ``autopilot.tuning.objective.FlightObjective`` whose
``fly_seeds`` hands each (seed, part of the candidates) to a Ray task and puts the parts
back in order. A candidate's figures do not depend on its batch-mates (the objective
flies them on common random numbers), so the tuner's results equal the in-process
tuner's for the same seed (``tests/test_campaign_tuning.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.control.pida import PIDAGains
from autopilot.tuning.objective import FlightObjective


def _fly_part(objective: FlightObjective, gains: np.ndarray, seed: int) -> tuple[dict, dict]:
    """One seed's figures of candidates ``gains`` (B, 4, 5), flown here."""
    raw: dict = {}
    terms: dict = {}
    with np.errstate(all="ignore"):
        objective._fly_all(PIDAGains.from_matrix(gains), len(gains), seed, raw, terms)
    return raw, terms


@dataclass
class EngineFlightObjective(FlightObjective):
    """The flight objective with its flights on Ray (module docstring); Ray must be
    initialised (``autopilot.campaign.engine.start_ray``). ``parts``: tasks per seed."""

    parts: int = 2

    def fly_seeds(self, gains: np.ndarray, raw: dict, terms: dict) -> None:
        import ray

        task = ray.remote(num_cpus=1)(_fly_part)
        me = ray.put(self)
        pieces = np.array_split(np.arange(len(gains)), min(self.parts, len(gains)))
        refs = [[task.remote(me, gains[idx], seed) for idx in pieces] for seed in self.seeds]
        for seed_refs in refs:
            found = ray.get(seed_refs)
            for store, k in ((raw, 0), (terms, 1)):
                for name in found[0][k]:
                    # One array per seed in each part: joined, in the candidates' order.
                    joined = np.concatenate([part[k][name][0] for part in found])
                    store.setdefault(name, []).append(joined)
