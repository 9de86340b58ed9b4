"""``pida-tune``: tune the four PIDA channels with SDSA and write a parameter file.

On the flight objective (the default; ``autopilot.tuning.objective``) both derivative
forms are tuned from the hand design and compared with it term by term; the better form's
gains and ``PIDA_D_ON_EST`` are written, and the comparison beside them
(``.comparison.json``). The result is checked on the full scenario 1 (all four steps at
once, coupled) and printed per channel with the same keys as ``pida-scenario
paper-steps``.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from autopilot.control.attitude_altitude import gains_from_params
from autopilot.control.pida import PIDAGains
from autopilot.params.airframe import vehicle_registry
from autopilot.params.definitions import (
    CHANNELS,
    GAIN_TERMS,
    default_registry,
    derivative_on_estimate,
    gain_param_name,
)
from autopilot.params.registry import ParamError, ParamRegistry
from autopilot.scenarios import paper_steps
from autopilot.scenarios.cli import format_table
from autopilot.scenarios.stability import StabilityReport, analyse
from autopilot.tuning.objective import (
    DEFAULT_SEEDS,
    FlightObjective,
    form_of,
    format_terms,
    score_gains,
)
from autopilot.tuning.pida_tuning import OBJECTIVES, ChannelResult, tune


def _progress_factory(enabled: bool):
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None

    def make(label: str):
        return tqdm(desc=f"tuning {label:<17}", unit="eval", file=sys.stderr, leave=True)

    return make


#: The two derivative forms compared (``PIDA_D_ON_EST``): Eq 25 as printed, derivative and
#: acceleration terms on the error; and setpoint weighting, those terms on the estimate in
#: the angle channels, whose setpoints the position loop steps at 50 Hz (altitude's
#: setpoint is the navigator's smooth ramp, and the derivative of its error is the climb's
#: damping feed-forward).
FORMS = {"eq25": 0, "setpoint-weighted": 7}
HAND_DESIGN = "hand-design"


def main(argv: list[str] | None = None) -> int:
    """Run ``pida-tune`` on ``argv`` (default: the command line); returns the exit status."""
    args = _parser().parse_args(argv)
    channels = _valid_channels(args)
    if channels is None:
        return 2
    try:
        if args.objective == "flight":
            params, results, comparison = _tune_flight(channels, args)
        else:
            params = default_registry()
            results, comparison = _tune_into(params, channels, args), None
    except (ParamError, OSError) as exc:
        print(f"pida-tune: {exc}", file=sys.stderr)
        return 2
    final = gains_from_params(params)
    metrics, stability = _check_on_scenario_1(final, derivative_on_estimate(params), args)
    result = _result(metrics, stability, results, channels, args.out)
    if comparison is not None:
        result["comparison"] = comparison
        result["flies"] = int(params["PIDA_D_ON_EST"])
        Path(args.out).with_suffix(".comparison.json").write_text(
            json.dumps(comparison, indent=1) + "\n"
        )
    _write_convergence(result["convergence"], Path(args.out))
    if args.json:
        print(json.dumps(result))
    else:
        if comparison is not None:
            print(format_terms(comparison) + "\n")
        _print_report(args.out, final, metrics, stability)
    return 0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pida-tune", description=__doc__)
    parser.add_argument("--out", default="out/tuned.params", help="parameter file to write")
    parser.add_argument(
        "--objective",
        choices=OBJECTIVES,
        default="flight",
        help="flight: Eq 22 on scenario 1 plus the vehicle's flight cases, saturation and "
        "motor noise (default); paper-steps: Eq 22 on scenario 1 alone",
    )
    parser.add_argument(
        "--form",
        choices=(*FORMS, "both"),
        default="both",
        help="derivative form to tune (flight objective): both tunes each and keeps the better",
    )
    parser.add_argument(
        "--budget",
        type=int,
        default=None,
        help="objective evaluations per channel (default 100 on the flight objective, 400 "
        "on paper-steps)",
    )
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--address",
        default=None,
        help="flight objective: fly the candidates on Ray: 'local' (a local Ray), 'auto' or "
        "ray://HOST:PORT (a cluster); the same results as in this process",
    )
    parser.add_argument(
        "--seeds",
        type=int,
        default=len(DEFAULT_SEEDS),
        help="flight objective: seeds flown per candidate, common random numbers (default 3)",
    )
    parser.add_argument(
        "--channels", default=",".join(CHANNELS), help="comma-separated channels to tune, in order"
    )
    parser.add_argument(
        "--params",
        help="parameter file (or hand-design) with the starting gains (default: the hand design)",
    )
    parser.add_argument(
        "--ideal-sensors",
        action="store_true",
        help="paper-steps: tune on the true state instead of the noisy estimate",
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--no-progress", action="store_true")
    return parser


def _valid_channels(args: argparse.Namespace) -> list[str] | None:
    """The channels of ``--channels`` in order, or None after printing why not to run."""
    channels = [c.strip() for c in args.channels.split(",") if c.strip()]
    bad = [c for c in channels if c not in CHANNELS]
    if args.budget is None:
        args.budget = 100 if args.objective == "flight" else 400
    if bad or args.budget < 1 or args.seeds < 1:
        msg = (
            f"unknown channel {bad[0]!r} (channels: {', '.join(CHANNELS)})"
            if bad
            else "--budget and --seeds must be positive"
        )
        print(f"pida-tune: {msg}", file=sys.stderr)
        return None
    return channels


def _start_gains(args: argparse.Namespace) -> tuple[np.ndarray, int]:
    """The starting gains ``(4, 5)`` and their ``PIDA_D_ON_EST`` (``--params`` or the hand
    design)."""
    start = vehicle_registry(args.params or HAND_DESIGN)
    return gains_from_params(start).as_matrix()[0], int(start["PIDA_D_ON_EST"])


def _tune_flight(
    channels: list[str], args: argparse.Namespace
) -> tuple[ParamRegistry, list[ChannelResult], dict]:
    """Tune each form asked on the flight objective, compare them with the starting gains
    on it, set the better form's gains in the vehicle's registry and write them."""
    params = vehicle_registry()
    start, start_form = _start_gains(args)
    seeds = tuple(range(args.seed, args.seed + args.seeds))
    forms = FORMS if args.form == "both" else {args.form: FORMS[args.form]}
    # No tuned form may pass more motor noise or saturate more than the start as it flies.
    limited = FlightObjective(params, form_of(start_form), seeds=seeds)
    limited.limit_to(start)
    jobs = [
        (form, bits, start, channels, args.budget, args.seed, seeds, limited.limits)
        for form, bits in forms.items()
    ]
    if args.address is not None:
        # The candidates' flights go to Ray's workers; the forms are tuned in turn.
        from autopilot.campaign.engine import start_ray

        ray, started = start_ray(None if args.address == "local" else args.address)
        try:
            done = [_tune_form(*job, engine=True) for job in jobs]
        finally:
            if started:
                ray.shutdown()
    elif len(jobs) > 1:
        # The forms are independent runs: one process each, the same results as in turn.
        with ProcessPoolExecutor(len(jobs), mp_context=get_context("spawn")) as pool:
            done = list(pool.map(_tune_form, *zip(*jobs, strict=True)))
    else:
        progress = _progress_factory(not args.no_progress and not args.json)
        done = [_tune_form(*jobs[0], progress=progress)]
    tuned = {form: (gains, bits) for (form, bits, *_), (gains, _) in zip(jobs, done, strict=True)}
    results = [r for _, res in done for r in res]
    lim = limited.limits
    comparison = {(args.params or HAND_DESIGN): score_gains(params, start, start_form, seeds, lim)}
    for form, (gains, bits) in tuned.items():
        comparison[form] = score_gains(params, gains, bits, seeds, lim)
    best = min(tuned, key=lambda f: comparison[f]["total"])
    gains, bits = tuned[best]
    if comparison[best]["total"] > comparison[args.params or HAND_DESIGN]["total"]:
        best, gains, bits = "none (the start kept)", start, start_form
    _set_gains(params, gains, bits)
    header = (
        f"PIDA gains tuned by SDSA on the flight objective, derivative form {best}: "
        f"pida-tune --seed {args.seed} --budget {args.budget} --seeds {args.seeds}"
        + (f" --form {args.form}" if args.form != "both" else "")
    )
    _save_gains(params, args.out, header)
    return params, results, comparison


def _tune_form(
    form: str,
    bits: int,
    start: np.ndarray,
    channels: list[str],
    budget: int,
    seed: int,
    seeds: tuple[int, ...],
    limits: dict[str, float] | None,
    progress=None,
    engine: bool = False,
) -> tuple[np.ndarray, list[ChannelResult]]:
    """One derivative form tuned on the flight objective within ``limits`` (runs in a
    worker process), its candidates flown on Ray's workers with ``engine``."""
    kind: type[FlightObjective] = FlightObjective
    if engine:
        from autopilot.campaign.tuning import EngineFlightObjective

        kind = EngineFlightObjective
    objective = kind(vehicle_registry(), form_of(bits), seeds=seeds, limits=limits)
    bar = (lambda label: progress(f"{form} {label}")) if progress else None
    gains, res = tune(start, channels, budget, seed, progress=bar, flight_objective=objective)
    return gains, [replace(r, pass_name=form) for r in res]


