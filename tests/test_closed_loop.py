"""The batched closed loop: reproducibility, the ideal-sensors path, position hold."""

import numpy as np
import pytest

from autopilot.closed_loop import ClosedLoopSim, LoopConfig, PositionSetpoint
from autopilot.control.attitude_altitude import AttitudeAltitudeSetpoint, gains_from_params
from autopilot.control.pida import PIDAGains
from autopilot.params.definitions import CHANNELS, INITIAL_GAINS, default_registry
from autopilot.scenarios import paper_steps
from sim.airframe import AirframeParams, AirframeState, initial_state

GAINS = gains_from_params(default_registry())


def _short(**kw):
    return paper_steps.StepScenario(duration_s=3.0, **kw)


def test_same_seed_same_flight_bit_for_bit_and_other_seed_differs():
    a = paper_steps.fly(GAINS, 2, _short(), seed=5)
    b = paper_steps.fly(GAINS, 2, _short(), seed=5)
    c = paper_steps.fly(GAINS, 2, _short(), seed=6)
    for field in ("euler", "rates", "position", "rotor_speed", "euler_est"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert not np.array_equal(a.euler, c.euler)
    # Vehicles of one batch draw their own noise unless common random numbers are asked for.
    assert not np.array_equal(a.euler[0], a.euler[1])
    crn = paper_steps.fly(GAINS, 2, _short(common_random_numbers=True), seed=5)
    np.testing.assert_array_equal(crn.euler[0], crn.euler[1])


def test_control_sees_ground_truth_only_with_ideal_sensors():
    noisy = paper_steps.fly(GAINS, 1, _short(), seed=1)
    ideal = paper_steps.fly(GAINS, 1, _short(ideal_sensors=True), seed=1)
    np.testing.assert_array_equal(ideal.euler_est, ideal.euler)
    err = np.abs(noisy.euler_est - noisy.euler)
    assert err.max() > 1e-4  # the estimate is not the truth...
    assert np.degrees(err.max()) < 2.0  # ...but close to it


def test_hover_holds_altitude_and_attitude_under_the_estimator():
    p = AirframeParams()
    sim = ClosedLoopSim(
        initial_state(1, p, position=(0, 0, -10)),
        GAINS,
        p,
        LoopConfig(warm_start_estimator=True),
        seed=2,
    )
    sp = AttitudeAltitudeSetpoint(*(np.array([v]) for v in (0.0, 0.0, 0.0, 10.0)))
    log = sim.run(8.0, lambda t: sp)
    late = log.time_s > 4.0
    assert np.all(np.abs(log.altitude[0, late] - 10.0) < 0.3)
    assert np.degrees(np.abs(log.euler[0, late]).max()) < 2.0


def test_position_cascade_flies_to_a_point_and_holds_it():
    # With the hand design the vehicle flies: the scenario-tuned gains saturate the rotors
    # in a manoeuvre this large (see the README).
    hand = PIDAGains.from_matrix(np.array([INITIAL_GAINS[c] for c in CHANNELS])[None])
    p = AirframeParams()
    sim = ClosedLoopSim(
        initial_state(1, p, position=(0, 0, -10)),
        hand,
        p,
        LoopConfig(warm_start_estimator=True),
        seed=3,
    )
    target = PositionSetpoint(np.array([[8.0, -5.0, -12.0]]), np.array([0.5]))
    log = sim.run(15.0, lambda t: target)
    late = log.time_s > 11.0
    err = np.linalg.norm(log.position[0, late] - target.position_ned[0], axis=1)
    assert err.max() < 0.5
    assert abs(log.euler[0, -1, 2] - 0.5) < np.radians(3)


def test_scenario_applies_the_paper_steps_at_two_seconds():
    log = paper_steps.fly(GAINS, 1, _short(ideal_sensors=True), seed=1)
    before = log.time_s < 2.0 - 1e-9
    np.testing.assert_allclose(log.setpoint[0, before], [[0, 0, 0, 50.0]] * before.sum())
    np.testing.assert_allclose(log.setpoint[0, -1], paper_steps.STEP_COMMAND)
    assert abs(log.altitude[0, 0] - 50.0) < 1e-9
    np.testing.assert_allclose(log.velocity[0, 0], [1.0, 1.0, 0.0], atol=1e-12)


#: A fixed hand design, so that these comparisons do not depend on the registry's tuning.
HAND_GAINS = PIDAGains.from_matrix(
    [
        [
            [1.46, 0.3, 0.29, 0.005, 0.01],
            [1.98, 0.4, 0.4, 0.007, 0.01],
            [2.8, 0.5, 0.56, 0.01, 0.01],
            [1.8, 0.3, 1.9, 0.05, 0.05],
        ]
    ]
)


def _sims(n=2, position_mode=False, reference=False, threads=None, **cfg):
    from sim.disturbance import DisturbanceParams

    p = AirframeParams()
    config = LoopConfig(
        warm_start_estimator=True,
        disturbance=DisturbanceParams(
            channel="pitch", sigma=0.5, start_time_s=0.3, wind_ned=(1.0, 0.5, 0.0), gust_std=0.4
        ),
        **cfg,
    )
    kinds = (False, reference)
    start = initial_state(n, p, position=(0, 0, -10))
    return [
        ClosedLoopSim(
            AirframeState(start.x.copy()),
            HAND_GAINS,
            p,
            config,
            seed=4,
            reference=r,
            threads=threads,
        )
        for r in kinds
    ]


def _setpoint(n, position_mode):
    if position_mode:
        target = PositionSetpoint(np.tile([[2.0, -1.0, -11.0]], (n, 1)), np.full(n, 0.2))
        return lambda t: target
    return lambda t: AttitudeAltitudeSetpoint(
        *(np.full(n, v) for v in ((0.05, -0.03, 0.3, 11.0) if t > 0.5 else (0, 0, 0, 10.0)))
    )


@pytest.mark.parametrize("position_mode", [False, True])
@pytest.mark.parametrize("cfg", [{}, {"common_random_numbers": True}, {"ideal_sensors": True}])
def test_compiled_run_reproduces_the_stepwise_loop(position_mode, cfg):
    compiled, stepwise = _sims(position_mode=position_mode, reference=True, **cfg)
    sp = _setpoint(2, position_mode)
    a = compiled.run(2.0, sp)
    b = stepwise.run(2.0, sp)
    np.testing.assert_array_equal(a.time_s, b.time_s)
    for f in ("setpoint", "euler", "euler_est", "rates", "position", "velocity", "rotor_speed"):
        x, y = getattr(a, f), getattr(b, f)
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-8 * np.abs(y).max())
    # The same draws from the same generators, and the components left as stepping left them.
    for rng in ("sensors", "disturbances"):
        state = getattr(compiled, rng).rng.bit_generator.state
        assert state == getattr(stepwise, rng).rng.bit_generator.state
    assert compiled.time_s == stepwise.time_s and compiled.steps == stepwise.steps
    np.testing.assert_allclose(compiled.state.x, stepwise.state.x, rtol=1e-7, atol=1e-9)
    ea, eb = compiled.estimate, stepwise.estimate
    assert ea.time_s == eb.time_s
    for f in ("quaternion", "position_ned", "velocity_ned", "gyro_bias", "accel_bias_down"):
        np.testing.assert_allclose(getattr(ea, f), getattr(eb, f), rtol=1e-7, atol=1e-9)
    for f in ("attitude_valid", "heading_valid", "altitude_valid", "position_valid"):
        np.testing.assert_array_equal(getattr(ea, f), getattr(eb, f))
    integral = [sim.controllers.pida_state[..., 0] for sim in (compiled, stepwise)]
    np.testing.assert_allclose(*integral, rtol=1e-7, atol=1e-9)
    # ...so that flying on continues the same flight.
    for sim in (compiled, stepwise):
        sim.run(0.014, sp)
    np.testing.assert_allclose(compiled.state.x, stepwise.state.x, rtol=1e-7, atol=1e-9)


