"""The campaign engine's cost: a hover-wind campaign flown on a local Ray against the same
chunks flown in this process, measured in one run (``python -m bench.campaign_overhead``).

Rows: the plain in-process batch (every chunk one after another on one core, and on two
threads), then the engine with a local Ray of 1 and of 2 workers. Each row gives runs per
second and vehicle-steps per second (physics steps of 2 ms times vehicles) of the
campaign itself; Ray's start is timed apart. The overhead is the 1-worker engine's wall
time over the 1-core in-process time, less one: in all, and once the worker has started
(from the first chunk's end to the last's, where the worker's own start-up, its imports
and the kernels' cache load, is behind it).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from autopilot.campaign import engine
from autopilot.campaign.spec import parse_spec

DT = 0.002


def spec(runs: int, chunk: int, duration_s: float):
    return parse_spec({
        "case": "hover-wind", "runs": runs, "seed": 11, "chunk": chunk,
        "fixed": {"duration_s": duration_s, "settle_s": 0.5},
        "sample": {"wind_north_mps": {"uniform": [-5.0, 5.0]},
                   "wind_east_mps": {"uniform": [-5.0, 5.0]},
                   "gust_std_mps": {"uniform": [0.0, 1.5]}},
    })  # fmt: skip


def in_process(s, threads: int) -> float:
    t0 = time.perf_counter()
    for c in range(len(s.chunks)):
        engine.fly_chunk(s, c, threads)
    return time.perf_counter() - t0


def on_engine(s, workers: int) -> tuple[float, float, float]:
    """(wall s of the campaign, wall s of Ray's start, runs per second from the first
    chunk's end to the last's) on a local Ray of ``workers``."""
    t0 = time.perf_counter()
    ray, _ = engine.start_ray(None, workers)
    start_s = time.perf_counter() - t0
    marks: list[tuple[int, float]] = []
    try:
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            engine.run_campaign(s, Path(out), progress=lambda d, _n, w: marks.append((d, w)))
            wall = time.perf_counter() - t0
    finally:
        ray.shutdown()
    (d0, w0), (d1, w1) = marks[0], marks[-1]
    return wall, start_s, (d1 - d0) / (w1 - w0) if w1 > w0 else float("nan")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bench.campaign_overhead")
    p.add_argument("--runs", type=int, default=10_000)
    p.add_argument("--chunk", type=int, default=500)
    p.add_argument("--duration", type=float, default=2.0, help="simulated s per run")
    args = p.parse_args(argv)
    s = spec(args.runs, args.chunk, args.duration)
    engine.fly_chunk(spec(4, 4, 0.1), 0)  # load the kernels
    steps = args.runs * round(args.duration / DT)
    rows = [("in-process, 1 core", in_process(s, 1), None),
            ("in-process, 2 threads", in_process(s, 2), None)]  # fmt: skip
    steady = {}
    for workers in (1, 2):
        wall, start, steady[workers] = on_engine(s, workers)
        rows.append((f"local Ray, {workers} worker{'s' * (workers > 1)}", wall, start))
    base = rows[0][1]
    print(f"Campaign engine (hover-wind, {args.runs} runs of {args.duration:g} s simulated, "
          f"chunks of {args.chunk})\n")  # fmt: skip
    print("| how | wall s | runs/s | vehicle-steps/s | Ray start s | against in-process, 1 core |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, wall, start in rows:
        start_text = "" if start is None else f"{start:.1f}"
        print(f"| {name} | {wall:.2f} | {args.runs / wall:,.0f} | {steps / wall:,.0f} | "
              f"{start_text} | {wall / base:.2f} |")  # fmt: skip
    print(f"\nengine overhead, 1 worker against 1 core: {rows[2][1] / base - 1:+.1%} in all, "
          f"{(args.runs / base) / steady[1] - 1:+.1%} once the worker had started "
          f"({steady[1]:,.0f} runs/s; 2 workers {steady[2]:,.0f} runs/s)")  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
