"""Vehicle benchmarks, measured in one run against real pida-sitl processes:

1. wall seconds from process start until MAVSDK reports the vehicle armable (PX4 SITL
   needs about 10 s for its GPS/EKF checks), at speed factor 1 and as fast as possible,
   with MAVSDK already listening on the instance's port, so that what is timed is the
   vehicle's start-up and not when the client's socket happened to open;
2. the speed factor a full vehicle achieves (all streams on, one MAVSDK native client
   connected) over a takeoff to 10 m, a 30 s hover and a landing, when asked to run as
   fast as it can; from simulated time (ATTITUDE_QUATERNION) over wall time, and as the
   vehicle itself reports it when it stops.
"""

from __future__ import annotations

import time

from groundstation.sitl import free_instance, instance_ports, start_vehicle

FAST = 1000.0


def _listen(url: str):
    import mavsdk

    config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    sdk = mavsdk.Mavsdk(config)
    sdk.add_any_connection(url)
    return sdk


def _plugins(sdk):
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.telemetry import Telemetry

    system = sdk.first_autopilot(30.0)
    return Telemetry(system), Action(system)


def _connect(url: str):
    sdk = _listen(url)
    return sdk, *_plugins(sdk)


def _wait(predicate, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError
        time.sleep(0.002)


def time_to_armable(speed_factor: float) -> float:
    instance = free_instance()
    sdk = _listen(f"udpin://0.0.0.0:{instance_ports(instance)[2]}")
    vehicle = start_vehicle(speed_factor, instance=instance)
    try:
        telemetry, _ = _plugins(sdk)
        _wait(lambda: telemetry.health().is_armable, 60)
        return time.monotonic() - vehicle.started_wall_s
    finally:
        sdk.destroy()
        vehicle.stop()


def flight_speed_factor() -> tuple[float, str]:
    vehicle = start_vehicle(FAST)
    sdk, telemetry, action = _connect(vehicle.url)
    try:
        _wait(lambda: telemetry.health().is_armable, 60)
        action.set_takeoff_altitude(10.0)

        def sim_s() -> float:
            return telemetry.attitude_quaternion().timestamp_us * 1e-6

        t_sim, t_wall = sim_s(), time.monotonic()
        action.arm()
        action.takeoff()
        _wait(lambda: telemetry.position().relative_altitude_m > 9.65, 120)
        hover_start = sim_s()
        _wait(lambda: sim_s() - hover_start >= 30.0, 120)
        action.land()
        _wait(lambda: not telemetry.armed(), 120)
        factor = (sim_s() - t_sim) / (time.monotonic() - t_wall)
    finally:
        sdk.destroy()
        vehicle.stop()
    reported = next((line for line in vehicle.stderr_lines if "achieved" in line), "")
    return factor, reported


def main() -> None:
    print("Vehicle benchmarks (pida-sitl process, MAVSDK native binding)\n")
    print("| measurement | value |")
    print("|---|---:|")
    for sf in (1.0, FAST):
        print(f"| wall s from start to armable, speed factor {sf:g} | {time_to_armable(sf):.2f} |")
    factor, reported = flight_speed_factor()
    print(f"| achieved speed factor, takeoff-hover-land, asked {FAST:g} | {factor:.1f} |")
    if reported:
        print(f"\nvehicle's own report: {reported}")


if __name__ == "__main__":
    main()