def test_compiled_runs_split_anywhere_give_the_same_flight_bit_for_bit():
    whole, split = _sims()
    sp = _setpoint(2, False)
    whole.run(1.5, sp)
    split.run(0.503, sp)
    split.run(0.997, sp)
    np.testing.assert_array_equal(whole.state.x, split.state.x)
    np.testing.assert_array_equal(whole.estimate.euler, split.estimate.euler)


def test_noise_drawn_in_small_chunks_gives_the_same_flight_bit_for_bit(monkeypatch):
    import autopilot.closed_loop.loop

    whole, chunked = _sims(position_mode=True)
    sp = _setpoint(2, True)
    a = whole.run(1.0, sp)
    monkeypatch.setattr(autopilot.closed_loop.loop, "CHUNK_VEHICLE_STEPS", 2 * 37)
    b = chunked.run(1.0, sp)
    for f in ("euler", "euler_est", "rates", "position", "velocity", "setpoint", "rotor_speed"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert whole.sensors.rng.bit_generator.state == chunked.sensors.rng.bit_generator.state


@pytest.mark.parametrize("position_mode", [False, True])
def test_a_batch_flown_in_parts_on_threads_is_the_same_flight_bit_for_bit(position_mode):
    from common.records import FailureInjection, FailureType

    n = 7
    sims = []
    for threads in (1, 2, 3):
        sim = _sims(n=n, position_mode=position_mode, threads=threads)[0]
        assert len(sim.loop.parts) == threads
        # Faults in some vehicles: garbage readings draw noise of their own, by row.
        sim.world.inject(FailureInjection(FailureType.GARBAGE, sensor="gyro", vehicles=(1, 5)))
        sim.world.inject(FailureInjection(FailureType.OFF, sensor="gps", vehicles=(4,)))
        sim.world.inject(FailureInjection(FailureType.OFF, rotors=(2,), vehicles=(6,)))
        sims.append(sim)
    sp = _setpoint(n, position_mode)
    logs = [sim.run(1.2, sp) for sim in sims]
    for log in logs[1:]:
        for f in ("euler", "euler_est", "rates", "position", "velocity", "setpoint", "rotor_speed"):
            np.testing.assert_array_equal(getattr(logs[0], f), getattr(log, f))
    for sim in sims[1:]:
        np.testing.assert_array_equal(sims[0].state.x, sim.state.x)
        assert sims[0].sensors.rng.bit_generator.state == sim.sensors.rng.bit_generator.state
    assert not np.array_equal(logs[0].euler[0], logs[0].euler[2])  # vehicles differ


def test_a_wind_per_vehicle_flies_each_vehicle_as_alone_in_its_wind():
    from sim.disturbance import DisturbanceParams

    p = AirframeParams()
    winds = np.array([[4.0, 0.0, 0.0], [0.0, -2.5, 0.5]])

    def fly(wind, n):
        disturbance = DisturbanceParams(channel=None, wind_ned=wind)
        cfg = LoopConfig(ideal_sensors=True, disturbance=disturbance)
        start = initial_state(n, p, position=(0, 0, -10))
        hold = PositionSetpoint(np.tile([[0.0, 0.0, -10.0]], (n, 1)), np.zeros(n))
        return ClosedLoopSim(start, HAND_GAINS, p, cfg).run(3.0, lambda t: hold)

    both = fly(winds, 2)
    for b in range(2):
        alone = fly(tuple(winds[b]), 1)
        np.testing.assert_array_equal(both.position[b], alone.position[0])
    # Each drifts downwind before its position loop catches up, in its own direction.
    north, east = both.position[0, :, 0], both.position[0, :, 1]
    assert north.max() > 0.05 and abs(east).max() < 0.01 * north.max()
    north, east = both.position[1, :, 0], both.position[1, :, 1]
    assert east.min() < -0.03 and abs(north).max() < 0.01 * -east.min()


def test_gusts_per_vehicle_leave_a_calm_vehicle_calm():
    from sim.disturbance import DisturbanceParams, Disturbances

    std = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 0.5]])
    gusty = DisturbanceParams(channel=None, gust_std=std, gust_time_constant_s=0.05)
    d = Disturbances(2, gusty, rng=np.random.default_rng(3))
    d.prepare_gusts(0.002)
    gusts = []
    for k in range(2000):
        gusts.append(d.loads(k * 0.002, 0.002).wind_ned.copy())
    gusts = np.array(gusts)
    assert not gusts[:, 0].any()
    assert 0.5 < gusts[:, 1, 0].std() < 1.5


