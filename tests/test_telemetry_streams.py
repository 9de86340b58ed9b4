"""The sensor, estimator and setpoint telemetry PX4 streams beside position and attitude:
HIGHRES_IMU, SCALED_IMU, SCALED_PRESSURE, ODOMETRY, ATTITUDE_TARGET,
POSITION_TARGET_LOCAL_NED, SERVO_OUTPUT_RAW, ACTUATOR_OUTPUT_STATUS, RC_CHANNELS and
FLIGHT_INFORMATION, on the ground and in a hover, read with pymavlink on the API link and
with MAVSDK's ``telemetry.imu()`` / ``odometry()`` / ``scaled_pressure()`` and
``info.flight_information()``."""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest
from mavlink_helpers import take_off
from mavsdk_helpers import classic_system
from mavsdk_helpers import first as _first

from groundstation.mavlink_client import MavlinkClient, mavlink
from groundstation.pytest_plugin import start_vehicle

pytestmark = pytest.mark.slow

#: ISA at PX4 SITL's home (488 m AMSL): pressure (hPa) and temperature (degC).
HOME_PRESSURE_HPA = 1013.25 * (1 - 0.0065 * 488.0 / 288.15) ** 5.25588
HOME_TEMPERATURE_C = 15.0 - 0.0065 * 488.0


@pytest.fixture(scope="module")
def vehicle():
    v = start_vehicle(speed_factor=5.0)
    yield v
    assert v.stop() == 0


@pytest.fixture(scope="module")
def client(vehicle):
    c = MavlinkClient(vehicle.pymavlink_url, vehicle.sysid)
    yield c
    c.close()


def test_sensor_streams_on_the_ground(client):
    imu = client.recv("HIGHRES_IMU", 5.0)
    assert imu is not None
    # At rest the accelerometer reads the reaction to gravity: up, i.e. -g on body z (FRD).
    assert imu.zacc == pytest.approx(-9.81, abs=0.3)
    assert math.hypot(imu.xacc, imu.yacc) < 0.3
    assert max(abs(imu.xgyro), abs(imu.ygyro), abs(imu.zgyro)) < 0.05
    assert math.hypot(imu.xmag, imu.ymag, imu.zmag) == pytest.approx(0.48, abs=0.05)
    assert imu.abs_pressure == pytest.approx(HOME_PRESSURE_HPA, abs=1.0)
    assert imu.pressure_alt == pytest.approx(488.0, abs=2.0)
    assert imu.temperature == pytest.approx(HOME_TEMPERATURE_C, abs=0.5)
    pressure = client.recv("SCALED_PRESSURE", 5.0)
    assert pressure.press_abs == pytest.approx(HOME_PRESSURE_HPA, abs=1.0)
    assert pressure.temperature == pytest.approx(HOME_TEMPERATURE_C * 100, abs=50)
    servo = client.recv("SERVO_OUTPUT_RAW", 5.0)
    assert [servo.servo1_raw, servo.servo2_raw, servo.servo3_raw, servo.servo4_raw] == [900] * 4
    # Setpoints are not streamed on the ground, nor RC channels without sticks.
    for name in ("ATTITUDE_TARGET", "POSITION_TARGET_LOCAL_NED", "RC_CHANNELS"):
        assert client.recv(name, 1.0) is None, name


def test_scaled_imu_on_request(client):
    ack = client.command(
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_SCALED_IMU, 1e5
    )
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    scaled = client.recv("SCALED_IMU", 5.0)
    assert scaled.zacc == pytest.approx(-1000, abs=40)  # mG
    assert math.hypot(scaled.xmag, scaled.ymag, scaled.zmag) == pytest.approx(480, abs=50)


