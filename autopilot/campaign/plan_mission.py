"""The ``plan-mission`` case: a QGroundControl ``.plan`` mission flown by the flight stack.

Each run is one ``autopilot.vehicle.vehicle.Vehicle`` (commander, navigator, mission
executor, failsafes, the compiled closed loop) stepped in this process as ``pida-sitl``
steps it, without MAVLink: the plan's mission (and geofence and rally points) stored as an
upload would store them, armed once armable, switched to Mission, and flown until it
disarms or ``duration_s`` runs out, in the run's world (``cases.WORLD_PARAMETERS``:
wind, gusts, mass, inertia, sensor noise, a motor or sensor failure at a time, which the
flight stack meets with its failsafes). The runs of a chunk fly one after another.

Metrics: ``items_reached`` (distinct mission items reported reached), ``mission_complete``
(1 if the mission ended COMPLETE), ``landed_disarmed`` (1 if it ended on the ground,
disarmed), ``flight_time_s`` (arming to disarming, or to the end), ``max_horizontal_error_m``
(the largest distance between the true and the estimated position), ``failsafe`` (1 if
any failsafe or attitude failure acted), ``sensor_failure_injected``.
"""

from __future__ import annotations

import numpy as np

from autopilot.params.airframe import vehicle_registry
from autopilot.services.mission_check import check_item, check_plan
from autopilot.services.mission_store import MissionItem, MissionState
from autopilot.vehicle.core import PHYSICS_HZ, POSITION_HZ
from autopilot.vehicle.vehicle import Vehicle
from common.flight_mode import FlightMode
from common.records import SystemStatus
from sim.disturbance import DisturbanceParams

#: Physics steps per navigation tick, as ``pida-sitl`` steps them.
STEPS_PER_TICK = round(PHYSICS_HZ / POSITION_HZ)
#: Simulated seconds a run waits to become armable (the estimate and GPS converging).
ARMABLE_WITHIN_S = 30.0


class PlanRefusedError(ValueError):
    """A plan the vehicle would refuse, as the upload's check says."""


def mission_items(plan_text: str) -> dict[int, list[MissionItem]]:
    """The plan's items by mission type, as an upload stores them (``PlanRefusedError`` if the
    vehicle would refuse them)."""
    from groundstation.plan import PlanError, parse_plan

    try:
        plan = parse_plan(plan_text)
    except PlanError as exc:
        raise PlanRefusedError(str(exc)) from None
    out = {}
    for mission_type, items in plan.by_type().items():
        stored = [
            MissionItem(seq, it.frame, it.command, int(seq == 0), it.autocontinue, it.param1,
                        it.param2, it.param3, it.param4, it.x, it.y, it.z, mission_type)
            for seq, it in enumerate(items)
        ]  # fmt: skip
        for item in stored:
            rejected = check_item(item, mission_type)
            if rejected is not None:
                raise PlanRefusedError(f"item {item.seq} of type {mission_type}: {rejected}")
        rejected = check_plan(stored, mission_type)
        if rejected is not None:
            raise PlanRefusedError(f"mission type {mission_type}: {rejected}")
        out[mission_type] = stored
    if not out.get(0):
        raise PlanRefusedError("the plan has no mission items")
    return out


def fly_run(items: dict[int, list[MissionItem]], world: dict[str, float], seed: int,
            duration_s: float, failures: list,
            params: dict[str, float] | None = None) -> dict[str, float]:  # fmt: skip
    """One run's flight and metrics (module docstring); ``failures`` as (time, injection)
    for this vehicle (``vehicles`` ignored); ``params`` set over the vehicle's."""
    wind = (world["wind_north_mps"], world["wind_east_mps"], world["wind_down_mps"])
    disturbance = DisturbanceParams(channel=None, wind_ned=wind, gust_std=world["gust_std_mps"])
    registry = vehicle_registry()
    registry.update(params or {})
    v = Vehicle(seed=seed, params=registry, disturbance=disturbance)
    v.core.world.scale_airframe(world["mass_scale"], world["inertia_scale"])
    v.core.world.scale_sensor_noise(world["sensor_noise_scale"])
    for mission_type, stored in items.items():
        v.missions.replace(mission_type, stored)
    ticks = 0

    def tick() -> None:
        nonlocal ticks
        v.navigation_tick()
        v.physics_ticks(STEPS_PER_TICK)
        v.outbox.acks.clear()
        v.messages.clear()
        ticks += 1

    while not v.armable and v.time_s < ARMABLE_WITHIN_S:
        tick()
    armed_at = v.time_s
    started = v.arm().accepted and v.set_mode(FlightMode.MISSION).accepted
    pending = sorted(failures, key=lambda f: f[0])
    reached: set[int] = set()
    worst_error = 0.0
    failsafe = False
    disarmed_at = None
    while started and v.time_s < armed_at + duration_s:
        while pending and v.time_s - armed_at >= pending[0][0]:
            v.core.world.inject(pending.pop(0)[1])
        tick()
        reached.update(v.mission.reached)
        truth = v.core.truth_position_ned
        estimate = v.core.estimate.position_ned[0]
        worst_error = max(worst_error, float(np.hypot(*(truth[:2] - estimate[:2]))))
        failsafe = failsafe or v.system_status in (SystemStatus.CRITICAL, SystemStatus.EMERGENCY)
        if not v.armed:
            disarmed_at = v.time_s
            break
    end = disarmed_at if disarmed_at is not None else v.time_s
    return {
        "items_reached": float(len(reached)),
        "mission_complete": float(v.mission.state is MissionState.COMPLETE),
        "landed_disarmed": float(started and not v.armed and v.landed),
        "flight_time_s": float(end - armed_at) if started else 0.0,
        "max_horizontal_error_m": worst_error,
        "failsafe": float(failsafe),
    }
