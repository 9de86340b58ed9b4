"""Flying a campaign on Ray: one task per chunk of runs, each chunk one batch.

``run_campaign`` starts a local Ray sized to the machine (no ``address``; stopped again at
the end) or joins an existing cluster (``"auto"``, ``"ray://HOST:PORT"``, or a GCS address),
submits one task per chunk of the spec that has no results yet, and writes each chunk's
rows to ``OUT/chunks/NNNNN.parquet`` as it finishes, so that an interrupted campaign
resumes (``resume=True``) by flying only the chunks without a file. Ctrl-C cancels the
tasks still running and keeps what finished. The chunks are then joined into
``OUT/runs.parquet`` (``results``).

Each run's vehicle draws its random numbers from a seed of the campaign's seed and its
index (``sampling.run_seed``), so a run's row depends on neither its chunk nor the node
that flies it.
Ray is imported here only, when a campaign runs.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

from autopilot.campaign.cases import CASES
from autopilot.campaign.sampling import run_inputs, run_seed
from autopilot.campaign.spec import CampaignSpec, SpecError

#: Columns every row has besides the inputs and metrics.
RUN_COLUMNS = ("run", "chunk", "node")


def fly_chunk(spec: CampaignSpec, chunk: int, threads: int = 1) -> list[dict]:
    """The rows of chunk ``chunk`` of ``spec``: run index, chunk, node, inputs, metrics."""
    runs = spec.chunks[chunk]
    inputs = [run_inputs(spec, i) for i in runs]
    case = CASES[spec.case]
    metrics = case.fly(spec.fixed, inputs, [run_seed(spec, i) for i in runs], threads)
    node = _node_id()
    rows = []
    for i, given, got in zip(runs, inputs, metrics, strict=True):
        row = {"run": i, "chunk": chunk, "node": node, **given}
        row.update({name: got[name] for name in spec.metrics})
        rows.append(row)
    return rows


def _node_id() -> str:
    """The Ray node this runs on ("local" outside Ray)."""
    if "ray" not in sys.modules:
        return "local"
    import ray

    return ray.get_runtime_context().get_node_id() if ray.is_initialized() else "local"


def chunk_path(out_dir: Path, chunk: int) -> Path:
    return out_dir / "chunks" / f"{chunk:05d}.parquet"


def pending_chunks(spec: CampaignSpec, out_dir: Path) -> list[int]:
    """The chunks of ``spec`` with no results in ``out_dir`` yet."""
    return [c for c in range(len(spec.chunks)) if not chunk_path(out_dir, c).exists()]


def prepare_out_dir(spec: CampaignSpec, out_dir: Path, resume: bool) -> None:
    """Make ``out_dir`` ready for ``spec``: refuse another campaign's results, or results
    of this one without ``resume``."""
    stored = out_dir / "spec.json"
    here = json.dumps(asdict(spec), sort_keys=True)
    if stored.exists():
        if stored.read_text() != here:
            raise SpecError(f"{out_dir}: holds another campaign's results; use another --out")
        if not resume and any((out_dir / "chunks").glob("*.parquet")):
            raise SpecError(f"{out_dir}: holds results of this campaign; --resume flies "
                            "only what is missing, or use another --out")  # fmt: skip
    (out_dir / "chunks").mkdir(parents=True, exist_ok=True)
    stored.write_text(here)


def write_chunk(out_dir: Path, chunk: int, rows: list[dict]) -> None:
    """One chunk's rows, written whole or not at all."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = chunk_path(out_dir, chunk)
    tmp = path.with_suffix(".tmp")
    pq.write_table(pa.Table.from_pylist(rows), tmp)
    os.replace(tmp, path)


def start_ray(address: str | None, num_cpus: int | None = None):
    """``ray`` initialised: a local instance on loopback sized to the machine (or to
    ``num_cpus`` workers), or the cluster at ``address``; whether this call started it (and
    must shut it down)."""
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    import ray

    if ray.is_initialized():
        return ray, False
    options = {"include_dashboard": False, "log_to_driver": False,
               "configure_logging": False}  # fmt: skip
    if address is None:
        cpus = num_cpus or os.cpu_count() or 1
        ray.init(num_cpus=cpus, _node_ip_address="127.0.0.1", **options)
        return ray, True
    try:
        ray.init(address=address, **options)
    except (ConnectionError, ValueError, RuntimeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise SpecError(f"--address {address}: no Ray cluster to join ({first})") from None
    return ray, True


def run_campaign(
    spec: CampaignSpec,
    out_dir: Path,
    address: str | None = None,
    resume: bool = False,
    progress: Callable[[int, int, float], None] | None = None,
    num_cpus: int | None = None,
) -> list[int]:
    """Fly the chunks of ``spec`` not yet in ``out_dir`` (module docstring); the chunks
    flown. ``progress(runs done, runs in all, wall seconds so far)`` after each chunk;
    ``num_cpus`` sizes a local Ray (default: the machine's cores)."""
    out_dir = Path(out_dir)
    prepare_out_dir(spec, out_dir, resume)
    todo = pending_chunks(spec, out_dir)
    done_runs = spec.runs - sum(len(spec.chunks[c]) for c in todo)
    flown: list[int] = []
    if not todo:
        return flown
    ray, started = start_ray(address, num_cpus)
    t0 = time.monotonic()
    try:
        task = ray.remote(num_cpus=1)(fly_chunk)
        spec_ref = ray.put(spec)
        refs = {task.remote(spec_ref, c): c for c in todo}
        # Ctrl-C (KeyboardInterrupt) leaves this loop with the finished chunks written; the
        # driver's end stops its tasks (and a local Ray's shutdown its workers). Cancelling
        # them one by one instead raced with their completion inside Ray.
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1)
            for ref in ready:
                chunk = refs.pop(ref)
                write_chunk(out_dir, chunk, ray.get(ref))
                flown.append(chunk)
                done_runs += len(spec.chunks[chunk])
                if progress is not None:
                    progress(done_runs, spec.runs, time.monotonic() - t0)
    finally:
        if started:
            ray.shutdown()
    return flown