def _set_gains(params: ParamRegistry, gains: np.ndarray, bits: int) -> None:
    for c, ch in enumerate(CHANNELS):
        for t, term in enumerate(GAIN_TERMS):
            params.set(gain_param_name(ch, term), float(np.float32(gains[c, t])))
    params.set("PIDA_D_ON_EST", bits)


def _save_gains(params: ParamRegistry, out: str, header: str) -> None:
    names = [gain_param_name(ch, t) for ch in CHANNELS for t in GAIN_TERMS] + ["PIDA_D_ON_EST"]
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    params.save(out, names, header=header)


def _tune_into(
    params: ParamRegistry, channels: list[str], args: argparse.Namespace
) -> list[ChannelResult]:
    """Tune ``channels`` on scenario 1 alone, set the gains in ``params`` and write them.

    Starts from the gains of ``--params`` or the hand design. Raises ParamError or OSError
    when a parameter file cannot be read or written.
    """
    start, _ = _start_gains(args)
    gains, results = tune(
        start,
        channels,
        args.budget,
        args.seed,
        ideal_sensors=args.ideal_sensors,
        progress=_progress_factory(not args.no_progress and not args.json),
    )
    # The tuner flies Eq 25 (derivative of the error): the file says so, so that a vehicle
    # loading it flies the controller the gains were tuned for.
    _set_gains(params, gains, 0)
    _save_gains(
        params,
        args.out,
        f"PIDA gains tuned by SDSA on scenario 1: pida-tune --objective paper-steps "
        f"--seed {args.seed} --budget {args.budget}",
    )
    return results


