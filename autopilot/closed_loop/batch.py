"""Headless flights of N vehicles on a setpoint schedule: scenarios, tuning, benchmarks.

``ClosedLoopSim`` is the composition root of a batch run: it builds the world
(``sim.vehicles.SimulatedVehicles``), the estimators and the controllers for N vehicles (N
= 1 for a scenario, hundreds of candidate gain sets for the tuner, thousands for Monte
Carlo) and flies them through the one compiled closed-loop step the ``pida-sitl`` vehicle
flies (``autopilot.closed_loop.step``), so a scenario's figures describe that controller.

The setpoint is a callable of simulated time returning an ``AttitudeAltitudeSetpoint``
(the paper's attitude/altitude flight), a ``PositionSetpoint`` (the horizontal cascade on
top) or a ``ScheduledSetpoint`` (rotor modes and trajectory setpoints, as the vehicle's
flight stack hands them to its controllers); it is read on the navigation ticks
(``position_hz``, 50 Hz), as the vehicle's navigator publishes its setpoints. The flight
is logged at ``log_hz``. With ``ideal_sensors`` the controllers read the true state, the
only path by which ground truth reaches control. Every run is seeded: the same seed gives
the same flight bit for bit, however ``run`` is cut into calls.

``reference=True`` flies the same loop through the component objects one physics step at a
time (``autopilot.closed_loop.reference``), which the tests hold the compiled step to.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from autopilot.closed_loop.loop import CHUNK_VEHICLE_STEPS, ClosedLoop, FlightRecorder
from autopilot.closed_loop.reference import ReferenceLoop
from autopilot.closed_loop.step import (
    LOG_EULER,
    LOG_EULER_EST,
    LOG_FRACTIONS,
    LOG_POS,
    LOG_RATES,
    LOG_ROTORS,
    LOG_SETPOINT,
    LOG_VEL,
    SCHEDULE_ATTITUDE_ALTITUDE,
    SCHEDULE_TRAJECTORY,
)
from autopilot.control.attitude_altitude import MODE_ALTITUDE, AttitudeAltitudeSetpoint
from autopilot.control.controllers import VehicleControllers, setpoint_rows
from autopilot.control.pida import PIDAGains
from autopilot.control.position import SP_SIZE, PositionGains
from autopilot.control.vehicle_model import VehicleModel
from autopilot.estimation import Estimator, VehicleEstimate, estimate_from_truth
from common.geodesy import GeoPoint
from common.records import TrajectorySetpoints
from sim.airframe import AirframeParams, AirframeState
from sim.disturbance import DisturbanceParams
from sim.sensors import SensorParams
from sim.vehicles import SimulatedVehicles


@dataclass
class PositionSetpoint:
    """Position (m, local NED, ``(N, 3)``) and yaw (rad, ``(N,)``) to hold."""

    position_ned: np.ndarray
    yaw: np.ndarray

    def trajectories(self, n: int) -> TrajectorySetpoints:
        """The trajectory setpoints of holding it, for ``n`` vehicles."""
        return TrajectorySetpoints(
            position_ned=np.broadcast_to(np.asarray(self.position_ned, float), (n, 3)),
            yaw=np.broadcast_to(np.asarray(self.yaw, float), (n,)),
            velocity_ne=np.zeros((n, 2)),
            accel_ne=None,
            velocity_down=np.zeros(n),
            accel_down=np.zeros(n),
            horizontal=np.ones(n, dtype=bool),
        )


@dataclass
class ScheduledSetpoint:
    """What a flight stack hands its controllers on a navigation tick, for replaying its
    flight headless: the rotors' modes (``autopilot.control.attitude_altitude.MODE_*``,
    (N,)) and the trajectory setpoints."""

    modes: np.ndarray
    trajectory: TrajectorySetpoints


Setpoint = AttitudeAltitudeSetpoint | PositionSetpoint | ScheduledSetpoint


@dataclass
class LoopConfig:
    """Rates, sensors, disturbances and the controller's derivative form of a run."""

    physics_dt: float = 0.002  # s
    control_hz: float = 250.0
    position_hz: float = 50.0
    log_hz: float = 100.0
    ideal_sensors: bool = False
    #: Start the estimator converged on the initial state (for runs that begin in flight).
    warm_start_estimator: bool = False
    #: Every vehicle sees the same sensor noise and disturbance draws (for comparing
    #: candidate controllers on equal terms); otherwise each vehicle draws its own.
    common_random_numbers: bool = False
    sensors: SensorParams = field(default_factory=SensorParams)
    disturbance: DisturbanceParams = field(default_factory=DisturbanceParams)
    home: GeoPoint = field(default_factory=GeoPoint)
    #: Per channel (roll, pitch, yaw, altitude): derivative terms on the estimate alone
    #: (``PIDA_D_ON_EST``); all False is Eq 25 as printed.
    derivative_on_estimate: tuple[bool, bool, bool, bool] = (False, False, False, False)


