"""Rendering geometry: projections, depth and disparity of the stereo camera (Eq 43-46)."""

from __future__ import annotations

import numpy as np
import pytest

from common.rotation import quat_from_euler, quat_to_rotation
from sim.camera import CameraIntrinsics, StereoCamera, StereoRig
from sim.render import render_views
from sim.world import FACE_HEIGHT_M, named_world, random_world


@pytest.fixture(scope="module")
def camera() -> StereoCamera:
    return StereoCamera(named_world("empty-room"), StereoRig(noise_sigma=0.0))


def _pose_facing(world, distance: float, height_offset: float = 0.0):
    face = world.target_face_center
    yaw = world.target_yaw + np.pi
    back = -distance * np.array([np.cos(yaw), np.sin(yaw), 0.0])
    return face + back + np.array([0.0, 0.0, height_offset]), quat_from_euler(0.0, 0.0, yaw)


def test_paper_room_layout():
    world = named_world("paper-room")
    assert world.target_feet == (5.0, 5.0, 0.0)
    assert world.drone_start == (0.0, 0.0, -5.0)
    assert world.target_face_center[2] == pytest.approx(-FACE_HEIGHT_M)
    # The face looks at the drone's start.
    to_start = np.array(world.drone_start[:2]) - np.array(world.target_feet[:2])
    heading = np.array([np.cos(world.target_yaw), np.sin(world.target_yaw)])
    assert heading @ to_start / np.linalg.norm(to_start) == pytest.approx(1.0)


def test_face_centre_projects_where_eq_45_46_say(camera):
    world = camera.world
    pos, q = _pose_facing(world, 4.0, height_offset=-0.3)
    frame = camera.render(pos, q, noise=False)
    x, y, z = frame.target_cam
    k = camera.rig.intrinsics
    u, v = k.cu + k.fu * x / z, k.cv + k.fv * y / z  # Eq 45-46 solved for (u, v)
    assert camera.project(world.target_face_center, pos, q) == pytest.approx([u, v, z])
    ui, vi = round(u), round(v)
    # The pixel shows the face, at the depth of Eq 44 and the disparity of Eq 43.
    assert frame.depth[vi, ui] == pytest.approx(z, abs=0.01)
    assert frame.disparity[vi, ui] == pytest.approx(k.fu * camera.rig.baseline_m / z, rel=3e-3)
    box = frame.target_box
    assert box[0] < u < box[2] and box[1] < v < box[3]
    assert frame.target_visible > 0.8  # pixel count over projected area, unoccluded


def test_right_view_is_shifted_by_the_disparity(camera):
    world = camera.world
    pos, q = _pose_facing(world, 3.0)
    k = camera.rig.intrinsics
    origins, r_nc = camera.camera_poses(pos, q)
    _, depth, ids = render_views(
        origins,
        np.stack([r_nc, r_nc]),
        (k.fu, k.fv, k.cu, k.cv),
        (k.width, k.height),
        world.arrays,
        world.atlas,
        world.light_vector(),
    )
    face_id = 6 * world.target_face + 1
    z = float(depth[0][ids[0] == face_id].mean())
    disparity = k.fu * camera.rig.baseline_m / z
    corners = camera.project(world.face_corners(), pos, q)
    for i, offset in ((0, 0.0), (1, disparity)):
        cols = np.flatnonzero((ids[i] == face_id).any(axis=0))
        # Pixel centres inside the projected face, the right view shifted by Eq 43.
        expected = (np.ceil(corners[:, 0].min() - offset), np.floor(corners[:, 0].max() - offset))
        assert cols[0] == pytest.approx(expected[0], abs=1)
        assert cols[-1] == pytest.approx(expected[1], abs=1)


def test_attitude_moves_the_image():
    world = named_world("paper-room")
    cam = StereoCamera(world, StereoRig(noise_sigma=0.0))
    pos, q = _pose_facing(world, 4.0)
    level = cam.render(pos, q, noise=False)
    yaw = world.target_yaw + np.pi
    pitched = cam.render(pos, quat_from_euler(0.0, 0.1, yaw), noise=False)
    # Pitching up 0.1 rad moves the target down by about f tan(0.1) pixels.
    dv = (
        pitched.target_box[1] + pitched.target_box[3] - level.target_box[1] - level.target_box[3]
    ) / 2
    assert dv == pytest.approx(cam.rig.intrinsics.fv * np.tan(0.1), rel=0.1)
    # Noise and blur change the pixels but not the ground truth.
    noisy = cam.render(pos, q, body_rates=np.array([0.0, 0.0, 3.0]))
    assert np.abs(noisy.left.astype(int) - level.left.astype(int)).mean() > 1.0
    assert np.array_equal(noisy.depth, level.depth)


def test_configurable_intrinsics_and_random_worlds():
    k = CameraIntrinsics.from_fov(160, 120, 70.0)
    rng = np.random.default_rng(3)
    world = random_world(rng)
    cam = StereoCamera(world, StereoRig(intrinsics=k))
    frame = cam.render(np.array([0.0, 0.0, -1.5]), quat_from_euler(0.0, 0.0, 0.0))
    assert frame.left.shape == (120, 160, 3) and frame.left.dtype == np.uint8
    assert frame.depth.shape == (120, 160)
    assert np.isfinite(frame.depth).all()  # inside a closed room every ray hits
    r = quat_to_rotation(quat_from_euler(0.0, 0.0, 0.0))
    assert np.allclose(r, np.eye(3))
    assert len({random_world(np.random.default_rng(s)).boxes for s in range(3)}) == 3


def test_the_left_camera_alone_renders_the_pairs_left_image(camera):
    pose = (np.array([0.0, 0.0, -1.5]), quat_from_euler(0.0, 0.0, 0.3))
    pair = camera.render(*pose, noise=False)
    left = camera.render(*pose, noise=False, left_only=True)
    assert left.right is None and pair.right is not None
    np.testing.assert_array_equal(left.left, pair.left)
    np.testing.assert_array_equal(left.depth, pair.depth)
    pose_face = _pose_facing(camera.world, 3.0)  # the face in view: the same box
    box_left = camera.render(*pose_face, noise=False, left_only=True).target_box
    np.testing.assert_array_equal(box_left, camera.render(*pose_face, noise=False).target_box)
