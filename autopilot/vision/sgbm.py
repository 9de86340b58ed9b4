"""OpenCV's semi-global block matching as the classic stereo method.

:func:`sgbm_disparity` returns the disparity of the left image in pixels, the same height
and width, NaN where the matcher found none (occlusions, pixels whose match would lie
left of the right image, textureless areas). Images of any size are accepted: small ones
are padded with replicated borders.
"""

from __future__ import annotations

import cv2
import numpy as np


def _grey(image: np.ndarray) -> np.ndarray:
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    return image


def sgbm_disparity(
    left: np.ndarray, right: np.ndarray, max_disparity: int = 64, block_size: int = 5
) -> np.ndarray:
    """Disparity (px, float32, NaN where unknown) of rectified RGB or grey uint8 images."""
    n_disp = max(16, int(np.ceil(max_disparity / 16)) * 16)
    matcher = cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=n_disp,
        blockSize=block_size,
        # Light smoothness penalties: OpenCV's usual 8/32 erase a face a dozen pixels wide
        # in front of a textured wall.
        P1=2 * 3 * block_size**2,
        P2=8 * 3 * block_size**2,
        disp12MaxDiff=1,
        uniquenessRatio=5,
        speckleWindowSize=0,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )
    grey_l, grey_r = _grey(left), _grey(right)
    height, width = grey_l.shape
    # SGBM needs numDisparities + blockSize columns and blockSize rows: pad smaller images
    # (replicated borders) and cut the answer back.
    pad_x = n_disp + block_size if width < n_disp + block_size else 0
    pad_y = max(block_size - height, 0)
    if pad_x or pad_y:
        grey_l = cv2.copyMakeBorder(grey_l, 0, pad_y, pad_x, 0, cv2.BORDER_REPLICATE)
        grey_r = cv2.copyMakeBorder(grey_r, 0, pad_y, pad_x, 0, cv2.BORDER_REPLICATE)
    raw = matcher.compute(grey_l, grey_r).astype(np.float32)[:height, pad_x:] / 16.0
    disp = np.where(raw > 0, raw, np.nan).astype(np.float32)
    # A match left of the right image's first column is no match.
    disp[np.arange(width)[None, :] < np.nan_to_num(disp, nan=0.0) - 0.5] = np.nan
    return disp
