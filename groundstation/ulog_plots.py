"""PNG plots of a ULog flight log (pyulog reads it, matplotlib draws it, no display needed).

The topics and fields are PX4's, as the vehicle's logger writes them (and as Flight Review
plots them): ``vehicle_local_position`` x, y, z (NED m) and
``vehicle_local_position_setpoint`` x, y, z; ``vehicle_attitude`` q and
``vehicle_attitude_setpoint`` q_d (w, x, y, z: body FRD to NED); ``actuator_motors``
control[] (0..1); ``vehicle_status`` nav_state; and the project's ``pida_status`` with,
per channel (roll, pitch, yaw, altitude), ``<channel>_error`` and the P, I, D and A terms
``<channel>_p`` ... ``<channel>_a`` and ``<channel>_output``. Every plot marks the flight
modes (the changes of nav_state) and shows time since the log started. A plot whose topics
the log lacks is left out.

``plot_ulog`` raises ``UlogPlotError`` with a one-line reason for a file that is missing,
is not a ULog, or holds none of the topics.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from groundstation.flight_plots import _pyplot, save_figure

#: PX4's vehicle_status.nav_state values, named as QGroundControl names the modes.
NAV_STATES = {
    0: "Manual",
    1: "Altitude",
    2: "Position",
    3: "Mission",
    4: "Hold",
    5: "Return",
    6: "Position slow",
    10: "Acro",
    12: "Descend",
    13: "Termination",
    14: "Offboard",
    15: "Stabilized",
    17: "Takeoff",
    18: "Land",
    19: "Follow target (approach)",
    20: "Precision land",
    21: "Orbit",
    22: "VTOL takeoff",
}
PIDA_CHANNELS = ("roll", "pitch", "yaw", "altitude")
PIDA_TERMS = ("p", "i", "d", "a")
DPI = 120
#: Legends go right of the axes, clear of the curves and the mode names.
_LEGEND = {"loc": "upper left", "bbox_to_anchor": (1.005, 1.0), "fontsize": 7}


class UlogPlotError(Exception):
    """Why a file cannot be plotted (one line)."""


class _Log:
    """The first instance of each topic of a ULog, its times in seconds since the log
    started."""

    def __init__(self, path: Path) -> None:
        try:
            from pyulog import ULog
        except ImportError as exc:
            raise UlogPlotError(f"reading a ULog needs pyulog: {exc}") from None
        if not path.is_file():
            raise UlogPlotError(f"{path}: no such file")
        try:
            ulog = ULog(str(path))
        except Exception as exc:  # pyulog raises whatever a broken file makes it hit
            raise UlogPlotError(f"{path}: not a ULog file ({exc})") from None
        self.start_us = ulog.start_timestamp
        self.topics = {}
        for d in ulog.data_list:
            if d.multi_id == 0 and len(d.data.get("timestamp", ())) > 0:
                self.topics[d.name] = d.data

    def has(self, topic: str, *fields: str) -> bool:
        data = self.topics.get(topic)
        return data is not None and all(f in data for f in fields)

    def time_s(self, topic: str) -> np.ndarray:
        return (self.topics[topic]["timestamp"].astype(np.int64) - self.start_us) * 1e-6

    def field(self, topic: str, name: str) -> np.ndarray:
        return np.asarray(self.topics[topic][name], dtype=float)

    def vector(self, topic: str, name: str, n: int) -> np.ndarray:
        """Fields ``name[0]`` .. ``name[n-1]`` as columns."""
        return np.column_stack([self.field(topic, f"{name}[{i}]") for i in range(n)])

    def modes(self) -> list[tuple[float, str]]:
        """(time s, mode name) at the start and at each change of nav_state."""
        if not self.has("vehicle_status", "nav_state"):
            return []
        t = self.time_s("vehicle_status")
        states = self.topics["vehicle_status"]["nav_state"]
        out, last = [], None
        for when, state in zip(t, states, strict=True):
            if state != last:
                last = state
                out.append((float(when), NAV_STATES.get(int(state), f"nav_state {state}")))
        return out


def euler_from_q(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad, ZYX) of quaternions ``q`` (rows w, x, y, z)."""
    w, x, y, z = q.T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.column_stack([roll, pitch, yaw])


def _mark_modes(axes, modes: list[tuple[float, str]]) -> None:
    """A line at each mode change on every axis; the names on the first, those of changes
    closer together than 2 % of its time span in one label ("Hold, Land")."""
    for ax in axes:
        for when, _name in modes:
            ax.axvline(when, color="0.75", lw=0.8, zorder=0)
    if not modes:
        return
    lo, hi = axes[0].get_xlim()
    labels: list[tuple[float, list[str]]] = []
    for when, name in modes:
        if labels and when - labels[-1][0] < 0.02 * (hi - lo):
            labels[-1][1].append(name)
        else:
            labels.append((when, [name]))
    for when, names in labels:
        axes[0].text(
            when, 1.0, " " + ", ".join(names), rotation=90, va="top", fontsize=7,
            transform=axes[0].get_xaxis_transform(),
        )  # fmt: skip


