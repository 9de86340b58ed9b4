"""The camera and perception task of a vehicle flying in a simulated world (``--world``).

At ``RATE_HZ`` of simulated time, while someone needs frames, it renders the stereo pair
at the airframe's *true* pose (the camera is a sensor, like the IMU). While the vision
approach is engaged it hands the frame to perception together with the *estimated* pose
and gives the measurement to ``vehicle.approach``. Nothing is rendered while nobody needs
frames, so a vehicle in a world flies as fast as one without until it is asked to
approach, to take a photo or to stream video.

Frames for others (the camera's captures, the video stream): one render per camera period
is shared by perception and every listener.

- ``frame_listeners``: ``Callable[[StereoFrame, OverlayInfo | None], None]``, each called
  with every rendered frame (``sim.camera.StereoFrame``: left/right RGB, depth in m, the
  time and the true pose) and what the approach made of it (``OverlayInfo``: state,
  detector box, tracker box, range; None while no approach runs). A listener must be
  quick (it runs in the simulation's thread); one that raises is counted in
  ``listener_errors`` and the frame goes on to the others.
- Frames render while the approach is engaged, while ``frames_wanted`` (a set of names,
  e.g. ``"video"``) is not empty, or while one of ``frame_demands`` (``Callable[[float],
  bool]``, called with the simulated time, s) says a frame is needed now. A viewer of the
  left image alone (the video stream) puts its demand in ``left_frame_demands``: when
  only such a demand is due, the left camera alone is rendered (the frame's ``right`` is
  None), at half the cost.
- ``last_frame`` is the latest frame rendered (None before the first).

World and vehicle frames: the vehicle's local NED origin is the point on the floor below
the world's ``drone_start``; world NED = vehicle NED + ``offset`` (the start's north and
east, 0 down). The vehicle takes off from the floor, so the paper's start at 5 m is
reached by a takeoff to 5 m.

torch (through perception's detector) is imported here, when the task is built: a
vehicle without ``--world`` never loads it.

With ``log_path`` every frame's measurement and ground truth, and a snapshot of the left
image, depth and boxes every ``SNAPSHOT_EVERY_S``, are written there (``.npz``) at close.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from autopilot.guidance.approach import ApproachState
from autopilot.vehicle.gimbal_control import line_of_sight_pitch

if TYPE_CHECKING:
    from sim.camera import StereoFrame

#: Frame rate of the camera task (Hz of simulated time; must divide the 500 Hz physics).
#: Rendering the pair and tracking take about 20 ms each per frame on one core: at 10 Hz
#: the approach ran at 2x real time, at 5 Hz at 4x, and flew as well.
RATE_HZ = 5.0
#: The camera looks this far below the nose (rad): the paper's start, 5 m up and 7 m
#: from the target, sees the face 24 deg below the horizon, beyond a level camera's
#: 23 deg half field of view; at the stop point the face is then 11 deg above centre.
#: It is the gimbal's neutral pitch (``autopilot.vehicle.gimbal_control``): during an
#: approach the gimbal then follows the face's box towards the image's centre row.
CAMERA_TILT_RAD = -0.2
SNAPSHOT_EVERY_S = 0.5
#: The detector runs on every DETECT_EVERY-th frame, the tracker in between and on misses;
#: while searching on every frame, since only the detector's fixes find a target (the
#: tracker drifts while the camera turns, see autopilot.guidance.approach).
DETECT_EVERY = 2


#: Image size as a fraction of the rig's default 320 x 240.
IMAGE_SCALE = 1.0


def approach_rig(rate_hz: float = RATE_HZ, scale: float = IMAGE_SCALE):
    """The stereo rig flown in approaches: the default rig tilted down by CAMERA_TILT_RAD,
    at ``rate_hz`` and ``scale`` times the default resolution."""
    from sim.camera import CameraIntrinsics, StereoRig

    k = CameraIntrinsics.from_fov().scaled(scale)
    return StereoRig(intrinsics=k, tilt_rad=CAMERA_TILT_RAD, rate_hz=rate_hz)


@dataclass(frozen=True)
class OverlayInfo:
    """What the approach made of one frame: its state (``ApproachState`` name), the
    detector's and the tracker's box in the left image (``[x1, y1, x2, y2]`` px, None
    when that one found nothing this frame) and the range to the target (m, None when
    not localised)."""

    state: str
    detector_box: np.ndarray | None
    tracker_box: np.ndarray | None
    range_m: float | None


#: A frame listener (see the module docstring).
FrameListener = Callable[["StereoFrame", OverlayInfo | None], None]


class VisionTask:
    """Renders, perceives and reports (see the module docstring)."""

    def __init__(
        self,
        vehicle,
        world_name: str,
        seed: int = 0,
        log_path: Path | None = None,
        rate_hz: float = RATE_HZ,
        scale: float = IMAGE_SCALE,
    ):
        import torch

        from autopilot.vision.models import load_detector
        from sim.camera import StereoCamera
        from sim.world import named_world

        # One thread: the detector shares the cores with the simulation (and on a busy
        # machine with everything else); two threads made each run 10-20 times slower.
        torch.set_num_threads(1)
        self.vehicle = vehicle
        self.world = named_world(world_name)
        self.rate_hz = rate_hz
        self.rig = approach_rig(rate_hz, scale)
        self.camera = StereoCamera(self.world, self.rig, seed=seed)
        start = self.world.drone_start
        self.offset = np.array([start[0], start[1], 0.0])
        self._detector = load_detector()
        self._perception = None
        self._engaged = None  # the VisionApproach the perception belongs to
        k = self.rig.intrinsics
        vehicle.approach.attach_camera((k.fu, k.fv, k.cu, k.cv))
        self.log_path = Path(log_path) if log_path is not None else None
        self._rows: list[np.ndarray] = []
        self._snapshots: list[dict] = []
        self._next_snapshot_s = 0.0
        self.frames = 0  # frames perceived
        self.errors = 0  # frames perception failed on (see tick)
        self.last_error = ""
        #: Called with every rendered frame (see the module docstring).
        self.frame_listeners: list[FrameListener] = []
        #: Names of those who need frames now (e.g. "video"); frames render while any.
        self.frames_wanted: set[str] = set()
        #: Asked with the simulated time (s) whether a frame is needed now.
        self.frame_demands: list[Callable[[float], bool]] = []
        self.left_frame_demands: list[Callable[[float], bool]] = []
        self.last_frame: StereoFrame | None = None
        self.rendered = 0  # frames rendered
        self.listener_errors = 0
        self.last_listener_error = ""

    @property
    def target_ned(self) -> np.ndarray:
        """Ground truth target (face centre) in the vehicle's local NED frame, m."""
        return self.world.target_face_center - self.offset

    def _new_perception(self):
        from autopilot.vision.perception import PerceptionConfig, TargetPerception

        config = PerceptionConfig(detect_every=DETECT_EVERY)
        return TargetPerception.from_rig(self.rig, config, detector=self._detector)

    def frames_needed(self) -> bool:
        """Whether a frame is to be rendered now (see the module docstring)."""
        if self.vehicle.approach.approach is not None or self.frames_wanted:
            return True
        now = self.vehicle.time_s
        return any(demand(now) for demand in self.frame_demands)

    def tick(self) -> None:
        stereo = self.frames_needed()
        if not stereo:
            now = self.vehicle.time_s
            if not any(demand(now) for demand in self.left_frame_demands):
                return
        frame = self._render(left_only=not stereo)
        self.rendered += 1
        self.last_frame = frame
        engaged = self.vehicle.approach.approach
        overlay = self._perceive(engaged, frame) if engaged is not None else None
        for listener in list(self.frame_listeners):
            try:
                listener(frame, overlay)
            except Exception as exc:  # a listener fails, never the flight
                self.listener_errors += 1
                self.last_listener_error = f"{type(exc).__name__}: {exc}".splitlines()[0][:200]

    def _render(self, left_only: bool = False) -> StereoFrame:
        """The pair (or the left image alone) at the airframe's true pose now, pointed
        where the gimbal is (the rig's fixed tilt on a vehicle without one)."""
        v = self.vehicle
        state = v.core.state
        truth = state.position[0] + self.offset
        gimbal = None if v.gimbal is None else v.gimbal.camera_angles()
        return self.camera.render(
            truth, state.quaternion[0].copy(), time_s=v.time_s, body_rates=state.rates[0].copy(),
            gimbal_rad=gimbal, left_only=left_only,
        )  # fmt: skip

    def _perceive(self, engaged, frame: StereoFrame) -> OverlayInfo:
        """Perception of ``frame`` for the engaged approach; what it found."""
        v = self.vehicle
        if engaged is not self._engaged:
            # A fresh tracker for every approach; the detector's weights are kept.
            self._perception = self._new_perception()
            self._engaged = engaged
            if v.gimbal is not None:  # every approach starts at the neutral angle
                v.gimbal.follow_line_of_sight(v.gimbal.neutral_pitch_rad)
        every = 1 if engaged.state is ApproachState.SEARCHING else DETECT_EVERY
        if self._perception.config.detect_every != every:
            self._perception.config = replace(self._perception.config, detect_every=every)
        est = v.core.estimate
        try:
            m = self._perception.update(
                frame, position_ned=est.position_ned[0], quaternion=est.quaternion[0]
            )
        except Exception as exc:
            # Seen: a tracked box at the image border leaves SGBM an empty window (cv2.error).
            # The frame counts as one without the target and the tracker starts afresh.
            self.errors += 1
            self.last_error = f"{type(exc).__name__}: {exc}".splitlines()[0][:200]
            self._perception = self._new_perception()
            m = None
        if m is not None:
            v.approach.observe(m)
        if v.gimbal is not None:
            k = self.rig.intrinsics
            pitch = line_of_sight_pitch(m, v.gimbal.gimbal.pitch_rad, k.fv, k.cv)
            if pitch is not None:  # no box: the gimbal holds where it looks
                v.gimbal.follow_line_of_sight(pitch)
        self.frames += 1
        if self.log_path is not None:
            self._log(frame, m, frame.position_ned - self.offset, est.position_ned[0])
        return _overlay(engaged.state.name, m)

    def _log(self, frame, m, truth_ned: np.ndarray, est_ned: np.ndarray) -> None:
        """One row per frame; ``m`` None for a frame perception failed on."""
        nan3, nan4 = np.full(3, np.nan), np.full(4, np.nan)
        box = m.box if m is not None and m.box is not None else nan4
        true_box = frame.target_box if frame.target_box is not None else nan4
        fix = m.position_ned if m is not None and m.position_ned is not None else nan3
        visible = float(m is not None and m.visible)
        self._rows.append(
            np.concatenate([[frame.time_s, visible], fix, truth_ned, est_ned, box, true_box])
        )
        if frame.time_s >= self._next_snapshot_s:
            self._next_snapshot_s = frame.time_s + SNAPSHOT_EVERY_S
            self._snapshots.append(
                {
                    "time_s": frame.time_s,
                    "left": frame.left,
                    "depth": frame.depth.astype(np.float16),
                    "box": box,
                    "true_box": true_box,
                    "range_m": m.range_m if m is not None and m.range_m is not None else np.nan,
                    "source": m.source if m is not None else "error",
                }
            )

    def close(self) -> None:
        """Write the log (if asked for)."""
        if self.log_path is None or not self._rows:
            return
        snaps = self._snapshots
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            self.log_path,
            columns=np.array(LOG_COLUMNS),
            rows=np.stack(self._rows),
            target_ned=self.target_ned,
            snapshot_time_s=np.array([s["time_s"] for s in snaps]),
            snapshot_left=np.stack([s["left"] for s in snaps]),
            snapshot_depth=np.stack([s["depth"] for s in snaps]),
            snapshot_box=np.stack([s["box"] for s in snaps]),
            snapshot_true_box=np.stack([s["true_box"] for s in snaps]),
            snapshot_range_m=np.array([s["range_m"] for s in snaps]),
            snapshot_source=np.array([s["source"] for s in snaps]),
            perception_errors=np.array(self.errors),
            last_error=np.array(self.last_error),
        )


def _overlay(state: str, m) -> OverlayInfo:
    """``OverlayInfo`` of measurement ``m`` (None: perception failed on the frame)."""
    if m is None or m.box is None:
        return OverlayInfo(state, None, None, None)
    box = np.asarray(m.box, float)
    rng = m.range_m if m.range_m is not None and np.isfinite(m.range_m) else None
    return OverlayInfo(
        state,
        box if m.source == "detector" else None,
        box if m.source in ("tracker", "coasting") else None,
        float(rng) if rng is not None else None,
    )


#: Columns of the ``rows`` array in the log: time (s), visible (0/1), the fix (NED m, NaN
#: when none), true vehicle position and estimate (NED m), detected and true box (px).
LOG_COLUMNS = (
    "time_s",
    "visible",
    "fix_n",
    "fix_e",
    "fix_d",
    "true_n",
    "true_e",
    "true_d",
    "est_n",
    "est_e",
    "est_d",
    "box_x1",
    "box_y1",
    "box_x2",
    "box_y2",
    "true_box_x1",
    "true_box_y1",
    "true_box_x2",
    "true_box_y2",
)
