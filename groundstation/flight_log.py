"""A flight read back from its telemetry log (``.tlog``, as ``pida-sitl --log-dir`` writes).

``read_tlog`` keeps what the vehicle sent: local position and velocity (LOCAL_POSITION_NED,
m and m/s, NED about the estimator's origin), attitude (ATTITUDE, rad), the heartbeat's
mode and armed flag, and STATUSTEXT lines. Times are the vehicle's ``time_boot_ms`` in
seconds (simulated time). A vehicle sends each stream on every link it serves, so a
message seen twice with the same timestamp is kept once.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from groundstation.cli import mode_name


@dataclass
class FlightRecord:
    """A flight's telemetry as arrays, one row per sample, times in s since boot."""

    position_time_s: np.ndarray
    position_ned: np.ndarray  # (n, 3) m
    velocity_ned: np.ndarray  # (n, 3) m/s
    attitude_time_s: np.ndarray
    euler: np.ndarray  # (n, 3) roll, pitch, yaw, rad
    rates: np.ndarray  # (n, 3) body rates, rad/s
    home_ned: np.ndarray | None = None  # the last HOME_POSITION's local x, y, z, m
    modes: list[tuple[float, str, bool]] = field(default_factory=list)  # (t, mode, armed)
    texts: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.position_time_s)


def read_tlog(path: Path, sysid: int | None = None) -> FlightRecord:
    """Read the vehicle's messages (system ``sysid``, or the first autopilot seen).

    Raises ``ValueError`` when the file holds no local position from a vehicle.
    """
    log = mavutil.mavlink_connection(str(path), dialect="common", robust_parsing=True)
    pos: dict[int, tuple] = {}
    att: dict[int, tuple] = {}
    modes: list[tuple[float, str, bool]] = []
    texts: list[str] = []
    home = None
    last_t = 0.0
    try:
        while (msg := log.recv_match(blocking=False)) is not None:
            if msg.get_type() == "BAD_DATA" or msg.get_srcComponent() != 1:
                continue
            if sysid is None and msg.get_type() == "HEARTBEAT" and msg.autopilot != 8:
                sysid = msg.get_srcSystem()
            if msg.get_srcSystem() != sysid:
                continue
            kind = msg.get_type()
            if kind == "LOCAL_POSITION_NED":
                pos[msg.time_boot_ms] = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
                last_t = msg.time_boot_ms * 1e-3
            elif kind == "ATTITUDE":
                att[msg.time_boot_ms] = (
                    msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed, msg.yawspeed
                )  # fmt: skip
            elif kind == "HEARTBEAT":
                armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                name = mode_name(msg.custom_mode)
                if not modes or modes[-1][1:] != (name, armed):
                    modes.append((last_t, name, armed))
            elif kind == "HOME_POSITION":
                home = np.array([msg.x, msg.y, msg.z])
            elif kind == "STATUSTEXT":
                texts.append(msg.text)
    finally:
        log.close()
    if not pos:
        raise ValueError(f"{path}: no LOCAL_POSITION_NED from a vehicle in this log")
    tp = np.array(sorted(pos)) * 1e-3
    p = np.array([pos[k] for k in sorted(pos)])
    ta = np.array(sorted(att)) * 1e-3
    a = np.array([att[k] for k in sorted(att)]).reshape(-1, 6)
    return FlightRecord(
        position_time_s=tp,
        position_ned=p[:, :3],
        velocity_ned=p[:, 3:],
        attitude_time_s=ta,
        euler=a[:, :3],
        rates=a[:, 3:],
        home_ned=home,
        modes=modes,
        texts=texts,
    )
