"""PNG plots of a flight read from its telemetry log (matplotlib, no display needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from groundstation.flight_log import FlightRecord


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(plt, fig, path: Path, dpi: int) -> Path:
    """Lay ``fig`` out, write it to ``path`` and free it; returns ``path``."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_flight(
    record: FlightRecord,
    out_dir: Path,
    waypoints_ned: list[tuple[float, float, float]] | None = None,
) -> list[Path]:
    """Trajectory (top view and altitude over time) and attitude; returns the files."""
    plt = _pyplot()
    out_dir.mkdir(parents=True, exist_ok=True)
    p, t = record.position_ned, record.position_time_s
    written = []

    fig, (top, alt) = plt.subplots(1, 2, figsize=(11, 4.8))
    top.plot(p[:, 1], p[:, 0], lw=1.2, label="flown")
    top.plot(p[0, 1], p[0, 0], "go", label="start")
    top.plot(p[-1, 1], p[-1, 0], "rs", label="end")
    if waypoints_ned:
        w = np.array(waypoints_ned)
        top.plot(w[:, 1], w[:, 0], "kx", ms=9, mew=2, label="goto targets")
    top.set_xlabel("east [m]")
    top.set_ylabel("north [m]")
    top.set_aspect("equal", adjustable="datalim")
    top.grid(alpha=0.3)
    top.legend(fontsize=8)
    top.set_title("Top view (local NED)")
    alt.plot(t, -p[:, 2], lw=1.2)
    for t_mode, name, _armed in record.modes:
        alt.axvline(t_mode, color="0.8", lw=0.8)
        alt.text(t_mode, alt.get_ylim()[1], name, rotation=90, va="top", fontsize=7)
    alt.set_xlabel("time since boot [s]")
    alt.set_ylabel("altitude above origin [m]")
    alt.grid(alpha=0.3)
    alt.set_title("Altitude and flight modes")
    written.append(save_figure(plt, fig, out_dir / "trajectory.png", dpi=120))

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    ta = record.attitude_time_s
    for i, name in enumerate(("roll", "pitch", "yaw")):
        axes[i].plot(ta, np.degrees(record.euler[:, i]), lw=1.0, label="angle [deg]")
        axes[i].plot(ta, np.degrees(record.rates[:, i]), lw=0.6, alpha=0.6, label="rate [deg/s]")
        axes[i].set_ylabel(name)
        axes[i].grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time since boot [s]")
    fig.suptitle("Attitude (ATTITUDE messages)")
    written.append(save_figure(plt, fig, out_dir / "attitude.png", dpi=120))
    return written
