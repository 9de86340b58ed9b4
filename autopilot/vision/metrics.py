"""Evaluation measures: detection average precision and stereo disparity errors.

- :func:`average_precision`: single-class AP at an IoU threshold, every detection matched
  greedily (best score first) to an unmatched ground-truth box, precision made monotone
  and integrated over all recall points (the VOC 2010+ / COCO-style area).
- :func:`disparity_errors`: end-point error (mean absolute disparity error, px) and bad-2 %
  (share of pixels off by more than 2 px) over pixels with ground truth; pixels where a
  method gives no disparity count as bad and are reported as its ``coverage``.
"""

from __future__ import annotations

import numpy as np


def box_iou_np(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU matrix ``(len(a), len(b))`` of boxes ``[x1, y1, x2, y2]``."""
    x1 = np.maximum(a[:, None, 0], b[None, :, 0])
    y1 = np.maximum(a[:, None, 1], b[None, :, 1])
    x2 = np.minimum(a[:, None, 2], b[None, :, 2])
    y2 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return inter / np.maximum(area_a[:, None] + area_b[None, :] - inter, 1e-9)


def average_precision(
    detections: list[tuple[np.ndarray, np.ndarray]],
    gt_boxes: np.ndarray,
    gt_valid: np.ndarray,
    iou_threshold: float,
) -> float:
    """AP over images; ``detections[i] = (boxes (K, 4), scores (K,))``, one GT box or none."""
    records = []
    for i, (boxes, scores) in enumerate(detections):
        for box, score in zip(boxes, scores, strict=True):
            records.append((float(score), i, np.asarray(box, float)))
    records.sort(key=lambda r: -r[0])
    n_gt = int(np.sum(gt_valid))
    if n_gt == 0:
        return float("nan")
    matched = np.zeros(len(gt_valid), bool)
    tp = np.zeros(len(records))
    for k, (_, i, box) in enumerate(records):
        hit = box_iou_np(box[None], gt_boxes[i][None])[0, 0] >= iou_threshold
        if gt_valid[i] and not matched[i] and hit:
            matched[i] = True
            tp[k] = 1
    if len(records) == 0:
        return 0.0
    ctp = np.cumsum(tp)
    recall = ctp / n_gt
    precision = ctp / np.arange(1, len(records) + 1)
    mrec = np.concatenate([[0.0], recall, [recall[-1]]])
    mpre = np.concatenate([[1.0], precision, [0.0]])
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]
    return float(np.sum((mrec[1:] - mrec[:-1]) * mpre[1:]))


def disparity_errors(pred: np.ndarray, truth: np.ndarray, valid: np.ndarray) -> dict[str, float]:
    """EPE (px), bad-2 % and coverage of ``pred`` (NaN where none) against ``truth``."""
    known = valid & np.isfinite(pred)
    err = np.abs(np.where(known, pred, 0.0) - truth)
    n = max(int(valid.sum()), 1)
    bad = (~known & valid) | (known & (err > 2.0))
    return {
        "epe_px": float(err[known].mean()) if known.any() else float("nan"),
        "bad2_pct": 100.0 * float(bad.sum()) / n,
        "coverage_pct": 100.0 * float(known.sum()) / n,
    }
