"""Speed of the vision-in-the-loop flight (the paper's scenario 2), measured in one run.

1. A ``pida-sitl --world paper-room`` process asked to run as fast as it can, flown over
   MAVLink by the scenario's ground station (``groundstation.paper_approach.fly``):
   arm, take off to 5 m, approach until it holds 2 m from the target, hold 5 s, land.
   The speed factor is simulated seconds (from the vehicle's timestamps) over wall
   seconds, for the whole flight (arming to disarmed) and for the approach alone (the
   approach command to the vehicle's "holding"), beside the vehicle's own report.
2. Per-frame wall time of the pieces, in this process on the approach's camera rig
   (5 Hz, 320 x 240 pair): rendering the pair, a perception frame that runs the
   detector, one that runs the tracker.

The vision work runs only while the approach is engaged (camera at 5 Hz, detector every
other frame), so takeoff and landing run at the vehicle's usual pace.
"""

from __future__ import annotations

import time

import numpy as np

from groundstation.mavlink_client import MavlinkClient
from groundstation.paper_approach import fly
from groundstation.sitl import start_vehicle

FAST = 1000.0


def flight(extra: list[str] | None = None) -> dict:
    """The flight's speed factors; ``extra``: more ``pida-sitl`` options."""
    vehicle = start_vehicle(FAST, ["--world", "paper-room", *(extra or [])])
    marks: dict[str, tuple[float, float]] = {}
    try:
        client = MavlinkClient(
            f"udpout:127.0.0.1:{18570 + vehicle.instance}", vehicle.sysid, ids=(255, 190)
        )

        def say(line: str) -> None:
            now = (client.sim_s, time.monotonic())
            for key, text in (
                ("armed", "armed, taking off"),
                ("approach", "starting the approach"),
                ("holding", "Approach: holding"),
                ("disarmed", "landed and disarmed"),
            ):
                if text in line and key not in marks:
                    marks[key] = now

        try:
            state = fly(client, say)
        finally:
            client.close()
    finally:
        vehicle.stop()

    def factor(a: str, b: str) -> float:
        (s0, w0), (s1, w1) = marks[a], marks[b]
        return (s1 - s0) / (w1 - w0)

    reported = next((line for line in vehicle.stderr_lines if "achieved" in line), "")
    return {
        "state": state,
        "flight_sim_s": marks["disarmed"][0] - marks["armed"][0],
        "flight_factor": factor("armed", "disarmed"),
        "approach_sim_s": marks["holding"][0] - marks["approach"][0],
        "approach_factor": factor("approach", "holding"),
        "reported": reported,
    }


def frame_costs(n: int = 20) -> dict:
    """Median wall ms per frame: render, perception with the detector, with the tracker."""
    import torch

    from autopilot.vehicle.vision_task import DETECT_EVERY, approach_rig
    from autopilot.vision.perception import PerceptionConfig, TargetPerception
    from common.rotation import quat_from_euler
    from sim.camera import StereoCamera
    from sim.world import named_world

    torch.set_num_threads(1)
    world = named_world("paper-room")
    rig = approach_rig()
    camera = StereoCamera(world, rig, seed=0)
    perception = TargetPerception.from_rig(rig, PerceptionConfig(detect_every=DETECT_EVERY))
    target = world.target_face_center
    render, detect, track = [], [], []
    for k in range(n + 2):
        s = k / (n + 1)
        pos = np.array([0.0, 0.0, -5.0]) * (1 - s) + np.array([3.5, 3.5, -1.8]) * s
        d = target - pos
        q = np.asarray(
            quat_from_euler(np.array(0.0), np.array(0.0), np.array(np.arctan2(d[1], d[0]))),
            float,
        ).reshape(4)
        t0 = time.perf_counter()
        frame = camera.render(pos, q, time_s=0.2 * k)
        t1 = time.perf_counter()
        m = perception.update(frame, position_ned=pos, quaternion=q)
        t2 = time.perf_counter()
        if k < 2:
            continue  # warm-up
        render.append(t1 - t0)
        (detect if m.source == "detector" else track).append(t2 - t1)
    ms = lambda xs: float(np.median(xs) * 1e3) if xs else float("nan")  # noqa: E731
    return {"render_ms": ms(render), "detector_frame_ms": ms(detect), "tracker_frame_ms": ms(track)}


def main() -> None:
    print("Vision-in-the-loop flight (pida-sitl --world paper-room, asked to run as fast")
    print("as it can; the scenario's ground station over MAVLink)\n")
    f = flight()
    print("| measurement | value |")
    print("|---|---:|")
    print(f"| speed factor, whole flight ({f['flight_sim_s']:.1f} s simulated) | "
          f"{f['flight_factor']:.1f} |")  # fmt: skip
    print(f"| speed factor, approach to holding ({f['approach_sim_s']:.1f} s simulated) | "
          f"{f['approach_factor']:.1f} |")  # fmt: skip
    c = frame_costs()
    print(f"| render the stereo pair, ms per frame | {c['render_ms']:.1f} |")
    print(f"| perception, frame with the detector, ms | {c['detector_frame_ms']:.1f} |")
    print(f"| perception, frame with the tracker, ms | {c['tracker_frame_ms']:.1f} |")
    print(f"\napproach ended: {f['state']}; vehicle's own report: {f['reported']}")


if __name__ == "__main__":
    main()
