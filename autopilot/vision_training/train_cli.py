"""``pida-train detector|stereo [--eval]``: train on rendered data or evaluate shipped weights.

Without ``--eval`` it renders the training set, trains (progress bars), evaluates on
held-out renders and writes the weight file (by default the shipped one). With
``--eval`` it only evaluates the weight file on the held-out renders of the same seed.
Both print the metrics as a table, or as JSON with ``--json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pida-train", description=__doc__.splitlines()[0])
    p.add_argument("model", choices=["detector", "stereo"])
    p.add_argument("--eval", action="store_true", help="evaluate the weight file, no training")
    p.add_argument("--weights", type=Path, help="weight file to write or evaluate")
    p.add_argument("--seed", type=int, help="data and training seed")
    p.add_argument("--n-train", type=int, help="rendered training frames")
    p.add_argument("--n-eval", type=int, help="rendered held-out frames")
    p.add_argument("--n-paper-room", type=int, help="detector: paper-room test views")
    p.add_argument("--epochs", type=int, help="detector epochs")
    p.add_argument("--steps", type=int, help="stereo training steps")
    p.add_argument("--one-step", action="store_true", help="detector without Eq 41-42")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--json", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    return p


def _print_table(metrics: dict, indent: str = "") -> None:
    for key, value in metrics.items():
        if isinstance(value, dict):
            print(f"{indent}{key}:")
            _print_table(value, indent + "  ")
        elif isinstance(value, float):
            print(f"{indent}{key:<22} {value:.4g}")
        else:
            print(f"{indent}{key:<22} {value}")


def _with_options(cfg, args, fields: tuple[str, ...]):
    """``cfg`` with each of ``fields`` replaced by the option of that name, where given."""
    given = {f: getattr(args, f) for f in fields if getattr(args, f) is not None}
    return replace(cfg, **given)


def _detector(args) -> dict:
    import torch

    from autopilot.vision.models import load_detector
    from autopilot.vision.weights import DETECTOR_FILE
    from autopilot.vision_training.data import paper_room_set, render_set
    from autopilot.vision_training.train_detector import (
        DetectorTraining,
        evaluate_detector,
        train_detector,
    )

    cfg = _with_options(
        DetectorTraining(threads=args.threads, two_step=not args.one_step),
        args,
        ("seed", "n_train", "n_eval", "n_paper_room", "epochs"),
    )
    path = args.weights or DETECTOR_FILE
    if not args.eval:
        _, metrics = train_detector(cfg, path, progress=not args.no_progress)
        return metrics | {"weights": str(path)}
    torch.set_num_threads(cfg.threads)
    model = load_detector(path)
    held_out = render_set(cfg.n_eval, cfg.seed + 1000)
    paper = evaluate_detector(model, paper_room_set(cfg.n_paper_room, cfg.seed + 3000))
    return evaluate_detector(model, held_out) | {"paper_room": paper, "weights": str(path)}


def _stereo(args) -> dict:
    import torch

    from autopilot.vision.models import load_stereo
    from autopilot.vision.weights import STEREO_FILE
    from autopilot.vision_training.data import render_set
    from autopilot.vision_training.train_stereo import (
        StereoTraining,
        evaluate_stereo,
        target_depth_errors,
        train_stereo,
    )

    cfg = _with_options(
        StereoTraining(threads=args.threads), args, ("seed", "n_train", "n_eval", "steps")
    )
    path = args.weights or STEREO_FILE
    if not args.eval:
        _, metrics = train_stereo(cfg, path, progress=not args.no_progress)
        return metrics | {"weights": str(path)}
    torch.set_num_threads(cfg.threads)
    model = load_stereo(path)
    held_out = render_set(cfg.n_eval, cfg.seed + 1000, stereo=True)
    return {
        "disparity": evaluate_stereo(model, held_out),
        "target_depth_error_m": target_depth_errors(model, cfg.seed + 2000, cfg.n_depth),
        "weights": str(path),
    }


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from autopilot.vision.weights import WeightsError

    try:
        metrics = _detector(args) if args.model == "detector" else _stereo(args)
    except WeightsError as exc:
        print(f"pida-train: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(metrics))
    else:
        _print_table(metrics)
    return 0


if __name__ == "__main__":
    sys.exit(main())
