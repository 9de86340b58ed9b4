"""What a campaign's runs fly: each headless case flies K runs at once as one batch.

A case names its settings (fixed for the whole campaign, with defaults), the parameters
a run may sample or the spec fix for every run (with their bounds where they have some),
and the metrics it reports per run; ``fly(fixed, inputs, seeds, threads)`` flies one
batch, a vehicle per entry of ``inputs``, each drawing its random numbers from its own
seed (so a run is the same flight in any batch), on ``threads`` threads (the batch's
parts, the same flight however many), and returns a metrics row per run. Both cases fly
the vehicle's own controller: its ``PIDA_*`` gains, derivative form and position-cascade
gains (``vehicle_registry``).

- ``hover-wind``: the vehicle holds a point ``altitude_m`` above home under its position
  cascade for ``duration_s``, noisy sensors and the estimator, in a mean wind of its own
  (``wind_north_mps``, ``wind_east_mps``, ``wind_down_mps``) with gusts of its own strength
  (``gust_std_mps``, each NED axis), its mass and moments of inertia scaled by
  ``mass_scale`` and ``inertia_scale`` (the controller keeps its nominal model), its
  sensors' white noise and biases by ``sensor_noise_scale``, and with ``failed_motor``
  (0-3, Eq 7 order; -1: none) stopping at ``failure_at_s`` and ``failed_sensor`` (1-5:
  gyro, accel, mag, baro, gps; 0: none) failing as ``sensor_failure`` (FAILURE_TYPE: 1 off,
  2 stuck, 3 garbage, 4 wrong) at ``sensor_failure_at_s``; metrics are the true position's
  horizontal error (RMS, largest, final) and altitude error (largest) after ``settle_s``,
  ``crashed`` (1 if it came within 0.3 m of the ground) and ``sensor_failure_injected`` (0
  where the world cannot simulate it: an IMU sensor switched off alone, as on PX4).
- ``position-steps``: as ``hover-wind`` (the same world parameters), with the setpoint
  stepping by ``step_north_m``, ``step_east_m``, ``step_up_m`` at ``step_at_s``; metrics
  are the overshoot along the step (m), the settling time into ``settle_band_m`` of the
  target (s; NaN if it never settles), the final miss (m), the largest altitude error
  after the step (m), ``crashed`` and ``sensor_failure_injected``.
- ``plan-mission``: a QGroundControl ``.plan`` (the spec's ``plan``) flown by the flight
  stack, each run one vehicle in its world with any vehicle parameter of its own
  (``autopilot.campaign.plan_mission``).
- ``paper-approach``: the paper's vision approach, a ``pida-sitl`` process per run, any
  vehicle parameter sampled (``autopilot.campaign.paper_approach_case``).
- ``paper-steps``: the paper's scenario 1 (Sec. V: 10 deg roll, pitch and yaw steps and a
  5 m climb at 2 s from 50 m, the roll-channel white noise from 1 s) under gains of the
  run's own: any ``PIDA_*`` gain parameter may be sampled within its registry range (the
  others keep the vehicle's values); metrics per channel are the overshoot (%) and the
  2 % settling time (s), then whether every channel met the paper's claim (overshoot
  under 5 %, settled within 2 s) and ``crashed``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields, replace

import numpy as np

from autopilot.closed_loop import ClosedLoopSim, FlightLog, LoopConfig, PositionSetpoint
from autopilot.control.pida import PIDAGains
from autopilot.control.position import PositionGains
from autopilot.params.airframe import vehicle_registry
from autopilot.params.definitions import CHANNELS, GAIN_TERMS, gain_param_name
from autopilot.scenarios import paper_steps
from autopilot.tuning.objective import form_of
from common.records import FailureInjection, FailureType
from sim.airframe import AirframeParams, initial_state
from sim.disturbance import DisturbanceParams
from sim.sensor_failures import SENSORS, SUPPORTED, Fault

#: Height above the ground below which a run counts as crashed, m.
CRASH_HEIGHT_M = 0.3

Rows = list[dict[str, float]]


@dataclass(frozen=True)
class Case:
    """A headless case (see the module docstring): ``fly_log`` flies a batch and returns
    its log, ``measure`` turns the log into a metrics row per run; a case without a batch
    log (``plan-mission``) has ``fly_runs`` instead. ``needs_plan``: the spec names a
    ``.plan`` file."""

    name: str
    settings: dict[str, float]
    parameters: dict[str, float]
    metrics: tuple[str, ...]
    ranges: dict[str, tuple[float, float]]
    fly_log: Callable[[dict[str, float], Rows, list[int], int], FlightLog] | None = None
    measure: Callable[[FlightLog, dict[str, float], Rows], Rows] | None = None
    fly_runs: Callable[[dict[str, float], Rows, list[int], int], Rows] | None = None
    needs_plan: bool = False

    def fly(self, fixed: dict[str, float], inputs: Rows, seeds: list[int],
            threads: int = 1) -> Rows:  # fmt: skip
        """The metrics of one batch (module docstring)."""
        if self.fly_runs is not None:
            return self.fly_runs(fixed, inputs, seeds, threads)
        return self.measure(self.fly_log(fixed, inputs, seeds, threads), fixed, inputs)

    def setting(self, fixed: dict[str, float], name: str) -> float:
        return fixed.get(name, self.settings[name])


def _value(run: dict[str, float], fixed: dict[str, float], case: Case, name: str) -> float:
    """A parameter of one run: sampled, else fixed by the spec, else the case's default."""
    return run.get(name, fixed.get(name, case.parameters[name]))