def _flight_information(client):
    ack = client.command(mavlink.MAV_CMD_REQUEST_FLIGHT_INFORMATION, 1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    return client.recv("FLIGHT_INFORMATION", 3.0)


def test_flight_information_before_arming(client):
    info = _flight_information(client)
    assert info.arming_time_utc == 0 and info.takeoff_time_utc == 0
    assert info.flight_uuid == 0


def test_setpoint_odometry_and_motor_streams_in_a_hover(client):
    take_off(client, 5.0)
    client.wait_sim(3.0)
    target = client.recv("POSITION_TARGET_LOCAL_NED", 5.0)
    assert target.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
    assert target.z == pytest.approx(-5.0, abs=0.2)
    assert math.hypot(target.vx, target.vy) < 0.1
    attitude = client.recv("ATTITUDE_TARGET", 5.0)
    assert attitude.thrust == pytest.approx(0.5, abs=0.1)  # hover on this airframe
    assert abs(attitude.q[0]) == pytest.approx(1.0, abs=0.01)  # about level
    odometry = client.recv("ODOMETRY", 5.0)
    local = client.recv("LOCAL_POSITION_NED", 5.0)
    assert odometry.frame_id == mavlink.MAV_FRAME_LOCAL_NED
    assert odometry.child_frame_id == mavlink.MAV_FRAME_BODY_FRD
    assert odometry.z == pytest.approx(local.z, abs=0.3)
    assert math.hypot(odometry.vx, odometry.vy, odometry.vz) < 0.5
    ack = client.command(
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 2e4
    )
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    pwm = []
    for _ in range(40):
        s = client.recv("SERVO_OUTPUT_RAW", 2.0)
        pwm.append([s.servo1_raw, s.servo2_raw, s.servo3_raw, s.servo4_raw])
    pwm = np.array(pwm)
    # Hover at half thrust: about mid-range on every motor.
    assert np.all((pwm >= 1000) & (pwm <= 2000))
    assert abs(float(pwm.mean()) - 1500.0) < 60.0
    outputs = client.recv("ACTUATOR_OUTPUT_STATUS", 2.0)
    assert outputs.active == 0b1111
    assert all(0.0 <= a <= 1.0 for a in outputs.actuator[:4])


def test_flight_information_in_flight(client):
    info = _flight_information(client)
    # Times since boot in us, as PX4 fills them (and MAVSDK reads them).
    assert 0 < info.arming_time_utc < info.takeoff_time_utc < info.time_boot_ms * 1000
    assert info.flight_uuid == 1


def test_rc_channels_follow_the_sticks(vehicle, client):
    for _ in range(5):
        client.conn.mav.manual_control_send(vehicle.sysid, 0, -400, 500, 200, 0)
        rc = client.recv("RC_CHANNELS", 0.5)
        if rc is not None:
            break
    assert rc is not None and rc.chancount == 4 and rc.rssi == 255
    assert (rc.chan1_raw, rc.chan3_raw, rc.chan4_raw) == (1300, 1500, 1600)


async def _mavsdk_telemetry(url: str) -> dict:
    async with classic_system(url) as drone:
        imu = await _first(drone.telemetry.imu(), lambda m: True, 20)
        odometry = await _first(drone.telemetry.odometry(), lambda m: True, 20)
        pressure = await _first(drone.telemetry.scaled_pressure(), lambda m: True, 20)
        flight = await _first(drone.info.flight_information(), lambda m: True, 20)
    return {"imu": imu, "odometry": odometry, "pressure": pressure, "flight": flight}


def test_mavsdk_imu_odometry_and_pressure_subscriptions():
    pytest.importorskip("mavsdk_grpc")
    v = start_vehicle(speed_factor=2.0)
    try:
        got = asyncio.run(asyncio.wait_for(_mavsdk_telemetry(v.url), 90))
    finally:
        assert v.stop() == 0
    assert got["imu"].acceleration_frd.down_m_s2 == pytest.approx(-9.81, abs=0.3)
    assert got["imu"].temperature_degc == pytest.approx(HOME_TEMPERATURE_C, abs=0.5)
    assert got["odometry"].position_body.z_m == pytest.approx(0.0, abs=0.3)
    assert got["pressure"].absolute_pressure_hpa == pytest.approx(HOME_PRESSURE_HPA, abs=1.0)
    assert got["flight"].duration_since_arming_ms == 0  # not armed (and no exception)
