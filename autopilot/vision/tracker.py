"""Ant colony detection: multi-region histograms scored by a continuous ant colony filter.

The paper's tracker (Zandavi et al., cited in Sec. VII) describes the target by the colour
histograms of *basic* regions and *random* regions of its box (MRH) and searches for it
with a Continuous Ant Colony Filter (CACF). The paper gives no equations for either; this
is the closest faithful reading:

- **MRH**: colours quantised to 4x4x4 RGB bins; regions are the whole box, its four
  quadrants (basic) and ``n_random`` sub-boxes drawn once in box-normalised coordinates
  (random). A candidate's fitness is the mean Bhattacharyya coefficient between its region
  histograms and the template's, in [0, 1]. Histograms come from an integral histogram of a
  region of interest, downscaled so that the box is about ``feature_px`` wide.
- **CACF**: the state is ``(c_x, c_y, w)`` in pixels (the height follows the template's
  aspect). A solution archive of ``archive_size`` states carries over between frames,
  shifted by a constant-velocity prediction. Each iteration samples ``n_ants`` ants from
  Gaussian kernels centred on archive members chosen with rank-based weights (as in
  continuous ACO), each kernel's width being ``xi`` times the mean distance to the other
  members (pheromone evaporation); ants and archive are merged and the best kept.
- **Missed frames**: a best fitness below ``min_fitness`` marks the frame as missed: the
  box coasts on the velocity, the search widens, and after ``max_missed`` frames the
  track is lost. A detection (:meth:`AntColonyTracker.correct`) re-seeds the archive and
  blends the template when it agrees with the track.

Pixel units, image coordinates ``(x right, y down)``, boxes ``[x1, y1, x2, y2]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

N_BINS = 64


@dataclass(frozen=True)
class TrackerConfig:
    n_random: int = 8
    archive_size: int = 10
    n_ants: int = 24
    n_iterations: int = 3
    q: float = 0.3
    xi: float = 0.85
    min_fitness: float = 0.72
    max_missed: int = 45
    template_rate: float = 0.05
    feature_px: float = 24.0
    velocity_smoothing: float = 0.5
    search: float = 0.3  # smallest kernel width, in box widths (at least 8 px)


@dataclass(frozen=True)
class TrackState:
    """The tracker's answer for one frame."""

    box: np.ndarray | None  # [x1, y1, x2, y2] px, the estimate (coasting when missed)
    fitness: float  # best mean Bhattacharyya coefficient this frame
    visible: bool  # found this frame (fitness above the threshold)
    missed: int  # consecutive missed frames
    lost: bool  # True once missed for more than max_missed frames, or never started


def _quantise(image: np.ndarray) -> np.ndarray:
    q = image[..., :3] >> 6
    return (q[..., 0].astype(np.int32) << 4) | (q[..., 1].astype(np.int32) << 2) | q[..., 2]


def _integral_histogram(bins: np.ndarray) -> np.ndarray:
    h, w = bins.shape
    onehot = np.zeros((h + 1, w + 1, N_BINS), np.float32)
    onehot[1:, 1:][np.arange(h)[:, None], np.arange(w)[None, :], bins] = 1.0
    return onehot.cumsum(0).cumsum(1)


