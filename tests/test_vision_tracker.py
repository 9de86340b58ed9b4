"""The ant-colony tracker on a moving target that is briefly hidden."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.vision.metrics import box_iou_np
from autopilot.vision.tracker import AntColonyTracker
from common.rotation import quat_from_euler
from sim.camera import StereoCamera
from sim.world import named_world

HIDDEN = range(12, 16)


@pytest.fixture(scope="module")
def sequence():
    """30 frames flying sideways past the paper-room target, its face masked in HIDDEN."""
    world = named_world("paper-room")
    cam = StereoCamera(world, seed=1)
    start = world.target_face_center + np.array([-4.0, -4.0, 0.5])
    q = quat_from_euler(0.0, 0.0, np.pi / 4)
    frames = []
    for k in range(30):
        frame = cam.render(start + np.array([0.05 * k, -0.05 * k, 0.02 * k]), q)
        image = frame.left.copy()
        if k in HIDDEN:
            x1, y1, x2, y2 = frame.target_box.astype(int)
            image[y1 - 3 : y2 + 3, x1 - 3 : x2 + 3] = 90
        frames.append((image, frame.target_box))
    return frames


def test_tracks_through_motion_and_a_brief_occlusion(sequence):
    tracker = AntColonyTracker(seed=0)
    tracker.init(*sequence[0])
    states = [tracker.update(image) for image, _ in sequence[1:]]
    truth = [box for _, box in sequence[1:]]
    iou = [box_iou_np(s.box[None], b[None])[0, 0] for s, b in zip(states, truth, strict=True)]
    for k, (s, overlap) in enumerate(zip(states, iou, strict=True), start=1):
        if k in HIDDEN:
            assert not s.visible and s.missed >= 1  # reports the miss, coasts
            assert overlap > 0.3  # the coasting box stays near the target
        elif k > HIDDEN[-1] + 1 or k < HIDDEN[0]:
            assert s.visible, k
            assert overlap > 0.6, (k, overlap)
    # The target moves about 1.4 px a frame across the image: the box follows it.
    first, last = sequence[1][1], sequence[-1][1]
    assert abs((last[0] - first[0]) - (states[-1].box[0] - states[0].box[0])) < 3.0


def test_lost_after_too_many_missed_frames(sequence):
    tracker = AntColonyTracker(seed=0)
    tracker.init(*sequence[0])
    blank = np.full_like(sequence[0][0], 90)
    states = [tracker.update(blank) for _ in range(tracker.config.max_missed + 2)]
    assert not states[0].visible
    assert states[-1].lost and not tracker.active


def test_a_detection_elsewhere_restarts_the_track(sequence):
    """A track on the wrong thing is not carried into the detection's track."""
    tracker = AntColonyTracker(seed=0)
    image = sequence[0][0]
    wrong = np.array([20.0, 20.0, 30.0, 32.0])
    tracker.init(image, wrong)
    for image, _ in sequence[1:4]:
        tracker.update(image)
    tracker.correct(sequence[4][0], sequence[4][1])
    states = [tracker.update(image) for image, _ in sequence[5:10]]
    for s, (_, truth) in zip(states, sequence[5:10], strict=True):
        assert s.visible
        assert box_iou_np(s.box[None], truth[None])[0, 0] > 0.6
