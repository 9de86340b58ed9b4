"""``pida-scenario``: run one of the paper's scenarios, print and save its metrics."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from autopilot.control.attitude_altitude import gains_from_params
from autopilot.control.pida import PIDAGains
from autopilot.params.airframe import vehicle_registry
from autopilot.params.definitions import (
    CHANNELS,
    PAPER_TABLE3,
    derivative_on_estimate,
)
from autopilot.params.registry import ParamError
from autopilot.scenarios.stability import analyse, discrete_spectral_radius

#: Period of the PIDA loops as flown (250 Hz).
CONTROL_DT_S = 0.004
CHANNEL_UNITS = {"roll": "deg", "pitch": "deg", "yaw": "deg", "altitude": "m"}


def format_table(metrics: dict[str, dict]) -> str:
    """The per-channel metrics as an aligned text table."""
    head = (
        f"{'channel':<9} {'overshoot %':>11} {'settling s':>10} {'rise s':>7} "
        f"{'ss error':>10}  meets <=5 % and <=2 s"
    )
    lines = [head, "-" * len(head)]
    for ch in CHANNELS:
        if ch not in metrics:
            continue
        m = metrics[ch]
        settle = f"{m['settling_time_s']:.2f}" + ("" if m["settled"] else "+")
        lines.append(
            f"{ch:<9} {m['overshoot_pct']:>11.2f} {settle:>10} {m['rise_time_s']:>7.2f} "
            f"{m['steady_state_error']:>7.3f} {CHANNEL_UNITS[ch]:<3}  "
            f"{'yes' if m['meets_paper_claim'] else 'no'}"
        )
    return "\n".join(lines)


def run_paper_steps(args: argparse.Namespace) -> int:
    from autopilot.scenarios import paper_steps

    params = vehicle_registry(args.params)
    gains = gains_from_params(params)
    scenario = paper_steps.StepScenario(
        noise_sigma=args.noise_sigma, ideal_sensors=args.ideal_sensors
    )
    form = derivative_on_estimate(params)
    log = paper_steps.fly(gains, 1, scenario, seed=args.seed, derivative_on_estimate=form)
    metrics = paper_steps.metrics(log, scenario)[0]
    stability = analyse(gains)
    result = {
        "scenario": "paper-steps",
        "seed": args.seed,
        **metrics,
        "paper_claim": {
            "overshoot_pct_max": paper_steps.CLAIM_OVERSHOOT_PCT,
            "settling_time_s_max": paper_steps.CLAIM_SETTLING_S,
        },
        "stability": {k: v for k, v in stability.as_dict().items() if k != "eigenvalues"},
        "derivative_on_estimate": dict(zip(CHANNELS, form, strict=True)),
        "gains": {
            ch: dict(zip(("kp", "ki", "kd", "ka", "tf"), map(float, row), strict=True))
            for ch, row in zip(CHANNELS, gains.as_matrix()[0], strict=True)
        },
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(result, indent=2) + "\n")
    np.savez_compressed(
        out / "flight.npz",
        time_s=log.time_s,
        euler=log.euler[0],
        euler_est=log.euler_est[0],
        rates=log.rates[0],
        position=log.position[0],
        setpoint=log.setpoint[0],
    )
    files = []
    if not args.no_plots:
        try:
            from autopilot.scenarios.plots import plot_step_flight

            files = plot_step_flight(log, out, paper_steps.STEP_TIME_S)
        except ImportError:
            print(
                "pida-scenario: plots skipped: matplotlib is not installed "
                "(pip install 'pida-sitl[plots]')",
                file=sys.stderr,
            )
    if args.json:
        print(json.dumps(result))
        return 0
    print(
        "Scenario 1 of the paper: steps to roll -5 deg, pitch 10 deg, yaw 30 deg, "
        "altitude 50 -> 20 m at t = 2 s,"
    )
    print(
        f"roll disturbance sigma {args.noise_sigma:g} rad/s^2 from t = 1 s, "
        f"{'ideal' if args.ideal_sensors else 'noisy'} sensors, seed {args.seed}.\n"
    )
    print(format_table(metrics))
    print(
        f"\nClosed loop about hover: largest eigenvalue real part "
        f"{stability.max_real_part:.4f} 1/s, Lyapunov P > 0: "
        f"{'yes' if stability.certified else 'no'}"
    )
    print(f"\nWrote {out}/metrics.json" + "".join(f", {f.name}" for f in files))
    return 0


def table3_gains(kp: np.ndarray) -> PIDAGains:
    """Table 3's gains with the proportional gains ``kp`` (one per channel) filled in."""
    rows = [(kp[c], *PAPER_TABLE3[ch]) for c, ch in enumerate(CHANNELS)]
    return PIDAGains.from_matrix(np.array(rows)[None, :, :])


