"""One speed or scale measurement of whichever flight stack is first on ``sys.path``.

Run as a script by ``bench.speed_and_scale``, with ``PYTHONPATH`` naming the source tree to
measure (this tree, or an earlier revision unpacked beside it), so that the same
measuring code runs against both. Its own folder comes first on ``sys.path`` when run as
a script, which is how the sibling benchmark modules are imported here without the
``bench`` package (an earlier revision's ``bench`` may not have them). Prints one JSON
object on its last line.

    python bench/speed_probe.py warm|headless|vehicle|swarm N|approach
"""

from __future__ import annotations

import json
import sys
import time


def warm() -> dict:
    """Fill the tree's compiled-kernel cache (an unpacked tree starts without one): short
    headless flights of both batch sizes and sensor kinds, and a vehicle with and without
    the world started until ready."""
    from closed_loop_speed import _time_flight

    from groundstation.sitl import start_vehicle

    t0 = time.monotonic()
    for n in (1, 1000):
        for ideal in (False, True):
            _time_flight(n, 0.1, ideal)
    for extra in ([], ["--world", "paper-room"]):
        start_vehicle(1.0, extra).stop()
    return {"warm_s": time.monotonic() - t0}


def headless() -> dict:
    """Scenario 1 with noisy sensors and the estimator: one vehicle's real-time factor and
    a batch of 1000 vehicles' vehicle-steps per second (``closed_loop_speed``)."""
    from closed_loop_speed import _time_flight

    one_s, batch_s = 12.0, 1.0
    wall_one = _time_flight(1, one_s, ideal=False)
    wall_batch = _time_flight(1000, batch_s, ideal=False)
    return {"rtf_1": one_s / wall_one, "steps_1000": 1000 * batch_s / 0.002 / wall_batch}


def vehicle() -> dict:
    """One ``pida-sitl``: start to armable, and the speed factor of a takeoff-hover-land
    asked to run as fast as it can, one MAVSDK client (``vehicle_speed``)."""
    from vehicle_speed import FAST, flight_speed_factor, time_to_armable

    armable_s = time_to_armable(FAST)
    factor, _ = flight_speed_factor()
    return {"armable_s": armable_s, "speed_factor": factor}


def swarm(n: int) -> dict:
    """``pida-swarm n`` at real time (``swarm_scale``)."""
    from swarm_scale import measure

    return measure(n)


def approach() -> dict:
    """The paper approach over MAVLink, as fast as it can (``approach_speed``): the better
    of two flights, since the first in a tree also pays for loading what perception
    compiles and reads on its first frames."""
    from approach_speed import flight

    f = max((flight() for _ in range(2)), key=lambda f: f["approach_factor"])
    return {"approach_factor": f["approach_factor"], "flight_factor": f["flight_factor"]}


def main(argv: list[str]) -> int:
    what = argv[0]
    if what == "warm":
        result = warm()
    elif what == "headless":
        result = headless()
    elif what == "vehicle":
        result = vehicle()
    elif what == "swarm":
        result = swarm(int(argv[1]))
    elif what == "approach":
        result = approach()
    else:
        print(f"speed_probe: unknown measurement {what!r}", file=sys.stderr)
        return 2
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
