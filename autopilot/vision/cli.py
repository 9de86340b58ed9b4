"""``pida-vision``: the detector and the stereo methods on your own images.

- ``pida-vision detect IMAGE [--json] [--min-score S] [--weights FILE]``: face boxes with
  scores; ``--json`` prints a list of ``{"box": [x1, y1, x2, y2], "score": s}`` (pixels).
- ``pida-vision depth LEFT RIGHT --out DISP.npy [--method psmnet|sgbm]
  [--max-disparity D]``: disparity of the left image in pixels (float32, the image's
  height and width, NaN where unknown) for a rectified pair of any size.

Exit codes: 0 done, 1 a file could not be read or written or weights are unusable,
2 bad usage.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def _read_rgb(path: Path) -> np.ndarray:
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise OSError(f"cannot read image {path}")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pida-vision", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("detect", help="find faces in an image")
    d.add_argument("image", type=Path)
    d.add_argument("--json", action="store_true")
    d.add_argument("--min-score", type=float, default=0.3)
    d.add_argument("--weights", type=Path)
    s = sub.add_parser("depth", help="disparity of a rectified stereo pair")
    s.add_argument("left", type=Path)
    s.add_argument("right", type=Path)
    s.add_argument("--out", type=Path, required=True)
    s.add_argument("--method", choices=["psmnet", "sgbm"], default="psmnet")
    s.add_argument("--max-disparity", type=int, default=48)
    s.add_argument("--weights", type=Path)
    return p


def _detect(args) -> int:
    import torch

    from autopilot.vision.detector import predict, to_tensor
    from autopilot.vision.models import load_detector

    torch.set_num_threads(2)
    model = load_detector(args.weights)
    image = _read_rgb(args.image)
    boxes, scores = predict(model, to_tensor(image), args.min_score)[0]
    found = [
        {"box": [round(float(c), 1) for c in b], "score": round(float(s), 4)}
        for b, s in zip(boxes.tolist(), scores.tolist(), strict=True)
    ]
    if args.json:
        print(json.dumps(found))
    else:
        for f in found:
            x1, y1, x2, y2 = f["box"]
            print(f"face  score {f['score']:.3f}  box {x1:.1f} {y1:.1f} {x2:.1f} {y2:.1f}")
        if not found:
            print("no face found")
    return 0


def _depth(args) -> int:
    left, right = _read_rgb(args.left), _read_rgb(args.right)
    if left.shape != right.shape:
        print("pida-vision: left and right images differ in size", file=sys.stderr)
        return 2
    if args.max_disparity < 1:
        print("pida-vision: --max-disparity must be positive", file=sys.stderr)
        return 2
    if args.method == "sgbm":
        from autopilot.vision.sgbm import sgbm_disparity

        disp = sgbm_disparity(left, right, args.max_disparity)
    else:
        import torch

        from autopilot.vision.models import load_stereo
        from autopilot.vision.stereo_net import predict_disparity

        torch.set_num_threads(2)
        disp = predict_disparity(load_stereo(args.weights), left, right, args.max_disparity)
    np.save(args.out, disp.astype(np.float32))
    known = np.isfinite(disp)
    print(
        f"disparity {disp.shape[1]}x{disp.shape[0]} px written to {args.out}: "
        f"{100 * known.mean():.1f} % known, median {np.nanmedian(disp):.2f} px"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from autopilot.vision.weights import WeightsError

    try:
        return _detect(args) if args.command == "detect" else _depth(args)
    except (OSError, WeightsError) as exc:
        print(f"pida-vision: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
