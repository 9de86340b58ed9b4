"""The ``paper-approach`` case: the paper's vision approach, a ``pida-sitl`` process a run.

Each run starts its own ``pida-sitl --world paper-room`` (stereo camera, detector, tracker
and stereo depth in the loop) on a free instance of the node, with the run's seed and its
sampled parameters applied over the vehicle's (``--load-params``: any registry parameter,
such as the ``PPN_*`` guidance gains or the ``PIDA_*`` gains, within its range), flies the
scenario over MAVLink as ``pida-scenario paper-approach`` does
(``groundstation.paper_approach``) and reports its figures. The runs of a chunk fly one
after another in their Ray task: the vehicle is a process of its own, the task only waits.

Metrics: ``held`` (1 if it reached and held the safe distance), ``final_distance_m`` and
``height_error_m`` (the last second's mean), ``arrival_time_s`` and ``holding_time_s`` from
the approach's start (NaN if never), ``max_target_lost_s`` (the longest run of frames
without the target after its first sighting), ``speed_factor`` (simulated over wall s).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import tempfile
from pathlib import Path

from autopilot.params.airframe import vehicle_registry


def fly_runs(settings: dict, inputs: list[dict[str, float]], seeds: list[int],
             threads: int = 1) -> list[dict[str, float]]:  # fmt: skip
    """Each run's approach and figures (module docstring)."""
    from groundstation import paper_approach

    del threads
    speed = float(settings.get("speed_factor", 1000.0))
    rows = []
    for run, seed in zip(inputs, seeds, strict=True):
        with tempfile.TemporaryDirectory(prefix="pida-approach-") as folder:
            out = Path(folder)
            extra = []
            if run:
                params = vehicle_registry()
                params.update(run)
                params.save(out / "run.params", names=sorted(run))
                extra = ["--load-params", str(out / "run.params")]
            with contextlib.redirect_stdout(io.StringIO()):
                paper_approach.run(out, speed, seed % 2**31, as_json=True, vehicle_args=extra)
            found = out / "metrics.json"
            m = json.loads(found.read_text()) if found.exists() else {}
        rows.append(_figures(m))
    return rows


def _figures(m: dict) -> dict[str, float]:
    def number(key: str) -> float:
        value = m.get(key)
        return math.nan if value is None else float(value)

    achieved = m.get("vehicle") or ""
    factor = math.nan
    if "achieved speed factor" in achieved:
        with contextlib.suppress(ValueError, IndexError):
            factor = float(achieved.rsplit("achieved speed factor", 1)[1].split()[0].strip(",;"))
    return {
        "held": float(bool(m.get("ok"))),
        "final_distance_m": number("final_distance_m"),
        "height_error_m": number("height_error_m"),
        "arrival_time_s": number("arrival_time_s"),
        "holding_time_s": number("holding_time_s"),
        "max_target_lost_s": number("max_target_lost_s"),
        "speed_factor": factor,
    }
