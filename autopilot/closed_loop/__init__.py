"""Closed-loop flight of one vehicle or thousands: the world and the flight stack's inner
loops joined, flown by one compiled step (``step``).

- ``loop.ClosedLoop``: N vehicles' world, estimators and controllers, advanced in place;
- ``batch.ClosedLoopSim``: headless flights on a setpoint schedule (scenarios, the tuner,
  benchmarks), with ``FlightLog``;
- ``reference.ReferenceLoop``: the same loop through the component objects, the reference
  the tests hold the compiled step to.
"""

from autopilot.closed_loop.batch import (
    ClosedLoopSim,
    FlightLog,
    LoopConfig,
    PositionSetpoint,
    ScheduledSetpoint,
    Setpoint,
)
from autopilot.closed_loop.loop import ClosedLoop, FlightRecorder

__all__ = [
    "ClosedLoop",
    "ClosedLoopSim",
    "FlightLog",
    "FlightRecorder",
    "LoopConfig",
    "PositionSetpoint",
    "ScheduledSetpoint",
    "Setpoint",
]
