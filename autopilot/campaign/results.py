"""A campaign's results: one Parquet table, its summary and its plots.

``OUT/runs.parquet`` holds a row per run, ordered by run index: ``run``, ``chunk``, ``node``
(the Ray node that flew it), the run's sampled inputs, then its metrics.
``OUT/summary.json`` gives, per metric, its mean, standard deviation, minimum, 5th, 50th
and 95th percentiles and maximum, the success rate (runs that did not crash), the runs
and the nodes that flew them. ``OUT/plots/`` holds a histogram per metric and, per sampled
parameter, the success rate and the mean of the first metric over ten bins of it, and
``worst_runs.png`` the trajectories of the runs with the largest first metric, flown
again from their seeds.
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


def reflown_worst(spec: CampaignSpec, table, k: int = 5):
    """The ``k`` runs with the largest first metric flown again, as one batch: their run
    indices, the log of the flight and its metrics (equal to the table's: a run is the
    same flight in any batch)."""
    from autopilot.campaign.cases import CASES
    from autopilot.campaign.sampling import run_inputs, run_seed

    columns = table.to_pydict()
    first = np.asarray(columns[spec.metrics[0]], dtype=float)
    order = np.argsort(-first, kind="stable")[:k]
    runs = [int(columns["run"][i]) for i in order]
    case = CASES[spec.case]
    inputs = [run_inputs(spec, r) for r in runs]
    log = case.fly_log(spec.fixed, inputs, [run_seed(spec, r) for r in runs], 1)
    return runs, log, case.measure(log, spec.fixed, inputs)


def plot_worst(spec: CampaignSpec, table, out_dir: Path, k: int = 5) -> list[Path]:
    """The worst runs (``reflown_worst``): top view and height of each, in one figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs, log, _ = reflown_worst(spec, table, k)
    fig, (top, up) = plt.subplots(1, 2, figsize=(11, 4.5))
    for b, run in enumerate(runs):
        top.plot(log.position[b, :, 1], log.position[b, :, 0], lw=1, label=f"run {run}")
        up.plot(log.time_s, -log.position[b, :, 2], lw=1, label=f"run {run}")
    top.set_xlabel("east [m]")
    top.set_ylabel("north [m]")
    top.set_aspect("equal", adjustable="datalim")
    top.legend(fontsize=7)
    up.set_xlabel("time [s]")
    up.set_ylabel("height [m]")
    fig.suptitle(f"{spec.case}: the {len(runs)} runs with the largest {spec.metrics[0]}, "
                 "flown again")  # fmt: skip
    (out_dir / "plots").mkdir(exist_ok=True)
    return [_save(fig, out_dir / "plots" / "worst_runs.png")]


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    from groundstation.flight_plots import save_figure

    return save_figure(plt, fig, path, dpi=100)
