"""Detection losses of Sec. VII: focal loss (Eq 38-39) and IoU loss (Eq 40).

- Eq 38-39: ``FL(p_t) = -nu_t (1 - p_t)^tau log(p_t)`` with ``p_t = p`` for the positive
  class and ``1 - p`` otherwise; ``nu_t`` is ``nu`` for positives and ``1 - nu`` for
  negatives (the balanced form of Lin et al.), ``tau`` the focusing parameter. It is
  :func:`torchvision.ops.sigmoid_focal_loss` with ``alpha = nu``, ``gamma = tau``.
- Eq 40: ``L_IoU = -ln(Intersection(B_p, B_gt) / Union(B_p, B_gt))`` for boxes
  ``[x1, y1, x2, y2]`` (UnitBox), one predicted box against its own ground truth.

Torch is imported here, so only vision code imports this module.
"""

from __future__ import annotations

import torch
from torchvision.ops import sigmoid_focal_loss


def focal_loss(
    logits: torch.Tensor, targets: torch.Tensor, nu: float = 0.25, tau: float = 2.0
) -> torch.Tensor:
    """Element-wise Eq 38 for logits of ``p`` and targets in {0, 1} (same shape)."""
    return sigmoid_focal_loss(logits, targets, alpha=nu, gamma=tau, reduction="none")


def paired_iou(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """IoU of each box of ``pred (..., 4)`` with the box at the same index of ``target``."""
    x1 = torch.maximum(pred[..., 0], target[..., 0])
    y1 = torch.maximum(pred[..., 1], target[..., 1])
    x2 = torch.minimum(pred[..., 2], target[..., 2])
    y2 = torch.minimum(pred[..., 3], target[..., 3])
    inter = (x2 - x1).clamp(min=0) * (y2 - y1).clamp(min=0)
    area_p = (pred[..., 2] - pred[..., 0]).clamp(min=0) * (pred[..., 3] - pred[..., 1]).clamp(min=0)
    area_t = (target[..., 2] - target[..., 0]) * (target[..., 3] - target[..., 1])
    return inter / (area_p + area_t - inter).clamp(min=1e-9)


def iou_loss(pred: torch.Tensor, target: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """Element-wise Eq 40, ``-ln IoU``; IoU floored at ``eps`` so disjoint boxes stay finite."""
    return -torch.log(paired_iou(pred, target).clamp(min=eps))
