"""What the approach knows, drawn on a video frame (OpenCV).

The detector's box in green, the tracker's in yellow (a box in pixels of the frame,
``[x1, y1, x2, y2]``, left-top and right-bottom corners), and a line of text at the top
left with the approach's state and the range to the target (m). Nothing is drawn for
what is unknown (None or NaN), so a frame outside an approach is left as rendered.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

#: Colours (RGB, the frames' channel order).
DETECTOR_RGB = (0, 255, 0)
TRACKER_RGB = (255, 255, 0)
TEXT_RGB = (255, 255, 255)
SHADOW_RGB = (0, 0, 0)
#: Line width of a box, px.
BOX_THICKNESS = 1


@dataclass(frozen=True)
class ApproachView:
    """What the approach knows at one frame: boxes in px of the frame (or None), the range
    to the target in m (or None), and the state's name (or None outside an approach).
    The camera task's ``OverlayInfo`` has the same fields and is drawn alike."""

    detector_box: Sequence[float] | None = None
    tracker_box: Sequence[float] | None = None
    range_m: float | None = None
    state: str | None = None


def _nothing_to_draw(view: ApproachView) -> bool:
    return (
        _box(view.detector_box) is None
        and _box(view.tracker_box) is None
        and _finite(view.range_m) is None
        and not view.state
    )


def _finite(value: float | None) -> float | None:
    if value is None:
        return None
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def _box(box: Sequence[float] | None) -> tuple[int, int, int, int] | None:
    """A box's corners as whole pixels, or None for no box (None, NaN, wrong length)."""
    if box is None:
        return None
    try:
        values = [float(v) for v in box]
    except (TypeError, ValueError):
        return None
    if len(values) != 4 or not all(math.isfinite(v) for v in values):
        return None
    x1, y1, x2, y2 = (round(v) for v in values)
    return x1, y1, x2, y2


def caption(view: ApproachView) -> str:
    """The text line: ``STATE  range 3.42 m`` (either part left out when unknown)."""
    parts = []
    if view.state:
        parts.append(str(view.state))
    range_m = _finite(view.range_m)
    if range_m is not None:
        parts.append(f"range {range_m:.2f} m")
    return "  ".join(parts)


def draw_overlay(rgb: np.ndarray, view: ApproachView) -> np.ndarray:
    """A copy of the ``(H, W, 3)`` uint8 frame with ``view`` drawn on it (the frame itself
    when there is nothing to draw)."""
    if _nothing_to_draw(view):
        return rgb
    out = np.ascontiguousarray(rgb).copy()
    for box, colour in ((view.detector_box, DETECTOR_RGB), (view.tracker_box, TRACKER_RGB)):
        corners = _box(box)
        if corners is not None:
            x1, y1, x2, y2 = corners
            cv2.rectangle(out, (x1, y1), (x2, y2), colour, BOX_THICKNESS)
    text = caption(view)
    if text:
        scale = max(0.35, out.shape[0] / 600.0)
        origin = (4, 4 + round(22 * scale))
        cv2.putText(out, text, origin, cv2.FONT_HERSHEY_SIMPLEX, scale, SHADOW_RGB, 2, cv2.LINE_AA)
        cv2.putText(out, text, origin, cv2.FONT_HERSHEY_SIMPLEX, scale, TEXT_RGB, 1, cv2.LINE_AA)
    return out
