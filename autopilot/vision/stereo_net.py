"""A small PSMNet-style stereo network: SPP features, cost volume, 3-D aggregation, soft-argmin.

Following Chang and Chen's PSMNet (cited in Sec. VII), scaled down for a CPU:

1. Shared feature extractor at 1/4 resolution: strided convolutions, residual blocks with
   dilated convolutions, then spatial pyramid pooling (average pools over 1/2, 1/4 and
   1/8 of the feature map, each reduced by a 1x1 convolution and upsampled) fused with
   the dilated features.
2. Cost volume ``(B, D/4, 2C + G, H/4, W/4)``: left features beside right features
   shifted by each disparity (PSMNet's concatenation), plus their group-wise
   correlation in ``G`` groups (as in GwcNet): without it the concatenation volume
   needs far longer training than a CPU affords before it learns to match.
3. 3-D convolutional aggregation (3x3x3 blocks, see
   :class:`Conv3dAs2d`) to one matching cost per disparity.
4. Soft-argmin at 1/4 resolution, ``d = 4 sum_k k softmax(-cost)_k`` over the feature
   shifts ``k``, and the disparity map upsampled bilinearly to the input size (PSMNet
   upsamples the cost volume to full resolution, which is too costly for this CPU).

Input: RGB uint8 pairs, rectified, any size (padded to a multiple of 16); output: the
left image's disparity in pixels. ``max_disparity`` can differ at inference from the one
trained with (the 3-D convolutions slide along disparity). Torch: vision code only.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812 - the usual torch alias
from torch import nn


@dataclass(frozen=True)
class StereoConfig:
    max_disparity: int = 48
    channels: int = 16
    feature_channels: int = 8
    correlation_groups: int = 4
    volume_channels: int = 8

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> StereoConfig:
        return cls(**d)


def _bn_conv(cin, cout, stride=1, dilation=1):
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride, dilation, dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class _Residual2d(nn.Module):
    def __init__(self, c: int, dilation: int):
        super().__init__()
        self.a = _bn_conv(c, c, dilation=dilation)
        self.b = nn.Sequential(
            nn.Conv2d(c, c, 3, 1, dilation, dilation, bias=False), nn.BatchNorm2d(c)
        )

    def forward(self, x):
        return F.relu(x + self.b(self.a(x)))


class Conv3dAs2d(nn.Module):
    """A 3x3x3 convolution over a volume laid out ``(B, D, C, H, W)``.

    The three disparity neighbours are stacked as channels and one 3x3 ``Conv2d`` runs
    over ``B * D`` images: the same operation as ``Conv3d``, which PyTorch's CPU backend
    runs many times slower at these channel counts.
    """

    def __init__(self, cin: int, cout: int, relu: bool = True):
        super().__init__()
        self.conv = nn.Conv2d(3 * cin, cout, 3, 1, 1, bias=not relu)
        self.bn = nn.BatchNorm2d(cout) if relu else None

    def forward(self, x):
        b, d, c, h, w = x.shape
        padded = F.pad(x, (0, 0, 0, 0, 0, 0, 1, 1))
        stacked = torch.cat([padded[:, :-2], padded[:, 1:-1], padded[:, 2:]], dim=2)
        y = self.conv(stacked.reshape(b * d, 3 * c, h, w))
        if self.bn is not None:
            y = F.relu(self.bn(y))
        return y.reshape(b, d, -1, h, w)


class SppFeatures(nn.Module):
    """Features ``(B, feature_channels, H/4, W/4)`` with spatial pyramid pooling."""

    def __init__(self, c: StereoConfig):
        super().__init__()
        ch = c.channels
        # Full- and half-resolution layers before 1/4: matching needs the fine texture.
        self.stem = nn.Sequential(
            _bn_conv(3, ch), _bn_conv(ch, ch, 2), _bn_conv(ch, ch), _bn_conv(ch, ch, 2)
        )
        self.dilated = nn.Sequential(_Residual2d(ch, 1), _Residual2d(ch, 2), _Residual2d(ch, 4))
        self.branches = nn.ModuleList(
            [nn.Sequential(nn.Conv2d(ch, ch // 2, 1, bias=False), nn.ReLU()) for _ in range(3)]
        )
        self.fuse = nn.Sequential(
            _bn_conv(ch + 3 * (ch // 2), ch), nn.Conv2d(ch, c.feature_channels, 1, bias=False)
        )

    def forward(self, x):
        f = self.dilated(self.stem(x))
        h, w = f.shape[2:]
        pooled = []
        for k, branch in zip((2, 4, 8), self.branches, strict=True):
            size = (max(h // k, 1), max(w // k, 1))
            p = branch(F.adaptive_avg_pool2d(f, size))
            pooled.append(F.interpolate(p, (h, w), mode="bilinear", align_corners=False))
        return self.fuse(torch.cat([f, *pooled], 1))


class StereoNet(nn.Module):
    """See the module docstring; ``forward(left, right)`` on ``(B, 3, H, W)`` in [0, 1]."""

    def __init__(self, config: StereoConfig | None = None):
        super().__init__()
        self.config = c = config or StereoConfig()
        self.features = SppFeatures(c)
        v = c.volume_channels
        self.aggregate = nn.Sequential(
            Conv3dAs2d(2 * c.feature_channels + c.correlation_groups, v),
            Conv3dAs2d(v, v),
            Conv3dAs2d(v, v),
        )
        self.cost = Conv3dAs2d(v, 1, relu=False)
        self.register_buffer("mean", torch.tensor([0.45, 0.42, 0.40]).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor([0.25, 0.25, 0.25]).view(1, 3, 1, 1))

    def forward(self, left, right, max_disparity: int | None = None):
        d_full = int(max_disparity or self.config.max_disparity)
        d4 = -(-d_full // 4)
        fl = self.features((left - self.mean) / self.std)
        fr = self.features((right - self.mean) / self.std)
        b, c, h, w = fl.shape
        g = self.config.correlation_groups
        volume = fl.new_zeros(b, d4, 2 * c + g, h, w)
        for d in range(d4):
            left_d, right_d = fl[:, :, :, d:], fr[:, :, :, : w - d]
            volume[:, d, :c, :, d:] = left_d
            volume[:, d, c : 2 * c, :, d:] = right_d
            corr = (left_d * right_d).reshape(b, g, c // g, h, w - d).mean(2)
            volume[:, d, 2 * c :, :, d:] = corr
        cost = self.cost(self.aggregate(volume))[:, :, 0]
        prob = F.softmax(-cost, dim=1)
        # Feature shift k is a disparity of 4k input pixels.
        disp = 4.0 * torch.arange(d4, dtype=prob.dtype, device=prob.device).view(1, -1, 1, 1)
        quarter = (prob * disp).sum(1, keepdim=True)
        full = F.interpolate(quarter, left.shape[2:], mode="bilinear", align_corners=False)
        return full[:, 0]


@torch.no_grad()
def predict_disparity(
    model: StereoNet, left: np.ndarray, right: np.ndarray, max_disparity: int | None = None
) -> np.ndarray:
    """Disparity (px, float32) of RGB uint8 ``left``; NaN in the band with no right match."""
    model.eval()
    h, w = left.shape[:2]
    pad_h, pad_w = (-h) % 16, (-w) % 16

    def prep(img):
        img = img if img.ndim == 3 else np.repeat(img[:, :, None], 3, 2)
        t = torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1)[None].float() / 255
        return F.pad(t, (0, pad_w, 0, pad_h), mode="replicate") if pad_h or pad_w else t

    d = model(prep(left), prep(right), max_disparity)[0, :h, :w].numpy().astype(np.float32)
    dmax = int(max_disparity or model.config.max_disparity)
    # Where the column is smaller than the disparity the point is outside the right image.
    cols = np.arange(w)[None, :]
    d[cols < np.minimum(d, dmax) - 0.5] = np.nan
    return d
