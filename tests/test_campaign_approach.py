"""A process case: the paper's vision approach, each run its own pida-sitl, with a sampled
guidance parameter applied over the vehicle's, on a local Ray of two workers."""

from __future__ import annotations

import pytest

from autopilot.campaign import engine, results
from autopilot.campaign.spec import SpecError, parse_spec

pytestmark = pytest.mark.slow


def test_two_approaches_with_their_own_guidance_speed_both_hold(tmp_path):
    spec = parse_spec({
        "case": "paper-approach", "runs": 2, "chunk": 1, "seed": 4,
        "sample": {"PPN_SPEED": {"grid": [1.5, 2.5]}},
    })  # fmt: skip
    out = tmp_path / "out"
    assert sorted(engine.run_campaign(spec, out, num_cpus=2)) == [0, 1]
    rows = results.join_chunks(spec, out).to_pylist()
    assert [r["PPN_SPEED"] for r in rows] == [1.5, 2.5]
    for r in rows:
        assert r["held"] == 1.0 and abs(r["final_distance_m"] - 2.0) < 0.2
    with pytest.raises(SpecError, match=r"sample\.PPN_SPEED\.grid: expected values within"):
        parse_spec({"case": "paper-approach", "runs": 1,
                    "sample": {"PPN_SPEED": {"grid": [1e6]}}})  # fmt: skip