def _column(inputs: Rows, fixed: dict[str, float], case: Case, name: str) -> np.ndarray:
    return np.array([_value(run, fixed, case, name) for run in inputs], dtype=float)


# -- hover-wind ---------------------------------------------------------------------------


def _held_flight(case: Case, settings: dict[str, float], inputs: Rows, seeds: list[int],
                 threads: int, target: Callable[[float], PositionSetpoint] | None = None,
                 ) -> FlightLog:  # fmt: skip
    """A batch under the position cascade in its runs' worlds (wind, gusts, mass, inertia,
    sensor noise, failures: ``WORLD_PARAMETERS``) with their ``PIDA_*`` gains, holding
    ``altitude_m`` above home, or flying to ``target(t)`` (simulated s) where given, for
    ``duration_s``."""
    n = len(inputs)
    p = {name: _column(inputs, settings, case, name) for name in case.parameters}
    wind = np.stack((p["wind_north_mps"], p["wind_east_mps"], p["wind_down_mps"]), axis=1)
    gusts = np.repeat(p["gust_std_mps"][:, None], 3, axis=1)
    params = vehicle_registry()
    airframe = AirframeParams()
    altitude = case.setting(settings, "altitude_m")
    config = LoopConfig(
        warm_start_estimator=True,
        derivative_on_estimate=form_of(int(params["PIDA_D_ON_EST"])),
        disturbance=DisturbanceParams(channel=None, wind_ned=wind, gust_std=gusts),
    )
    start = initial_state(n, airframe, position=(0.0, 0.0, -altitude))
    names = [[gain_param_name(ch, t) for t in GAIN_TERMS] for ch in CHANNELS]
    gains = np.array([[[_value(run, settings, case, name) for name in row] for row in names]
                      for run in inputs])  # fmt: skip
    sim = ClosedLoopSim(start, PIDAGains.from_matrix(gains), airframe, config,
                        PositionGains.from_params(params), threads=threads,
                        vehicle_seeds=seeds)  # fmt: skip
    sim.world.scale_airframe(p["mass_scale"], p["inertia_scale"])
    sim.world.scale_sensor_noise(p["sensor_noise_scale"])
    hold = PositionSetpoint(np.tile([[0.0, 0.0, -altitude]], (n, 1)), np.zeros(n))
    flying = target or (lambda _t: hold)
    return _fly_with_failures(sim, case.setting(settings, "duration_s"), flying, _failures(p))


def _hover_wind_log(settings: dict[str, float], inputs: Rows, seeds: list[int],
                    threads: int = 1) -> FlightLog:  # fmt: skip
    """``hover-wind``'s flight of one batch (module docstring)."""
    return _held_flight(HOVER_WIND, settings, inputs, seeds, threads)


