"""The forward stereo camera pair on the airframe, rendering with ground truth.

Frames:
- camera (OpenCV): x right, y down, z forward along the optical axis; the *left* camera
  is the reference (Eq 43-46 measure in it);
- body (FRD) and local NED as in :mod:`common.rotation`.

The two cameras sit ``baseline_m`` apart along body y (0.15 m, the paper's), centred on
``mount_body_m``, both looking along body x tilted by ``tilt_rad`` (positive up), or,
on a gimbal, turned by its pitch and yaw relative to the body (``render(...,
gimbal_rad=(pitch, yaw))``, ``sim.gimbal``); each frame carries the ``cam_to_body`` it was
rendered with.
Disparity of a point is ``f_u b / z`` (Eq 43), the left image's column minus the right's.

Use::

    camera = StereoCamera(named_world("paper-room"), StereoRig())
    frame = camera.render(position_ned, quaternion)   # StereoFrame
    frame.left, frame.right          # (H, W, 3) uint8 RGB, with sensor noise and blur
    frame.depth, frame.disparity     # (H, W) float32 truth of the left image (m, px)
    frame.target_box                 # [x1, y1, x2, y2] px of the target's face, or None

``StereoRig.rate_hz`` is the frame rate a caller should render at; :meth:`StereoCamera.due`
tells whether a frame is due at a simulated time.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from common.rotation import quat_to_rotation
from sim.gimbal import gimbal_rotation
from sim.render import finish_image, render_views
from sim.world import World

# Camera axes (x right, y down, z forward) expressed in the body frame (FRD).
CAM_TO_BODY = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels; pixel ``(u, v)`` is column ``u``, row ``v``."""

    width: int = 320
    height: int = 240
    fu: float = 277.13
    fv: float = 277.13
    cu: float = 159.5
    cv: float = 119.5

    @classmethod
    def from_fov(cls, width: int = 320, height: int = 240, hfov_deg: float = 60.0):
        """Square pixels, principal point at the image centre, horizontal field of view."""
        f = (width / 2) / np.tan(np.radians(hfov_deg) / 2)
        return cls(width, height, f, f, (width - 1) / 2, (height - 1) / 2)

    def scaled(self, factor: float) -> CameraIntrinsics:
        """The same camera at ``factor`` times the resolution."""
        w, h = round(self.width * factor), round(self.height * factor)
        return CameraIntrinsics(
            w,
            h,
            self.fu * factor,
            self.fv * factor,
            (self.cu + 0.5) * factor - 0.5,
            (self.cv + 0.5) * factor - 0.5,
        )

    def matrix(self) -> np.ndarray:
        return np.array([[self.fu, 0, self.cu], [0, self.fv, self.cv], [0, 0, 1.0]])


@dataclass(frozen=True)
class StereoRig:
    """Stereo pair geometry, rate and sensor imperfections."""

    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics.from_fov)
    baseline_m: float = 0.15
    mount_body_m: tuple[float, float, float] = (0.1, 0.0, 0.0)
    tilt_rad: float = 0.0
    rate_hz: float = 15.0
    noise_sigma: float = 2.0  # grey levels, white and near-Gaussian, per pixel and channel
    exposure_s: float = 0.008  # motion blur from the body rates over this time

    def cam_to_body(self, gimbal_rad: tuple[float, float] | None = None) -> np.ndarray:
        """Rotation taking left/right camera-frame vectors to the body frame; with
        ``gimbal_rad`` (pitch positive up, yaw positive right, rad: the gimbal's angles
        relative to the body, ``sim.gimbal``) those replace the fixed ``tilt_rad``."""
        pitch, yaw = (self.tilt_rad, 0.0) if gimbal_rad is None else gimbal_rad
        return gimbal_rotation(pitch, yaw) @ CAM_TO_BODY

    def left_in_body(self) -> np.ndarray:
        """Centre of the left camera in the body frame, metres."""
        return np.asarray(self.mount_body_m) + np.array([0.0, -self.baseline_m / 2, 0.0])


@dataclass
class StereoFrame:
    """One rendered pair and its ground truth (all of the left camera unless named)."""

    time_s: float
    left: np.ndarray  # (H, W, 3) uint8 RGB
    right: np.ndarray | None  # (H, W, 3) uint8 RGB; None when rendered ``left_only``
    depth: np.ndarray  # (H, W) float32 metres along the optical axis, inf where nothing
    disparity: np.ndarray  # (H, W) float32 px, f_u b / depth (0 where nothing)
    target_box: np.ndarray | None  # [x1, y1, x2, y2] px of the visible face, or None
    target_visible: float  # fraction of the face's projected area seen in the left image
    target_cam: np.ndarray  # face centre in the left camera frame, metres (truth)
    position_ned: np.ndarray  # body position, NED metres
    quaternion: np.ndarray  # body attitude [w x y z], body to NED
    rig: StereoRig
    #: The rotation the pair was rendered with, camera frame to body (the rig's fixed
    #: tilt, or the gimbal's angles of this frame).
    cam_to_body: np.ndarray | None = None


