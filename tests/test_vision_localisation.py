"""Target localisation (Eq 43-46): exact on true disparity, within its uncertainty on SGBM."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.vision.localisation import (
    StereoGeometry,
    localise_box,
    point_from_pixel,
    to_body,
    to_ned,
)
from autopilot.vision.sgbm import sgbm_disparity
from autopilot.vision_training.data import sample_pose
from common.rotation import quat_from_euler, quat_to_rotation
from sim.camera import StereoCamera, StereoRig
from sim.world import named_world, random_world


def test_eq_43_to_46_by_hand():
    rig = StereoRig()
    g = StereoGeometry.from_rig(rig)
    # 10 px of disparity: z = f b / Y; x, y from the pixel offsets.
    p = point_from_pixel(g.cu + 20.0, g.cv - 10.0, 10.0, g)
    z = g.fu * 0.15 / 10.0
    assert p == pytest.approx([20.0 * z / g.fu, -10.0 * z / g.fv, z])
    # The camera looks along body x; camera x is body y, camera y is body z.
    body, _ = to_body(
        type("P", (), {"position": np.array([1.0, 2.0, 3.0]), "covariance": np.eye(3)})(), g
    )
    assert body == pytest.approx(rig.left_in_body() + np.array([3.0, 1.0, 2.0]))


def test_true_disparity_gives_the_face_in_every_frame():
    world = named_world("paper-room")
    cam = StereoCamera(world, StereoRig(noise_sigma=0.0))
    g = StereoGeometry.from_rig(cam.rig)
    pos = np.array([1.0, 0.5, -3.0])
    rel = world.target_face_center - pos
    q = quat_from_euler(0.05, np.arctan2(-rel[2], np.hypot(*rel[:2])), np.arctan2(rel[1], rel[0]))
    frame = cam.render(pos, q, noise=False)
    point = localise_box(frame.target_box, frame.disparity, g)
    assert point.position == pytest.approx(frame.target_cam, abs=0.05)
    p_ned, cov = to_ned(point, g, pos, quat_to_rotation(q))
    assert p_ned == pytest.approx(world.target_face_center, abs=0.08)
    assert np.all(np.linalg.eigvalsh(cov) > 0)


def test_sgbm_localisation_error_within_its_stated_uncertainty():
    rng = np.random.default_rng(11)
    rig = StereoRig()
    g = StereoGeometry.from_rig(rig)
    normalised, n = [], 0
    while n < 24:
        world = random_world(rng)
        cam = StereoCamera(world, rig, seed=n)
        pos, q = sample_pose(world, rng, distance=rng.uniform(1.5, 8.0), look_away=0.0)
        frame = cam.render(pos, q)
        if frame.target_box is None or frame.target_visible < 0.7:
            continue
        if frame.target_box[0] < 48:  # the right image cannot show its match
            continue
        n += 1
        point = localise_box(frame.target_box, sgbm_disparity(frame.left, frame.right, 48), g)
        assert point is not None
        err = point.position - frame.target_cam
        normalised.append(np.abs(err) / point.sigma)
    normalised = np.array(normalised)
    # Gaussian 3-sigma covers 99.7 %: allow a few outliers from matching failures.
    assert np.mean(normalised < 3.0) >= 0.9
    assert np.median(normalised[:, 2]) < 2.0
