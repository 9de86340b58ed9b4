"""Scenario 1 of the paper (Sec. VIII): step commands under a roll disturbance.

The vehicle starts at 50 m altitude with body velocity ``[u, v, w] = [1, 1, 0]`` m/s. From
``t = 1 s`` a white-noise disturbance (mean 0, sigma 1 rad/s^2 by default) acts in the roll
channel; at ``t = 2 s`` the commands step to roll -5 deg, pitch 10 deg, yaw 30 deg and
altitude 20 m. Measurements are noisy and control flies on the estimate. The metrics are
computed on the true response from the step to the end.

"Noisy measurements" are the paper's white noise: every sensor keeps its default noise, but
the turn-on biases of gyro and accelerometer are off (a 0.05 m/s^2 accelerometer bias alone
tilts the estimate by 0.3 deg, three times the 2 % band of the 5 deg roll step). Since the
run begins in flight, the estimator starts converged on the initial state.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from autopilot.closed_loop import ClosedLoopSim, FlightLog, LoopConfig
from autopilot.control.attitude_altitude import AttitudeAltitudeSetpoint
from autopilot.control.pida import PIDAGains
from autopilot.params.definitions import CHANNELS
from autopilot.tuning.step_metrics import step_metrics_batch
from sim.airframe import AirframeParams, initial_state
from sim.disturbance import DisturbanceParams
from sim.sensors import SensorParams

START_ALTITUDE_M = 50.0
START_VELOCITY_BODY = (1.0, 1.0, 0.0)
DISTURBANCE_START_S = 1.0
STEP_TIME_S = 2.0
#: Step commands: roll, pitch, yaw (rad) and altitude (m).
STEP_COMMAND = np.array([np.radians(-5.0), np.radians(10.0), np.radians(30.0), 20.0])
HOLD_COMMAND = np.array([0.0, 0.0, 0.0, START_ALTITUDE_M])
DURATION_S = 12.0
#: What the paper claims for every channel.
CLAIM_OVERSHOOT_PCT = 5.0
CLAIM_SETTLING_S = 2.0


@dataclass(frozen=True)
class StepScenario:
    """Which channels step, and the conditions of the run."""

    stepped: tuple[bool, bool, bool, bool] = (True, True, True, True)
    duration_s: float = DURATION_S
    noise_sigma: float = 1.0  # rad/s^2, roll-channel disturbance
    ideal_sensors: bool = False
    #: Same noise for every vehicle of a batch (tuning compares candidates this way).
    common_random_numbers: bool = False

    def command(self, t: float) -> np.ndarray:
        """``[roll, pitch, yaw, altitude]`` commanded at time ``t``."""
        if t < STEP_TIME_S:
            return HOLD_COMMAND
        return np.where(self.stepped, STEP_COMMAND, HOLD_COMMAND)


def loop_config(
    scenario: StepScenario, derivative_on_estimate: tuple[bool, bool, bool, bool] = (False,) * 4
) -> LoopConfig:
    """The loop of ``scenario`` for a controller whose channels take their derivative terms
    on the estimate where ``derivative_on_estimate`` says (``PIDA_D_ON_EST``)."""
    cfg = LoopConfig(
        derivative_on_estimate=derivative_on_estimate,
        ideal_sensors=scenario.ideal_sensors,
        warm_start_estimator=True,
        common_random_numbers=scenario.common_random_numbers,
        sensors=SensorParams(gyro_bias_std=0.0, accel_bias_std=0.0),
    )
    return replace(
        cfg,
        disturbance=DisturbanceParams(
            channel="roll" if scenario.noise_sigma > 0 else None,
            sigma=scenario.noise_sigma,
            start_time_s=DISTURBANCE_START_S,
        ),
    )


def fly(
    gains: PIDAGains,
    n: int,
    scenario: StepScenario,
    seed: int = 1,
    airframe: AirframeParams | None = None,
    derivative_on_estimate: tuple[bool, bool, bool, bool] = (False,) * 4,
    vehicle_seeds: list[int] | None = None,
) -> FlightLog:
    """Fly the scenario for ``n`` vehicles (gains broadcast to ``(n, 4)``); the derivative
    form per channel as ``PIDA_D_ON_EST`` says (default Eq 25 on the error); with
    ``vehicle_seeds`` each vehicle draws its noise from its own seed instead of ``seed``."""
    params = airframe or AirframeParams()
    state = initial_state(
        n, params, position=(0.0, 0.0, -START_ALTITUDE_M), velocity_body=START_VELOCITY_BODY
    )
    config = loop_config(scenario, derivative_on_estimate)
    sim = ClosedLoopSim(state, gains, params, config, seed=seed, vehicle_seeds=vehicle_seeds)

    # The command takes two values only: build each setpoint once.
    hold, step = (
        AttitudeAltitudeSetpoint(*(np.full(n, v) for v in scenario.command(t)))
        for t in (0.0, STEP_TIME_S)
    )

    def setpoint(t: float) -> AttitudeAltitudeSetpoint:
        return hold if t < STEP_TIME_S else step

    return sim.run(scenario.duration_s, setpoint)


def channel_responses(log: FlightLog) -> np.ndarray:
    """True roll, pitch, yaw (rad) and altitude (m): ``(N, 4, T)``."""
    return np.concatenate((np.moveaxis(log.euler, -1, 1), log.altitude[:, None, :]), axis=1)


def metrics(log: FlightLog, scenario: StepScenario) -> list[dict[str, dict]]:
    """Per vehicle, per channel: overshoot, settling, rise time, steady-state error."""
    y = channel_responses(log)
    final = scenario.command(STEP_TIME_S)
    out: list[dict[str, dict]] = [{} for _ in range(y.shape[0])]
    for c, ch in enumerate(CHANNELS):
        if not scenario.stepped[c]:
            continue
        m = step_metrics_batch(log.time_s, y[:, c, :], STEP_TIME_S, np.full(y.shape[0], final[c]))
        for i in range(y.shape[0]):
            entry = {k: (bool(v[i]) if k == "settled" else float(v[i])) for k, v in m.items()}
            if c < 3:
                entry["steady_state_error"] = float(np.degrees(entry["steady_state_error"]))
            entry["steady_state_error_unit"] = "deg" if c < 3 else "m"
            entry["meets_paper_claim"] = bool(
                entry["settled"]
                and entry["overshoot_pct"] <= CLAIM_OVERSHOOT_PCT
                and entry["settling_time_s"] <= CLAIM_SETTLING_S
            )
            out[i][ch] = entry
    return out
