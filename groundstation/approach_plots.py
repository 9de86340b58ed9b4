"""PNG plots of a vision approach (``pida-scenario paper-approach``), matplotlib, no display.

Inputs: the flight's telemetry (``groundstation.flight_log.FlightRecord``), the vehicle's
vision log (``autopilot.vehicle.vision_task``; local NED metres, ground truth beside the
measurements) and the timed status texts. Times are simulated seconds since boot.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from groundstation.flight_log import FlightRecord
from groundstation.flight_plots import _pyplot, save_figure


def _columns(vision: dict, *names: str) -> np.ndarray:
    cols = list(vision["columns"])
    return vision["rows"][:, [cols.index(n) for n in names]]


@dataclass(frozen=True)
class _Approach:
    """The approach as the plots show it: vision log columns and the approach's events."""

    target: np.ndarray
    """``(3,)`` target face centre, local NED metres."""
    t: np.ndarray
    """``(n,)`` times of the vision log rows, s since boot."""
    truth: np.ndarray
    """``(n, 3)`` true vehicle position, local NED metres."""
    fix: np.ndarray
    """``(n, 3)`` target position measured by vision, local NED metres."""
    est: np.ndarray
    """``(n, 3)`` estimated vehicle position, local NED metres."""
    visible: np.ndarray
    """``(n,)`` whether the frame of each row showed the target."""
    start: float
    """Time of the approach command (of the first vision row if no text says), s since boot."""
    held: float | None
    """Time the vehicle started holding at the safe distance, s since boot, if it did."""

    @property
    def horizontal(self) -> np.ndarray:
        """``(n,)`` true horizontal distance from the vehicle to the target, metres."""
        return np.hypot(*(self.target[:2] - self.truth[:, :2]).T)


def _approach(vision: dict, texts: list[tuple[float, str]]) -> _Approach:
    t = _columns(vision, "time_s")[:, 0]
    return _Approach(
        target=vision["target_ned"],
        t=t,
        truth=_columns(vision, "true_n", "true_e", "true_d"),
        fix=_columns(vision, "fix_n", "fix_e", "fix_d"),
        est=_columns(vision, "est_n", "est_e", "est_d"),
        visible=_columns(vision, "visible")[:, 0] > 0.5,
        start=next((s for s, x in texts if x.startswith("Approach: started")), t[0]),
        held=next((s for s, x in texts if x.startswith("Approach: holding")), None),
    )


def plot_approach(
    record: FlightRecord,
    vision: dict,
    texts: list[tuple[float, str]],
    out_dir: Path,
    safe_distance: float,
) -> list[Path]:
    """trajectory.png, distance.png, attitude.png and frames.png; returns the files."""
    plt = _pyplot()
    out_dir.mkdir(parents=True, exist_ok=True)
    approach = _approach(vision, texts)
    return [
        _plot_trajectory(plt, record, approach, safe_distance, out_dir / "trajectory.png"),
        _plot_distance(plt, approach, safe_distance, out_dir / "distance.png"),
        _plot_attitude(plt, record, approach, out_dir / "attitude.png"),
        _plot_frames(plt, vision, approach.start, out_dir / "frames.png"),
    ]


def _plot_trajectory(
    plt, record: FlightRecord, approach: _Approach, safe_distance: float, path: Path
) -> Path:
    """Top view and side view (height over distance from the target)."""
    fig, (top, side) = plt.subplots(1, 2, figsize=(11, 4.8))
    _top_view(top, record, approach, safe_distance)
    _side_view(side, approach, safe_distance)
    return save_figure(plt, fig, path, dpi=110)


def _top_view(ax, record: FlightRecord, approach: _Approach, safe_distance: float) -> None:
    """North over east: the whole flight, the approach, the vision fixes and the target."""
    target, truth, fix, visible = approach.target, approach.truth, approach.fix, approach.visible
    p = record.position_ned
    ax.plot(p[:, 1], p[:, 0], color="0.7", lw=1, label="whole flight (estimate)")
    ax.plot(truth[:, 1], truth[:, 0], lw=1.6, label="approach (true)")
    ax.plot(fix[visible, 1], fix[visible, 0], ".", ms=2, color="tab:green", label="vision fixes")
    ax.plot(target[1], target[0], "r*", ms=12, label="target face")
    ring = np.linspace(0, 2 * np.pi, 100)
    ax.plot(
        target[1] + safe_distance * np.sin(ring),
        target[0] + safe_distance * np.cos(ring),
        "r--",
        lw=0.8,
        label=f"{safe_distance:g} m",
    )
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal")
    ax.legend(fontsize=8)
    ax.set_title("Top view")


def _side_view(ax, approach: _Approach, safe_distance: float) -> None:
    """Height above the floor over the horizontal distance to the target."""
    target = approach.target
    ax.plot(approach.horizontal, -approach.truth[:, 2], lw=1.6, label="vehicle (true)")
    ax.plot(0, -target[2], "r*", ms=12, label="target face")
    ax.axvline(safe_distance, color="r", ls="--", lw=0.8)
    ax.axhline(-target[2], color="r", ls=":", lw=0.8)
    ax.set_xlabel("horizontal distance to the target [m]")
    ax.set_ylabel("height above the floor [m]")
    ax.invert_xaxis()
    ax.legend(fontsize=8)
    ax.set_title("Side view")


