"""The tuning objective: Eq 22 on the paper's steps plus the flights the vehicle meets.

A candidate's score is a sum of terms, each a quantity ``x >= 0`` divided by its design
value ``d`` and squared, so that a term is 1 where the quantity reaches what the design
asks for, and every term weighs the same (weight 1): no case can be bought by ruining
another, and the README's table reads in the same units throughout. The terms:

- ``paper-steps``: Eq 22 as intended (``((M_s - 5 %) / 5 %)^2 + ((t_s - 2 s) / 2 s)^2``,
  unsettled +10) on scenario 1, summed over the four channels;
- per flight case of ``flight_cases`` that moves: ``tracking`` (RMS distance of the true
  position from the navigator's setpoint after the command, d = 0.3 m, the offboard hold the
  vehicle promises), ``overshoot`` (beyond the target along the step, d = 5 % of the step as
  Eq 22, at least 0.1 m) and ``settling`` (from the setpoint's arrival to the last time the
  vehicle is further than 0.25 m from the target, d = 2 s as Eq 22; unsettled: the rest of
  the window + 10);
- ``yaw-climb`` adds ``yaw-overshoot`` (d = 5 % of the 45 deg turn) and ``yaw-settling``
  (within 2.5 deg, d = 2 s);
- ``hover-gusts``: ``tracking`` about the hover point (d = 0.3 m);
- ``motor-noise``: the standard deviation of the rotors' thrust fractions over a calm
  hover on the noisy sensors, every control tick, mean over the four rotors (d = 0.05: a
  tenth of the hover thrust's 0.5; sensor noise that reaches the motors heats them and
  wastes battery);
- ``saturation``: the share of motor outputs at 0 or full over every flight case
  (d = 1 %: at a saturated rotor the mixer trades thrust for attitude, and the vehicle sinks).

The settling bands sit above what the estimate alone gets wrong: in a calm hover on the
noisy sensors the true position stays 0.05-0.15 m and the true heading 0.2-1.7 deg from
the estimate's (seeds 1-3, the turn-on biases of GPS and magnetometer), which no gain can
remove; Eq 22's 2 % band of a 1 m step (2 cm) would measure the sensors, not the loops.

Every flight is flown on ``seeds`` (default three) with common random numbers: within a
seed every candidate meets the same sensor noise, gusts and disturbance, and the score is
the mean over the seeds, so that a candidate cannot win by a lucky draw. A candidate
whose closed loop linearised about hover (``autopilot.scenarios.stability``) has an
eigenvalue with real part above ``-STABILITY_MARGIN`` (1/s) is rejected (``REJECTED``)
before it flies: a noisy 12 s flight can look acceptable while a slow unstable or barely
damped mode is still growing. The derivative form does not change the linearised loop's
eigenvalues (setpoint weighting moves only its zeros), so the check is the same for both.

``limits`` turn motor noise and saturation into constraints as well: ``pida-tune`` sets them
to what the gains it starts from (the hand design) pass, so that a tuned controller may
follow better but never put more sensor noise on the motors or saturate them more often
than the design it replaces. The quadratic terms alone let the search buy a few units of
Eq 22 (whose unsettled penalties dominate the sum) with two and a half times the hand
design's motor noise (seed 1, budget 120).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from autopilot.control.pida import PIDAGains
from autopilot.control.position import PositionGains
from autopilot.params.definitions import CHANNELS, D_ON_EST_BITS
from autopilot.params.registry import ParamRegistry
from autopilot.scenarios import paper_steps
from autopilot.scenarios.stability import HoverClosedLoop
from autopilot.tuning import flight_cases
from autopilot.tuning.flight_cases import CASES, FlightCase, Reference
from sim.airframe import AirframeParams

DESIRED_OVERSHOOT_PCT = 5.0
DESIRED_SETTLING_S = 2.0
UNSETTLED_PENALTY = 10.0
REJECTED = 1e6
#: Smallest decay rate of the linearised closed loop about hover a candidate needs, 1/s.
STABILITY_MARGIN = 0.05
TRACKING_M = 0.3
SETTLE_BAND_M = 0.25
MIN_OVERSHOOT_M = 0.1
YAW_BAND_DEG = 2.5
MOTOR_NOISE = 0.05
SATURATION_SHARE = 0.01
#: The calm hover whose thrust fractions measure motor-output noise.
HOVER = FlightCase("hover", 8.0)
DEFAULT_SEEDS = (1, 2, 3)
#: Added to the score of a candidate over a limit, plus as much again per unit of relative
#: excess: every candidate within the limits ranks before every one over them, and among
#: those over them the search is led back towards them.
OVER_LIMIT_STEP = 1000.0
LIMIT_TOLERANCE = 1e-6


def eq22(overshoot_pct: np.ndarray, settling_s: np.ndarray, settled: np.ndarray) -> np.ndarray:
    """Eq 22 as intended, unsettled +10, non-finite ``REJECTED``; arrays ``(B,)``."""
    f = ((overshoot_pct - DESIRED_OVERSHOOT_PCT) / DESIRED_OVERSHOOT_PCT) ** 2 + (
        (settling_s - DESIRED_SETTLING_S) / DESIRED_SETTLING_S
    ) ** 2
    f = np.where(settled, f, f + UNSETTLED_PENALTY)
    return np.where(np.isfinite(f), f, REJECTED)


def stability_margin(gains: np.ndarray, airframe: AirframeParams | None = None) -> float:
    """``-max Re(eig)`` (1/s) of the closed loop about hover for gains ``(4, 5)``."""
    loop = HoverClosedLoop(
        PIDAGains.from_matrix(np.asarray(gains)[None]), airframe or AirframeParams()
    )
    return float(-np.linalg.eigvals(loop.jacobian()).real.max())


@dataclass
class Evaluation:
    """Scores of B candidates: ``total (B,)`` and each term ``(B,)`` by name
    (``"case/term"``), the raw quantities behind them in ``raw``, and which were rejected."""

    total: np.ndarray
    terms: dict[str, np.ndarray]
    raw: dict[str, np.ndarray]
    rejected: np.ndarray


@dataclass
class FlightObjective:
    """The objective of the module docstring for one derivative form.

    ``derivative_on_estimate`` per channel as ``PIDA_D_ON_EST``; ``params`` are the
    vehicle's (navigator limits and position cascade gains).
    """

    params: ParamRegistry
    derivative_on_estimate: tuple[bool, bool, bool, bool]
    seeds: Sequence[int] = DEFAULT_SEEDS
    cases: Sequence[FlightCase] = CASES
    airframe: AirframeParams = field(default_factory=AirframeParams)
    #: Most motor-output noise and saturation share a candidate may have (``raw`` names);
    #: None: no limits. See ``OVER_LIMIT_STEP``.
    limits: dict[str, float] | None = None
    evaluations: int = 0

    def __post_init__(self) -> None:
        self.position_gains = PositionGains.from_params(self.params)
        self._refs = {c.name: flight_cases.reference(c, self.params) for c in (*self.cases, HOVER)}

    def __call__(self, gains: np.ndarray) -> np.ndarray:
        """Totals ``(B,)`` for gain sets ``(B, 4, 5)``."""
        return self.evaluate(gains).total

    def evaluate(self, gains: np.ndarray) -> Evaluation:
        g = np.asarray(gains, float).reshape(-1, 4, 5)
        self.evaluations += len(g)
        ok = np.array([stability_margin(x, self.airframe) >= STABILITY_MARGIN for x in g])
        raw: dict[str, list[np.ndarray]] = {}
        terms: dict[str, list[np.ndarray]] = {}
        if ok.any():
            self.fly_seeds(g[ok], raw, terms)
        ev = _evaluation(ok, raw, terms)
        for name, limit in (self.limits or {}).items():
            if name not in ev.raw:  # nothing flew: every candidate was rejected
                continue
            excess = np.nan_to_num(ev.raw[name] / limit - 1.0, nan=0.0)
            # A hair above: the same gains in another batch differ in the last bits.
            over = excess > LIMIT_TOLERANCE
            ev.total[over] += OVER_LIMIT_STEP * (1.0 + excess[over])
        return ev

    def limit_to(self, gains: np.ndarray) -> None:
        """Let no candidate pass more motor noise to the rotors, or saturate them more
        often, than ``gains`` ``(4, 5)`` do (``limits``)."""
        ev = self.evaluate(np.asarray(gains)[None])
        self.limits = {name: float(ev.raw[name][0]) for name in ("motor-noise", "saturation")}

    def fly_seeds(self, gains: np.ndarray, raw: dict, terms: dict) -> None:
        """Fly the accepted candidates ``(B, 4, 5)`` on every seed, in order, adding each
        quantity and term ``(B,)`` per seed to ``raw``/``terms`` (lists by name). Each
        candidate's figures do not depend on the others in its batch (common random
        numbers), so an engine may fly them in parts (``autopilot.campaign.tuning``)."""
        flown = PIDAGains.from_matrix(gains)
        for seed in self.seeds:
            with np.errstate(all="ignore"):
                self._fly_all(flown, len(gains), seed, raw, terms)

    def _fly_all(self, gains: PIDAGains, n: int, seed: int, raw: dict, terms: dict) -> None:
        def add(store: dict, key: str, value: np.ndarray) -> None:
            store.setdefault(key, []).append(np.asarray(value, float))

        scenario = paper_steps.StepScenario(common_random_numbers=True)
        log = paper_steps.fly(
            gains, n, scenario, seed=seed, derivative_on_estimate=self.derivative_on_estimate
        )
        steps = paper_steps.metrics(log, scenario)
        total = np.zeros(n)
        for ch in CHANNELS:
            m = {
                k: np.array([v[ch][k] for v in steps])
                for k in ("overshoot_pct", "settling_time_s", "settled")
            }
            total += eq22(m["overshoot_pct"], m["settling_time_s"], m["settled"])
            add(raw, f"paper-steps/{ch}-overshoot-pct", m["overshoot_pct"])
            add(raw, f"paper-steps/{ch}-settling-s", m["settling_time_s"])
        add(terms, "paper-steps/eq22", total)
        saturated = []
        for case in (*self.cases, HOVER):
            log = self._fly(case, gains, n, seed)
            # The first log row comes before the first control tick: no command yet.
            saturated.append(saturated_share(log.thrust_fraction[:, log.time_s > 0.0]))
            if case is HOVER:
                held = np.ascontiguousarray(log.thrust_fraction[:, log.time_s >= 1.0])
                noise = held.std(axis=1).mean(axis=1)
                add(raw, "motor-noise", noise)
                add(terms, "motor-noise", (noise / MOTOR_NOISE) ** 2)
                continue
            for name, value in case_quantities(case, self._refs[case.name], log).items():
                add(raw, f"{case.name}/{name}", value)
                add(terms, f"{case.name}/{name}", _term(case, name, value))
        share = np.concatenate(saturated, axis=1).mean(axis=1)
        add(raw, "saturation", share)
        add(terms, "saturation", (share / SATURATION_SHARE) ** 2)

    def _fly(self, case: FlightCase, gains: PIDAGains, n: int, seed: int):
        return flight_cases.fly(
            case, self._refs[case.name], gains, n, seed, self.derivative_on_estimate,
            self.position_gains, self.airframe,
        )  # fmt: skip


def case_quantities(case: FlightCase, ref: Reference, log) -> dict[str, np.ndarray]:
    """The raw quantities of one flight case, arrays ``(B,)``: tracking RMS (m), and for a
    case that moves the overshoot (m) and settling time (s); for a turn the yaw overshoot
    (deg) and yaw settling time (s)."""
    t = log.time_s
    ref_pos = ref.interpolate(t)
    after = t >= case.command_time_s
    dist = np.linalg.norm(log.position - ref_pos[None], axis=2)
    # Contiguous rows: a reduction along a strided axis sums in an order that depends on
    # the batch's size, and a candidate's figures must not depend on its batch-mates.
    out = {"tracking": np.sqrt(np.mean(np.ascontiguousarray(dist[:, after]) ** 2, axis=1))}
    offset = np.array(case.offset_ned)
    if case.moves:
        length = float(np.linalg.norm(offset))
        progress = (log.position - (case.target_ned - offset)) @ (offset / length)
        out["overshoot"] = np.maximum(0.0, progress.max(axis=1) - length)
        off_target = np.linalg.norm(log.position - case.target_ned, axis=2) > SETTLE_BAND_M
        out["settling"] = settling_time(t, off_target, ref.arrival_s)
    if case.yaw_deg:
        yaw_err = np.degrees(
            (log.euler[..., 2] - np.radians(case.yaw_deg) + np.pi) % (2 * np.pi) - np.pi
        )
        out["yaw-overshoot"] = np.maximum(0.0, (yaw_err * np.sign(case.yaw_deg)).max(axis=1))
        out["yaw-settling"] = settling_time(t, np.abs(yaw_err) > YAW_BAND_DEG, ref.arrival_s)
    return out


def settling_time(t: np.ndarray, outside: np.ndarray, from_s: float) -> np.ndarray:
    """Seconds from ``from_s`` to the last sample ``outside`` (``(B, T)``) after it; one
    still outside at the end scores the rest of the window + UNSETTLED_PENALTY."""
    after = t >= from_s
    ta, out = t[after], outside[:, after]
    any_out = out.any(axis=1)
    last = out.shape[1] - 1 - np.argmax(out[:, ::-1], axis=1)
    settling = np.where(any_out, ta[np.minimum(last + 1, len(ta) - 1)] - from_s, 0.0)
    return np.where(out[:, -1], ta[-1] - from_s + UNSETTLED_PENALTY, settling)


def _term(case: FlightCase, name: str, value: np.ndarray) -> np.ndarray:
    design = {
        "tracking": TRACKING_M,
        "overshoot": max(0.05 * float(np.linalg.norm(case.offset_ned)), MIN_OVERSHOOT_M),
        "settling": DESIRED_SETTLING_S,
        "yaw-overshoot": 0.05 * abs(case.yaw_deg),
        "yaw-settling": DESIRED_SETTLING_S,
    }[name]
    term = (value / design) ** 2
    return np.where(np.isfinite(term), term, REJECTED)


def saturated_share(fractions: np.ndarray) -> np.ndarray:
    """Per vehicle and log row, the share of the four outputs at 0 or full: ``(B, T)``."""
    return ((fractions <= 1e-6) | (fractions >= 1.0 - 1e-6)).mean(axis=2)


def _evaluation(ok: np.ndarray, raw: dict, terms: dict) -> Evaluation:
    """Means over the seeds, spread back to all B candidates (rejected ones REJECTED)."""
    b = len(ok)

    def spread(values: list[np.ndarray], fill: float) -> np.ndarray:
        full = np.full(b, fill)
        full[ok] = np.mean(values, axis=0)
        return full

    term_means = {k: spread(v, REJECTED) for k, v in terms.items()}
    total = np.full(b, REJECTED)
    if term_means:
        total = np.minimum(sum(term_means.values()), REJECTED)
    return Evaluation(
        total=np.where(ok, total, REJECTED),
        terms=term_means,
        raw={k: spread(v, np.nan) for k, v in raw.items()},
        rejected=~ok,
    )


def form_of(bits: int) -> tuple[bool, bool, bool, bool]:
    """Per channel, whether ``PIDA_D_ON_EST`` = ``bits`` takes its derivative on the estimate."""
    return tuple(bool(bits & D_ON_EST_BITS[ch]) for ch in CHANNELS)


def score_gains(
    params: ParamRegistry,
    gains: np.ndarray,
    bits: int,
    seeds: Sequence[int] = DEFAULT_SEEDS,
    limits: dict[str, float] | None = None,
) -> dict:
    """Gains ``(4, 5)`` flown in derivative form ``bits`` (``PIDA_D_ON_EST``) on the
    objective (within ``limits``, if given): its total, each term and the raw quantities,
    as plain numbers."""
    ev = FlightObjective(params, form_of(bits), seeds=seeds, limits=limits).evaluate(gains[None])
    return {
        "PIDA_D_ON_EST": bits,
        "total": float(ev.total[0]),
        "within_limits": bool(ev.total[0] < OVER_LIMIT_STEP),
        "terms": {k: float(v[0]) for k, v in ev.terms.items()},
        "raw": {k: float(v[0]) for k, v in ev.raw.items()},
        "gains": np.asarray(gains).tolist(),
    }


def format_terms(comparison: dict) -> str:
    """``score_gains`` results by name, term by term (and the raw motor noise and
    saturation share), as an aligned text table."""
    names = list(comparison)
    keys = list(next(iter(comparison.values()))["terms"])
    head = f"{'term':<26}" + "".join(f"{n:>19}" for n in names)
    lines = [head, "-" * len(head)]
    for k in [*keys, "total"]:
        cells = [
            comparison[n]["total"] if k == "total" else comparison[n]["terms"][k] for n in names
        ]
        lines.append(f"{k:<26}" + "".join(f"{v:>19.3f}" for v in cells))
    for k, label in (("motor-noise", "motor noise (std)"), ("saturation", "saturated share")):
        cells = [comparison[n]["raw"].get(k, np.nan) for n in names]
        lines.append(f"{label:<26}" + "".join(f"{v:>19.4f}" for v in cells))
    return "\n".join(lines)
