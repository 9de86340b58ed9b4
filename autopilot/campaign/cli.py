"""``pida-campaign run SPEC.toml [--address ADDR] [--out DIR] [--resume]`` and
``pida-campaign farm SCRIPT --vehicles N [--address ADDR] [--out DIR] [-- ARGS...]``.

Checks the spec (exit 2 with one line if it cannot run), flies its chunks on Ray
(``engine``: a local Ray by default, ``--address auto`` or ``ray://HOST:PORT`` for a
cluster) with a progress line of runs done, rate and time left, then writes
``runs.parquet``, ``summary.json`` and the plots (``results``) and prints the summary's
headline. Ctrl-C stops the workers, keeps the finished chunks and exits 130; ``--resume``
then flies only what is missing.

``farm`` runs a script (a MAVSDK or pymavlink script, or pytest) against N vehicles at once
(``groundstation.farm``) and exits 0 only if every run exited 0.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from autopilot.campaign.spec import SpecError, load_spec

PROG = "pida-campaign"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="Monte Carlo campaigns on Ray.")
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="fly a campaign spec")
    run.add_argument("spec", type=Path, help="the campaign's TOML file")
    run.add_argument("--address", default=None,
                     help="Ray cluster: auto, ray://HOST:PORT (default: a local Ray)")  # fmt: skip
    run.add_argument("--out", type=Path, default=None,
                     help="results folder (default: out/campaign-<spec name>)")  # fmt: skip
    run.add_argument("--resume", action="store_true", help="fly only the missing chunks")
    run.add_argument("--workers", type=int, default=None,
                     help="size of the local Ray (default: the machine's cores)")  # fmt: skip
    run.add_argument("--no-plots", action="store_true", help="skip the plots")
    run.add_argument("--quiet", action="store_true", help="no progress line")
    farm = sub.add_parser("farm", help="run a script against N vehicles at once")
    farm.add_argument("script", type=Path, help="a Python script (PIDA_SITL_URL names its vehicle)")
    farm.add_argument("--vehicles", type=_vehicles, required=True, help="how many at once")
    farm.add_argument("--address", default=None, help="Ray cluster (default: a local Ray)")
    farm.add_argument("--out", type=Path, default=Path("out") / "farm", help="results folder")
    farm.add_argument("--speed-factor", type=float, default=10.0)
    farm.add_argument("--timeout", type=float, default=300.0, help="per run, wall s")
    farm.epilog = "the script's own arguments follow --; {url}, {instance}, {sysid} are filled"
    return p


def _vehicles(text: str) -> int:
    from groundstation.farm import MAX_VEHICLES_PER_NODE

    try:
        n = int(text)
    except ValueError:
        n = 0
    if not 1 <= n <= 1000:
        raise argparse.ArgumentTypeError(f"expected a number of vehicles from 1, got {text!r}")
    if n > MAX_VEHICLES_PER_NODE:
        sys.stderr.write(f"{PROG}: note: a node hosts at most {MAX_VEHICLES_PER_NODE} "
                         "vehicles (PX4's client ports); the rest need other nodes\n")  # fmt: skip
    return n


def farm(args: argparse.Namespace) -> int:
    from groundstation.farm import run_farm, write_summary

    if not args.script.is_file():
        sys.stderr.write(f"{PROG}: error: {args.script}: no such script\n")
        return 2
    results = run_farm(args.script, args.vehicles, args.out, args.args, args.speed_factor,
                       args.timeout, args.address)  # fmt: skip
    summary = write_summary(results, args.out)
    for r in results:
        print(f"{PROG}: vehicle {r.vehicle} (instance {r.instance}, sysid {r.sysid}): "
              f"exit {r.exit_code} in {r.wall_s:.1f} s")  # fmt: skip
    failed = sum(r.exit_code != 0 for r in results)
    print(f"{PROG}: {len(results) - failed}/{len(results)} passed; results in {summary.parent}")
    return 0 if failed == 0 else 1


def _progress_line(done: int, total: int, wall_s: float) -> None:
    rate = done / wall_s if wall_s > 0 else 0.0
    left = (total - done) / rate if rate > 0 else float("inf")
    sys.stderr.write(f"\r{PROG}: {done}/{total} runs, {rate:.0f} runs/s, {left:.0f} s left ")
    sys.stderr.flush()


def run(args: argparse.Namespace) -> int:
    from autopilot.campaign import engine, results

    try:
        spec = load_spec(args.spec)
        out = args.out or Path("out") / f"campaign-{args.spec.stem}"
        t0 = time.monotonic()
        progress = None if args.quiet else _progress_line
        if args.workers is not None and args.workers < 1:
            raise SpecError(f"--workers: expected at least 1, got {args.workers}")
        engine.run_campaign(spec, out, args.address, args.resume, progress, args.workers)
    except SpecError as exc:
        sys.stderr.write(f"{PROG}: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write(f"\n{PROG}: interrupted; finished chunks kept in {out} (--resume)\n")
        return 130
    if progress is not None:
        sys.stderr.write("\n")
    table = results.join_chunks(spec, out)
    summary = results.summarise(spec, table, out, time.monotonic() - t0)
    if not args.no_plots:
        results.plot(spec, table, out)
        results.plot_worst(spec, table, out)
    print(f"{PROG}: {summary['runs']} runs of {spec.case} on {len(summary['nodes'])} node(s), "
          f"success rate {summary['success_rate']:.3f}; results in {out}")  # fmt: skip
    for name, m in summary["metrics"].items():
        print(f"  {name}: mean {m['mean']:.4g}, p95 {m['p95']:.4g}, max {m['max']:.4g}")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # The script's arguments, after "--", are its own (argparse cannot take positionals
    # after options here).
    script_args = argv[argv.index("--") + 1 :] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    args = build_parser().parse_args(argv)
    args.args = script_args
    if args.command == "run":
        return run(args)
    return farm(args)


if __name__ == "__main__":
    sys.exit(main())
