"""A campaign on a two-node Ray cluster on this machine (Ray's own cluster utility, on
loopback): both nodes fly runs, and the rows equal those of the same chunks flown here."""

from __future__ import annotations

import os

import pytest

from autopilot.campaign import engine, results
from autopilot.campaign.spec import parse_spec

pytestmark = pytest.mark.slow

SPEC = {
    "case": "hover-wind",
    "runs": 24,
    "seed": 3,
    "chunk": 3,
    "fixed": {"duration_s": 3.0},
    "sample": {"wind_north_mps": {"uniform": [-5.0, 5.0]}, "gust_std_mps": {"normal": [0.5, 0.2]}},
}


@pytest.fixture
def two_nodes():
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    import ray
    from ray.cluster_utils import Cluster

    if ray.is_initialized():
        ray.shutdown()
    node = {"num_cpus": 1, "node_ip_address": "127.0.0.1"}
    cluster = Cluster(initialize_head=True, head_node_args={**node, "include_dashboard": False})
    cluster.add_node(**node)
    cluster.wait_for_nodes()
    yield cluster
    if ray.is_initialized():
        ray.shutdown()
    cluster.shutdown()


def test_a_campaign_on_two_nodes_uses_both_and_equals_the_local_rows(tmp_path, two_nodes):
    spec = parse_spec(SPEC)
    out = tmp_path / "out"
    assert sorted(engine.run_campaign(spec, out, address=two_nodes.address)) == list(range(8))
    table = results.join_chunks(spec, out).to_pydict()
    assert table["run"] == list(range(24))
    assert len(set(table["node"])) == 2  # both nodes flew runs
    here = [row for c in range(8) for row in engine.fly_chunk(spec, c)]
    flown = [{k: table[k][i] for k in table} for i in range(24)]
    assert [{**r, "node": None} for r in flown] == [{**r, "node": None} for r in here]
