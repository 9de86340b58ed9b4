"""Training and evaluation data rendered by the simulator (no files, no downloads).

:func:`sample_views` draws camera poses in a world that look at, past or away from the
target: distance 1.2-11 m from the face, the face anywhere in (or sometimes out of) the
image, small roll and pitch as a flying airframe has; the stereo set comes closer and
looks away more often, so that near surfaces (large disparities) are not rare.
:func:`render_set` renders ``n`` stereo frames over ``n / views_per_world`` random worlds
(:func:`sim.world.random_world`) from one seed, so a seed names a data set exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.rotation import quat_from_euler
from sim.camera import StereoCamera, StereoRig
from sim.world import World, named_world, random_world

MIN_VISIBLE = 0.4
MIN_BOX_PX = 4.0


@dataclass
class RenderedSet:
    """Stacked frames: images ``(N, H, W, 3)`` uint8, ``boxes (N, 4)`` px, ``valid (N,)``."""

    left: np.ndarray
    right: np.ndarray | None
    disparity: np.ndarray | None
    boxes: np.ndarray
    valid: np.ndarray
    target_depth: np.ndarray  # (N,) z of the face centre in the left camera, m


def sample_pose(
    world: World,
    rng: np.random.Generator,
    distance: float | None = None,
    look_away: float = 0.12,
    distance_range: tuple[float, float] = (1.2, 11.0),
) -> tuple[np.ndarray, np.ndarray]:
    """A body position (NED) and quaternion viewing the target's face (usually)."""
    geom = world.arrays[0][0]
    lo, hi = geom[:3] - geom[3:6] + 0.3, geom[:3] + geom[3:6] - 0.3
    face = world.target_face_center
    d = rng.uniform(*distance_range) if distance is None else distance
    bearing = world.target_yaw + rng.uniform(-1.1, 1.1)
    height = rng.uniform(0.5, min(6.0, -lo[2]))
    pos = np.array([face[0] + d * np.cos(bearing), face[1] + d * np.sin(bearing), -height])
    pos = np.clip(pos, lo, hi)
    rel = face - pos
    yaw = np.arctan2(rel[1], rel[0])
    pitch = np.arctan2(-rel[2], np.hypot(rel[0], rel[1]))
    if rng.random() < look_away:
        yaw += rng.choice([-1, 1]) * rng.uniform(0.7, 2.5)
    else:
        yaw += rng.uniform(-0.45, 0.45)
        pitch += rng.uniform(-0.3, 0.3)
    q = quat_from_euler(rng.uniform(-0.15, 0.15), pitch, yaw)
    return pos, q


def render_set(
    n: int,
    seed: int,
    rig: StereoRig | None = None,
    stereo: bool = False,
    views_per_world: int = 8,
    progress=None,
    distance_range: tuple[float, float] = (1.2, 11.0),
    look_away: float = 0.12,
) -> RenderedSet:
    """``n`` rendered frames from ``seed``; ``stereo`` keeps right images and disparity."""
    rng = np.random.default_rng(seed)
    rig = rig or StereoRig()
    lefts, rights, disps, boxes, valid, depth = [], [], [], [], [], []
    world = None
    camera = None
    for i in range(n):
        if i % views_per_world == 0:
            world = random_world(rng)
            camera = StereoCamera(world, rig, seed=int(rng.integers(1 << 31)))
        pos, q = sample_pose(world, rng, look_away=look_away, distance_range=distance_range)
        rates = rng.normal(0, 0.6, 3) if rng.random() < 0.3 else None
        frame = camera.render(pos, q, body_rates=rates)
        lefts.append(frame.left)
        if stereo:
            rights.append(frame.right)
            disps.append(frame.disparity)
        ok = frame.target_box is not None and frame.target_visible >= MIN_VISIBLE
        box = frame.target_box if ok else np.zeros(4)
        ok = ok and min(box[2] - box[0], box[3] - box[1]) >= MIN_BOX_PX
        boxes.append(box if ok else np.zeros(4))
        valid.append(ok)
        depth.append(frame.target_cam[2])
        if progress is not None:
            progress.update(1)
    return RenderedSet(
        np.stack(lefts),
        np.stack(rights) if stereo else None,
        np.stack(disps) if stereo else None,
        np.array(boxes, np.float32),
        np.array(valid, bool),
        np.array(depth, np.float32),
    )


def paper_room_set(n: int, seed: int, rig: StereoRig | None = None) -> RenderedSet:
    """``n`` left views of ``paper-room`` from 2-9 m, the face in view (detector test set)."""
    rng = np.random.default_rng(seed)
    world = named_world("paper-room")
    camera = StereoCamera(world, rig or StereoRig(), seed=seed)
    lefts, boxes, valid, depth = [], [], [], []
    for _ in range(n):
        pos, q = sample_pose(world, rng, look_away=0.0, distance_range=(2.0, 9.0))
        frame = camera.render(pos, q)
        ok = frame.target_box is not None and frame.target_visible >= MIN_VISIBLE
        lefts.append(frame.left)
        boxes.append(frame.target_box if ok else np.zeros(4))
        valid.append(ok)
        depth.append(frame.target_cam[2])
    return RenderedSet(
        np.stack(lefts), None, None, np.array(boxes, np.float32), np.array(valid), np.array(depth)
    )
