"""PNG plots of a vision approach (``pida-scenario paper-approach``), matplotlib, no display.

Inputs: the flight's telemetry (``groundstation.flight_log.FlightRecord``), the vehicle's
vision log (``autopilot.vehicle.vision_task``; local NED metres, ground truth beside the
measurements) and the timed status texts. Times are simulated seconds since boot.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from groundstation.flight_log import FlightRecord
from groundstation.flight_plots import _pyplot, save_figure


def _columns(vision: dict, *names: str) -> np.ndarray:
    cols = list(vision["columns"])
    return vision["rows"][:, [cols.index(n) for n in names]]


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
    target = vision["target_ned"]
    t = _columns(vision, "time_s")[:, 0]
    truth = _columns(vision, "true_n", "true_e", "true_d")
    fix = _columns(vision, "fix_n", "fix_e", "fix_d")
    visible = _columns(vision, "visible")[:, 0] > 0.5
    start = next((s for s, x in texts if x.startswith("Approach: started")), t[0])
    held = next((s for s, x in texts if x.startswith("Approach: holding")), None)
    written = []

    # Trajectory: top view and side view (height over distance from the target).
    fig, (top, side) = plt.subplots(1, 2, figsize=(11, 4.8))
    p = record.position_ned
    top.plot(p[:, 1], p[:, 0], color="0.7", lw=1, label="whole flight (estimate)")
    top.plot(truth[:, 1], truth[:, 0], lw=1.6, label="approach (true)")
    top.plot(fix[visible, 1], fix[visible, 0], ".", ms=2, color="tab:green", label="vision fixes")
    top.plot(target[1], target[0], "r*", ms=12, label="target face")
    ring = np.linspace(0, 2 * np.pi, 100)
    top.plot(
        target[1] + safe_distance * np.sin(ring),
        target[0] + safe_distance * np.cos(ring),
        "r--",
        lw=0.8,
        label=f"{safe_distance:g} m",
    )
    top.set_xlabel("east [m]")
    top.set_ylabel("north [m]")
    top.set_aspect("equal")
    top.legend(fontsize=8)
    top.set_title("Top view")
    horizontal = np.hypot(*(target[:2] - truth[:, :2]).T)
    side.plot(horizontal, -truth[:, 2], lw=1.6, label="vehicle (true)")
    side.plot(0, -target[2], "r*", ms=12, label="target face")
    side.axvline(safe_distance, color="r", ls="--", lw=0.8)
    side.axhline(-target[2], color="r", ls=":", lw=0.8)
    side.set_xlabel("horizontal distance to the target [m]")
    side.set_ylabel("height above the floor [m]")
    side.invert_xaxis()
    side.legend(fontsize=8)
    side.set_title("Side view")
    written.append(save_figure(plt, fig, out_dir / "trajectory.png", dpi=110))

    # Distance and height error over time.
    fig, (ax, az) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ts = t - start
    ax.plot(ts, horizontal, label="horizontal distance (true)")
    est = _columns(vision, "est_n", "est_e", "est_d")
    measured = np.hypot(*(fix[:, :2] - est[:, :2]).T)
    ax.plot(ts[visible], measured[visible], ".", ms=2, label="horizontal distance by vision")
    ax.axhspan(safe_distance - 0.2, safe_distance + 0.2, color="g", alpha=0.15, label="2 m +- 0.2")
    ax.set_ylabel("m")
    az.plot(ts, target[2] - truth[:, 2], label="vehicle height - target height (true)")
    az.axhspan(-0.2, 0.2, color="g", alpha=0.15)
    az.set_ylabel("m")
    az.set_xlabel("s since the approach command")
    for a in (ax, az):
        for k in np.flatnonzero(~visible):
            a.axvspan(ts[k] - 0.05, ts[k] + 0.05, color="r", alpha=0.15, lw=0)
        if held is not None:
            a.axvline(held - start, color="k", ls=":", lw=0.8)
        a.legend(fontsize=8)
        a.grid(alpha=0.3)
    ax.set_title("Distance to the target (red: frames without the target; dotted: holding)")
    written.append(save_figure(plt, fig, out_dir / "distance.png", dpi=110))

    # Angles and rates during the approach.
    ta = record.attitude_time_s
    window = (ta >= start - 1.0) & (ta <= t[-1])
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for i, name in enumerate(("roll", "pitch", "yaw")):
        axes[0].plot(ta[window] - start, np.degrees(record.euler[window, i]), label=name)
        axes[1].plot(ta[window] - start, np.degrees(record.rates[window, i]), label=f"{name} rate")
    axes[0].set_ylabel("deg")
    axes[1].set_ylabel("deg/s")
    axes[1].set_xlabel("s since the approach command")
    for a in axes:
        a.legend(fontsize=8)
        a.grid(alpha=0.3)
    axes[0].set_title("Attitude (estimate, from ATTITUDE)")
    written.append(save_figure(plt, fig, out_dir / "attitude.png", dpi=110))

    written.append(_plot_frames(plt, vision, start, out_dir / "frames.png"))
    return written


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