def _injected(case: Case, settings: dict[str, float], inputs: Rows) -> list[bool]:
    """Which runs' sensor failures the world simulates."""
    sensor = _column(inputs, settings, case, "failed_sensor").astype(int)
    kind = _column(inputs, settings, case, "sensor_failure").astype(int)
    return [
        s > 0 and Fault(k) in SUPPORTED[SENSORS[s - 1]] for s, k in zip(sensor, kind, strict=True)
    ]


def _hover_wind_metrics(log: FlightLog, settings: dict[str, float], inputs: Rows) -> Rows:
    """``hover-wind``'s metrics of a batch's log (module docstring)."""
    n = log.position.shape[0]
    injected = _injected(HOVER_WIND, settings, inputs)
    altitude = HOVER_WIND.setting(settings, "altitude_m")
    after = log.time_s >= min(HOVER_WIND.setting(settings, "settle_s"), log.time_s[-1])
    horizontal = np.hypot(log.position[:, after, 0], log.position[:, after, 1])
    altitude_error = np.abs(-log.position[:, after, 2] - altitude)
    crashed = (-log.position[..., 2]).min(axis=1) < CRASH_HEIGHT_M
    return [
        {
            "rms_horizontal_error_m": float(np.sqrt(np.mean(horizontal[b] ** 2))),
            "max_horizontal_error_m": float(horizontal[b].max()),
            "final_horizontal_error_m": float(horizontal[b, -1]),
            "max_altitude_error_m": float(altitude_error[b].max()),
            "crashed": float(crashed[b]),
            "sensor_failure_injected": float(injected[b]),
        }
        for b in range(n)
    ]


def _failures(p: dict[str, np.ndarray]) -> list[tuple[float, FailureInjection]]:
    """The failures the runs of a batch ask for, as (time, injection) grouped by vehicles:
    ``failed_motor`` (0-3; -1 none) at ``failure_at_s``, and ``failed_sensor`` (1-5: gyro,
    accel, mag, baro, gps; 0 none) failing as ``sensor_failure`` (MAVLink's FAILURE_TYPE:
    1 off, 2 stuck, 3 garbage, 4 wrong) at ``sensor_failure_at_s``."""
    events: dict[tuple, list[int]] = {}
    for b in range(p["failed_motor"].size):
        motor = int(p["failed_motor"][b])
        if motor >= 0:
            events.setdefault((float(p["failure_at_s"][b]), "motor", motor, 1), []).append(b)
        sensor = int(p["failed_sensor"][b])
        if sensor > 0:
            key = (
                float(p["sensor_failure_at_s"][b]),
                "sensor",
                sensor,
                int(p["sensor_failure"][b]),
            )
            events.setdefault(key, []).append(b)
    out = []
    for (when, what, which, kind), vehicles in sorted(events.items()):
        rows = tuple(vehicles)
        if what == "motor":
            out.append((when, FailureInjection(FailureType.OFF, rotors=(which,), vehicles=rows)))
        else:
            out.append((when, FailureInjection(FailureType(kind), sensor=SENSORS[which - 1],
                                               vehicles=rows)))  # fmt: skip
    return out


def _fly_with_failures(sim: ClosedLoopSim, duration_s: float,
                       target: Callable[[float], PositionSetpoint],
                       failures: list[tuple[float, FailureInjection]]) -> FlightLog:  # fmt: skip
    """``sim.run`` for ``duration_s`` with ``failures`` injected at their times (the run is
    cut there: a run cut anywhere is the same flight); a sensor failure the world cannot
    simulate (an IMU switched off alone, as on PX4) is not injected."""
    logs, t = [], 0.0
    pending = [(when, f) for when, f in failures if 0.0 <= when < duration_s]
    for when in [*sorted({w for w, _ in pending}), duration_s]:
        if when > t:
            logs.append(sim.run(when - t, target))
            t = when
        for at, failure in pending:
            if at == when:
                sim.world.inject(failure)
    return _joined(logs)


