"""RetinaNet-style one-stage face detector with the selective two-step refinement (Eq 38-42).

Architecture (:class:`FaceDetector`): a small plain-convolution backbone with feature maps
at strides 4, 8 and 16, torchvision's :class:`~torchvision.ops.FeaturePyramidNetwork`
over them, and heads shared across levels: classification (one class, the target's face)
and box regression for each anchor. Anchors are ``sizes_px`` wide per level with the
face's aspect (height / width 1.3).

Training losses:

- one step (RetinaNet): focal loss (Eq 38-39) over all non-ignored anchors plus the IoU
  loss (Eq 40) of the decoded boxes of positive anchors, each normalised by the number of
  positives;
- two steps (``two_step=True``, the selective refinement network of Eq 41-42): a second
  classification ``q`` and regression ``t`` act on the anchors refined by the first
  regression ``r``. STC (Eq 41): the second step classifies only the samples ``Gamma``
  that the first step did not reject as easy negatives (``p > 0.01``), on the low
  levels (strides 4 and 8); STR (Eq 42): the second regression runs on the high levels
  (strides 8 and 16). Elsewhere the first step's answer stands.

Boxes are ``[x1, y1, x2, y2]`` in input pixels; images are RGB uint8 ``(H, W, 3)`` of any
size (padded to a multiple of 16 internally). Torch is imported here: vision code only.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812 - the usual torch alias
from torch import nn
from torchvision.ops import FeaturePyramidNetwork, box_iou, nms

from autopilot.vision.losses import focal_loss, iou_loss

STRIDES = (4, 8, 16)
ASPECT = 1.3
BOX_CLAMP = float(np.log(1000.0 / 16))


@dataclass(frozen=True)
class DetectorConfig:
    sizes_px: tuple[tuple[float, ...], ...] = ((7.0, 11.0), (16.0, 24.0), (34.0, 50.0))
    channels: tuple[int, int, int] = (24, 48, 64)
    fpn_channels: int = 32
    two_step: bool = True
    stc_levels: tuple[int, ...] = (0, 1)
    str_levels: tuple[int, ...] = (1, 2)
    positive_iou: float = 0.5
    negative_iou: float = 0.4
    reject_p: float = 0.01
    nu: float = 0.25
    tau: float = 2.0

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> DetectorConfig:
        d = dict(d)
        d["sizes_px"] = tuple(tuple(s) for s in d["sizes_px"])
        for key in ("channels", "stc_levels", "str_levels"):
            d[key] = tuple(d[key])
        return cls(**d)


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
    )


class _Head(nn.Module):
    def __init__(self, channels: int, n_out: int, prior: float | None = None):
        super().__init__()
        self.tower = nn.Sequential(nn.Conv2d(channels, channels, 3, 1, 1), nn.ReLU(inplace=True))
        self.out = nn.Conv2d(channels, n_out, 3, 1, 1)
        nn.init.normal_(self.out.weight, std=0.01)
        nn.init.constant_(self.out.bias, 0.0 if prior is None else -np.log((1 - prior) / prior))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.tower(x))


class FaceDetector(nn.Module):
    """See the module docstring; ``forward`` takes ``(B, 3, H, W)`` floats in [0, 1]."""

    def __init__(self, config: DetectorConfig | None = None):
        super().__init__()
        self.config = c = config or DetectorConfig()
        c1, c2, c3 = c.channels
        self.stem = nn.Sequential(_conv(3, 16, 2), _conv(16, c1, 2), _conv(c1, c1))
        self.down8 = nn.Sequential(_conv(c1, c2, 2), _conv(c2, c2))
        self.down16 = nn.Sequential(_conv(c2, c3, 2), _conv(c3, c3))
        self.fpn = FeaturePyramidNetwork([c1, c2, c3], c.fpn_channels)
        a = len(c.sizes_px[0])
        self.cls1 = _Head(c.fpn_channels, a, prior=0.01)
        self.reg1 = _Head(c.fpn_channels, 4 * a)
        if c.two_step:
            self.cls2 = _Head(c.fpn_channels, a, prior=0.01)
            self.reg2 = _Head(c.fpn_channels, 4 * a)
        self.register_buffer("mean", torch.tensor([0.45, 0.42, 0.40]).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor([0.25, 0.25, 0.25]).view(1, 3, 1, 1))

    def features(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = (x - self.mean) / self.std
        f4 = self.stem(x)
        f8 = self.down8(f4)
        f16 = self.down16(f8)
        return list(self.fpn({"0": f4, "1": f8, "2": f16}).values())

    def forward(self, x: torch.Tensor) -> dict[str, list[torch.Tensor]]:
        """Per level, ``(B, H_l W_l A)`` logits and ``(B, H_l W_l A, 4)`` box deltas."""
        out: dict[str, list[torch.Tensor]] = {"p": [], "r": [], "q": [], "t": []}
        for feat in self.features(x):
            b = feat.shape[0]
            out["p"].append(self.cls1(feat).permute(0, 2, 3, 1).reshape(b, -1))
            out["r"].append(self.reg1(feat).permute(0, 2, 3, 1).reshape(b, -1, 4))
            if self.config.two_step:
                out["q"].append(self.cls2(feat).permute(0, 2, 3, 1).reshape(b, -1))
                out["t"].append(self.reg2(feat).permute(0, 2, 3, 1).reshape(b, -1, 4))
        return out

    def anchors(self, height: int, width: int) -> list[torch.Tensor]:
        """Anchor boxes ``(H_l W_l A, 4)`` px per level for an input of that size."""
        result = []
        for stride, sizes in zip(STRIDES, self.config.sizes_px, strict=True):
            h, w = -(-height // stride), -(-width // stride)
            ys, xs = torch.meshgrid(
                (torch.arange(h) + 0.5) * stride, (torch.arange(w) + 0.5) * stride, indexing="ij"
            )
            centres = torch.stack([xs, ys], -1).reshape(-1, 1, 2)
            half = torch.tensor([[s / 2, s * ASPECT / 2] for s in sizes])
            boxes = torch.cat([centres - half, centres + half], -1)
            result.append(boxes.reshape(-1, 4))
        return result


def decode(anchors: torch.Tensor, deltas: torch.Tensor) -> torch.Tensor:
    """Boxes from anchor-relative deltas ``(dx, dy, log dw, log dh)`` (centre-size form)."""
    wa = anchors[..., 2] - anchors[..., 0]
    ha = anchors[..., 3] - anchors[..., 1]
    xa = anchors[..., 0] + wa / 2
    ya = anchors[..., 1] + ha / 2
    dx, dy = deltas[..., 0] * 0.1, deltas[..., 1] * 0.1
    dw = (deltas[..., 2] * 0.2).clamp(max=BOX_CLAMP)
    dh = (deltas[..., 3] * 0.2).clamp(max=BOX_CLAMP)
    x, y = xa + dx * wa, ya + dy * ha
    w, h = wa * torch.exp(dw), ha * torch.exp(dh)
    return torch.stack([x - w / 2, y - h / 2, x + w / 2, y + h / 2], -1)


def _assign(anchors: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor, c: DetectorConfig):
    """Labels ``(B, N)``: 1 positive, 0 negative, -1 ignored; anchors ``(B, N, 4)``."""
    b, n = anchors.shape[:2]
    labels = torch.zeros(b, n)
    for i in range(b):
        if not valid[i]:
            continue
        iou = box_iou(anchors[i], gt[i : i + 1])[:, 0]
        labels[i][iou >= c.negative_iou] = -1
        labels[i][iou >= c.positive_iou] = 1
        best = int(torch.argmax(iou))
        if iou[best] > 0.2:
            labels[i][best] = 1
    return labels


def _step_losses(logits, deltas, anchors, gt, valid, mask_cls, do_reg, c: DetectorConfig):
    labels = _assign(anchors, gt, valid, c)
    n_pos = (labels == 1).sum().clamp(min=1).float()
    use = (labels >= 0) & mask_cls
    cls = focal_loss(logits, (labels == 1).float(), c.nu, c.tau)
    cls_loss = (cls * use).sum() / n_pos
    if not do_reg.any():
        return cls_loss, torch.zeros(())
    pos = (labels == 1) & do_reg
    boxes = decode(anchors, deltas)
    target = gt[:, None, :].expand_as(boxes)
    reg_loss = iou_loss(boxes[pos], target[pos]).sum() / n_pos
    return cls_loss, reg_loss


def detector_loss(
    model: FaceDetector, out: dict, gt: torch.Tensor, valid: torch.Tensor, size: tuple[int, int]
) -> dict[str, torch.Tensor]:
    """Losses of a batch: ``gt (B, 4)`` px, ``valid (B,)`` bool (a target in the image)."""
    c = model.config
    anchors_l = model.anchors(*size)
    b = gt.shape[0]
    anchors = torch.cat(anchors_l)[None].expand(b, -1, -1)
    level = torch.cat([torch.full((len(a),), i) for i, a in enumerate(anchors_l)])
    p, r = torch.cat(out["p"], 1), torch.cat(out["r"], 1)
    everywhere = torch.ones_like(p, dtype=torch.bool)
    cls1, reg1 = _step_losses(p, r, anchors, gt, valid, everywhere, everywhere, c)
    losses = {"cls1": cls1, "reg1": reg1}
    if c.two_step:
        q, t = torch.cat(out["q"], 1), torch.cat(out["t"], 1)
        refined = decode(anchors, r.detach())
        stc = torch.isin(level, torch.tensor(c.stc_levels))[None].expand_as(p)
        strl = torch.isin(level, torch.tensor(c.str_levels))[None].expand_as(p)
        gamma = stc & (torch.sigmoid(p.detach()) > c.reject_p)
        # STR anchors start from the refined boxes; others from the original anchors.
        start = torch.where(strl[..., None], refined, anchors)
        cls2, reg2 = _step_losses(q, t, start, gt, valid, gamma, strl, c)
        losses |= {"cls2": cls2, "reg2": reg2}
    return losses


@torch.no_grad()
def predict(
    model: FaceDetector,
    images: torch.Tensor,
    score_threshold: float = 0.3,
    nms_iou: float = 0.4,
    max_boxes: int = 10,
) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Per image ``(boxes (K, 4) px, scores (K,))``, best first, after NMS."""
    c = model.config
    _, _, height, width = images.shape
    pad_h, pad_w = (-height) % 16, (-width) % 16
    x = F.pad(images, (0, pad_w, 0, pad_h), mode="replicate") if pad_h or pad_w else images
    out = model(x)
    anchors_l = model.anchors(x.shape[2], x.shape[3])
    anchors = torch.cat(anchors_l)
    level = torch.cat([torch.full((len(a),), i) for i, a in enumerate(anchors_l)])
    p = torch.sigmoid(torch.cat(out["p"], 1))
    r = torch.cat(out["r"], 1)
    boxes = decode(anchors[None], r)
    scores = p
    if c.two_step:
        q = torch.sigmoid(torch.cat(out["q"], 1))
        t = torch.cat(out["t"], 1)
        stc = torch.isin(level, torch.tensor(c.stc_levels))[None]
        strl = torch.isin(level, torch.tensor(c.str_levels))[None]
        scores = torch.where(stc, torch.where(p > c.reject_p, q, torch.zeros_like(q)), p)
        refined = decode(anchors[None], r)
        boxes = torch.where(strl[..., None], decode(refined, t), boxes)
    result = []
    for i in range(images.shape[0]):
        keep = scores[i] >= score_threshold
        bx, sc = boxes[i][keep], scores[i][keep]
        if len(sc) > 200:
            top = torch.topk(sc, 200).indices
            bx, sc = bx[top], sc[top]
        k = nms(bx, sc, nms_iou)[:max_boxes]
        bx = bx[k]
        bx[:, 0::2] = bx[:, 0::2].clamp(0, width)
        bx[:, 1::2] = bx[:, 1::2].clamp(0, height)
        result.append((bx, sc[k]))
    return result


def to_tensor(images: np.ndarray) -> torch.Tensor:
    """RGB uint8 ``(H, W, 3)`` or ``(B, H, W, 3)`` to ``(B, 3, H, W)`` floats in [0, 1]."""
    arr = np.asarray(images)
    if arr.ndim == 3:
        arr = arr[None]
    return torch.from_numpy(np.ascontiguousarray(arr)).permute(0, 3, 1, 2).float() / 255.0
