"""``pida-campaign run SPEC.toml [--address ADDR] [--out DIR] [--resume]``.

Checks the spec (exit 2 with one line if it cannot run), flies its chunks on Ray
(``engine``: a local Ray by default, ``--address auto`` or ``ray://HOST:PORT`` for a
cluster) with a progress line of runs done, rate and time left, then writes
``runs.parquet``, ``summary.json`` and the plots (``results``) and prints the summary's
headline. Ctrl-C stops the workers, keeps the finished chunks and exits 130; ``--resume``
then flies only what is missing.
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
    run.add_argument("--no-plots", action="store_true", help="skip the plots")
    run.add_argument("--quiet", action="store_true", help="no progress line")
    return p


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
        engine.run_campaign(spec, out, args.address, args.resume, progress)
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
    print(f"{PROG}: {summary['runs']} runs of {spec.case} on {len(summary['nodes'])} node(s), "
          f"success rate {summary['success_rate']:.3f}; results in {out}")  # fmt: skip
    for name, m in summary["metrics"].items():
        print(f"  {name}: mean {m['mean']:.4g}, p95 {m['p95']:.4g}, max {m['max']:.4g}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "run":
        return run(args)
    return 2


if __name__ == "__main__":
    sys.exit(main())
