"""``pida-tune``: tune the four PIDA channels with SDSA and write a parameter file.

The result is checked on the full scenario 1 (all four steps at once, coupled) and printed
per channel with the same keys as ``pida-scenario paper-steps``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from autopilot.control.attitude_altitude import gains_from_params
from autopilot.control.pida import PIDAGains
from autopilot.params.definitions import (
    CHANNELS,
    GAIN_TERMS,
    INITIAL_GAINS,
    default_registry,
    gain_param_name,
)
from autopilot.params.registry import ParamError, ParamRegistry
from autopilot.scenarios import paper_steps
from autopilot.scenarios.cli import format_table
from autopilot.scenarios.stability import StabilityReport, analyse
from autopilot.tuning.pida_tuning import ChannelResult, tune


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


def main(argv: list[str] | None = None) -> int:
    """Run ``pida-tune`` on ``argv`` (default: the command line); returns the exit status."""
    args = _parser().parse_args(argv)
    channels = _valid_channels(args)
    if channels is None:
        return 2
    params = default_registry()
    try:
        results = _tune_into(params, channels, args)
    except (ParamError, OSError) as exc:
        print(f"pida-tune: {exc}", file=sys.stderr)
        return 2
    final = gains_from_params(params)
    metrics, stability = _check_on_scenario_1(final, args)
    result = _result(metrics, stability, results, channels, args.out)
    _write_convergence(result["convergence"], Path(args.out))
    if args.json:
        print(json.dumps(result))
    else:
        _print_report(args.out, final, metrics, stability)
    return 0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pida-tune", description=__doc__)
    parser.add_argument("--out", default="out/tuned.params", help="parameter file to write")
    parser.add_argument(
        "--budget", type=int, default=400, help="objective evaluations per channel (default 400)"
    )
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--channels", default=",".join(CHANNELS), help="comma-separated channels to tune, in order"
    )
    parser.add_argument(
        "--params",
        help="parameter file with the starting gains "
        "(default: the fixed hand design INITIAL_GAINS)",
    )
    parser.add_argument(
        "--ideal-sensors",
        action="store_true",
        help="tune on the true state instead of the noisy estimate",
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--no-progress", action="store_true")
    return parser


def _valid_channels(args: argparse.Namespace) -> list[str] | None:
    """The channels of ``--channels`` in order, or None after printing why not to run."""
    channels = [c.strip() for c in args.channels.split(",") if c.strip()]
    bad = [c for c in channels if c not in CHANNELS]
    if bad or args.budget < 1:
        msg = f"unknown channel {bad[0]!r}" if bad else "--budget must be positive"
        print(f"pida-tune: {msg} (channels: {', '.join(CHANNELS)})", file=sys.stderr)
        return None
    return channels


def _tune_into(
    params: ParamRegistry, channels: list[str], args: argparse.Namespace
) -> list[ChannelResult]:
    """Tune ``channels``, set the gains in ``params`` and write them to ``--out``.

    Starts from the gains of ``--params`` (loaded into ``params``) or from INITIAL_GAINS.
    Raises ParamError or OSError when a parameter file cannot be read or written.
    """
    if args.params:
        params.load(args.params)
        start = gains_from_params(params).as_matrix()[0]
    else:
        start = np.array([INITIAL_GAINS[ch] for ch in CHANNELS])
    gains, results = tune(
        start,
        channels,
        args.budget,
        args.seed,
        ideal_sensors=args.ideal_sensors,
        progress=_progress_factory(not args.no_progress and not args.json),
    )
    for c, ch in enumerate(CHANNELS):
        for t, term in enumerate(GAIN_TERMS):
            params.set(gain_param_name(ch, term), float(np.float32(gains[c, t])))
    # The tuner flies Eq 25 (derivative of the error): the file says so, so that a vehicle
    # loading it flies the controller the gains were tuned for.
    params.set("PIDA_D_ON_EST", 0)
    names = [gain_param_name(ch, t) for ch in CHANNELS for t in GAIN_TERMS] + ["PIDA_D_ON_EST"]
    params.save(
        args.out,
        names,
        header=f"PIDA gains tuned by SDSA: pida-tune --seed {args.seed} --budget {args.budget}",
    )
    return results


def _check_on_scenario_1(
    gains: PIDAGains, args: argparse.Namespace
) -> tuple[dict[str, dict], StabilityReport]:
    """Per-channel step metrics of the coupled scenario 1 and the closed-loop stability."""
    scenario = paper_steps.StepScenario(ideal_sensors=args.ideal_sensors)
    log = paper_steps.fly(gains, 1, scenario, seed=args.seed)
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
