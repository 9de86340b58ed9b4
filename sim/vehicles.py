"""The simulated world of N vehicles: airframes, disturbances, sensors and their faults.

This is the world side of every closed-loop run, one vehicle (``pida-sitl``) or thousands
(scenarios, tuning, campaigns). It holds what the flight stack must never read: the true
state, the wind, the turn-on biases, the faults injected into sensors and rotors. What
crosses to the flight stack are the sensor readings; what comes back are the rotors'
thrust fractions (``actuator_motors``), which the world turns into rotor speed commands.

The compiled closed-loop step (``autopilot.closed_loop.step``) advances the arrays held
here in place (``packed``); ``draw_noise`` draws, from the world's own generators, exactly
the random numbers a stretch of steps takes, in the order the component objects would draw
them one step at a time, so that a run is the same however it is cut into calls.

Frames and units: NED, body FRD, SI; rotors in Eq 7 order (1 rear, 2 left, 3 front, 4 right).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from common.compiled import kernel
from common.geodesy import PX4_SITL_HOME, GeoPoint
from common.records import FailureInjection, FailureType, GpsFix, SensorSample
from sim.airframe import (
    AIR_INERTIA,
    AIR_MASS,
    Airframe,
    AirframeParams,
    AirframeState,
    initial_state,
)
from sim.disturbance import DisturbanceParams, Disturbances
from sim.sensor_failures import (
    GARBAGE_DRAWS,
    HELD_SIZE,
    SENSORS,
    SUPPORTED,
    Fault,
    SensorFailures,
)
from sim.sensors import (
    READING_ACCEL,
    READING_BARO,
    READING_GEO,
    READING_GPS_VEL,
    READING_GYRO,
    READING_MAG,
    READING_ROWS,
    SENSOR_NOISE_STDS,
    SensorParams,
    SensorSuite,
    schedule_due,
)
from sim.vehicle_noise import (
    DISTURBANCE_STREAM,
    FAULT_STREAM,
    READING_SENSOR,
    READING_WIDTH,
    SENSOR_STREAM,
    VehicleNoise,
    disturbance_blocks,
    noise_blocks,
)

#: Index of each sensor of ``SENSORS`` in the fault codes.
_SENSOR_INDEX = {name: i for i, name in enumerate(SENSORS)}
_GARBAGE = Fault.GARBAGE.value


class SimulatedVehicles:
    """``n`` simulated quadcopters in one world (see the module docstring).

    ``seed`` seeds the sensor noise and the disturbances (two independent streams); with
    ``common_random_numbers`` every vehicle draws the same noise (a batch of candidate
    controllers compared on equal terms), so each vehicle flies as the single vehicle of
    the same seed would. With ``vehicle_seeds`` (one per vehicle) each vehicle draws all
    its random numbers from its own seed instead (``sim.vehicle_noise``): it flies the same
    whatever batch it is in.
    """

    def __init__(
        self,
        n: int,
        airframe: AirframeParams | None = None,
        sensors: SensorParams | None = None,
        disturbance: DisturbanceParams | None = None,
        home: GeoPoint = PX4_SITL_HOME,
        seed: int = 0,
        common_random_numbers: bool = False,
        state: AirframeState | None = None,
        physics_dt: float = 0.002,
        vehicle_seeds: Sequence[int] | None = None,
    ) -> None:
        self.n = n
        self.params = airframe or AirframeParams()
        self.home = home
        self.dt = physics_dt
        self.airframe = Airframe(self.params, dt=physics_dt)
        self.state = state if state is not None else initial_state(n, self.params, hovering=False)
        if self.state.batch_size != n:
            raise ValueError(f"state has {self.state.batch_size} vehicles, not {n}")
        rng_sensors, rng_dist = (
            np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)
        )
        crn = common_random_numbers
        self.sensors = SensorSuite(n, sensors or SensorParams(), home, rng_sensors, crn)
        self.disturbances = Disturbances(
            n, disturbance or DisturbanceParams(channel=None), self.params, rng_dist, crn
        )
        #: The garbage noise of faulty sensors, from a generator of its own (as
        #: ``SensorFailures``), so that a healthy vehicle's readings do not depend on it.
        self.fault_rng = SensorFailures().rng
        #: Injected faults, one code per vehicle and sensor of ``SENSORS`` (0: healthy).
        self.faults = np.zeros((n, len(SENSORS)), dtype=np.int64)
        #: The last healthy reading of each sensor, which a stuck one repeats.
        self.held = np.zeros((n, HELD_SIZE))
        #: Rotors an injected failure has stopped, ``(n, 4)``.
        self.failed_rotors = np.zeros((n, 4), dtype=bool)
        #: Rotor speed commands (rad/s) from the last thrust fractions.
        self.rotor_cmd = np.zeros((n, 4))
        #: Kinematic acceleration (m/s^2, NED) over the last step: what the accelerometers
        #: integrate.
        self.accel = np.zeros((n, 3))
        #: The sensors' turn-on biases, gyro then accelerometer (N, 6).
        self.biases = self.sensors.packed_biases()
        #: Incremented whenever the injected faults change.
        self.fault_version = 0
        #: Whether each vehicle touches the ground.
        self.contact = np.ones(n, dtype=bool)
        #: The latest delivered reading of each sensor (``sim.sensors.READING_*`` rows).
        self.readings = np.zeros((n, READING_ROWS, 3))
        #: When each vehicle's last GPS fix was delivered (s; NaN: none, or lost).
        self.gps_time_s = np.full(n, np.nan)
        #: Each vehicle's airframe and sensor parameter rows (``AirframeParams.as_array``,
        #: ``SensorSuite.packed_params``): the same for all unless scaled per vehicle
        #: (``scale_airframe``, ``scale_sensor_noise``).
        self.air_params = np.tile(self.airframe.packed_params, (n, 1))
        self.sensor_params = np.tile(self.sensors.packed_params(), (n, 1))
        self.draw_flags = self.sensors.draw_flags()
        self.dist_params = self.disturbances.packed_params(physics_dt)
        self._draws_per_sample = self.sensors.draws_per_sample()
        self._fault_flags_version = -1
        self.vehicle_noise: VehicleNoise | None = None
        if vehicle_seeds is not None:
            self._own_noise(vehicle_seeds, crn)
        self._garbage = np.zeros(len(SENSORS), dtype=bool)
        self._faulty = np.zeros(n, dtype=bool)
        #: Per vehicle: the time of its latest GPS fix (s), its record, the sensor
        #: parameters it was made with.
        self._last_gps: dict[int, tuple[float, GpsFix, SensorParams]] = {}

    # -- what the flight stack's side may know ---------------------------------------------

    def last_gps(self, b: int = 0) -> GpsFix | None:
        """Vehicle ``b``'s latest GPS fix as the receiver reports it (None: none yet, or
        the receiver is off)."""
        fix_time_s = float(self.gps_time_s[b])
        if math.isnan(fix_time_s):
            return None
        p = self.sensors.params
        cached = self._last_gps.get(b)
        if cached is not None and cached[0] == fix_time_s and cached[2] is p:  # no new fix
            return cached[1]
        geo, vel = self.readings[b, READING_GEO], self.readings[b, READING_GPS_VEL]
        fix = GpsFix(
            lat_deg=geo[0:1].copy(),
            lon_deg=geo[1:2].copy(),
            alt_amsl_m=geo[2:3].copy(),
            vel_ned=vel[None, :].copy(),
            eph_m=np.array([p.gps_eph_m]),
            epv_m=np.array([p.gps_epv_m]),
            fix_type=np.array([p.gps_fix_type], dtype=np.int64),
            satellites_visible=np.array([p.gps_satellites], dtype=np.int64),
        )
        self._last_gps[b] = (fix_time_s, fix, p)
        return fix

    @property
    def gps_has_fix(self) -> bool:
        """Whether the receivers report a 3-D fix (the estimator fuses only those)."""
        return self.sensors.params.gps_fix_type >= 3

    def sample_now(self, time_s: float) -> SensorSample:
        """The sensors due at ``time_s`` (s) sampled now, through the suite's component path
        (the first sample of a run, at t = 0, before any step), kept as the latest readings."""
        sample = self.sensors.sample(time_s, self.state, self.accel)
        keep_readings(sample, self.readings)
        if sample.gps is not None:
            self.gps_time_s[:] = time_s
        return sample

    # -- failures ---------------------------------------------------------------------------

    def inject(self, failure: FailureInjection) -> bool:
        """Break (or with ``FailureType.OK`` restore) a sensor or rotors of the vehicles
        ``failure.vehicles`` (all if None); False if the world cannot simulate it."""
        rows = slice(None) if failure.vehicles is None else list(failure.vehicles)
        self.fault_version += 1
        if failure.rotors is not None:
            if failure.kind not in (FailureType.OK, FailureType.OFF):
                return False
            for rotor in failure.rotors:
                self.failed_rotors[rows, rotor] = failure.kind is FailureType.OFF
            return True
        sensor = failure.sensor
        if sensor not in _SENSOR_INDEX:
            return False
        if failure.kind is FailureType.OK:
            self.faults[rows, _SENSOR_INDEX[sensor]] = 0
            return True
        fault = Fault(failure.kind.value)
        if fault not in SUPPORTED[sensor]:
            return False
        self.faults[rows, _SENSOR_INDEX[sensor]] = fault.value
        if sensor == "gps" and fault is Fault.OFF:
            self.gps_time_s[rows] = np.nan
        return True

    # -- the compiled step's view -------------------------------------------------------------

    def scale_airframe(self, mass: np.ndarray, inertia: np.ndarray) -> None:
        """Scale each vehicle's mass and its three moments of inertia by its factor
        (``(N,)`` each), for the compiled step; the controllers keep their nominal model."""
        mass, inertia = (np.broadcast_to(np.asarray(a, float), (self.n,)) for a in (mass, inertia))
        if not (np.all(mass > 0) and np.all(inertia > 0)):
            raise ValueError("mass and inertia scales must be positive")
        self.air_params[:, AIR_MASS] *= mass
        self.air_params[:, AIR_INERTIA : AIR_INERTIA + 3] *= inertia[:, None]

    def scale_sensor_noise(self, scale: np.ndarray) -> None:
        """Scale each vehicle's sensor white noise and turn-on biases by its factor
        (``(N,)``, at least 0), for the compiled step."""
        scale = np.broadcast_to(np.asarray(scale, float), (self.n,))
        if not np.all(scale >= 0):
            raise ValueError("sensor noise scales must be at least 0")
        self.sensor_params[:, :SENSOR_NOISE_STDS] *= scale[:, None]
        self.biases *= scale[:, None]

    def _own_noise(self, seeds: Sequence[int], crn: bool) -> None:
        """Every vehicle's random numbers from its own seed (``vehicle_seeds``): its turn-on
        biases, its first gusts, then all it draws in flight."""
        if len(seeds) != self.n or crn:
            raise ValueError("vehicle_seeds needs one seed per vehicle, without common "
                             "random numbers")  # fmt: skip
        noise = self.vehicle_noise = VehicleNoise(seeds)
        p = self.sensors.params
        for name, std in (("gyro_bias", p.gyro_bias_std), ("accel_bias", p.accel_bias_std)):
            if std != 0.0:
                setattr(self.sensors, name, std * noise.rows(SENSOR_STREAM, (3,)))
        self.biases = self.sensors.packed_biases()
        d = self.disturbances
        if d.gusty:
            d.gust_ned = d.gust_std * noise.rows(DISTURBANCE_STREAM, (3,))
        flags = self.sensors.draw_flags()[:7].astype(bool)

        def sample_noise(due: np.ndarray) -> np.ndarray:
            drawn = due[READING_SENSOR] & flags
            return noise.draw(SENSOR_STREAM, READING_WIDTH[drawn])

        self.sensors.noise_for = sample_noise

    def draw_noise(
        self, k0: int, n_steps: int, sensing: bool = True
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The sensor, disturbance and fault noise of physics steps ``k0 .. k0 + n_steps - 1``
        (their samples at the ends of the steps), drawn as the stepwise components would;
        no sensor or fault noise without ``sensing`` (the sensors are not read)."""
        if self.vehicle_noise is not None:
            return self._draw_own_noise(k0, n_steps, sensing)
        dist_draws = self.disturbances.draws(k0, n_steps, self.dt)
        dist = self.disturbances.rng.standard_normal(dist_draws) if dist_draws else _NO_NOISE
        if not sensing:
            return _NO_NOISE, dist, _NO_NOISE
        counts = count_samples(self.sensors.schedules, k0, n_steps, self.dt)
        n_sensor = int(counts @ self._draws_per_sample)
        sensor = self.sensors.rng.standard_normal(n_sensor) if n_sensor else _NO_NOISE
        garbage = self.garbage_sensors()
        n_fault = 0
        if garbage.any():
            per_sample = self.n * GARBAGE_DRAWS * garbage
            n_fault = int(sum(counts[r] * per_sample[s] for s, r in enumerate((0, 0, 1, 2, 3))))
        fault = self.fault_rng.standard_normal(n_fault) if n_fault else _NO_NOISE
        return sensor, dist, fault

    def _draw_own_noise(
        self, k0: int, n_steps: int, sensing: bool
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``draw_noise`` from each vehicle's own generators (``vehicle_seeds``)."""
        noise = self.vehicle_noise
        d = self.disturbances
        torque_from = d.params.start_time_s if d.params.torque_enabled else None
        widths = disturbance_blocks(k0, n_steps, self.dt, torque_from, d.gusty)
        dist = noise.draw(DISTURBANCE_STREAM, widths) if widths.size else _NO_NOISE
        if not sensing:
            return _NO_NOISE, dist, _NO_NOISE
        garbage = self.garbage_sensors()
        sensor_w, fault_w = noise_blocks(self.sensors.schedules, k0, n_steps, self.dt,
                                         self.draw_flags, garbage)  # fmt: skip
        sensor = noise.draw(SENSOR_STREAM, sensor_w) if sensor_w.size else _NO_NOISE
        fault = noise.draw(FAULT_STREAM, fault_w) if fault_w.size else _NO_NOISE
        return sensor, dist, fault

    def garbage_sensors(self) -> np.ndarray:
        """Which sensors of ``SENSORS`` have a GARBAGE fault in any vehicle, (5,) bool."""
        self._sync_fault_flags()
        return self._garbage

    def faulty_vehicles(self) -> np.ndarray:
        """Which vehicles have a sensor fault injected, (N,) bool."""
        self._sync_fault_flags()
        return self._faulty

    def _sync_fault_flags(self) -> None:
        if self._fault_flags_version != self.fault_version:
            self._garbage = (self.faults == _GARBAGE).any(axis=0)
            self._faulty = (self.faults != 0).any(axis=1)
            self._fault_flags_version = self.fault_version

    def packed(self) -> tuple[tuple, tuple]:
        """The arrays the compiled step advances in place: the world's and the sensors'
        (``autopilot.closed_loop.step.fly_steps``)."""
        world = (
            self.state.x, self.accel, self.rotor_cmd, self.failed_rotors, self.contact,
            self.air_params, self.dist_params, self.disturbances.gust_ned,
            self.disturbances.wind_mean, self.disturbances.gust_drive,
        )  # fmt: skip
        sensing = (
            self.sensors.schedules, self.biases, self.sensor_params, self.draw_flags,
            self.readings, self.faults, self.faulty_vehicles(), self.held, self.gps_time_s,
            self.garbage_sensors(),
        )  # fmt: skip
        return world, sensing


_NO_NOISE = np.zeros(0)


def keep_readings(sample: SensorSample, readings: np.ndarray) -> None:
    """Store the readings ``sample`` delivered into ``readings`` (N, ``READING_ROWS``, 3)."""
    if sample.gyro is not None:
        readings[:, READING_GYRO] = sample.gyro
    if sample.accel is not None:
        readings[:, READING_ACCEL] = sample.accel
    if sample.mag is not None:
        readings[:, READING_MAG] = sample.mag
    if sample.baro is not None:
        readings[:, READING_BARO, 0] = sample.baro.pressure_pa
        readings[:, READING_BARO, 1] = sample.baro.altitude_amsl_m
    if sample.gps is not None:
        readings[:, READING_GEO, 0] = sample.gps.lat_deg
        readings[:, READING_GEO, 1] = sample.gps.lon_deg
        readings[:, READING_GEO, 2] = sample.gps.alt_amsl_m
        readings[:, READING_GPS_VEL] = sample.gps.vel_ned


@kernel
def count_samples(sched, k0, n_steps, dt):  # pragma: no cover - compiled
    """How many IMU, magnetometer, barometer and GPS samples the ends of physics steps
    ``k0 .. k0 + n_steps - 1`` produce (``sched`` is read, not advanced), (4,)."""
    s = sched.copy()
    counts = np.zeros(4, dtype=np.int64)
    for k in range(k0 + 1, k0 + n_steps + 1):
        t_us = np.rint(k * dt * 1e6)
        for i in range(4):
            if schedule_due(s[i], t_us):
                counts[i] += 1
    return counts
