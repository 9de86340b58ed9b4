"""The records one vehicle's flight stack publishes, for the MAVLink side to read.

``PublishedTopics`` is the flight stack's ``autopilot.services.vehicle_link.VehicleTopics``:
each property builds its record from the part that owns it when the wire asks, so
nothing is copied for topics no one reads (the wire reads at its stream rates, a few times
per navigation tick at most). A record once returned never changes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from autopilot.control.attitude_altitude import PIDA_STATUS_FIELDS, pida_status_of
from autopilot.guidance.ppn import los_geometry
from autopilot.vehicle.core import Motors
from common.flight_mode import FlightMode
from common.geodesy import GeoPoint, ned_point_to_geodetic, ned_to_geodetic
from common.records import (
    ActuatorMotors,
    BatteryStatus,
    DistanceSensor,
    GimbalStatus,
    GpsFix,
    HomePosition,
    LandingTarget,
    ManualControlSetpoint,
    MissionResult,
    OrbitStatus,
    PidaStatus,
    PpnStatus,
    SensorReadings,
    TrajectorySetpoint,
    VehicleAttitude,
    VehicleAttitudeSetpoint,
    VehicleGlobalPosition,
    VehicleGroundTruth,
    VehicleLocalPosition,
    VehicleRatesSetpoint,
    VehicleStatus,
    Wind,
)

if TYPE_CHECKING:
    from autopilot.vehicle.vehicle import Vehicle


class PublishedTopics:
    """The topics of ``vehicle`` (see module docstring)."""

    def __init__(self, vehicle: Vehicle) -> None:
        self._v = vehicle

    @property
    def time_s(self) -> float:
        return self._v.time_s

    @property
    def origin(self) -> GeoPoint:
        return self._v.origin

    @property
    def vehicle_status(self) -> VehicleStatus:
        v = self._v
        f = v.failsafes
        return VehicleStatus(
            armed=v.armed,
            nav_state=v.mode,
            system_status=v.system_status,
            landed_state=v.landed_state,
            health=v.health(),
            rc_available=v.rc_available,
            fence_enabled=v.fence_enabled,
            fence_breach=v.fence_breach,
            fence_breach_count=f.breach_count,
            fence_breach_time_s=f.breach_time_s,
            flight_count=v.flight_count,
            arming_time_s=v.arming_time_s,
            takeoff_time_s=v.takeoff_time_s,
        )

    @property
    def home_version(self) -> int:
        v = self._v
        return v.home_version if v.home is not None else 0

    @property
    def status_signature(self) -> tuple:
        v = self._v
        return (v.armed, v.mode, v.landed_state, v.armable, v.system_status, v.fence_breach)

    @property
    def vehicle_local_position(self) -> VehicleLocalPosition:
        v = self._v
        est = v.estimate
        return VehicleLocalPosition(
            position_ned=est.position_ned[0],
            velocity_ned=est.velocity_ned[0],
            position_valid=bool(est.position_valid[0]),
            ground_down_m=v.land_detector.ground_down_m,
        )

    @property
    def vehicle_global_position(self) -> VehicleGlobalPosition:
        lat, lon, alt = self._v.geodetic
        return VehicleGlobalPosition(lat, lon, alt)

    @property
    def vehicle_attitude(self) -> VehicleAttitude:
        est = self._v.estimate
        return VehicleAttitude(est.quaternion[0], est.euler[0], est.rates[0])

    @property
    def vehicle_gps_position(self) -> GpsFix | None:
        return self._v.core.last_gps

    @property
    def home_position(self) -> HomePosition | None:
        v = self._v
        h = v.home
        if h is None:
            return None
        return HomePosition(h.lat_deg, h.lon_deg, h.alt_amsl_m, v.home_ned.copy(), v.home_version)

    @property
    def battery_status(self) -> BatteryStatus:
        b = self._v.battery
        return BatteryStatus(
            b.voltage_v, b.current_a, b.remaining, b.consumed_mah, tuple(b.cell_voltages_v)
        )

    @property
    def sensor_readings(self) -> SensorReadings:
        return self._v.core.sensor_readings

    @property
    def distance_sensor(self) -> DistanceSensor:
        return self._v.core.distance_sensor

    @property
    def wind(self) -> Wind:
        return self._v.core.wind

    @property
    def vehicle_attitude_setpoint(self) -> VehicleAttitudeSetpoint | None:
        sp = self._v.core.attitude_setpoint
        return None if sp is None else VehicleAttitudeSetpoint(*sp)

    @property
    def vehicle_rates_setpoint(self) -> VehicleRatesSetpoint | None:
        """Offboard body-rate control's setpoint while it flies; None otherwise (the PIDA
        angle loops turn attitude errors into torques, with no rate loop between)."""
        core = self._v.core
        target = core.attitude_target
        if core.motors is not Motors.FLYING or not isinstance(target, VehicleRatesSetpoint):
            return None
        return target

    @property
    def pida_status(self) -> PidaStatus | None:
        """The four PIDA loops at their last control step; None while not flying."""
        core = self._v.core
        if core.motors is not Motors.FLYING:
            return None
        c = core.controllers
        status = pida_status_of(c.rows[0], c.pida_state[0], c.pida_gains[0])
        return PidaStatus(*(status[:, k].copy() for k in range(len(PIDA_STATUS_FIELDS))))

    @property
    def ppn_status(self) -> PpnStatus | None:
        """The vision approach's guidance at its last PPN step; None when it is not
        guiding (no approach, or no target yet)."""
        v = self._v
        engaged = v.approach.approach
        if engaged is None or engaged.guidance is None:
            return None
        los, v_cmd, a_cmd = engaged.guidance
        n = float(engaged.config.n)
        range_m, azimuth, elevation, rate, acc = los_geometry(los, v_cmd, n)
        return PpnStatus(
            v.time_s, engaged.state.value, n, los.copy(), float(range_m), float(azimuth),
            float(elevation), rate, acc, a_cmd.copy(), v_cmd.copy(),
        )  # fmt: skip

    @property
    def trajectory_setpoint(self) -> TrajectorySetpoint | None:
        v = self._v
        if not v.armed or v.landed:
            return None
        return v.core.setpoint

    @property
    def actuator_motors(self) -> ActuatorMotors:
        return ActuatorMotors(self._v.core.thrust_fraction.copy())

    @property
    def manual_control_setpoint(self) -> ManualControlSetpoint | None:
        return self._v.sticks

    @property
    def mission_result(self) -> MissionResult:
        return self._v.mission_result

    @property
    def orbit_status(self) -> OrbitStatus | None:
        v = self._v
        plan = v.navigator.orbit_plan
        if v.mode is not FlightMode.ORBIT or plan is None:
            return None
        center = np.array([plan.center_ne[0], plan.center_ne[1], plan.down])
        lat, lon, alt = ned_to_geodetic(center, v.origin)
        radius = plan.radius if plan.speed >= 0 else -plan.radius
        return OrbitStatus(float(radius), float(lat), float(lon), float(alt))

    @property
    def landing_target(self) -> LandingTarget | None:
        v = self._v
        return v.approach.fresh_report(v.time_s)

    @property
    def approach_state(self) -> str | None:
        state = self._v.approach.state
        return None if state is None else state.value

    @property
    def ground_truth(self) -> VehicleGroundTruth:
        v = self._v
        s = v.core.state
        pos = s.position[0].copy()
        lat, lon, alt = ned_point_to_geodetic(*pos.tolist(), v.origin)
        return VehicleGroundTruth(
            s.quaternion[0].copy(), s.rates[0].copy(), pos, s.velocity[0].copy(),
            float(lat), float(lon), float(alt),
        )  # fmt: skip

    @property
    def gimbal_status(self) -> GimbalStatus | None:
        gimbal = self._v.gimbal
        return None if gimbal is None else gimbal.status
