"""A campaign's results: one Parquet table, its summary and its plots.

``OUT/runs.parquet`` holds a row per run, ordered by run index: ``run``, ``chunk``, ``node``
(the Ray node that flew it), the run's sampled inputs, then its metrics.
``OUT/summary.json`` gives, per metric, its mean, standard deviation, minimum, 5th, 50th
and 95th percentiles and maximum, the success rate (runs that did not crash), the runs
and the nodes that flew them. ``OUT/plots/`` holds a histogram per metric and, per sampled
parameter, the success rate and the mean of the first metric over ten bins of it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from autopilot.campaign.spec import CampaignSpec

PERCENTILES = (5, 50, 95)


def join_chunks(spec: CampaignSpec, out_dir: Path):
    """Every finished chunk's rows as one pyarrow table ordered by run, written to
    ``runs.parquet``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = sorted((out_dir / "chunks").glob("*.parquet"))
    table = pa.concat_tables([pq.read_table(f) for f in files]) if files else None
    if table is None:
        return None
    table = table.sort_by("run")
    pq.write_table(table, out_dir / "runs.parquet")
    return table


def summarise(spec: CampaignSpec, table, out_dir: Path, wall_s: float | None = None) -> dict:
    """``summary.json`` of the joined ``table`` (module docstring)."""
    columns = table.to_pydict()
    metrics = {}
    for name in spec.metrics:
        v = np.asarray(columns[name], dtype=float)
        metrics[name] = {
            "mean": float(v.mean()), "std": float(v.std()), "min": float(v.min()),
            **{f"p{q}": float(np.percentile(v, q)) for q in PERCENTILES},
            "max": float(v.max()),
        }  # fmt: skip
    crashed = np.asarray(columns.get("crashed", np.zeros(table.num_rows)), dtype=float)
    summary = {
        "case": spec.case,
        "runs": table.num_rows,
        "runs_asked": spec.runs,
        "seed": spec.seed,
        "success_rate": float(np.mean(crashed == 0.0)),
        "nodes": sorted(set(columns["node"])),
        "metrics": metrics,
        "sampled": [s.name for s in spec.sampled],
    }
    if wall_s is not None:
        summary["wall_s"] = wall_s
        summary["runs_per_s"] = table.num_rows / wall_s if wall_s > 0 else None
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def plot(spec: CampaignSpec, table, out_dir: Path) -> list[Path]:
    """The histograms and the per-parameter plots (module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = table.to_pydict()
    plots = out_dir / "plots"
    plots.mkdir(exist_ok=True)
    written = []
    for name in spec.metrics:
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.hist(np.asarray(columns[name], dtype=float), bins=40)
        ax.set_xlabel(name)
        ax.set_ylabel("runs")
        ax.set_title(f"{spec.case}: {name} ({table.num_rows} runs)")
        written.append(_save(fig, plots / f"hist_{name}.png"))
    crashed = np.asarray(columns.get("crashed", np.zeros(table.num_rows)), dtype=float)
    first = np.asarray(columns[spec.metrics[0]], dtype=float)
    for s in spec.sampled:
        x = np.asarray(columns[s.name], dtype=float)
        edges = np.unique(np.quantile(x, np.linspace(0, 1, 11)))
        if edges.size < 2:
            continue
        bins = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, edges.size - 2)
        centres = 0.5 * (edges[:-1] + edges[1:])
        used = [b for b in range(edges.size - 1) if np.any(bins == b)]
        success = [float(np.mean(crashed[bins == b] == 0.0)) for b in used]
        mean = [float(first[bins == b].mean()) for b in used]
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.plot(centres[used], success, "o-", label="success rate")
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel(s.name)
        ax.set_ylabel("success rate")
        ax2 = ax.twinx()
        ax2.plot(centres[used], mean, "s--", color="tab:red", label=spec.metrics[0])
        ax2.set_ylabel(f"mean {spec.metrics[0]}")
        ax.set_title(f"{spec.case}: against {s.name}")
        written.append(_save(fig, plots / f"by_{s.name}.png"))
    return written


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