def _joined(logs: list[FlightLog]) -> FlightLog:
    """One log of consecutive runs' logs (each ends with a row at its last step, which the
    next one's first row repeats)."""
    if len(logs) == 1:
        return logs[0]
    parts = [_cut_last(log) for log in logs[:-1]] + [logs[-1]]

    def joined(name: str) -> np.ndarray:
        return np.concatenate([getattr(p, name) for p in parts], axis=0 if name == "time_s" else 1)

    return FlightLog(**{f.name: joined(f.name) for f in fields(FlightLog)})


def _cut_last(log: FlightLog) -> FlightLog:
    def cut(name: str) -> np.ndarray:
        a = getattr(log, name)
        return a[:-1] if name == "time_s" else a[:, :-1]

    return FlightLog(**{f.name: cut(f.name) for f in fields(FlightLog)})


def _registry() -> tuple[dict[str, float], dict[str, tuple[float, float]]]:
    """Every vehicle parameter: its value and its range."""
    params = vehicle_registry()
    values = {name: float(params[name]) for name in params}
    ranges = {}
    for name in params:
        d = params.definition(name)
        ranges[name] = (float(d.min), float(d.max))
    return values, ranges


_REGISTRY_VALUES, _REGISTRY_RANGES = _registry()

_GAIN_NAMES = [gain_param_name(ch, t) for ch in CHANNELS for t in GAIN_TERMS]
#: The ``PIDA_*`` gains: the vehicle's values and the registry's ranges.
_GAINS = {name: _REGISTRY_VALUES[name] for name in _GAIN_NAMES}
_GAIN_RANGES = {name: _REGISTRY_RANGES[name] for name in _GAIN_NAMES}

#: The world of each run of the held-flight cases, with defaults and bounds.
WORLD_PARAMETERS = {
    "wind_north_mps": 0.0, "wind_east_mps": 0.0, "wind_down_mps": 0.0, "gust_std_mps": 0.0,
    "mass_scale": 1.0, "inertia_scale": 1.0, "sensor_noise_scale": 1.0,
    "failed_motor": -1.0, "failure_at_s": 5.0,
    "failed_sensor": 0.0, "sensor_failure": 3.0, "sensor_failure_at_s": 5.0,
}  # fmt: skip
WORLD_RANGES = {
    "wind_north_mps": (-50.0, 50.0), "wind_east_mps": (-50.0, 50.0),
    "wind_down_mps": (-20.0, 20.0), "gust_std_mps": (0.0, 20.0),
    "mass_scale": (0.5, 2.0), "inertia_scale": (0.5, 2.0), "sensor_noise_scale": (0.0, 10.0),
    "failed_motor": (-1.0, 3.0), "failure_at_s": (0.0, 3600.0),
    "failed_sensor": (0.0, 5.0), "sensor_failure": (1.0, 4.0),
    "sensor_failure_at_s": (0.0, 3600.0),
    "duration_s": (0.1, 3600.0), "altitude_m": (1.0, 500.0), "settle_s": (0.0, 3600.0),
}  # fmt: skip

HOVER_WIND = Case(
    name="hover-wind",
    settings={"duration_s": 20.0, "altitude_m": 10.0, "settle_s": 2.0},
    parameters={**WORLD_PARAMETERS, **_GAINS},
    metrics=(
        "rms_horizontal_error_m",
        "max_horizontal_error_m",
        "final_horizontal_error_m",
        "max_altitude_error_m",
        "crashed",
        "sensor_failure_injected",
    ),
    ranges={**WORLD_RANGES, **_GAIN_RANGES},
    fly_log=_hover_wind_log,
    measure=_hover_wind_metrics,
)


# -- position-steps -----------------------------------------------------------------------


def _step_target(settings: dict[str, float], inputs: Rows) -> tuple[np.ndarray, np.ndarray]:
    """Each run's position before and after its step, m NED, ``(N, 3)`` each."""
    altitude = POSITION_STEPS.setting(settings, "altitude_m")
    start = np.tile([0.0, 0.0, -altitude], (len(inputs), 1))
    step = np.stack([_column(inputs, settings, POSITION_STEPS, name) for name in
                     ("step_north_m", "step_east_m", "step_up_m")], axis=1)  # fmt: skip
    step[:, 2] *= -1.0
    return start, start + step


