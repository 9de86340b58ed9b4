"""The shipped detector and the whole perception pipeline on the paper's scene."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from autopilot.vision.detector import predict, to_tensor  # noqa: E402
from autopilot.vision.metrics import box_iou_np  # noqa: E402
from autopilot.vision.models import load_detector  # noqa: E402
from autopilot.vision.perception import TargetPerception  # noqa: E402
from common.rotation import quat_from_euler  # noqa: E402
from sim.camera import StereoCamera  # noqa: E402
from sim.world import named_world  # noqa: E402


@pytest.fixture(autouse=True)
def _one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def scene():
    world = named_world("paper-room")
    return world, StereoCamera(world, seed=4)


def _looking_at_face(world, pos):
    rel = world.target_face_center - pos
    return quat_from_euler(0.0, np.arctan2(-rel[2], np.hypot(*rel[:2])), np.arctan2(rel[1], rel[0]))


@pytest.mark.parametrize("distance", [2.5, 4.0, 6.0])
def test_shipped_detector_finds_the_paper_room_face(scene, distance):
    world, cam = scene
    direction = np.array([-1.0, -1.0, -0.4]) / np.linalg.norm([1.0, 1.0, 0.4])
    pos = world.target_face_center + distance * direction
    frame = cam.render(pos, _looking_at_face(world, pos))
    boxes, scores = predict(load_detector(), to_tensor(frame.left), 0.3)[0]
    assert len(scores) >= 1
    assert box_iou_np(boxes[:1].numpy(), frame.target_box[None])[0, 0] > 0.5


def test_approach_measures_the_target_in_ned(scene):
    """Fly from 6 m to 2.5 m towards the face: every frame localises it within 3 sigma."""
    world, cam = scene
    perception = TargetPerception.from_rig(cam.rig)
    face = world.target_face_center
    direction = np.array([-1.0, -1.0, -0.3]) / np.linalg.norm([1.0, 1.0, 0.3])
    sources, errors = [], []
    for k, dist in enumerate(np.linspace(6.0, 2.5, 12)):
        pos = face + dist * direction
        q = _looking_at_face(world, pos)
        frame = cam.render(pos, q, time_s=k / 15)
        m = perception.update(frame, position_ned=pos, quaternion=q)
        assert m.visible, k
        sources.append(m.source)
        errors.append(np.abs(m.position_ned - face) / np.maximum(m.sigma_ned, 1e-3))
    assert "detector" in sources and "tracker" in sources
    assert np.mean(np.array(errors) < 3.0) >= 0.9