def plot_ulog(path: str | Path, out_dir: str | Path) -> list[Path]:
    """Trajectory, attitude with setpoints, PIDA terms and motors of the ULog at ``path``
    as PNGs in ``out_dir`` (created); the files written."""
    log = _Log(Path(path))
    plots = [
        (("vehicle_local_position", "x", "y", "z"), _trajectory, "trajectory.png"),
        (("vehicle_attitude", "q[0]"), _attitude, "attitude.png"),
        (("pida_status", "roll_error"), _pida, "pida.png"),
        (("actuator_motors", "control[0]"), _motors, "motors.png"),
    ]
    todo = [(draw, name) for need, draw, name in plots if log.has(*need)]
    if not todo:
        raise UlogPlotError(f"{path}: none of the plotted topics is in the log")
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UlogPlotError(f"{out}: cannot create the folder ({exc.strerror})") from None
    plt = _pyplot()
    modes = log.modes()
    return [save_figure(plt, draw(plt, log, modes), out / name, DPI) for draw, name in todo]


def _trajectory(plt, log: _Log, modes):
    t = log.time_s("vehicle_local_position")
    x, y, z = (log.field("vehicle_local_position", f) for f in "xyz")
    sp = "vehicle_local_position_setpoint"
    has_sp = log.has(sp, "x", "y", "z")
    fig, (top, alt) = plt.subplots(1, 2, figsize=(11, 4.8))
    top.plot(y, x, lw=1.2, label="estimated")
    if has_sp:
        top.plot(log.field(sp, "y"), log.field(sp, "x"), "--", lw=0.9, label="setpoint")
    top.plot(y[0], x[0], "go", label="start")
    top.plot(y[-1], x[-1], "rs", label="end")
    top.set_xlabel("east [m]")
    top.set_ylabel("north [m]")
    top.set_aspect("equal", adjustable="datalim")
    top.grid(alpha=0.3)
    top.legend(fontsize=8)
    top.set_title("Top view (local NED)")
    alt.plot(t, -z, lw=1.2, label="estimated")
    if has_sp:
        alt.plot(log.time_s(sp), -log.field(sp, "z"), "--", lw=0.9, label="setpoint")
    _mark_modes([alt], modes)
    alt.set_xlabel("time [s]")
    alt.set_ylabel("up from the origin [m]")
    alt.grid(alpha=0.3)
    alt.legend(fontsize=8, loc="lower right")
    alt.set_title("Altitude and flight modes")
    return fig


def _attitude(plt, log: _Log, modes):
    t = log.time_s("vehicle_attitude")
    euler = np.degrees(euler_from_q(log.vector("vehicle_attitude", "q", 4)))
    sp = "vehicle_attitude_setpoint"
    has_sp = log.has(sp, "q_d[0]")
    if has_sp:
        t_sp = log.time_s(sp)
        euler_sp = np.degrees(euler_from_q(log.vector(sp, "q_d", 4)))
    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    for i, name in enumerate(("roll", "pitch", "yaw")):
        axes[i].plot(t, euler[:, i], lw=1.0, label="estimated")
        if has_sp:
            axes[i].plot(t_sp, euler_sp[:, i], "--", lw=0.9, label="setpoint")
        axes[i].set_ylabel(f"{name} [deg]")
        axes[i].grid(alpha=0.3)
    axes[0].legend(**_LEGEND)
    _mark_modes(axes, modes)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Attitude and its setpoint (vehicle_attitude, vehicle_attitude_setpoint)")
    return fig


def _pida(plt, log: _Log, modes):
    topic = "pida_status"
    t = log.time_s(topic)
    channels = [ch for ch in PIDA_CHANNELS if log.has(topic, f"{ch}_error")]
    fig, axes = plt.subplots(len(channels), 1, figsize=(10, 2.3 * len(channels) + 1), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, ch in zip(axes, channels, strict=True):
        ax.plot(t, log.field(topic, f"{ch}_error"), color="k", lw=1.0, label="error")
        for term in PIDA_TERMS:
            if log.has(topic, f"{ch}_{term}"):
                ax.plot(t, log.field(topic, f"{ch}_{term}"), lw=0.8, label=term.upper())
        if log.has(topic, f"{ch}_output"):
            ax.plot(t, log.field(topic, f"{ch}_output"), ":", lw=0.9, label="output")
        ax.set_ylabel(ch)
        ax.grid(alpha=0.3)
        ax.legend(**_LEGEND)
    _mark_modes(axes, modes)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("PIDA loops: error and the P, I, D, A terms (pida_status)")
    return fig


def _motors(plt, log: _Log, modes):
    topic = "actuator_motors"
    t = log.time_s(topic)
    n = 0
    while log.has(topic, f"control[{n}]"):
        n += 1
    controls = log.vector(topic, "control", n)
    used = [i for i in range(n) if np.any(np.nan_to_num(controls[:, i]) != 0.0)] or [0]
    fig, ax = plt.subplots(figsize=(10, 4))
    for i in used:
        ax.plot(t, controls[:, i], lw=0.9, label=f"motor {i + 1}")
    _mark_modes([ax], modes)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("command [0..1]")
    ax.grid(alpha=0.3)
    ax.legend(**_LEGEND)
    ax.set_title("Motor commands (actuator_motors)")
    return fig
