"""Motor-output noise and saturation of the pida-sitl vehicle: the shipped gains against the
hand design, flown in-process through the whole flight stack.

    python -m bench.motor_noise [--seeds N]

Per gain set and seed: take off to 10 m, settle 15 s, hover 30 s (the standard deviation of
each rotor's commanded thrust fraction, mean over the four, and the share of outputs at 0
or full), then fly a 60 m reposition at 12 m/s and back (the share saturated). Every
control tick (250 Hz of simulated time) is sampled. The figures print as ranges over the
seeds.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from autopilot.params.airframe import vehicle_registry
from autopilot.vehicle.vehicle import Vehicle
from common.records import VehicleCommand

GAIN_SETS = {"shipped (airframe file)": None, "hand design": "hand-design"}


def _command(v: Vehicle, command: int, *params: float, alt: float = math.nan) -> None:
    p = (*params, *([math.nan] * (4 - len(params))))
    v.inbox.commands.append(
        VehicleCommand(command, p[:4], math.nan, math.nan, alt, None, None, None)
    )


def _fly(v: Vehicle, seconds: float, samples: list | None = None) -> None:
    """Fly ``seconds``; with ``samples``, take the thrust fractions of every control tick
    (250 Hz): sampled at the navigation ticks alone, the figure depends on the phase, since
    the position loop's setpoint steps at 50 Hz."""
    for _ in range(round(seconds * 50)):
        v.navigation_tick()
        if samples is None:
            v.physics_ticks(10)
            continue
        for _ in range(5):
            v.physics_ticks(2)
            samples.append(v.core.thrust_fraction.copy())


def _saturated(samples: list) -> float:
    f = np.array(samples)
    return float(((f <= 1e-6) | (f >= 1.0 - 1e-6)).mean())


def measure(params_file: str | None, seed: int) -> dict[str, float]:
    """One flight's figures (see the module docstring)."""
    params = vehicle_registry(params_file)
    params.set("MPC_XY_CRUISE", 12.0)
    v = Vehicle(params=params, seed=seed)
    _fly(v, 1.0)
    _command(v, mavlink.MAV_CMD_NAV_TAKEOFF, -1, alt=v.origin.alt_amsl_m + 10.0)
    _command(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    _fly(v, 15.0)
    hover: list = []
    _fly(v, 30.0, hover)
    here = v.core.estimate.position_ned[0].copy()
    leg: list = []
    for north in (60.0, 0.0):
        v.hold_task.goto(v.core.estimate, here + np.array([north, 0.0, 0.0]), math.nan)
        _fly(v, 15.0, leg)
    return {
        "hover_std": float(np.array(hover).std(axis=0).mean()),
        "hover_saturated": _saturated(hover),
        "leg_saturated": _saturated(leg),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.motor_noise", description=__doc__)
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args(argv)
    print(
        f"Motor outputs, seeds 1..{args.seeds} (ranges): hover thrust-fraction std, share "
        "saturated in the hover, share saturated on a 60 m leg at 12 m/s and back"
    )
    print(f"{'gains':<26}{'hover std':>16}{'hover saturated':>18}{'leg saturated':>18}")
    for name, params_file in GAIN_SETS.items():
        runs = [measure(params_file, seed) for seed in range(1, args.seeds + 1)]

        def span(key: str, fmt: str, runs=runs) -> str:
            values = [r[key] for r in runs]
            return f"{min(values):{fmt}}-{max(values):{fmt}}"

        print(
            f"{name:<26}{span('hover_std', '.4f'):>16}{span('hover_saturated', '.4f'):>18}"
            f"{span('leg_saturated', '.4f'):>18}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
