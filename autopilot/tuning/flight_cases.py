"""Flights the vehicle meets, flown headless through the full stack for the tuner.

Each ``FlightCase`` starts the vehicle hovering at 10 m on its noisy sensors (the
estimator converged, the vehicle's default sensor model with its turn-on biases), gives
one navigator command at ``command_time_s`` (a goto with a yaw, as DO_REPOSITION or an
offboard position setpoint; a 60 m mission-like leg at 12 m/s) and flies the navigator's
moving setpoint through the position cascade, the PIDA loops, the mixer and the airframe,
as ``pida-sitl`` flies it (``autopilot.closed_loop``):

- ``position-1m`` and ``position-10m``: position steps of 1 and 10 m north;
- ``leg-60m``: 60 m north at 12 m/s and a stop (the navigator speeds up and brakes at its
  2 m/s^2, so the leg peaks at about 11 m/s);
- ``hover-gusts``: a hover in 4 m/s of wind from the east with 1.5 m/s gusts (2 s
  correlation time);
- ``yaw-climb``: a 45 deg heading change while climbing 5 m.

The navigator's setpoint is computed once per case with the navigator fed its own
setpoint as the vehicle's position (``reference``): its leash, which holds the setpoint
back only for a vehicle more than 4 m behind, does not act, so every candidate flies the
same schedule and a lagging candidate pays for its lag in the tracking terms.

Frames: local NED, m; yaw rad; simulated seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.closed_loop import ClosedLoopSim, FlightLog, LoopConfig, ScheduledSetpoint
from autopilot.control.attitude_altitude import MODE_ALTITUDE
from autopilot.control.pida import PIDAGains
from autopilot.control.position import PositionGains
from autopilot.navigator.navigator import Navigator
from autopilot.params.registry import ParamRegistry
from common.records import TrajectorySetpoints
from sim.airframe import AirframeParams, initial_state
from sim.disturbance import DisturbanceParams

START_DOWN_M = -10.0
#: Navigation ticks of the vehicle (its navigator's rate), Hz.
NAVIGATION_HZ = 50.0
#: The flights are logged at the control rate: every motor command is seen. (The position
#: loop's setpoint steps at 50 Hz, and the thrust fractions of the control ticks right
#: after a step differ from the others: sampled at 100 Hz, the hover's thrust-fraction
#: standard deviation reads 0.034 instead of 0.073.)
CONTROL_LOG_HZ = 250.0


@dataclass(frozen=True)
class FlightCase:
    """One flight: a navigator goto ``offset_ned`` (m) away, turning by ``yaw_deg``, at
    ``speed_m_s`` (None: ``MPC_XY_CRUISE``), in ``wind_ned`` (m/s) with ``gust_std`` (m/s)."""

    name: str
    duration_s: float
    offset_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_deg: float = 0.0
    speed_m_s: float | None = None
    wind_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std: float = 0.0
    command_time_s: float = 1.0

    @property
    def moves(self) -> bool:
        return any(self.offset_ned)

    @property
    def target_ned(self) -> np.ndarray:
        return np.array([0.0, 0.0, START_DOWN_M]) + np.array(self.offset_ned)

    def disturbance(self) -> DisturbanceParams:
        return DisturbanceParams(channel=None, wind_ned=self.wind_ned, gust_std=self.gust_std)


CASES: tuple[FlightCase, ...] = (
    FlightCase("position-1m", 8.0, offset_ned=(1.0, 0.0, 0.0)),
    FlightCase("position-10m", 14.0, offset_ned=(10.0, 0.0, 0.0)),
    FlightCase("leg-60m", 20.0, offset_ned=(60.0, 0.0, 0.0), speed_m_s=12.0),
    FlightCase("hover-gusts", 12.0, wind_ned=(0.0, -4.0, 0.0), gust_std=1.5),
    FlightCase("yaw-climb", 9.0, offset_ned=(0.0, 0.0, -5.0), yaw_deg=45.0),
)
CASE_NAMES = tuple(c.name for c in CASES)


@dataclass
class Reference:
    """The navigator's setpoint of a case on every navigation tick: ``time_s (T,)``,
    ``position (T, 3)``, ``yaw (T,)``, velocities and accelerations, and ``arrival_s``,
    when it reached the target and the heading (the case's start when nothing moves)."""

    time_s: np.ndarray
    position: np.ndarray
    yaw: np.ndarray
    velocity_ne: np.ndarray
    velocity_down: np.ndarray
    accel_down: np.ndarray
    arrival_s: float

    def at(self, t: float) -> int:
        return min(int(round(t * NAVIGATION_HZ)), len(self.time_s) - 1)

    def interpolate(self, t: np.ndarray) -> np.ndarray:
        """The setpoint's position ``(T', 3)`` at log times ``t`` (the tick's value held)."""
        idx = np.minimum(np.floor(t * NAVIGATION_HZ + 1e-9).astype(int), len(self.time_s) - 1)
        return self.position[idx]


def reference(case: FlightCase, params: ParamRegistry) -> Reference:
    """The navigator's moving setpoint for ``case`` (see the module docstring)."""
    nav = Navigator(params)
    start = np.array([0.0, 0.0, START_DOWN_M])
    nav.hold(start.copy())
    dt = 1.0 / NAVIGATION_HZ
    ticks = int(round(case.duration_s * NAVIGATION_HZ)) + 1
    out = {k: [] for k in ("position", "yaw", "velocity_ne", "velocity_down", "accel_down")}
    target, arrival = case.target_ned, None
    yaw_target = np.radians(case.yaw_deg)
    for k in range(ticks):
        t = k * dt
        if abs(t - case.command_time_s) < 0.5 * dt:
            nav.goto(target, yaw_target, speed=case.speed_m_s)
        sp = nav.update(dt, nav.setpoint.position_ned.copy())
        out["position"].append(sp.position_ned.copy())
        out["yaw"].append(sp.yaw)
        out["velocity_ne"].append(np.array(sp.velocity_ne, float))
        out["velocity_down"].append(sp.velocity_down)
        out["accel_down"].append(sp.accel_down)
        there = np.allclose(sp.position_ned, target) and abs(sp.yaw - yaw_target) < 1e-9
        if arrival is None and t >= case.command_time_s and there:
            arrival = t
    arrays = {k: np.array(v, float) for k, v in out.items()}
    return Reference(
        time_s=np.arange(ticks) * dt,
        arrival_s=case.command_time_s if arrival is None or not case.moves else arrival,
        **arrays,
    )


def fly(
    case: FlightCase,
    ref: Reference,
    gains: PIDAGains,
    n: int,
    seed: int,
    derivative_on_estimate: tuple[bool, bool, bool, bool],
    position_gains: PositionGains,
    airframe: AirframeParams | None = None,
) -> FlightLog:
    """Fly ``case`` for ``n`` vehicles (``gains`` broadcast to n), every vehicle on the same
    sensor noise and gusts (common random numbers): they differ only by their gains."""
    params = airframe or AirframeParams()
    config = LoopConfig(
        log_hz=CONTROL_LOG_HZ,
        warm_start_estimator=True,
        common_random_numbers=True,
        disturbance=case.disturbance(),
        derivative_on_estimate=derivative_on_estimate,
    )
    state = initial_state(n, params, position=(0.0, 0.0, START_DOWN_M))
    sim = ClosedLoopSim(state, gains, params, config, position_gains, seed=seed)
    modes = np.full(n, MODE_ALTITUDE)

    def setpoint(t: float) -> ScheduledSetpoint:
        k = ref.at(t)
        return ScheduledSetpoint(
            modes,
            TrajectorySetpoints(
                position_ned=np.broadcast_to(ref.position[k], (n, 3)),
                yaw=np.full(n, ref.yaw[k]),
                velocity_ne=np.broadcast_to(ref.velocity_ne[k], (n, 2)),
                accel_ne=None,
                velocity_down=np.full(n, ref.velocity_down[k]),
                accel_down=np.full(n, ref.accel_down[k]),
                horizontal=np.ones(n, dtype=bool),
            ),
        )

    return sim.run(case.duration_s, setpoint)
