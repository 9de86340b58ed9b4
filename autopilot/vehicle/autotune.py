"""In-flight autotune: the paper's SDSA tuner run on the live vehicle, started over MAVLink.

``MAV_CMD_DO_AUTOTUNE_ENABLE`` (param1 = 1; what QGroundControl's PID-tuning page sends
PX4's ``mc_autotune_attitude_control``, once a second while it waits) starts a tune in a
vehicle hovering in Hold. Each channel in turn (roll, pitch, yaw, altitude) flies small,
bounded step manoeuvres about the hover point: a hold (1 s, the window in which the
motor-output noise is measured), a step out and a step back (4 s each): 0.5 m east for
roll, 0.5 m north for pitch, 30 deg of heading for yaw, 0.5 m up for altitude
(``PIDA_AT_STEP_*``). One manoeuvre is one evaluation of SDSA (``autopilot.tuning.
live_sdsa``: two simplexes, as the paper's dual simplex) over the channel's kp, ki and kd
within ``PIDA_AT_SPAN`` of the gains it started with and the registry's ranges; ka and Tf
stay, since a live budget of ``PIDA_AT_EVALS`` manoeuvres per channel buys too few
evaluations for five dimensions. Each response is scored on the estimate with the terms
and design values of the offline objective (``autopilot.tuning.objective``): tracking of
the navigator's setpoint, overshoot and settling of each leg, motor-output noise in the
hold, saturation share.

Safety envelope: a candidate whose linearised loop misses the stability margin is never
flown; one that would take the vehicle further than ``PIDA_AT_ENVELOPE`` from the hover
point (where it would stop, braking at 2 m/s^2 from its velocity), or tilts it beyond
35 deg, is reverted at once to the last good gains (the best so far)
and scored as rejected, and the vehicle flies back to the hover point before the next
candidate. Any operator command, a mode change (a failsafe's included), landing or
disarming aborts the tune and puts back the gains the vehicle flew before it.

Progress as PX4 reports it: every DO_AUTOTUNE_ENABLE while the tune runs is answered with
COMMAND_ACK IN_PROGRESS and a percentage in QGroundControl's bands (below 20 starting,
20-39 roll, 40-59 pitch, 60-79 yaw, 80-94 altitude, 95 waiting for disarm, 100 done), and
status texts say each channel's start and result. At the end ``MC_AT_APPLY`` decides: 2
(default) applies the gains and saves them to the parameter file at once, 1 at disarm
(progress 95 until then), 0 only reports them. The next DO_AUTOTUNE_ENABLE after the end
is answered ACCEPTED with progress 100 (or FAILED after an abort); the one after that
starts a new tune.

Frames: local NED, m; headings rad; simulated seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np

from autopilot.closed_loop.loop import FlightRecorder
from autopilot.closed_loop.step import LOG_FRACTIONS
from autopilot.control.attitude_altitude import gains_from_params
from autopilot.control.pida import PIDAGains
from autopilot.flight_tasks import wrap_heading
from autopilot.params.definitions import CHANNELS, GAIN_RANGES, GAIN_TERMS, gain_param_name
from common.flight_mode import FlightMode
from common.records import Result, Severity

if TYPE_CHECKING:
    from autopilot.tuning.live_sdsa import LiveSdsa
    from autopilot.vehicle.vehicle import Vehicle

#: MAV_CMD_DO_AUTOTUNE_ENABLE.
AUTOTUNE_COMMAND = 212
#: Progress percentages (COMMAND_ACK.progress) of each channel, as QGroundControl reads them.
PROGRESS_BANDS = {"roll": (20, 40), "pitch": (40, 60), "yaw": (60, 80), "altitude": (80, 95)}
PROGRESS_WAIT_DISARM = 95
PROGRESS_DONE = 100
#: The gain terms tuned in flight (kp, ki, kd).
TUNED_TERMS = (0, 1, 2)
SETTLE_S = 2.0
HOLD_S = 1.0
LEG_S = 4.0
#: Back within this distance (m) of the hover point and for this long (s) after a revert.
RECOVERED_M = 0.3
RECOVER_S = 2.0
RECOVER_TIMEOUT_S = 20.0
TILT_LIMIT_RAD = math.radians(35.0)
#: The manoeuvres' motor commands are logged at every control tick (two physics steps),
#: with room for the whole manoeuvre and a second more.
MOTOR_LOG_EVERY = 2
MOTOR_LOG_ROWS = round((HOLD_S + 2 * LEG_S + 1.0) * 250)
#: Deceleration assumed for where a swinging vehicle would stop, m/s^2 (the navigator's).
BRAKE_ACCEL = 2.0


class Stage(Enum):
    IDLE = "idle"
    SETTLING = "settling"
    FLYING = "flying"
    RECOVERING = "recovering"
    WAITING_FOR_DISARM = "waiting for disarm"
    SUCCEEDED = "succeeded"
    FAILED = "failed"


@dataclass
class Manoeuvre:
    """One candidate's flight: when it began (s), its gains ``(4, 5)`` and what was seen on
    each navigation tick (time, estimated position and heading, the setpoint's); the
    motor commands come from the core's recorder."""

    start_s: float
    gains: np.ndarray
    rows: list[np.ndarray] = field(default_factory=list)
    #: Legs begun: 0 holding, 1 stepped out, 2 stepped back.
    legs: int = 0


@dataclass
class ChannelTune:
    """The tune of one channel: its optimiser, the score of the gains it started with and
    the best seen so far."""

    channel: str
    optimiser: LiveSdsa
    start: np.ndarray
    start_score: float | None = None
    best: np.ndarray | None = None
    best_score: float = math.inf
    evaluations: int = 0


class Autotune:
    """The autotune of one vehicle (see the module docstring)."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.v = vehicle
        self.stage = Stage.IDLE
        self.progress = 0
        self._before: np.ndarray | None = None  # the gains flown before the tune, (4, 5)
        self._good: np.ndarray | None = None  # the last good gains, (4, 5)
        self._channels: list[str] = []
        self._tune: ChannelTune | None = None
        self._manoeuvre: Manoeuvre | None = None
        self._hover = np.zeros(3)
        self._yaw0 = 0.0
        self._since = 0.0
        self._recovered_since: float | None = None
        self.scores: dict[str, tuple[float, float]] = {}

    @property
    def active(self) -> bool:
        return self.stage in (Stage.SETTLING, Stage.FLYING, Stage.RECOVERING)

    # -- commands ---------------------------------------------------------------------------

    def command(self, enable: float) -> tuple[Result, int]:
        """DO_AUTOTUNE_ENABLE with param1 ``enable``: the result and progress to answer."""
        if enable == 0.0:
            if self.active:
                self.abort("Autotune stopped by the operator")
            return Result.ACCEPTED, 0
        if enable != 1.0:
            return Result.DENIED, 0
        if self.active or self.stage is Stage.WAITING_FOR_DISARM:
            return Result.IN_PROGRESS, self.progress
        if self.stage is Stage.SUCCEEDED:
            self.stage = Stage.IDLE
            return Result.ACCEPTED, PROGRESS_DONE
        if self.stage is Stage.FAILED:
            self.stage = Stage.IDLE
            return Result.FAILED, 0
        return self._start()

    def operator_command(self) -> None:
        """Any other command arrived: it ends a tune under way."""
        if self.active:
            self.abort("Autotune aborted: operator command")

    def _start(self) -> tuple[Result, int]:
        v = self.v
        if int(v.params["MC_AT_EN"]) != 1:
            return self._refuse("Autotune denied: MC_AT_EN is 0")
        if not v.armed or v.landed or v.mode is not FlightMode.HOLD:
            return self._refuse("Autotune denied: hover in Hold to tune")
        # The tuner's modules load here, once, so that the first channel does not stall the
        # loop: its first stability check also loads the airframe's compiled derivative.
        from autopilot.tuning import live_sdsa, pida_tuning  # noqa: F401
        from autopilot.tuning.objective import stability_margin

        self._before = gains_from_params(v.params).as_matrix()[0]
        stability_margin(self._before, v.core.airframe_params)
        self._good = self._before.copy()
        self._hover = np.array(v.navigator.setpoint.position_ned, float)
        self._yaw0 = float(v.navigator.setpoint.yaw)
        self._channels = list(CHANNELS)
        self.scores = {}
        self.stage, self.progress, self._since = Stage.SETTLING, 10, v.time_s
        v.hold_task.goto(v.core.estimate, self._hover, self._yaw0)
        v.commander.say(Severity.INFO, "Autotune started: roll, pitch, yaw, altitude")
        return Result.IN_PROGRESS, self.progress

    def _refuse(self, why: str) -> tuple[Result, int]:
        self.v.commander.say(Severity.WARNING, why)
        return Result.DENIED, 0

    # -- flying -----------------------------------------------------------------------------

    def tick(self) -> None:
        """One navigation tick (before the flight task's update)."""
        v = self.v
        if self.stage is Stage.WAITING_FOR_DISARM:
            if not v.armed:
                self._apply_and_save()
            return
        if not self.active:
            return
        if not v.armed or v.landed or v.mode is not FlightMode.HOLD:
            self.abort("Autotune aborted: the vehicle left Hold")
            return
        now = v.time_s
        if self.stage is Stage.SETTLING:
            if now - self._since >= SETTLE_S:
                self._next_channel()
        elif self.stage is Stage.RECOVERING:
            self._recover(now)
        else:
            self._fly_manoeuvre(now)

    def _next_channel(self) -> None:
        from autopilot.tuning.live_sdsa import LiveSdsa
        from autopilot.tuning.pida_tuning import search_box

        self._close_channel()
        if not self._channels:
            self._finish()
            return
        ch = self._channels.pop(0)
        c = CHANNELS.index(ch)
        start = self._good[c, list(TUNED_TERMS)].copy()
        span = float(self.v.params["PIDA_AT_SPAN"])
        bounds = search_box(start, [GAIN_RANGES[ch][t] for t in TUNED_TERMS], span)
        budget = int(self.v.params["PIDA_AT_EVALS"])
        self._tune = ChannelTune(ch, LiveSdsa(bounds, start, budget, seed=1 + c), start)
        self.progress = PROGRESS_BANDS[ch][0]
        self.v.commander.say(Severity.INFO, f"Autotune {ch}: {budget} manoeuvres")
        self._next_candidate()

    def _next_candidate(self) -> None:
        """Ask the optimiser for the next candidate and start flying it (or end the channel)."""
        from autopilot.tuning.objective import REJECTED, STABILITY_MARGIN, stability_margin

        tune = self._tune
        while True:
            x = tune.optimiser.ask()
            if x is None:
                if tune.optimiser.error is not None:
                    self.abort(f"Autotune failed: {tune.optimiser.error}")
                    return
                self._next_channel()
                return
            gains = self._good.copy()
            gains[CHANNELS.index(tune.channel), list(TUNED_TERMS)] = x
            if stability_margin(gains, self.v.core.airframe_params) >= STABILITY_MARGIN:
                break
            self._scored(x, REJECTED)  # never flown: its linearised loop is not stable enough
        self._fly_gains(gains)
        self._manoeuvre = Manoeuvre(self.v.time_s, gains)
        self.v.core.recorder = FlightRecorder(1, MOTOR_LOG_ROWS, MOTOR_LOG_EVERY)
        self.stage = Stage.FLYING

    def _fly_manoeuvre(self, now: float) -> None:
        m, v = self._manoeuvre, self.v
        est = v.core.estimate
        pos, euler = est.position_ned[0], est.euler[0]
        sp = v.navigator.setpoint
        m.rows.append(np.concatenate(([now], pos, [euler[2]], sp.position_ned, [sp.yaw])))
        if self._diverged(pos, est.velocity_ned[0], euler):
            from autopilot.tuning.objective import REJECTED

            self._fly_gains(self._good)
            v.core.recorder = None
            self._scored(m.gains[CHANNELS.index(self._tune.channel), list(TUNED_TERMS)], REJECTED)
            v.commander.say(Severity.WARNING, f"Autotune {self._tune.channel}: candidate reverted")
            v.hold_task.goto(est, self._hover, self._yaw0)
            self.stage, self._since, self._recovered_since = Stage.RECOVERING, now, None
            return
        t = now - m.start_s
        target, yaw = self._leg_target(t)
        if target is not None:
            v.hold_task.goto(est, target, yaw)
        if t >= HOLD_S + 2 * LEG_S:
            log, v.core.recorder = v.core.recorder, None
            fractions = log.rows[0, : log.count, LOG_FRACTIONS : LOG_FRACTIONS + 4]
            score = self._score(np.array(m.rows), fractions)
            self._scored(m.gains[CHANNELS.index(self._tune.channel), list(TUNED_TERMS)], score)
            self._next_candidate()

    def _leg_target(self, t: float) -> tuple[np.ndarray | None, float]:
        """Where the manoeuvre sends the vehicle when ``t`` s into it (None: nowhere new)."""
        m = self._manoeuvre
        if m.legs == 0 and t >= HOLD_S:
            m.legs = 1
            offset, turn = self._step()
            return self._hover + offset, wrap_heading(self._yaw0 + turn)
        if m.legs == 1 and t >= HOLD_S + LEG_S:
            m.legs = 2
            return self._hover, self._yaw0
        return None, self._yaw0

    def _step(self) -> tuple[np.ndarray, float]:
        """The manoeuvre's step of the channel being tuned: offset (m, NED), turn (rad)."""
        p = self.v.params
        xy, z = float(p["PIDA_AT_STEP_XY"]), float(p["PIDA_AT_STEP_Z"])
        return {
            "roll": (np.array([0.0, xy, 0.0]), 0.0),
            "pitch": (np.array([xy, 0.0, 0.0]), 0.0),
            "yaw": (np.zeros(3), math.radians(float(p["PIDA_AT_STEP_YAW"]))),
            "altitude": (np.array([0.0, 0.0, -z]), 0.0),
        }[self._tune.channel]

    def _diverged(self, pos: np.ndarray, vel: np.ndarray, euler: np.ndarray) -> bool:
        """Whether the candidate must go: the point where the vehicle would stop, braking
        at ``BRAKE_ACCEL`` from its velocity, lies outside the envelope (so that a fast
        swing is caught while the good gains can still stop it inside), or it tilts too
        far, or the estimate is not finite."""
        stop = pos + vel * float(np.linalg.norm(vel)) / (2.0 * BRAKE_ACCEL)
        far = float(np.linalg.norm(stop - self._hover)) > float(self.v.params["PIDA_AT_ENVELOPE"])
        tilted = max(abs(float(euler[0])), abs(float(euler[1]))) > TILT_LIMIT_RAD
        return far or tilted or not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel)))

    def _recover(self, now: float) -> None:
        pos = self.v.core.estimate.position_ned[0]
        if float(np.linalg.norm(pos - self._hover)) > RECOVERED_M:
            self._recovered_since = None
        elif self._recovered_since is None:
            self._recovered_since = now
        if self._recovered_since is not None and now - self._recovered_since >= RECOVER_S:
            self._next_candidate()
        elif now - self._since > RECOVER_TIMEOUT_S:
            self.abort("Autotune aborted: the vehicle did not return to its hover point")

    def _score(self, rows: np.ndarray, fractions: np.ndarray) -> float:
        """The manoeuvre's score on the offline objective's terms (module docstring):
        ``rows`` one per navigation tick, ``fractions`` the motor commands of every
        control tick ``(T, 4)``."""
        from autopilot.tuning import objective as obj

        t, pos, yaw = rows[:, 0] - rows[0, 0], rows[:, 1:4], rows[:, 4]
        sp_pos, sp_yaw = rows[:, 5:8], rows[:, 8]
        offset, turn = self._step()
        terms = [(np.sqrt(np.mean(np.sum((pos - sp_pos) ** 2, axis=1))) / obj.TRACKING_M) ** 2]
        hold = np.arange(len(fractions)) * MOTOR_LOG_EVERY * self.v.core.physics_dt < HOLD_S
        noise = float(fractions[hold].std(axis=0).mean())
        terms.append((noise / obj.MOTOR_NOISE) ** 2)
        share = float(obj.saturated_share(fractions[None])[0].mean())
        terms.append((share / obj.SATURATION_SHARE) ** 2)
        for start, end, direction in (
            (HOLD_S, HOLD_S + LEG_S, 1.0),
            (HOLD_S + LEG_S, t[-1] + 1e-9, -1.0),
        ):
            leg = (t >= start) & (t < end)
            terms += _leg_terms(
                t[leg], pos[leg], yaw[leg], sp_pos[leg], sp_yaw[leg],
                direction * offset, direction * turn,
            )  # fmt: skip
        score = float(sum(terms))
        return score if math.isfinite(score) else obj.REJECTED

    def _scored(self, x: np.ndarray, score: float) -> None:
        tune = self._tune
        tune.evaluations += 1
        if tune.start_score is None and np.allclose(x, tune.start):
            tune.start_score = score
        if score < tune.best_score:
            tune.best, tune.best_score = np.array(x, float), score
        lo, hi = PROGRESS_BANDS[tune.channel]
        budget = int(self.v.params["PIDA_AT_EVALS"])
        self.progress = min(hi - 1, lo + (hi - lo) * tune.evaluations // budget)
        tune.optimiser.tell(score)

    def _close_channel(self) -> None:
        """Keep the finished channel's best gains if they beat the ones it started with."""
        tune, self._tune = self._tune, None
        if tune is None:
            return
        c = CHANNELS.index(tune.channel)
        start_score = tune.start_score if tune.start_score is not None else math.inf
        if tune.best is not None and tune.best_score < start_score:
            self._good[c, list(TUNED_TERMS)] = tune.best
        self._fly_gains(self._good)
        self.scores[tune.channel] = (start_score, min(start_score, tune.best_score))
        before, after = self.scores[tune.channel]
        self.v.commander.say(
            Severity.INFO, f"Autotune {tune.channel}: score {before:.2f} -> {after:.2f}"
        )

    def _finish(self) -> None:
        apply = int(self.v.params["MC_AT_APPLY"])
        if apply == 0:
            self._fly_gains(self._before)
            self.v.commander.say(
                Severity.INFO, "Autotune done: gains reported, not applied (MC_AT_APPLY 0)"
            )
            self._succeed()
        elif apply == 1:
            self.stage, self.progress = Stage.WAITING_FOR_DISARM, PROGRESS_WAIT_DISARM
            self.v.commander.say(Severity.INFO, "Autotune done: land and disarm to apply the gains")
        else:
            self._apply_and_save()

    def _apply_and_save(self) -> None:
        """The tuned gains into the parameters, saved to the vehicle's parameter file."""
        params = self.v.params
        for c, ch in enumerate(CHANNELS):
            for t, term in enumerate(GAIN_TERMS):
                name, value = gain_param_name(ch, term), np.float32(self._good[c, t])
                if value != np.float32(params[name]):  # untuned terms keep their exact value
                    params.set(name, float(value))
        self.v.core.reload_gains()
        self.v.save_params()
        self.v.commander.say(Severity.INFO, "Autotune done: gains applied and saved")
        self._succeed()

    def _succeed(self) -> None:
        self.stage, self.progress = Stage.SUCCEEDED, PROGRESS_DONE

    def abort(self, why: str) -> None:
        """End the tune now and fly the gains of before it again."""
        if self._tune is not None:
            self._tune.optimiser.cancel()
            self._tune = None
        if self._before is not None:
            self._fly_gains(self._before)
        self._manoeuvre = None
        self.v.core.recorder = None
        self.stage, self.progress = Stage.FAILED, 0
        self.v.commander.say(Severity.WARNING, why)

    def _fly_gains(self, gains: np.ndarray) -> None:
        self.v.core.controllers.set_gains(PIDAGains.from_matrix(np.asarray(gains)[None]))


def _leg_terms(
    t: np.ndarray,
    pos: np.ndarray,
    yaw: np.ndarray,
    sp_pos: np.ndarray,
    sp_yaw: np.ndarray,
    offset: np.ndarray,
    turn: float,
) -> list[float]:
    """Overshoot and settling terms of one leg (the offline objective's design values);
    ``offset`` and ``turn`` point from where the leg starts to where it goes."""
    from autopilot.tuning import objective as obj

    arrived = np.all(np.abs(sp_pos - sp_pos[-1]) < 1e-6, axis=1) & (
        np.abs(_wrap_array(sp_yaw - sp_yaw[-1])) < 1e-6
    )
    arrival = float(t[np.argmax(arrived)]) if arrived.any() else float(t[-1])
    target = sp_pos[-1]
    terms = []
    length = float(np.linalg.norm(offset))
    if length > 0:
        progress = (pos - (target - offset)) @ (offset / length)
        overshoot = max(0.0, float(progress.max()) - length)
        terms.append((overshoot / max(0.05 * length, obj.MIN_OVERSHOOT_M)) ** 2)
        outside = np.linalg.norm(pos - target, axis=1) > obj.SETTLE_BAND_M
        settle = float(obj.settling_time(t, outside[None], arrival)[0])
        terms.append((settle / obj.DESIRED_SETTLING_S) ** 2)
    if turn:
        err = np.degrees(_wrap_array(yaw - sp_yaw[-1])) * np.sign(turn)
        terms.append((max(0.0, float(err.max())) / (0.05 * abs(math.degrees(turn)))) ** 2)
        settle = float(obj.settling_time(t, (np.abs(err) > obj.YAW_BAND_DEG)[None], arrival)[0])
        terms.append((settle / obj.DESIRED_SETTLING_S) ** 2)
    return terms


def _wrap_array(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi
