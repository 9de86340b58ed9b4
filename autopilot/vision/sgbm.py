"""OpenCV's semi-global block matching as the classic stereo method.

:func:`sgbm_disparity` returns the disparity of the left image in pixels, the same height
and width, NaN where the matcher found none (occlusions, the left band of width
``max_disparity`` where the right image has no match, textureless areas).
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
    raw = matcher.compute(_grey(left), _grey(right)).astype(np.float32) / 16.0
    return np.where(raw > 0, raw, np.nan).astype(np.float32)