class StereoCamera:
    """Renders a :class:`StereoRig` on a body at a pose in a :class:`World`."""

    def __init__(self, world: World, rig: StereoRig | None = None, seed: int = 0):
        self.world = world
        self.rig = rig or StereoRig()
        self._rng = np.random.default_rng(seed)
        self._last_time: float | None = None

    def due(self, time_s: float) -> bool:
        """True when a frame is due at ``time_s`` (the rig's rate); marks it taken."""
        if self._last_time is not None and time_s - self._last_time < 1.0 / self.rig.rate_hz - 1e-9:
            return False
        self._last_time = time_s
        return True

    def camera_poses(
        self, position_ned: np.ndarray, quaternion: np.ndarray, gimbal_rad=None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Left and right camera centres ``(2, 3)`` NED and their camera-to-NED rotation
        (``gimbal_rad`` as for ``StereoRig.cam_to_body``). The pair turns about its mount
        point: the baseline stays along body y (a small gimbal's lever arms are ignored)."""
        r_nb = quat_to_rotation(np.asarray(quaternion, float))
        left = np.asarray(position_ned, float) + r_nb @ self.rig.left_in_body()
        right = left + r_nb @ np.array([0.0, self.rig.baseline_m, 0.0])
        return np.stack([left, right]), r_nb @ self.rig.cam_to_body(gimbal_rad)

    def render(
        self,
        position_ned: np.ndarray,
        quaternion: np.ndarray,
        time_s: float = 0.0,
        body_rates: np.ndarray | None = None,
        noise: bool = True,
        gimbal_rad: tuple[float, float] | None = None,
        left_only: bool = False,
    ) -> StereoFrame:
        """Render the pair at a body pose; ``body_rates`` (rad/s, FRD) blur the images;
        ``gimbal_rad`` (pitch, yaw relative to the body, rad) points the camera in place
        of the rig's fixed tilt; ``left_only`` renders the left camera alone (the frame's
        ``right`` is None), at half the cost, for a viewer of the left image."""
        k = self.rig.intrinsics
        origins, r_nc = self.camera_poses(position_ned, quaternion, gimbal_rad)
        if left_only:
            origins = origins[:1]
        cam_to_body = self.rig.cam_to_body(gimbal_rad)
        rgb, depth, ids = render_views(
            origins,
            np.stack([r_nc] * len(origins)),
            (k.fu, k.fv, k.cu, k.cv),
            (k.width, k.height),
            self.world.arrays,
            self.world.atlas,
            self.world.light_vector(),
        )
        images = [self._imperfect(rgb[i], body_rates, noise, cam_to_body) for i in range(len(rgb))]
        left_depth = depth[0]
        with np.errstate(divide="ignore"):
            disparity = np.where(
                np.isfinite(left_depth), k.fu * self.rig.baseline_m / left_depth, 0.0
            ).astype(np.float32)
        box, visible = self._target_box(origins[0], r_nc, ids[0])
        target_cam = r_nc.T @ (self.world.target_face_center - origins[0])
        return StereoFrame(
            time_s,
            images[0],
            images[1] if len(images) > 1 else None,
            left_depth,
            disparity,
            box,
            visible,
            target_cam,
            np.asarray(position_ned, float),
            np.asarray(quaternion, float),
            self.rig,
            cam_to_body,
        )

    def project(self, point_ned: np.ndarray, position_ned, quaternion, gimbal_rad=None):
        """Pixel ``(u, v)`` and depth ``z`` of NED points ``(..., 3)`` in the left image."""
        k = self.rig.intrinsics
        origins, r_nc = self.camera_poses(position_ned, quaternion, gimbal_rad)
        p = (np.asarray(point_ned, float) - origins[0]) @ r_nc
        z = p[..., 2]
        return np.stack([k.cu + k.fu * p[..., 0] / z, k.cv + k.fv * p[..., 1] / z, z], axis=-1)

    def _imperfect(self, rgb: np.ndarray, body_rates, noise: bool, cam_to_body) -> np.ndarray:
        k = self.rig.intrinsics
        if body_rates is not None:
            w_cam = cam_to_body.T @ np.asarray(body_rates, float)
            # Image-plane speed of the centre pixel under rotation, px over the exposure.
            du = k.fu * w_cam[1] * self.rig.exposure_s
            dv = -k.fv * w_cam[0] * self.rig.exposure_s
            length = float(np.hypot(du, dv))
            if length > 0.75:
                n = int(np.ceil(length)) | 1
                kernel = np.zeros((n, n), np.float32)
                c = n // 2
                for s in np.linspace(-0.5, 0.5, 2 * n):
                    kernel[round(c + s * dv), round(c + s * du)] += 1.0
                rgb = cv2.filter2D(rgb, -1, kernel / kernel.sum(), borderType=cv2.BORDER_REFLECT)
        sigma = self.rig.noise_sigma if noise else 0.0
        return finish_image(rgb, sigma, int(self._rng.integers(1 << 31)))

    def _target_box(self, origin, r_nc, ids) -> tuple[np.ndarray | None, float]:
        k = self.rig.intrinsics
        corners = (self.world.face_corners() - origin) @ r_nc
        if np.any(corners[:, 2] <= 0.05):
            return None, 0.0
        u = k.cu + k.fu * corners[:, 0] / corners[:, 2]
        v = k.cv + k.fv * corners[:, 1] / corners[:, 2]
        full = np.array([u.min() - 0.5, v.min() - 0.5, u.max() + 0.5, v.max() + 0.5])
        area = (full[2] - full[0]) * (full[3] - full[1])
        seen = ids == 6 * self.world.target_face + 1
        n_seen = int(seen.sum())
        if n_seen == 0 or area <= 0:
            return None, 0.0
        rows = np.flatnonzero(seen.any(axis=1))
        cols = np.flatnonzero(seen.any(axis=0))
        box = np.array([cols[0] - 0.5, rows[0] - 0.5, cols[-1] + 0.5, rows[-1] + 0.5])
        return box, min(1.0, n_seen / area)
