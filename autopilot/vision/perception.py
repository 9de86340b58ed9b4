"""The target-perception pipeline: detector, ant-colony tracker, stereo depth, localisation.

Per stereo frame, :meth:`TargetPerception.update`:

1. runs the detector every ``detect_every`` frames (and on every frame while it has no
   track); a detection above ``min_score`` re-seeds the tracker;
2. between detector runs, and when the detector misses, the ant-colony tracker carries
   the box (:mod:`autopilot.vision.tracker`), coasting through briefly hidden frames;
3. computes disparity only in a window around the box (SGBM by default, or the stereo
   network), widened to the left by ``max_disparity`` so that every pixel of the box can
   find its match;
4. localises the face with Eq 43-46 (:mod:`autopilot.vision.localisation`) in the left
   camera, body and local NED frames with a covariance.

Use (issue 6 flies on this)::

    perception = TargetPerception.from_rig(camera.rig)
    m = perception.update(frame, position_ned=est_pos, quaternion=est_q)
    if m.visible:
        m.position_ned, m.sigma_ned    # target (face centre), NED m, and 1-sigma per axis

``frame`` needs ``left``, ``right`` (RGB uint8) and ``time_s``, and may carry the camera's
``cam_to_body`` of that frame (a gimbal's), which then replaces the rig's; the pose is the
autopilot's own estimate (the frame's true pose is never read). Without a pose the NED
fields are None. Networks load from the shipped weights unless passed in.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from autopilot.vision.localisation import (
    StereoGeometry,
    StereoRigGeometry,
    localise_box,
    to_body,
    to_ned,
)
from autopilot.vision.sgbm import sgbm_disparity
from autopilot.vision.tracker import AntColonyTracker, TrackerConfig


@dataclass(frozen=True)
class PerceptionConfig:
    detect_every: int = 5
    min_score: float = 0.4
    max_detector_misses: int = 6
    depth_method: str = "sgbm"  # or "psmnet"
    max_disparity: int = 48
    roi_margin_px: int = 12
    #: Width and height (m) of what is sought: the front of a head. A box whose size at its
    #: measured depth is off by more than ``size_tolerance`` times is something else (the
    #: detector's false alarms on floor and wall textures are mostly two to five times
    #: too large or too small); None turns the check off.
    target_size_m: tuple[float, float] | None = (0.20, 0.26)
    size_tolerance: float = 1.5


@dataclass(frozen=True)
class TargetMeasurement:
    """What perception says about the target in one frame."""

    time_s: float
    visible: bool  # a box was found this frame (detected or tracked) and localised
    box: np.ndarray | None  # [x1, y1, x2, y2] px, left image (coasting box when hidden)
    source: str  # "detector", "tracker", "coasting" or "none"
    score: float  # detector score or tracker fitness
    disparity_px: float
    position_cam: np.ndarray | None  # face centre, left camera frame (x right, y down, z fwd), m
    covariance_cam: np.ndarray | None  # 3x3, m^2
    position_body: np.ndarray | None  # FRD body frame, m
    position_ned: np.ndarray | None  # local NED, m (needs the pose)
    covariance_ned: np.ndarray | None

    @property
    def sigma_ned(self) -> np.ndarray | None:
        """1-sigma (m) along N, E, D."""
        return None if self.covariance_ned is None else np.sqrt(np.diag(self.covariance_ned))

    @property
    def range_m(self) -> float | None:
        return None if self.position_cam is None else float(np.linalg.norm(self.position_cam))


def _rotation(quaternion: np.ndarray) -> np.ndarray:
    from common.rotation import quat_to_rotation

    return quat_to_rotation(np.asarray(quaternion, float))


class TargetPerception:
    """Detector + tracker + stereo localisation; see the module docstring."""

    def __init__(
        self,
        geometry: StereoGeometry,
        config: PerceptionConfig | None = None,
        detector=None,
        stereo=None,
        tracker: AntColonyTracker | None = None,
    ):
        self.geometry = geometry
        self.config = config or PerceptionConfig()
        if detector is None:
            from autopilot.vision.models import load_detector

            detector = load_detector()
        self.detector = detector
        if stereo is None and self.config.depth_method == "psmnet":
            from autopilot.vision.models import load_stereo

            stereo = load_stereo()
        self.stereo = stereo
        self.tracker = tracker or AntColonyTracker(TrackerConfig())
        self._frame = 0
        self._detector_misses = 0

    @classmethod
    def from_rig(
        cls, rig: StereoRigGeometry, config: PerceptionConfig | None = None, **kwargs
    ) -> TargetPerception:
        """A pipeline for the geometry of ``rig``; ``kwargs`` as for the constructor."""
        return cls(StereoGeometry.from_rig(rig), config, **kwargs)

    def detect(self, image: np.ndarray) -> tuple[np.ndarray, float] | None:
        """Best detector box and score above ``min_score`` in an RGB image, or None."""
        from autopilot.vision.detector import predict, to_tensor

        boxes, scores = predict(self.detector, to_tensor(image), self.config.min_score)[0]
        if len(scores) == 0:
            return None
        return boxes[0].numpy().astype(float), float(scores[0])

    def disparity_window(self, left, right, box) -> tuple[np.ndarray, tuple[int, int]]:
        """Disparity (px, NaN unknown) of a window round ``box`` and the window's corner."""
        c = self.config
        h, w = left.shape[:2]
        m = c.roi_margin_px
        x0 = max(int(box[0]) - m - c.max_disparity, 0)
        x1 = min(int(np.ceil(box[2])) + m, w)
        y0 = max(int(box[1]) - m, 0)
        y1 = min(int(np.ceil(box[3])) + m, h)
        if self.stereo is not None and c.depth_method == "psmnet":
            from autopilot.vision.stereo_net import predict_disparity

            disp = predict_disparity(
                self.stereo, left[y0:y1, x0:x1], right[y0:y1, x0:x1], c.max_disparity
            )
        else:
            disp = sgbm_disparity(left[y0:y1, x0:x1], right[y0:y1, x0:x1], c.max_disparity)
        return disp, (x0, y0)

    def _detect_if_due(self, image: np.ndarray) -> tuple[bool, tuple[np.ndarray, float] | None]:
        """(whether the detector ran this frame, its best box and score or None)."""
        run_detector = not self.tracker.active or self._frame % self.config.detect_every == 0
        self._frame += 1
        return run_detector, self.detect(image) if run_detector else None

    def _detector_missed(self) -> None:
        self._detector_misses += 1
        if self._detector_misses > self.config.max_detector_misses:
            self.tracker.reset()

    def _track(self, image: np.ndarray) -> tuple[np.ndarray | None, str, float, bool]:
        if not self.tracker.active:
            return None, "none", 0.0, False
        state = self.tracker.update(image)
        if state.box is None:
            return None, "none", 0.0, False
        return state.box, "tracker" if state.visible else "coasting", state.fitness, state.visible

    def plausible_size(self, box: np.ndarray, depth_m: float, image_shape) -> bool:
        """Whether ``box`` (px) at ``depth_m`` (m, along the optical axis) has the size of
        the target; a box cut by the image border is only checked for being too large."""
        c = self.config
        if c.target_size_m is None or not np.isfinite(depth_m) or depth_m <= 0:
            return True
        size = np.array(
            [(box[2] - box[0]) / self.geometry.fu, (box[3] - box[1]) / self.geometry.fv]
        )
        ratio = size * depth_m / np.asarray(c.target_size_m, float)
        h, w = image_shape[:2]
        inside = box[0] > 1 and box[1] > 1 and box[2] < w - 1 and box[3] < h - 1
        too_small = inside and bool(np.any(ratio < 1.0 / c.size_tolerance))
        return not too_small and bool(np.all(ratio <= c.size_tolerance))

    def update(
        self,
        frame,
        position_ned: np.ndarray | None = None,
        quaternion: np.ndarray | None = None,
    ) -> TargetMeasurement:
        """One stereo frame in, the target measurement out (see the module docstring).

        A detection re-seeds the tracker unless its depth shows it has the wrong size
        (``plausible_size``); such a detection counts as a miss and the tracker, if it
        has a track, carries the box this frame.
        """
        pose = (position_ned, quaternion)
        ran, found = self._detect_if_due(frame.left)
        if found is not None:
            m = self._measure(frame, found[0], "detector", found[1], pose)
            if m is not None:
                self._detector_misses = 0
                self.tracker.correct(frame.left, found[0])
                return m
        if ran:
            self._detector_missed()
        box, source, score, seen = self._track(frame.left)
        if box is not None and seen:
            m = self._measure(frame, box, source, score, pose)
            if m is not None:
                return m
        return TargetMeasurement(
            frame.time_s, False, box, source, score, float("nan"), None, None, None, None, None
        )

    def geometry_of(self, frame) -> StereoGeometry:
        """The rig's geometry as it was for ``frame``: a frame that carries its
        ``cam_to_body`` (a camera on a gimbal) is localised with that orientation."""
        cam_to_body = getattr(frame, "cam_to_body", None)
        if cam_to_body is None:
            return self.geometry
        return replace(self.geometry, cam_to_body=np.asarray(cam_to_body, float))

    def _measure(self, frame, box, source: str, score: float, pose) -> TargetMeasurement | None:
        """The localised target for ``box``; None when it has no depth or the wrong size.
        A detector box without depth still counts (empty measurement) so the tracker is
        re-seeded on it."""
        h, w = frame.left.shape[:2]
        if not (np.all(np.isfinite(box)) and box[2] > box[0] and box[3] > box[1]):
            return None
        if box[2] <= 0 or box[3] <= 0 or box[0] >= w or box[1] >= h:
            return None  # the coasting box has left the image
        disp, (x0, y0) = self.disparity_window(frame.left, frame.right, box)
        g = self.geometry_of(frame)
        # Eq 45-46 in window pixels: the principal point moves with the window.
        window = StereoGeometry(
            g.fu, g.fv, g.cu - x0, g.cv - y0, g.baseline_m, g.cam_to_body, g.left_in_body
        )
        point = localise_box(np.asarray(box, float) - [x0, y0, x0, y0], disp, window)
        if point is None:
            if source != "detector":
                return None
            return TargetMeasurement(
                frame.time_s, False, box, source, score, float("nan"), None, None, None, None, None
            )
        if not self.plausible_size(box, float(point.position[2]), frame.left.shape):
            return None
        p_body, _ = to_body(point, g)
        p_ned = cov_ned = None
        position_ned, quaternion = pose
        if position_ned is not None and quaternion is not None:
            position = np.asarray(position_ned, float)
            p_ned, cov_ned = to_ned(point, g, position, _rotation(quaternion))
        return TargetMeasurement(
            frame.time_s,
            True,
            box,
            source,
            score,
            point.disparity_px,
            point.position,
            point.covariance,
            p_body,
            p_ned,
            cov_ned,
        )