def _check_on_scenario_1(
    gains: PIDAGains, form: tuple[bool, bool, bool, bool], args: argparse.Namespace
) -> tuple[dict[str, dict], StabilityReport]:
    """Per-channel step metrics of the coupled scenario 1 flown in derivative form
    ``form`` and the closed-loop stability."""
    scenario = paper_steps.StepScenario(ideal_sensors=args.ideal_sensors)
    log = paper_steps.fly(gains, 1, scenario, seed=args.seed, derivative_on_estimate=form)
    return paper_steps.metrics(log, scenario)[0], analyse(gains)


def _result(
    metrics: dict[str, dict],
    stability: StabilityReport,
    results: list[ChannelResult],
    channels: list[str],
    out: str,
) -> dict:
    """The ``--json`` output: the scenario 1 metrics, then the tuning and stability keys."""
    return {
        **metrics,
        "objective": {f"{r.pass_name} {r.channel}": r.objective for r in results},
        "evaluations": {
            ch: sum(r.evaluations for r in results if r.channel == ch) for ch in channels
        },
        "convergence": {f"{r.pass_name} {r.channel}": r.history for r in results},
        "stability": {k: v for k, v in stability.as_dict().items() if k != "eigenvalues"},
        "params_file": str(out),
    }


def _write_convergence(convergence: dict, out: Path) -> None:
    """The objective histories beside the parameter file, as JSON and, if possible, a plot."""
    out.with_suffix(".convergence.json").write_text(json.dumps(convergence) + "\n")
    try:
        from autopilot.scenarios.plots import plot_convergence

        plot_convergence(convergence, out.with_suffix(".convergence.png"))
    except ImportError:
        print("pida-tune: convergence plot skipped: matplotlib is not installed", file=sys.stderr)


def _print_report(
    out: str, gains: PIDAGains, metrics: dict[str, dict], stability: StabilityReport
) -> None:
    """The text output: the tuned gains, the scenario 1 table and the stability verdict."""
    print(f"Wrote {out}; gains (kp, ki, kd, ka, Tf):")
    for c, ch in enumerate(CHANNELS):
        print(f"  {ch:<9}" + " ".join(f"{v:9.4g}" for v in gains.as_matrix()[0, c]))
    print("\nScenario 1 with the tuned gains:\n")
    print(format_table(metrics))
    print(
        f"\nLargest closed-loop eigenvalue real part {stability.max_real_part:.4f} 1/s; "
        f"Lyapunov P > 0: {'yes' if stability.certified else 'no'}"
    )


if __name__ == "__main__":
    sys.exit(main())