def _stability_text(name: str, rep, rho: float) -> list[str]:
    lines = [
        f"{name}:",
        f"  largest real part of the eigenvalues: {rep.max_real_part:+.4f} 1/s "
        f"({'stable' if rep.stable else 'UNSTABLE'})",
        f"  sampled at 250 Hz as flown: spectral radius {rho:.6f} "
        f"({'stable' if rho < 1 else 'UNSTABLE'})",
        f"  Lyapunov A^T P + P A = -I: min eigenvalue of P {rep.P_min_eigenvalue:+.4g}"
        f" -> P > 0: {'yes' if rep.certified else 'no'}",
        "  eigenvalues (1/s):",
    ]
    for k in range(0, len(rep.eigenvalues), 4):
        lines.append(
            "    " + "  ".join(f"{e.real:+9.3f}{e.imag:+9.3f}j" for e in rep.eigenvalues[k : k + 4])
        )
    return lines


def run_stability(args: argparse.Namespace) -> int:
    params = vehicle_registry(args.params)
    gains = gains_from_params(params)
    kp = gains.as_matrix()[0, :, 0]
    sets = {"project": gains, "paper_table3": table3_gains(kp)}
    reports = {k: analyse(g) for k, g in sets.items()}
    radius = {k: discrete_spectral_radius(g, CONTROL_DT_S) for k, g in sets.items()}
    if args.json:
        out = {k: r.as_dict() | {"discrete_spectral_radius": radius[k]} for k, r in reports.items()}
        print(json.dumps(out | {"table3_kp": dict(zip(CHANNELS, map(float, kp), strict=True))}))
        return 0
    print("Closed loop linearised about hover at 50 m (24 states: attitude, rates, altitude,")
    print("vertical speed, 4 rotor speeds, 3 PIDA states per channel).\n")
    lines = _stability_text(
        "The gains the vehicle flies (airframe file)", reports["project"], radius["project"]
    )
    kp_text = ", ".join(f"{ch} {v:.3g}" for ch, v in zip(CHANNELS, kp, strict=True))
    lines += [
        "",
        *_stability_text(
            f"Paper Table 3 (kp taken from the project gains: {kp_text})",
            reports["paper_table3"],
            radius["paper_table3"],
        ),
    ]
    print("\n".join(lines))
    return 0


def run_flight_cases(args: argparse.Namespace) -> int:
    """The tuner's flight objective, term by term, for each gain set asked (default: the
    gains the vehicle flies), each in its own derivative form (``PIDA_D_ON_EST``)."""
    from autopilot.tuning.objective import format_terms, score_gains

    names = args.params or ["vehicle"]
    vehicle = vehicle_registry()
    scores = {}
    for name in names:
        params = vehicle_registry(None if name == "vehicle" else name)
        gains = gains_from_params(params).as_matrix()[0]
        seeds = tuple(range(args.seed, args.seed + args.seeds))
        scores[name] = score_gains(vehicle, gains, int(params["PIDA_D_ON_EST"]), seeds)
    if args.json:
        print(json.dumps(scores))
    else:
        print(format_terms(scores))
    return 0


def _approach_arguments(parser: argparse.ArgumentParser) -> None:
    # Imported here: the scenario is a ground station flying a vehicle process, and the
    # flight stack does not import the ground station at module import time.
    from groundstation.paper_approach import add_arguments

    add_arguments(parser)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="pida-scenario", description=__doc__)
    sub = parser.add_subparsers(dest="scenario", required=True)
    steps = sub.add_parser("paper-steps", help="scenario 1: step commands under disturbance")
    steps.add_argument("--out", default="out/paper-steps", help="output folder")
    steps.add_argument("--json", action="store_true", help="print the metrics as JSON")
    steps.add_argument("--seed", type=int, default=1)
    steps.add_argument(
        "--params",
        help="parameter file with gains over the vehicle's (e.g. from pida-tune; "
        "hand-design: the hand-designed gains); default: the gains the vehicle flies",
    )
    steps.add_argument(
        "--noise-sigma", type=float, default=1.0, help="roll disturbance sigma, rad/s^2 (default 1)"
    )
    steps.add_argument(
        "--ideal-sensors",
        action="store_true",
        help="control on the true state instead of the estimate",
    )
    steps.add_argument("--no-plots", action="store_true")
    stab = sub.add_parser("stability", help="eigenvalues and Lyapunov certificate at hover")
    stab.add_argument(
        "--params", help="parameter file with gains (default: the gains the vehicle flies)"
    )
    stab.add_argument("--json", action="store_true")
    cases = sub.add_parser(
        "flight-cases", help="the tuner's objective term by term: scenario 1 and flight cases"
    )
    cases.add_argument(
        "--params",
        action="append",
        help="parameter file or hand-design (repeat to compare; default: the vehicle's gains)",
    )
    cases.add_argument("--seed", type=int, default=1, help="first seed (default 1)")
    cases.add_argument("--seeds", type=int, default=3, help="seeds flown (default 3)")
    cases.add_argument("--json", action="store_true")
    approach = sub.add_parser(
        "paper-approach", help="scenario 2: vision approach to 2 m from the target, over MAVLink"
    )
    _approach_arguments(approach)
    args = parser.parse_args(argv)
    try:
        if args.scenario == "stability":
            return run_stability(args)
        if args.scenario == "flight-cases":
            return run_flight_cases(args)
        if args.scenario == "paper-approach":
            from groundstation.paper_approach import run

            return run(Path(args.out), args.speed_factor, args.seed, args.json)
        return run_paper_steps(args)
    except (ParamError, OSError) as exc:
        print(f"pida-scenario: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