def _position_steps_log(settings: dict[str, float], inputs: Rows, seeds: list[int],
                        threads: int = 1) -> FlightLog:  # fmt: skip
    """``position-steps``'s flight of one batch (module docstring)."""
    start, end = _step_target(settings, inputs)
    step_at = POSITION_STEPS.setting(settings, "step_at_s")
    zero = np.zeros(len(inputs))
    before, after = PositionSetpoint(start, zero), PositionSetpoint(end, zero)
    return _held_flight(POSITION_STEPS, settings, inputs, seeds, threads,
                        lambda t: before if t < step_at else after)  # fmt: skip


def _position_steps_metrics(log: FlightLog, settings: dict[str, float], inputs: Rows) -> Rows:
    """``position-steps``'s metrics of a batch's log (module docstring)."""
    start, end = _step_target(settings, inputs)
    step_at = POSITION_STEPS.setting(settings, "step_at_s")
    band = POSITION_STEPS.setting(settings, "settle_band_m")
    injected = _injected(POSITION_STEPS, settings, inputs)
    crashed = (-log.position[..., 2]).min(axis=1) < CRASH_HEIGHT_M
    after = log.time_s >= step_at
    t = log.time_s[after]
    rows = []
    for b in range(log.position.shape[0]):
        path = log.position[b, after]
        offset = end[b] - start[b]
        length = float(np.linalg.norm(offset))
        miss = np.linalg.norm(path - end[b], axis=1)
        outside = np.flatnonzero(miss > band)
        settled = outside.size == 0 or outside[-1] < miss.size - 1
        settling = (
            0.0 if outside.size == 0 else float(t[min(outside[-1] + 1, t.size - 1)] - step_at)
        )
        progress = (path - start[b]) @ (offset / length) if length > 0 else np.zeros(len(path))
        rows.append({
            "overshoot_m": float(max(0.0, progress.max() - length)) if length > 0 else 0.0,
            "settling_s": settling if settled else float("nan"),
            "final_error_m": float(miss[-1]),
            "max_altitude_error_m": float(np.abs(path[:, 2] - end[b, 2]).max()),
            "crashed": float(crashed[b]),
            "sensor_failure_injected": float(injected[b]),
        })  # fmt: skip
    return rows


POSITION_STEPS = Case(
    name="position-steps",
    settings={"duration_s": 15.0, "altitude_m": 10.0, "step_at_s": 2.0, "settle_band_m": 0.25},
    parameters={
        "step_north_m": 5.0,
        "step_east_m": 0.0,
        "step_up_m": 0.0,
        **WORLD_PARAMETERS,
        **_GAINS,
    },
    metrics=(
        "overshoot_m",
        "settling_s",
        "final_error_m",
        "max_altitude_error_m",
        "crashed",
        "sensor_failure_injected",
    ),
    ranges={
        "step_north_m": (-200.0, 200.0),
        "step_east_m": (-200.0, 200.0),
        "step_up_m": (-5.0, 50.0),
        "step_at_s": (0.0, 3600.0),
        "settle_band_m": (0.01, 100.0),
        **WORLD_RANGES,
        **_GAIN_RANGES,
    },
    fly_log=_position_steps_log,
    measure=_position_steps_metrics,
)


# -- paper-steps --------------------------------------------------------------------------


def _paper_steps_log(settings: dict[str, float], inputs: Rows, seeds: list[int],
                     threads: int = 1) -> FlightLog:  # fmt: skip
    """``paper-steps``'s flight of one batch (module docstring)."""
    del threads  # scenario 1's flight picks its parts itself
    n = len(inputs)
    names = [[gain_param_name(ch, t) for t in GAIN_TERMS] for ch in CHANNELS]
    g = np.array([[[_value(run, settings, PAPER_STEPS, name) for name in row] for row in names]
                  for run in inputs])  # fmt: skip
    scenario = paper_steps.StepScenario(duration_s=PAPER_STEPS.setting(settings, "duration_s"))
    form = form_of(int(vehicle_registry()["PIDA_D_ON_EST"]))
    return paper_steps.fly(PIDAGains.from_matrix(g), n, scenario, vehicle_seeds=seeds,
                           derivative_on_estimate=form)  # fmt: skip


