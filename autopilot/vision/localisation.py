"""Target localisation from a disparity map (Eq 43-46), with an uncertainty.

Camera frame (OpenCV, the left camera): x right, y down, z forward. For a pixel ``(u, v)``
of disparity ``Y`` (px):

- Eq 43-44: ``z = D(u, v) = f_u b / Y(u, v)``
- Eq 45: ``x = (u - c_u) z / f_u``
- Eq 46: ``y = (v - c_v) z / f_v``

:func:`localise_box` applies them to the target's box: the disparity is the median of the
valid disparities in the box's central part (the face, not the background at its edges),
the pixel is the box centre. The uncertainty propagates, to first order, a disparity
standard deviation (the spread of the box's disparities over the square root of their
count, floored by ``min_disparity_sigma_px``) and a pixel standard deviation (a tenth of
the box size, floored at 0.5 px) through Eq 43-46, giving a camera-frame covariance that
:func:`to_body` and :func:`to_ned` rotate with the point.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


class PinholeIntrinsics(Protocol):
    """A camera's focal lengths and principal point, px."""

    @property
    def fu(self) -> float: ...
    @property
    def fv(self) -> float: ...
    @property
    def cu(self) -> float: ...
    @property
    def cv(self) -> float: ...


class StereoRigGeometry(Protocol):
    """What localisation reads of a stereo rig (the simulator's ``StereoRig`` is one)."""

    @property
    def intrinsics(self) -> PinholeIntrinsics: ...
    @property
    def baseline_m(self) -> float: ...
    def cam_to_body(self) -> np.ndarray: ...
    def left_in_body(self) -> np.ndarray: ...


@dataclass(frozen=True)
class StereoGeometry:
    """What localisation needs of the rig: intrinsics (px), baseline (m), mounting."""

    fu: float
    fv: float
    cu: float
    cv: float
    baseline_m: float
    cam_to_body: np.ndarray  # (3, 3) rotation, camera-frame vectors to body FRD
    left_in_body: np.ndarray  # (3,) left camera centre in the body frame, m

    @classmethod
    def from_rig(cls, rig: StereoRigGeometry) -> StereoGeometry:
        """From a stereo rig's intrinsics, baseline and mounting."""
        k = rig.intrinsics
        return cls(k.fu, k.fv, k.cu, k.cv, rig.baseline_m, rig.cam_to_body(), rig.left_in_body())


@dataclass(frozen=True)
class CameraPoint:
    """A point in the left camera frame (m) with its 3x3 covariance (m^2)."""

    position: np.ndarray
    covariance: np.ndarray
    disparity_px: float
    n_pixels: int

    @property
    def sigma(self) -> np.ndarray:
        """Standard deviations along the camera axes, m."""
        return np.sqrt(np.diag(self.covariance))


def point_from_pixel(u: float, v: float, disparity: float, g: StereoGeometry) -> np.ndarray:
    """Eq 43-46: camera-frame ``(x, y, z)`` metres of pixel ``(u, v)`` at ``disparity`` px."""
    z = g.fu * g.baseline_m / disparity
    return np.array([(u - g.cu) * z / g.fu, (v - g.cv) * z / g.fv, z])


def point_covariance(
    u: float, v: float, disparity: float, sigma_uv: float, sigma_d: float, g: StereoGeometry
) -> np.ndarray:
    """First-order covariance of :func:`point_from_pixel` for independent errors in u, v, Y."""
    z = g.fu * g.baseline_m / disparity
    dz_dd = -z / disparity
    jac = np.array(
        [
            [z / g.fu, 0.0, (u - g.cu) / g.fu * dz_dd],
            [0.0, z / g.fv, (v - g.cv) / g.fv * dz_dd],
            [0.0, 0.0, dz_dd],
        ]
    )
    return jac @ np.diag([sigma_uv**2, sigma_uv**2, sigma_d**2]) @ jac.T


def localise_box(
    box: np.ndarray,
    disparity: np.ndarray,
    g: StereoGeometry,
    core_fraction: float = 0.6,
    min_disparity_sigma_px: float = 0.25,
) -> CameraPoint | None:
    """The box's target in the left camera frame, or None without valid disparities.

    Args:
        box: ``[x1, y1, x2, y2]`` pixels of the left image.
        disparity: ``(H, W)`` px of the left image, NaN or <= 0 where unknown.
        core_fraction: width and height share of the box (about its centre) sampled.
    """
    x1, y1, x2, y2 = (float(c) for c in box)
    cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
    hw = max((x2 - x1) * core_fraction / 2, 0.5)
    hh = max((y2 - y1) * core_fraction / 2, 0.5)
    height, width = disparity.shape
    c0, c1 = max(int(np.floor(cx - hw + 0.5)), 0), min(int(np.ceil(cx + hw + 0.5)), width)
    r0, r1 = max(int(np.floor(cy - hh + 0.5)), 0), min(int(np.ceil(cy + hh + 0.5)), height)
    patch = disparity[r0:r1, c0:c1]
    values = patch[np.isfinite(patch) & (patch > 0)]
    if values.size == 0:
        return None
    d = float(np.median(values))
    spread = 1.4826 * float(np.median(np.abs(values - d)))
    sigma_d = max(spread / np.sqrt(values.size) * 2.0, min_disparity_sigma_px)
    sigma_uv = max(0.1 * max(x2 - x1, y2 - y1), 0.5)
    p = point_from_pixel(cx, cy, d, g)
    cov = point_covariance(cx, cy, d, sigma_uv, sigma_d, g)
    return CameraPoint(p, cov, d, int(values.size))


def to_body(point: CameraPoint, g: StereoGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Position (m) and covariance of a camera point in the body frame (FRD)."""
    r = g.cam_to_body
    return r @ point.position + g.left_in_body, r @ point.covariance @ r.T


def to_ned(
    point: CameraPoint, g: StereoGeometry, position_ned: np.ndarray, body_to_ned: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Position (m) and covariance in local NED for a body pose (position, rotation)."""
    p_body, cov_body = to_body(point, g)
    return position_ned + body_to_ned @ p_body, body_to_ned @ cov_body @ body_to_ned.T
