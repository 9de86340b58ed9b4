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
    from sim.camera import CameraIntrinsics, StereoCamera, StereoRig
    from sim.rotation import quat_from_euler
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


if __name__ == "__main__":
    main()