@dataclass
class FlightLog:
    """Logged run, sampled at ``log_hz``: arrays ``(N, T, ...)`` against ``time_s (T,)``.

    ``euler``/``rates``/``position``/``velocity`` are true; ``euler_est`` is what the
    controllers saw; ``setpoint`` is ``[roll, pitch, yaw, altitude]`` (rad, m) the PIDA
    loops flew; ``rotor_speed`` rad/s; ``thrust_fraction`` the rotors' commands 0..1.
    """

    time_s: np.ndarray
    euler: np.ndarray
    euler_est: np.ndarray
    rates: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    setpoint: np.ndarray
    rotor_speed: np.ndarray
    thrust_fraction: np.ndarray

    @property
    def altitude(self) -> np.ndarray:
        """True height above home, m, ``(N, T)``."""
        return -self.position[..., 2]

    @classmethod
    def from_rows(cls, time_s: np.ndarray, rows: np.ndarray) -> FlightLog:
        """The log of ``step.LOG_*`` rows ``(N, T, LOG_WIDTH)``."""

        def cols(c: int, w: int) -> np.ndarray:
            return np.ascontiguousarray(rows[:, :, c : c + w])

        return cls(
            time_s=time_s,
            euler=cols(LOG_EULER, 3),
            euler_est=cols(LOG_EULER_EST, 3),
            rates=cols(LOG_RATES, 3),
            position=cols(LOG_POS, 3),
            velocity=cols(LOG_VEL, 3),
            setpoint=cols(LOG_SETPOINT, 4),
            rotor_speed=cols(LOG_ROTORS, 4),
            thrust_fraction=cols(LOG_FRACTIONS, 4),
        )