def _paper_steps_metrics(log: FlightLog, settings: dict[str, float], inputs: Rows) -> Rows:
    """``paper-steps``'s metrics of a batch's log (module docstring)."""
    n = log.position.shape[0]
    scenario = paper_steps.StepScenario(duration_s=PAPER_STEPS.setting(settings, "duration_s"))
    steps = paper_steps.metrics(log, scenario)
    crashed = (-log.position[..., 2]).min(axis=1) < CRASH_HEIGHT_M
    rows = []
    for b in range(n):
        row = {}
        for ch in CHANNELS:
            row[f"{ch}_overshoot_pct"] = steps[b][ch]["overshoot_pct"]
            row[f"{ch}_settling_s"] = steps[b][ch]["settling_time_s"]
        row["meets_paper_claim"] = float(all(steps[b][ch]["meets_paper_claim"] for ch in CHANNELS))
        row["crashed"] = float(crashed[b])
        rows.append(row)
    return rows


PAPER_STEPS = Case(
    name="paper-steps",
    settings={"duration_s": paper_steps.DURATION_S},
    parameters=_GAINS,
    metrics=(
        *(f"{ch}_{m}" for ch in CHANNELS for m in ("overshoot_pct", "settling_s")),
        "meets_paper_claim",
        "crashed",
    ),
    ranges={**_GAIN_RANGES, "duration_s": (3.0, 3600.0)},
    fly_log=_paper_steps_log,
    measure=_paper_steps_metrics,
)

# -- plan-mission -------------------------------------------------------------------------


def _fly_plan_missions(settings: dict, inputs: Rows, seeds: list[int], threads: int = 1) -> Rows:
    """``plan-mission``: each run flown by the flight stack (``plan_mission``), in turn."""
    from autopilot.campaign import plan_mission

    del threads
    items = plan_mission.mission_items(settings["plan"])
    duration = PLAN_MISSION.setting(settings, "duration_s")
    rows = []
    for run, seed in zip(inputs, seeds, strict=True):
        world = {name: _value(run, settings, PLAN_MISSION, name) for name in WORLD_PARAMETERS}
        p = {name: np.array([value]) for name, value in world.items()}
        failures = [(when, replace(f, vehicles=None)) for when, f in _failures(p)]
        registry = {name: value for name, value in {**settings, **run}.items()
                    if name in _REGISTRY_VALUES}  # fmt: skip
        row = plan_mission.fly_run(items, world, seed, duration, failures, registry)
        row["sensor_failure_injected"] = float(_injected(PLAN_MISSION, settings, [run])[0])
        rows.append(row)
    return rows


PLAN_MISSION = Case(
    name="plan-mission",
    settings={"duration_s": 600.0},
    parameters={**WORLD_PARAMETERS, **_REGISTRY_VALUES},
    metrics=(
        "items_reached",
        "mission_complete",
        "landed_disarmed",
        "flight_time_s",
        "max_horizontal_error_m",
        "failsafe",
        "sensor_failure_injected",
    ),
    ranges={**WORLD_RANGES, **_REGISTRY_RANGES, "duration_s": (1.0, 36000.0)},
    fly_runs=_fly_plan_missions,
    needs_plan=True,
)

# -- paper-approach -----------------------------------------------------------------------


def _fly_approaches(settings: dict, inputs: Rows, seeds: list[int], threads: int = 1) -> Rows:
    from autopilot.campaign import paper_approach_case

    return paper_approach_case.fly_runs(settings, inputs, seeds, threads)


def _approach_case() -> Case:
    values, ranges = _REGISTRY_VALUES, _REGISTRY_RANGES
    return Case(
        name="paper-approach",
        settings={"speed_factor": 1000.0},
        parameters=values,
        metrics=(
            "held",
            "final_distance_m",
            "height_error_m",
            "arrival_time_s",
            "holding_time_s",
            "max_target_lost_s",
            "speed_factor",
        ),
        ranges={**ranges, "speed_factor": (0.1, 10000.0)},
        fly_runs=_fly_approaches,
    )


PAPER_APPROACH = _approach_case()

#: Every case by name.
CASES: dict[str, Case] = {
    c.name: c for c in (HOVER_WIND, POSITION_STEPS, PAPER_STEPS, PLAN_MISSION, PAPER_APPROACH)
}
