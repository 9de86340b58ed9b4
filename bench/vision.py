"""Perception benchmarks: milliseconds per frame of each stage, measured in one run.

Frames are rendered in ``paper-room`` from 4 m in front of the target (320x240 unless
``--size`` says otherwise); each figure is the median over ``--repeat`` calls after one
warm-up call. Torch runs on ``--threads`` threads (1 by default: on a busy 2-core machine
two threads made the detector 5-10 times slower, not faster).
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _median_ms(fn, repeat: int) -> float:
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def approach(jitter_rad: float, n_frames: int = 60, seed: int = 0) -> dict:
    """The paper's approach in paper-room: [0 0 -5] m straight to 2 m from the face.

    The camera looks at the face, with ``jitter_rad`` of random roll, pitch and yaw added
    to every frame; 10 frames per simulated second; the true pose is passed to
    perception as its estimate.
    """
    from autopilot.vision.perception import TargetPerception
    from common.rotation import quat_from_euler
    from sim.camera import StereoCamera
    from sim.world import named_world

    world = named_world("paper-room")
    camera = StereoCamera(world, seed=3)
    perception = TargetPerception.from_rig(camera.rig)
    rng = np.random.default_rng(seed)
    face, start = world.target_face_center, np.array(world.drone_start)
    goal = face + 2.0 * (start - face) / np.linalg.norm(start - face)
    errors, sources = [], {"detector": 0, "tracker": 0}
    for k in range(n_frames):
        pos = start + (goal - start) * k / (n_frames - 1)
        rel = face - pos
        attitude = np.array(
            [0.0, np.arctan2(-rel[2], np.hypot(*rel[:2])), np.arctan2(rel[1], rel[0])]
        )
        q = quat_from_euler(*(attitude + rng.normal(0.0, jitter_rad, 3)))
        frame = camera.render(pos, q, time_s=k / 10, body_rates=rng.normal(0.0, 0.3, 3))
        m = perception.update(frame, position_ned=pos, quaternion=q)
        if m.visible:
            sources[m.source] += 1
            errors.append(float(np.linalg.norm(m.position_ned - face)))
    return {
        "measured": len(errors),
        **sources,
        "median_m": float(np.median(errors)) if errors else float("nan"),
        "max_m": float(np.max(errors)) if errors else float("nan"),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m bench.vision", description=__doc__)
    parser.add_argument("--repeat", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--size", type=int, nargs=2, default=(320, 240), metavar=("W", "H"))
    args = parser.parse_args(argv)

    import torch

    from autopilot.vision.detector import predict, to_tensor
    from autopilot.vision.localisation import StereoGeometry, localise_box
    from autopilot.vision.models import load_detector, load_stereo
    from autopilot.vision.perception import PerceptionConfig, TargetPerception
    from autopilot.vision.sgbm import sgbm_disparity
    from autopilot.vision.stereo_net import predict_disparity
    from autopilot.vision.tracker import AntColonyTracker
    from common.rotation import quat_from_euler
    from sim.camera import CameraIntrinsics, StereoCamera, StereoRig
    from sim.world import named_world

    torch.set_num_threads(args.threads)
    world = named_world("paper-room")
    rig = StereoRig(intrinsics=CameraIntrinsics.from_fov(*args.size))
    camera = StereoCamera(world, rig)
    yaw = world.target_yaw + np.pi
    pos = world.target_face_center - 4.0 * np.array([np.cos(yaw), np.sin(yaw), 0.0])
    q = quat_from_euler(0.0, 0.0, yaw)
    frame = camera.render(pos, q)
    detector, stereo = load_detector(), load_stereo()
    tracker = AntColonyTracker()
    tracker.init(frame.left, frame.target_box)
    geometry = StereoGeometry.from_rig(rig)
    perception = TargetPerception(geometry, detector=detector)
    with_network = TargetPerception(
        geometry, PerceptionConfig(depth_method="psmnet"), detector=detector, stereo=stereo
    )
    x = to_tensor(frame.left)
    disparity = frame.disparity
    rows = [
        ("render stereo pair (both views, noise)", lambda: camera.render(pos, q)),
        ("detector (whole frame)", lambda: predict(detector, x)),
        ("ant-colony tracker update", lambda: tracker.update(frame.left)),
        ("SGBM disparity (whole frame)", lambda: sgbm_disparity(frame.left, frame.right, 48)),
        (
            "stereo network (whole frame)",
            lambda: predict_disparity(stereo, frame.left, frame.right),
        ),
        (
            "SGBM disparity (window round the box)",
            lambda: perception.disparity_window(frame.left, frame.right, frame.target_box),
        ),
        (
            "stereo network (window round the box)",
            lambda: with_network.disparity_window(frame.left, frame.right, frame.target_box),
        ),
        ("localisation Eq 43-46", lambda: localise_box(frame.target_box, disparity, geometry)),
        # The detector runs on every 5th call: the median is a tracker frame.
        ("perception update (median frame, SGBM window)", lambda: perception.update(frame)),
    ]
    print(f"Perception benchmarks ({args.size[0]}x{args.size[1]}, {args.threads} torch threads)\n")
    print("| stage | ms per frame |")
    print("|---|---:|")
    for name, fn in rows:
        print(f"| {name} | {_median_ms(fn, args.repeat):.2f} |")
    print("\nPaper approach, 60 frames from [0 0 -5] m to 2 m from the face (perception only)\n")
    print(
        "| attitude jitter per frame | frames measured | by detector | by tracker |"
        " median NED error m | worst m |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    for jitter in (0.0, 0.03):
        r = approach(jitter)
        print(
            f"| {jitter:g} rad | {r['measured']} | {r['detector']} | {r['tracker']} |"
            f" {r['median_m']:.3f} | {r['max_m']:.2f} |"
        )


if __name__ == "__main__":
    main()