def _plot_distance(plt, approach: _Approach, safe_distance: float, path: Path) -> Path:
    """Horizontal distance and height error over the time since the approach command."""
    fig, (ax, az) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ts = approach.t - approach.start
    _distance_panel(ax, ts, approach, safe_distance)
    _height_error_panel(az, ts, approach)
    for panel in (ax, az):
        _mark_events(panel, ts, approach)
    ax.set_title("Distance to the target (red: frames without the target; dotted: holding)")
    return save_figure(plt, fig, path, dpi=110)


def _distance_panel(ax, ts: np.ndarray, approach: _Approach, safe_distance: float) -> None:
    """True and vision-measured horizontal distance, metres, over ``ts`` seconds."""
    visible = approach.visible
    ax.plot(ts, approach.horizontal, label="horizontal distance (true)")
    measured = np.hypot(*(approach.fix[:, :2] - approach.est[:, :2]).T)
    ax.plot(ts[visible], measured[visible], ".", ms=2, label="horizontal distance by vision")
    ax.axhspan(safe_distance - 0.2, safe_distance + 0.2, color="g", alpha=0.15, label="2 m +- 0.2")
    ax.set_ylabel("m")


def _height_error_panel(az, ts: np.ndarray, approach: _Approach) -> None:
    """Vehicle height minus target height, metres, over ``ts`` seconds."""
    az.plot(
        ts, approach.target[2] - approach.truth[:, 2], label="vehicle height - target height (true)"
    )
    az.axhspan(-0.2, 0.2, color="g", alpha=0.15)
    az.set_ylabel("m")
    az.set_xlabel("s since the approach command")


def _mark_events(ax, ts: np.ndarray, approach: _Approach) -> None:
    """Shade the frames without the target, mark the start of the hold; legend and grid."""
    for k in np.flatnonzero(~approach.visible):
        ax.axvspan(ts[k] - 0.05, ts[k] + 0.05, color="r", alpha=0.15, lw=0)
    if approach.held is not None:
        ax.axvline(approach.held - approach.start, color="k", ls=":", lw=0.8)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


def _plot_attitude(plt, record: FlightRecord, approach: _Approach, path: Path) -> Path:
    """Angles and rates (estimate) from a second before the approach to its last vision row."""
    ta = record.attitude_time_s
    start = approach.start
    window = (ta >= start - 1.0) & (ta <= approach.t[-1])
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for i, name in enumerate(("roll", "pitch", "yaw")):
        axes[0].plot(ta[window] - start, np.degrees(record.euler[window, i]), label=name)
        axes[1].plot(ta[window] - start, np.degrees(record.rates[window, i]), label=f"{name} rate")
    axes[0].set_ylabel("deg")
    axes[1].set_ylabel("deg/s")
    axes[1].set_xlabel("s since the approach command")
    for ax in axes:
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].set_title("Attitude (estimate, from ATTITUDE)")
    return save_figure(plt, fig, path, dpi=110)


def _plot_frames(plt, vision: dict, start: float, path: Path, count: int = 6) -> Path:
    """Left images with the detected (green) and true (red) face box, and the depth."""
    times = vision["snapshot_time_s"]
    picks = np.unique(np.linspace(0, len(times) - 1, min(count, len(times))).round().astype(int))
    fig, axes = plt.subplots(2, len(picks), figsize=(2.6 * len(picks), 4.4), squeeze=False)
    for j, k in enumerate(picks):
        img, depth = vision["snapshot_left"][k], vision["snapshot_depth"][k].astype(float)
        top, bottom = axes[0, j], axes[1, j]
        top.imshow(img)
        for box, colour, ls in (
            (vision["snapshot_box"][k], "lime", "-"),
            (vision["snapshot_true_box"][k], "red", "--"),
        ):
            if np.all(np.isfinite(box)):
                x1, y1, x2, y2 = box
                top.add_patch(
                    plt.Rectangle((x1, y1), x2 - x1, y2 - y1, fill=False, ec=colour, ls=ls, lw=1.2)
                )
        rng = vision["snapshot_range_m"][k]
        label = f"{rng:.2f} m" if np.isfinite(rng) else "no fix"
        top.set_title(f"t={times[k] - start:.1f} s, {label}", fontsize=8)
        bottom.imshow(np.where(np.isfinite(depth), depth, np.nan), cmap="viridis", vmin=0, vmax=12)
        bottom.set_title(str(vision["snapshot_source"][k]), fontsize=8)
        for a in (top, bottom):
            a.set_xticks([])
            a.set_yticks([])
    fig.suptitle("Left camera (green: perception's box, red: true face) and depth (0-12 m)")
    return save_figure(plt, fig, path, dpi=110)