@pytest.mark.parametrize("faulty", [False, True])
def test_a_vehicle_with_a_seed_of_its_own_flies_the_same_in_any_batch(faulty):
    """Noisy sensors, the estimator, gusts and a disturbance torque, and (``faulty``) a
    garbage gyro: vehicle seeded 11 flies bit for bit the same alone, third of five, or
    first of two beside other seeds."""
    from common.records import FailureInjection, FailureType
    from sim.disturbance import DisturbanceParams

    p = AirframeParams()
    disturbance = DisturbanceParams(channel="pitch", sigma=0.5, start_time_s=0.3,
                                    wind_ned=(1.0, 0.5, 0.0), gust_std=0.4)  # fmt: skip

    def fly(seeds):
        cfg = LoopConfig(disturbance=disturbance)
        n = len(seeds)
        start = initial_state(n, p, position=(0, 0, -10))
        sim = ClosedLoopSim(start, HAND_GAINS, p, cfg, vehicle_seeds=seeds)
        if faulty:
            sim.world.inject(FailureInjection(FailureType.GARBAGE, sensor="gyro"))
        hold = PositionSetpoint(np.tile([[1.0, -1.0, -11.0]], (n, 1)), np.zeros(n))
        return sim.run(1.5, lambda t: hold)

    alone = fly([11])
    third = fly([3, 4, 11, 5, 6])
    first = fly([11, 12])
    for log, b in ((third, 2), (first, 0)):
        for f in ("euler", "euler_est", "position", "velocity", "rotor_speed"):
            np.testing.assert_array_equal(getattr(log, f)[b], getattr(alone, f)[0])
    assert not np.array_equal(third.euler[0], third.euler[2])  # other seeds, other flights