class ClosedLoopSim:
    """N vehicles under the paper's controller, flown together (see module docstring)."""

    def __init__(
        self,
        state: AirframeState,
        gains: PIDAGains,
        airframe: AirframeParams | None = None,
        config: LoopConfig | None = None,
        position_gains: PositionGains | None = None,
        seed: int = 0,
        reference: bool = False,
        threads: int | None = None,
        vehicle_seeds: Sequence[int] | None = None,
    ) -> None:
        """``threads``: parts the batch flies in at once (``ClosedLoop``; the same flight
        however many). ``vehicle_seeds``: one per vehicle, each drawing its random numbers
        from its own (``sim.vehicle_noise``), so that a vehicle flies the same in any batch;
        ``seed`` is then unused."""
        self.config = cfg = config or LoopConfig()
        self.params = airframe or AirframeParams()
        self.n = n = state.batch_size
        self.world = SimulatedVehicles(
            n, self.params, cfg.sensors, cfg.disturbance, cfg.home, seed,
            cfg.common_random_numbers, state, cfg.physics_dt, vehicle_seeds,
        )  # fmt: skip
        control_every = _ticks(cfg.control_hz, cfg.physics_dt)
        self._setpoint_every = _ticks(cfg.position_hz, cfg.physics_dt)
        self._log_every = _ticks(cfg.log_hz, cfg.physics_dt)
        model = VehicleModel.from_airframe(self.params)
        self.controllers = VehicleControllers(
            n, gains, model, control_every * cfg.physics_dt,
            self._setpoint_every * cfg.physics_dt, position_gains,
            cfg.derivative_on_estimate, vertical_drag=self.params.linear_drag[2],
        )  # fmt: skip
        self.controllers.set_modes(np.full(n, MODE_ALTITUDE))
        estimator = None if cfg.ideal_sensors else Estimator(n, home=cfg.home)
        if estimator is not None:
            if cfg.warm_start_estimator:
                estimator.warm_start(estimate_from_truth(state))
            estimator.update(self.world.sample_now(0.0))
        self.loop: ClosedLoop | ReferenceLoop
        if reference:
            self.loop = ReferenceLoop(self.world, self.controllers, estimator, control_every)
        else:
            self.loop = ClosedLoop(
                self.world, self.controllers, estimator, control_every, threads=threads
            )

    # -- what tests and tools read ---------------------------------------------------------

    @property
    def state(self) -> AirframeState:
        return self.world.state

    @property
    def sensors(self):
        return self.world.sensors

    @property
    def disturbances(self):
        return self.world.disturbances

    @property
    def estimate(self) -> VehicleEstimate:
        return self.loop.estimate

    @property
    def time_s(self) -> float:
        return self.loop.time_s

    @property
    def steps(self) -> int:
        """Physics steps flown so far."""
        return self.loop.k

    # -- flying ---------------------------------------------------------------------------

    def run(self, duration_s: float, setpoint: Callable[[float], Setpoint]) -> FlightLog:
        """Fly for ``duration_s`` seconds of simulated time, logging at ``log_hz``.

        ``setpoint`` is called on the navigation ticks with the simulated time of the tick.
        """
        loop = self.loop
        dt = self.config.physics_dt
        k0 = loop.k
        k_end = k0 + round(duration_s / dt)
        every, log_every = self._setpoint_every, self._log_every
        logged = np.arange(-(-k0 // log_every) * log_every, k_end, log_every)
        recorder = FlightRecorder(self.n, logged.size + 1, log_every)
        if isinstance(loop, ClosedLoop):
            self._fly_scheduled(k_end, setpoint, recorder)
        else:
            k = k0
            while k < k_end:
                if k % every == 0:
                    self._apply(setpoint(k * dt))
                nxt = min((k // every + 1) * every, k_end)
                loop.advance(nxt - k, recorder)
                k = nxt
        loop.log_now(recorder)
        time_s = np.append(logged, k_end) * dt
        return FlightLog.from_rows(time_s, recorder.rows)

    def _fly_scheduled(
        self, k_end: int, setpoint: Callable[[float], Setpoint], recorder: FlightRecorder
    ) -> None:
        """Fly to step ``k_end`` in compiled stretches of a few ``CHUNK_VEHICLE_STEPS``,
        each with the setpoints of its navigation ticks as a schedule (one call each)."""
        loop, dt, every = self.loop, self.config.physics_dt, self._setpoint_every
        chunk = max(every, CHUNK_VEHICLE_STEPS // self.n // every * every)
        while loop.k < k_end:
            k = loop.k
            stop = min(k + chunk, k_end)
            ticks = range(-(-k // every) * every, stop, every)
            kinds, rows = [], []
            for t in ticks:
                kind, row = self._schedule_row(setpoint(t * dt))
                if kinds and kind != kinds[0]:
                    stop = t  # one kind per call: the next call starts with this tick
                    break
                kinds.append(kind)
                rows.append(row)
            kind = kinds[0] if kinds else SCHEDULE_ATTITUDE_ALTITUDE
            table = np.stack(rows) if rows else np.zeros((0, self.n, 4))
            loop.fly_schedule(stop - k, kind, table, every, recorder)

    def _schedule_row(self, sp: Setpoint) -> tuple[int, np.ndarray]:
        """``sp`` as a schedule row (``step.SCHEDULE_*`` kind, (N, W))."""
        n = self.n
        if isinstance(sp, ScheduledSetpoint | PositionSetpoint):
            if isinstance(sp, ScheduledSetpoint):
                modes, trajectory = sp.modes, sp.trajectory
            else:
                modes, trajectory = -1.0, sp.trajectories(n)
            row = np.empty((n, 1 + SP_SIZE))
            row[:, 0] = modes
            row[:, 1:] = setpoint_rows(trajectory, n)
            return SCHEDULE_TRAJECTORY, row
        row = np.empty((n, 4))
        row[:, 0], row[:, 1], row[:, 2], row[:, 3] = sp.roll, sp.pitch, sp.yaw, sp.altitude
        return SCHEDULE_ATTITUDE_ALTITUDE, row

    def _apply(self, sp: Setpoint) -> None:
        """Hand ``sp`` to the controllers (the position cascade runs here, on the estimate)."""
        c = self.controllers
        if isinstance(sp, ScheduledSetpoint):
            c.set_modes(sp.modes)
            c.track_trajectories(self.loop.estimate, sp.trajectory)
        elif isinstance(sp, PositionSetpoint):
            c.track_trajectories(self.loop.estimate, sp.trajectories(self.n))
        else:
            c.track_attitude_altitude(sp)


def _ticks(rate_hz: float, dt: float) -> int:
    n = round(1.0 / (rate_hz * dt))
    if n < 1 or abs(n * rate_hz * dt - 1.0) > 1e-9:
        raise ValueError(f"{rate_hz} Hz is not a whole number of {dt} s physics steps")
    return n