class AntColonyTracker:
    """Carries a target box from frame to frame; see the module docstring."""

    def __init__(self, config: TrackerConfig | None = None, seed: int = 0):
        self.config = config or TrackerConfig()
        self._rng = np.random.default_rng(seed)
        c = self.config
        basic = [
            (0, 0, 1, 1),
            (0, 0, 0.5, 0.5),
            (0.5, 0, 1, 0.5),
            (0, 0.5, 0.5, 1),
            (0.5, 0.5, 1, 1),
        ]
        lo = self._rng.uniform(0.0, 0.6, (c.n_random, 2))
        size = self._rng.uniform(0.3, 0.6, (c.n_random, 2))
        hi = np.minimum(lo + size, 1.0)
        self._regions = np.vstack([np.array(basic), np.hstack([lo, hi])])
        self._template: np.ndarray | None = None
        self._aspect = 1.0
        self._archive: np.ndarray | None = None
        self._velocity = np.zeros(2)
        self._missed = 0
        self._last = None

    @property
    def active(self) -> bool:
        return self._template is not None and self._missed <= self.config.max_missed

    def reset(self) -> None:
        self._template = None
        self._archive = None

    def init(self, image: np.ndarray, box: np.ndarray) -> None:
        """Start tracking ``box`` (px) of ``image`` (RGB uint8)."""
        box = np.asarray(box, float)
        w, h = box[2] - box[0], box[3] - box[1]
        self._aspect = h / max(w, 1.0)
        state = np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2, w])
        self._template = self._features(image, state[None])[0]
        self._archive = state + self._rng.normal(0, 1, (self.config.archive_size, 3)) * [
            0.05 * w,
            0.05 * w,
            0.02 * w,
        ]
        self._archive[0] = state
        self._velocity = np.zeros(2)
        self._missed = 0
        self._last = state

    def correct(self, image: np.ndarray, box: np.ndarray) -> None:
        """A detection of the target: re-seed around it, keeping what the track knew.

        If the track was following the detected target (found last frame, within one box
        width of the detection), the templates are blended (rate 0.5) and the velocity
        kept; otherwise the track restarts from the detection alone.
        """
        old_template, last, missed = self._template, self._last, self._missed
        old_velocity = self._velocity.copy()
        self.init(image, box)
        if old_template is None or last is None or missed > 0:
            return
        if np.hypot(*(self._last[:2] - last[:2])) > max(self._last[2], 4.0):
            return
        self._template = 0.5 * self._template + 0.5 * old_template
        self._velocity = old_velocity

    def update(self, image: np.ndarray) -> TrackState:
        """Search ``image`` (RGB uint8) for the target; call once per frame."""
        c = self.config
        if self._template is None or self._archive is None:
            return TrackState(None, 0.0, False, self._missed, True)
        if self._missed > c.max_missed:
            return TrackState(None, 0.0, False, self._missed, True)
        height, width = image.shape[:2]
        archive = self._archive.copy()
        archive[:, :2] += self._velocity
        widen = 1.0 + 0.5 * min(self._missed, 10)
        scores = self._fitness(image, archive)
        k = len(archive)
        ranks = np.arange(k)
        weights = np.exp(-(ranks**2) / (2 * (c.q * k) ** 2))
        weights /= weights.sum()
        for _ in range(c.n_iterations):
            order = np.argsort(-scores)
            archive, scores = archive[order], scores[order]
            spread = np.abs(archive[:, None, :] - archive[None, :, :]).sum(1) / max(k - 1, 1)
            floor = np.array([1.0, 1.0, 0.02]) * np.maximum(archive[:, 2:3], 8.0) * c.search * widen
            sigma = np.maximum(c.xi * spread, floor)
            pick = self._rng.choice(k, size=c.n_ants, p=weights)
            ants = archive[pick] + self._rng.normal(0, 1, (c.n_ants, 3)) * sigma[pick]
            ants[:, 2] = np.clip(ants[:, 2], 3.0, width)
            ants[:, 0] = np.clip(ants[:, 0], 0, width - 1)
            ants[:, 1] = np.clip(ants[:, 1], 0, height - 1)
            ant_scores = self._fitness(image, ants)
            merged = np.vstack([archive, ants])
            merged_scores = np.concatenate([scores, ant_scores])
            keep = np.argsort(-merged_scores)[:k]
            archive, scores = merged[keep], merged_scores[keep]
        best, fitness = archive[0], float(scores[0])
        visible = fitness >= c.min_fitness
        if visible:
            if self._last is not None:
                step = best[:2] - self._last[:2] - self._velocity
                self._velocity = self._velocity + c.velocity_smoothing * step
            self._missed = 0
            self._last = best
            self._archive = archive
            feat = self._features(image, best[None])[0]
            self._template = (1 - c.template_rate) * self._template + c.template_rate * feat
            box = self._box(best)
        else:
            self._missed += 1
            coast = self._last.copy()
            coast[:2] += self._velocity
            self._last = coast
            # Keep searching around the coasting prediction and the best ants seen.
            self._archive = np.vstack([coast[None], archive[: k - 1]])
            self._archive[:, :2] -= self._velocity
            box = self._box(coast)
        return TrackState(box, fitness, visible, self._missed, self._missed > c.max_missed)

    def _box(self, state: np.ndarray) -> np.ndarray:
        cx, cy, w = state
        h = w * self._aspect
        return np.array([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2])

    def _features(self, image: np.ndarray, states: np.ndarray) -> np.ndarray:
        """Normalised region histograms ``(n, R, N_BINS)`` of candidate states."""
        boxes = np.array([self._box(s) for s in states])
        x0 = max(int(np.floor(boxes[:, 0].min())) - 1, 0)
        y0 = max(int(np.floor(boxes[:, 1].min())) - 1, 0)
        x1 = min(int(np.ceil(boxes[:, 2].max())) + 2, image.shape[1])
        y1 = min(int(np.ceil(boxes[:, 3].max())) + 2, image.shape[0])
        if x1 - x0 < 2 or y1 - y0 < 2:
            return np.zeros((len(states), len(self._regions), N_BINS), np.float32)
        roi = image[y0:y1, x0:x1]
        scale = min(1.0, self.config.feature_px / max(float(np.median(states[:, 2])), 1.0))
        if scale < 1.0:
            size = (max(int(roi.shape[1] * scale), 2), max(int(roi.shape[0] * scale), 2))
            roi = cv2.resize(roi, size, interpolation=cv2.INTER_AREA)
        sy, sx = roi.shape[0] / (y1 - y0), roi.shape[1] / (x1 - x0)
        integral = _integral_histogram(_quantise(roi))
        bw = (boxes[:, 2] - boxes[:, 0])[:, None]
        bh = (boxes[:, 3] - boxes[:, 1])[:, None]
        rx0 = (boxes[:, 0:1] + self._regions[None, :, 0] * bw - x0) * sx
        ry0 = (boxes[:, 1:2] + self._regions[None, :, 1] * bh - y0) * sy
        rx1 = (boxes[:, 0:1] + self._regions[None, :, 2] * bw - x0) * sx
        ry1 = (boxes[:, 1:2] + self._regions[None, :, 3] * bh - y0) * sy
        hmax, wmax = roi.shape[0], roi.shape[1]

        def idx(a, top):
            return np.clip(np.round(a).astype(np.int64), 0, top)

        ix0, ix1 = idx(rx0, wmax), idx(rx1, wmax)
        iy0, iy1 = idx(ry0, hmax), idx(ry1, hmax)
        hist = integral[iy1, ix1] - integral[iy0, ix1] - integral[iy1, ix0] + integral[iy0, ix0]
        total = hist.sum(-1, keepdims=True)
        return hist / np.maximum(total, 1e-6)

    def _fitness(self, image: np.ndarray, states: np.ndarray) -> np.ndarray:
        feats = self._features(image, states)
        rho = np.sqrt(feats * self._template[None]).sum(-1)
        return rho.mean(-1)
