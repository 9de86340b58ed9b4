"""``python -m bench`` (``make bench``): every benchmark, each printing its table."""

from __future__ import annotations

import sys

from bench import (
    approach_speed,
    campaign_overhead,
    closed_loop_speed,
    flood,
    motor_noise,
    sdsa_validation,
    speed_and_scale,
    ulog_cost,
    vehicle_speed,
    video_cost,
    vision,
)


def main() -> int:
    speed_and_scale.main([])
    print()
    closed_loop_speed.main()
    print()
    sdsa_validation.main([])
    print()
    vehicle_speed.main()
    print()
    vision.main([])
    print()
    approach_speed.main()
    print()
    motor_noise.main([])
    print()
    campaign_overhead.main([])
    print()
    flood.main([])
    print()
    ulog_cost.main([])
    print()
    video_cost.main([])
    return 0


if __name__ == "__main__":
    sys.exit(main())
