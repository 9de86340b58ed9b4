"""The camera's gimbal: its dynamics (sim.gimbal), its manager in the flight stack
(autopilot.vehicle.gimbal_control), gimbal protocol v2 on the wire
(autopilot.mavlink.gimbal_manager), the camera pointed by it, and MAVSDK's gimbal plugin
against a vehicle in a world."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink import gimbal_manager
from autopilot.vehicle.gimbal_control import GimbalControl, line_of_sight_pitch
from autopilot.vehicle.vision_task import CAMERA_TILT_RAD
from common.geodesy import geodetic_to_ned
from common.records import GimbalSetpoint, Result, VehicleCommand
from common.rotation import euler_from_quat, quat_from_euler
from sim.gimbal import Gimbal, GimbalLimits

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
GCS = (255, 190)


def _run(gimbal: Gimbal, seconds: float, dt: float = 0.01) -> None:
    for _ in range(round(seconds / dt)):
        gimbal.step(dt)


# -- dynamics ---------------------------------------------------------------------------------


def test_a_small_step_settles_as_a_first_order_lag():
    limits = GimbalLimits(tau_s=0.15, max_rate_rad_s=math.radians(180))
    g = Gimbal(limits)
    step = math.radians(5.0)
    g.set_target(pitch_rad=-step)
    _run(g, limits.tau_s)
    # After one time constant 1/e of the error is left (unsaturated: 33 deg/s at most).
    assert g.pitch_rad == pytest.approx(-step * (1 - math.exp(-1)), rel=1e-6)
    _run(g, 5 * limits.tau_s)
    assert g.pitch_rad == pytest.approx(-step, abs=math.radians(0.05))


def test_a_large_step_is_rate_limited():
    limits = GimbalLimits(max_rate_rad_s=math.radians(30), tau_s=0.1)
    g = Gimbal(limits)
    g.set_target(pitch_rad=math.radians(-80))
    _run(g, 0.5)
    assert g.pitch_rad == pytest.approx(math.radians(-15), abs=1e-9)
    assert g.rates_rad_s[0] == pytest.approx(-math.radians(30))


def test_angles_are_held_within_their_ranges():
    g = Gimbal(GimbalLimits())
    g.set_target(pitch_rad=math.radians(-120), yaw_rad=math.radians(30))
    _run(g, 3.0)
    assert math.degrees(g.target_pitch_rad) == pytest.approx(-90.0)
    assert math.degrees(g.pitch_rad) == pytest.approx(-90.0, abs=1e-3)
    g.set_target(pitch_rad=math.radians(60))
    _run(g, 3.0)
    assert math.degrees(g.target_pitch_rad) == pytest.approx(30.0)
    assert math.degrees(g.pitch_rad) == pytest.approx(30.0, abs=1e-3)
    g.set_target(yaw_rad=float("nan"))  # NaN leaves the axis's target
    assert math.degrees(g.target_yaw_rad) == pytest.approx(30.0)


def test_a_full_turn_of_yaw_takes_the_short_way_round():
    g = Gimbal(GimbalLimits())
    g.set_target(yaw_rad=math.radians(170))
    _run(g, 3.0)
    g.set_target(yaw_rad=math.radians(-170))
    g.step(0.05)
    # Through 180, not back through 0.
    assert abs(math.degrees(g.yaw_rad)) > 170


# -- the manager ------------------------------------------------------------------------------


def _command(command: int, params, sender=GCS, lat=math.nan, alt=math.nan) -> VehicleCommand:
    return VehicleCommand(command, tuple(params), lat, math.nan, alt, sender=sender)


def _settle(control: GimbalControl, seconds=2.0, quaternion=LEVEL, position=(0.0, 0.0, 0.0)):
    for i in range(round(seconds / 0.02)):
        status = control.step(0.02, i * 0.02, np.array(position), quaternion)
    return status


def test_the_gimbal_rests_at_its_neutral_pitch():
    control = GimbalControl(1, neutral_pitch_rad=-0.2)
    status = _settle(control)
    assert status.pitch_rad == pytest.approx(-0.2)
    assert status.yaw_rad == pytest.approx(0.0)
    assert status.primary_control == (0, 0)


def test_configure_takes_and_releases_control_and_only_the_controller_steers():
    control = GimbalControl(1)
    configure = mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE
    pitchyaw = mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW
    assert control.configure(_command(configure, (255, 190, 255, 190))) is Result.ACCEPTED
    assert control.primary == GCS
    other = (1, 240)
    assert control.pitch_yaw_command(_command(pitchyaw, (-30, 0, math.nan, math.nan), other)) is (
        Result.DENIED
    )
    assert control.pitch_yaw_command(_command(pitchyaw, (-30, 10, math.nan, math.nan))) is (
        Result.ACCEPTED
    )
    status = _settle(control)
    assert math.degrees(status.pitch_rad) == pytest.approx(-30, abs=0.01)
    assert math.degrees(status.yaw_rad) == pytest.approx(10, abs=0.01)
    # -3 releases control held by the sender; -2 hands it to the autopilot itself.
    control.configure(_command(configure, (-3, -3, -3, -3)))
    assert control.primary == (0, 0)
    control.configure(_command(configure, (-2, -2, -1, -1)))
    assert control.primary == (1, 1)
    # Another device's command is not this gimbal's.
    assert control.configure(_command(configure, (0, 0, 0, 0), alt=7)) is Result.DENIED


def test_rates_move_the_target_and_earth_locked_yaw_holds_north():
    control = GimbalControl(1)
    control.take_setpoint(GimbalSetpoint(0.0, GCS, math.nan, math.nan, math.radians(5), 0.0))
    status = _settle(control, 2.0)
    assert math.degrees(status.pitch_rad) == pytest.approx(10, abs=1.0)
    heading_east = quat_from_euler(0.0, 0.0, math.pi / 2)
    control.take_setpoint(GimbalSetpoint(0.0, GCS, 0.0, 0.0, yaw_lock=True))
    status = _settle(control, 3.0, quaternion=heading_east)
    assert math.degrees(status.yaw_rad) == pytest.approx(-90, abs=0.1)
    assert status.yaw_earth_rad == pytest.approx(0.0, abs=1e-3)
    assert status.yaw_lock


def test_a_region_of_interest_points_pitch_and_yaw_at_it():
    control = GimbalControl(1)
    control.set_roi(np.array([10.0, 10.0, 0.0]))
    status = _settle(control, 3.0, position=(0.0, 0.0, -10.0))
    assert math.degrees(status.pitch_rad) == pytest.approx(-math.degrees(math.atan(1 / 2**0.5)))
    assert math.degrees(status.yaw_rad) == pytest.approx(45.0)
    assert status.roi_ned == (10.0, 10.0, 0.0)
    control.set_roi(None)
    status = _settle(control, 3.0)
    assert status.pitch_rad == pytest.approx(0.0, abs=1e-4)


def test_the_approach_points_the_pitch_at_the_box():
    k = SimpleNamespace(fv=277.13, cv=119.5)
    below = SimpleNamespace(visible=True, box=np.array([150.0, 180.0, 170.0, 200.0]))
    pitch = line_of_sight_pitch(below, -0.2, k.fv, k.cv)
    assert pitch < -0.2  # a face below the centre row tilts the camera down
    assert line_of_sight_pitch(None, -0.2, k.fv, k.cv) is None
    control = GimbalControl(1, neutral_pitch_rad=-0.2)
    control.take_setpoint(GimbalSetpoint(0.0, GCS, 0.3, 0.0))
    control.follow_line_of_sight(pitch)
    status = _settle(control)
    assert status.pitch_rad == pytest.approx(pitch)
    assert status.primary_control == (1, 1)  # the autopilot points it meanwhile
    control.follow_line_of_sight(None)
    assert _settle(control).pitch_rad == pytest.approx(0.3, abs=1e-4)


# -- the wire ---------------------------------------------------------------------------------


def _mav():
    return mavlink.MAVLink(None, srcSystem=1, srcComponent=1)


def _roundtrip(msg):
    mav = _mav()
    return mav.parse_char(msg.pack(mav))


def test_manager_information_names_device_1_and_the_ranges():
    status = _settle(GimbalControl(1))
    info = _roundtrip(gimbal_manager.manager_information(_mav(), status))
    assert info.gimbal_device_id == 1
    assert math.degrees(info.pitch_min) == pytest.approx(-90)
    assert math.degrees(info.pitch_max) == pytest.approx(30)
    assert info.cap_flags & mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_AXIS
    device = _roundtrip(gimbal_manager.device_information(_mav(), status))
    assert device.gimbal_device_id == 1


def test_device_attitude_status_carries_the_angles_as_a_quaternion():
    control = GimbalControl(1)
    control.configure(_command(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, (255, 190, -1, -1)))
    control.take_setpoint(GimbalSetpoint(0.0, GCS, math.radians(-30), math.radians(20)))
    status = _settle(control, 3.0)
    att = _roundtrip(gimbal_manager.device_attitude_status(_mav(), status))
    _roll, pitch, yaw = euler_from_quat(np.array(att.q, float))
    assert math.degrees(pitch) == pytest.approx(-30, abs=0.01)
    assert math.degrees(yaw) == pytest.approx(20, abs=0.01)
    assert att.flags & mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
    manager = _roundtrip(gimbal_manager.manager_status(_mav(), status))
    assert (manager.primary_control_sysid, manager.primary_control_compid) == GCS


def test_set_attitude_and_set_pitchyaw_become_setpoints():
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    q = quat_from_euler(0.0, math.radians(-30), math.radians(15))
    flags = mavlink.GIMBAL_MANAGER_FLAGS_ROLL_LOCK | mavlink.GIMBAL_MANAGER_FLAGS_PITCH_LOCK
    msg = mav.parse_char(
        mav.gimbal_manager_set_attitude_encode(
            1, 1, flags, 1, [float(x) for x in q], math.nan, math.nan, math.nan
        ).pack(mav)
    )
    sp = gimbal_manager.setpoint_from(msg, 3.0)
    assert sp.sender == GCS
    assert math.degrees(sp.pitch_rad) == pytest.approx(-30, abs=1e-3)
    assert math.degrees(sp.yaw_rad) == pytest.approx(15, abs=1e-3)
    assert not sp.yaw_lock
    rates = mav.parse_char(
        mav.gimbal_manager_set_attitude_encode(
            1, 1, flags, 0, [math.nan] * 4, 0.0, math.radians(5), 0.0
        ).pack(mav)
    )
    sp = gimbal_manager.setpoint_from(rates, 3.0)
    assert math.isnan(sp.pitch_rad) and sp.pitch_rate_rad_s == pytest.approx(math.radians(5))
    locked = flags | mavlink.GIMBAL_MANAGER_FLAGS_YAW_LOCK
    pitchyaw = mav.parse_char(
        mav.gimbal_manager_set_pitchyaw_encode(1, 1, locked, 1, -0.5, 0.25, math.nan, math.nan)
        .pack(mav)
    )  # fmt: skip
    sp = gimbal_manager.setpoint_from(pitchyaw, 3.0)
    assert (sp.pitch_rad, sp.yaw_rad, sp.yaw_lock) == (-0.5, 0.25, True)
    other = mav.parse_char(
        mav.gimbal_manager_set_pitchyaw_encode(1, 1, 0, 9, -0.5, 0.0, 0.0, 0.0).pack(mav)
    )
    assert gimbal_manager.setpoint_from(other, 3.0) is None


class _Link:
    def __init__(self) -> None:
        self.mav = _mav()
        self.sent: list = []

    def has_receiver(self) -> bool:
        return True

    def send(self, msg) -> None:
        self.sent.append(msg.get_type())


def test_streams_run_at_their_rates_of_the_vehicles_time_and_a_client_may_set_them():
    wall = [0.0]
    streams = gimbal_manager.GimbalStreams(lambda: wall[0])
    link = _Link()
    control = GimbalControl(1)
    for i in range(100):  # 2 s of vehicle time, 0.2 s of wall time
        wall[0] = i * 0.002
        streams.tick(control.step(0.02, i * 0.02, np.zeros(3), LEVEL), [link])
    # 10 Hz and 5 Hz of the vehicle's time, capped at 20 a wall second: 4 and 4 here.
    assert link.sent.count("GIMBAL_DEVICE_ATTITUDE_STATUS") == 4
    assert link.sent.count("GIMBAL_MANAGER_STATUS") == 4
    streams.tick(None, [link])  # no gimbal: nothing
    status_id = mavlink.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS
    assert streams.set_interval(status_id, -1)
    assert not streams.set_interval(status_id, math.nan)
    link.sent.clear()
    for i in range(100):
        wall[0] = 1.0 + i * 0.1
        streams.tick(control.step(0.02, 2.0 + i * 0.15, np.zeros(3), LEVEL), [link])
    assert "GIMBAL_MANAGER_STATUS" not in link.sent
    assert link.sent.count("GIMBAL_DEVICE_ATTITUDE_STATUS") == 100


# -- the camera on the gimbal -----------------------------------------------------------------


def test_the_camera_points_where_the_gimbal_points():
    from sim.camera import StereoCamera, StereoRig
    from sim.world import named_world

    world = named_world("paper-room")
    camera = StereoCamera(world, StereoRig(tilt_rad=-0.2))
    position = np.array([*world.drone_start[:2], -1.0])
    ahead = position + np.array([10.0, 0.0, 0.0])
    level = camera.project(ahead, position, LEVEL, gimbal_rad=(0.0, 0.0))
    down = camera.project(ahead, position, LEVEL, gimbal_rad=(math.radians(-30), 0.0))
    k = camera.rig.intrinsics
    assert level[1] == pytest.approx(k.cv)
    # Pitching down 30 deg lifts a point ahead by fv tan(30 deg) rows.
    assert level[1] - down[1] == pytest.approx(k.fv * math.tan(math.radians(30)), rel=1e-6)
    # The fixed tilt is the default; a frame carries the rotation it was rendered with.
    assert np.allclose(camera.rig.cam_to_body(), camera.rig.cam_to_body((-0.2, 0.0)))
    frame = camera.render(position, LEVEL, gimbal_rad=(math.radians(-30), 0.0), noise=False)
    assert np.allclose(frame.cam_to_body, camera.rig.cam_to_body((math.radians(-30), 0.0)))


def test_perception_localises_with_the_frames_camera_orientation():
    from autopilot.vision.localisation import StereoGeometry
    from autopilot.vision.perception import TargetPerception
    from sim.camera import StereoRig

    rig = StereoRig(tilt_rad=-0.2)
    perception = TargetPerception(
        StereoGeometry.from_rig(rig), detector=object(), stereo=object(), tracker=object()
    )
    turned = rig.cam_to_body((math.radians(-30), math.radians(10)))
    assert np.allclose(perception.geometry_of(SimpleNamespace()).cam_to_body, rig.cam_to_body())
    assert np.allclose(perception.geometry_of(SimpleNamespace(cam_to_body=turned)).cam_to_body,
                       turned)  # fmt: skip


# -- MAVSDK against a vehicle in a world ------------------------------------------------------

#: MAV_CMD_REQUEST_MESSAGE for GIMBAL_MANAGER_INFORMATION, as MAVSDK asks for it.
_INFO_ID = mavlink.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION


def _information_requests(tlog: Path) -> tuple[dict[int, int], float, float]:
    """The GIMBAL_MANAGER_INFORMATION requests the vehicle received, from its tlog: how
    many to each component, the time of the last one and the tlog's end (s)."""
    log = mavutil.mavlink_connection(str(tlog))
    counts: dict[int, int] = {}
    last = end = 0.0
    while (msg := log.recv_match()) is not None:
        end = msg._timestamp
        if msg.get_type() not in ("COMMAND_LONG", "COMMAND_INT"):
            continue
        if msg.command == mavlink.MAV_CMD_REQUEST_MESSAGE and int(msg.param1) == _INFO_ID:
            counts[msg.target_component] = counts.get(msg.target_component, 0) + 1
            last = msg._timestamp
    return counts, last, end


#: The camera component's id (``autopilot.mavlink`` camera, issue 16).
CAMERA_COMPONENT_ID = 100


def _pitch_of_photo(depth_png: Path, position_ned, quaternion) -> float:
    """The camera pitch (deg) at which a render at the photo's pose (the vehicle's local
    NED, m, and attitude) gives the photo's depth: the best of a half-degree grid, by
    the median depth difference where both see something."""
    import cv2

    from autopilot.vehicle.vision_task import approach_rig
    from sim.camera import StereoCamera
    from sim.world import named_world

    world = named_world("paper-room")
    camera = StereoCamera(world, approach_rig())
    photo = cv2.imread(str(depth_png), cv2.IMREAD_UNCHANGED).astype(float) / 1000.0
    start = np.array([world.drone_start[0], world.drone_start[1], 0.0])
    errors = {}
    for pitch in np.arange(-45.0, 10.01, 0.5):
        frame = camera.render(
            start + position_ned, quaternion, gimbal_rad=(math.radians(pitch), 0.0), noise=False
        )
        seen = (photo > 0) & np.isfinite(frame.depth)
        if seen.mean() > 0.2:
            errors[float(pitch)] = float(np.median(np.abs(photo[seen] - frame.depth[seen])))
    return min(errors, key=errors.get)


@pytest.mark.slow
def test_mavsdk_classic_takes_control_points_the_camera_and_stops_asking(sitl_factory, tmp_path):
    from mavsdk_helpers import SimClock, classic_system, classic_take_off, first

    pytest.importorskip("mavsdk_grpc")
    from mavsdk_grpc.gimbal import ControlMode, GimbalMode, SendMode

    vehicle = sitl_factory(extra=["--world", "paper-room", "--log-dir", str(tmp_path)])

    async def photo(drone) -> Path:
        shots = drone.camera.capture_info()
        waiting = asyncio.ensure_future(first(shots, lambda _i: True, 30))
        await asyncio.sleep(0.2)
        await drone.camera.take_photo(CAMERA_COMPONENT_ID)
        shot = await waiting
        name = shot.file_url.removeprefix("mftp://").lstrip("/").removesuffix(".jpg")
        p, q = shot.position, shot.attitude_quaternion
        ned = geodetic_to_ned(p.latitude_deg, p.longitude_deg, p.absolute_altitude_m)
        # The geotag and attitude are the estimate's; the render is at the true pose,
        # centimetres and a fraction of a degree from it.
        return vehicle.root_dir / f"{name}_depth.png", ned, np.array([q.w, q.x, q.y, q.z])

    async def fly():
        async with classic_system(vehicle.url) as drone:
            clock = SimClock(drone)
            await classic_take_off(drone, 3.0)
            before = await photo(drone)
            gimbals = await first(drone.gimbal.gimbal_list(), lambda g: g.gimbals, 30)
            gimbal_id = gimbals.gimbals[0].gimbal_id
            await drone.gimbal.take_control(gimbal_id, ControlMode.PRIMARY)
            status = await first(
                drone.gimbal.control_status(),
                lambda s: s.control_mode == ControlMode.PRIMARY, 10,
            )  # fmt: skip
            await drone.gimbal.set_angles(gimbal_id, 0, -30, 0, GimbalMode.YAW_FOLLOW,
                                          SendMode.ONCE)  # fmt: skip
            await clock.sleep(2.0)
            attitude = await first(drone.gimbal.attitude(), lambda a: True, 10)
            after = await photo(drone)
            # Ten more seconds of the vehicle's time after discovery: no more requests.
            await clock.sleep(10.0)
            clock.cancel()
            return status, attitude, _pitch_of_photo(*before), _pitch_of_photo(*after)

    status, attitude, pitch_before, pitch_after = asyncio.run(asyncio.wait_for(fly(), 180))
    assert status.control_mode.name == "PRIMARY"
    assert attitude.euler_angle_forward.pitch_deg == pytest.approx(-30, abs=1.0)
    assert attitude.euler_angle_forward.yaw_deg == pytest.approx(0, abs=1.0)
    # The photos show it: before, the neutral tilt (the approach's); after, 30 deg down.
    assert pitch_before == pytest.approx(math.degrees(CAMERA_TILT_RAD), abs=1.0)
    assert pitch_after == pytest.approx(-30.0, abs=1.0)
    vehicle.stop()
    tlogs = sorted(tmp_path.glob("*.tlog"))
    assert tlogs
    counts, last_s, end_s = _information_requests(tlogs[-1])
    # MAVSDK asks the autopilot until it answers (once here), and another component that
    # heartbeats (the camera's) a few times; then it stops asking.
    assert 1 <= counts.get(1, 0) <= 5
    assert end_s - last_s > 5.0


@pytest.mark.slow
def test_mavsdk_native_finds_the_gimbal_and_reads_its_attitude(sitl_factory):
    from mavsdk_helpers import native_system, wait_for

    pytest.importorskip("mavsdk")
    from mavsdk.plugins.gimbal import ControlMode, Gimbal, GimbalMode, SendMode

    vehicle = sitl_factory(extra=["--world", "paper-room"])
    with native_system(vehicle.url) as system:
        gimbal = Gimbal(system)
        try:
            listing = wait_for(lambda: gimbal.gimbal_list().gimbals, 30, "a gimbal")
            gimbal_id = listing[0].gimbal_id
            gimbal.take_control(gimbal_id, ControlMode.PRIMARY)
            gimbal.set_angles(gimbal_id, 0.0, -30.0, 0.0, GimbalMode.YAW_FOLLOW, SendMode.ONCE)

            def settled():
                pitch = gimbal.get_attitude(gimbal_id).euler_angle_forward.pitch_deg
                return abs(pitch + 30.0) < 1.0

            wait_for(settled, 60, "the gimbal at -30 deg")
            status = gimbal.get_control_status(gimbal_id)
            assert status.control_mode == ControlMode.PRIMARY
        finally:
            gimbal.destroy()


@pytest.mark.slow
def test_without_a_world_there_is_no_gimbal(sitl_factory):
    from groundstation.mavlink_client import MavlinkClient

    vehicle = sitl_factory()
    client = MavlinkClient(vehicle.pymavlink_url, vehicle.sysid, connect_timeout=30)
    try:
        ack = client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, _INFO_ID, timeout=6.0)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_UNSUPPORTED
        pitchyaw = client.command(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, -30, 0, timeout=6.0)
        assert pitchyaw is not None and pitchyaw.result == mavlink.MAV_RESULT_UNSUPPORTED
    finally:
        client.close()


# -- the flight stack's commands --------------------------------------------------------------


def _vehicle_with_gimbal():
    from autopilot.vehicle.vehicle import Vehicle

    vehicle = Vehicle()
    vehicle.gimbal = GimbalControl(1, neutral_pitch_rad=CAMERA_TILT_RAD)
    return vehicle


def _fly(vehicle, seconds: float) -> None:
    for _ in range(round(seconds * 50)):
        vehicle.navigation_tick()
        vehicle.physics_ticks(10)


def test_roi_location_points_the_gimbal_and_roi_none_returns_it_to_neutral():
    from autopilot.vehicle.command_handler import handle_command
    from common.geodesy import ned_point_to_geodetic

    vehicle = _vehicle_with_gimbal()
    # 20 m north of the vehicle and 20 m below it, and 20 m east of that on a second try.
    lat, lon, alt = ned_point_to_geodetic(20.0, 0.0, 20.0, vehicle.origin)
    roi = VehicleCommand(
        mavlink.MAV_CMD_DO_SET_ROI_LOCATION, (0.0, math.nan, math.nan, math.nan),
        float(lat), float(lon), float(alt), mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        sender=GCS,
    )  # fmt: skip
    assert handle_command(vehicle, roi).result is Result.ACCEPTED
    _fly(vehicle, 2.0)
    status = vehicle.gimbal.status
    assert math.degrees(status.pitch_rad) == pytest.approx(-45.0, abs=0.5)
    assert math.degrees(status.yaw_rad) == pytest.approx(0.0, abs=0.5)
    lat, lon, alt = ned_point_to_geodetic(20.0, 20.0, 0.0, vehicle.origin)
    handle_command(vehicle, VehicleCommand(roi.command, roi.params, float(lat), float(lon),
                                           float(alt), roi.frame, sender=GCS))  # fmt: skip
    _fly(vehicle, 2.0)
    assert math.degrees(vehicle.gimbal.status.yaw_rad) == pytest.approx(45.0, abs=0.5)
    none = VehicleCommand(mavlink.MAV_CMD_DO_SET_ROI_NONE, (0.0, math.nan, math.nan, math.nan))
    assert handle_command(vehicle, none).result is Result.ACCEPTED
    _fly(vehicle, 2.0)
    assert vehicle.gimbal.status.pitch_rad == pytest.approx(CAMERA_TILT_RAD, abs=1e-3)
    assert vehicle.gimbal.status.roi_ned is None


def test_gimbal_commands_are_unsupported_without_a_gimbal_and_bad_values_change_nothing():
    from autopilot.vehicle.command_handler import handle_command
    from autopilot.vehicle.vehicle import Vehicle

    bare = Vehicle()
    pitchyaw = VehicleCommand(
        mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, (-30.0, 0.0, math.nan, math.nan), sender=GCS
    )
    assert handle_command(bare, pitchyaw).result is Result.UNSUPPORTED
    vehicle = _vehicle_with_gimbal()
    for params in ((math.inf, math.nan, math.nan, math.nan), (math.nan,) * 4):
        cmd = VehicleCommand(pitchyaw.command, params, sender=GCS)
        assert handle_command(vehicle, cmd).result is Result.ACCEPTED
    configure = VehicleCommand(
        mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, (1e30, -1e30, math.inf, 7.0), sender=GCS
    )
    handle_command(vehicle, configure)
    # A setpoint of garbage from the wire: ignored; the gimbal stays where it was.
    vehicle.inbox.gimbal_setpoints.append(GimbalSetpoint(0.0, GCS, math.inf, math.nan, math.nan))
    _fly(vehicle, 1.0)
    status = vehicle.gimbal.status
    assert status.pitch_rad == pytest.approx(CAMERA_TILT_RAD, abs=1e-3)
    assert status.primary_control == (0, 0)
    roi = VehicleCommand(mavlink.MAV_CMD_DO_SET_ROI_LOCATION, (0.0,) * 4, sender=GCS)
    assert handle_command(vehicle, roi).result is Result.DENIED  # no location (NaN)


def test_a_missions_region_of_interest_points_the_gimbal_until_roi_none():
    from autopilot.services import mission_check as mc
    from autopilot.services.mission_store import MissionItem
    from common.flight_mode import FlightMode
    from common.geodesy import ned_to_geodetic

    vehicle = _vehicle_with_gimbal()

    def e7(north: float, east: float) -> tuple[int, int]:
        lat, lon, _ = ned_to_geodetic(np.array([north, east, 0.0]), vehicle.origin)
        return round(float(lat) * 1e7), round(float(lon) * 1e7)

    relative = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    vehicle.missions.replace(0, [
        MissionItem(0, relative, mc.NAV_TAKEOFF, 0, 1, 0, 0, 0, math.nan, *e7(0, 0), 10.0),
        # On the ground 10 m north: 45 deg down from 10 m up.
        MissionItem(1, relative, mc.DO_SET_ROI_LOCATION, 0, 1, 0, 0, 0, 0, *e7(10, 0), 0.0),
        MissionItem(2, relative, mc.NAV_WAYPOINT, 0, 1, 4.0, 1, 0, math.nan, *e7(0, 0), 10.0),
        MissionItem(3, 2, mc.DO_SET_ROI_NONE, 0, 1, 0, 0, 0, 0, 0, 0, math.nan),
        MissionItem(4, relative, mc.NAV_WAYPOINT, 0, 1, 3.0, 1, 0, math.nan, *e7(0, 5), 10.0),
    ])  # fmt: skip
    _fly(vehicle, 5.0)
    assert vehicle.arm().result is Result.ACCEPTED
    assert vehicle.set_mode(FlightMode.MISSION).result is Result.ACCEPTED
    pitches: dict[int, list[float]] = {2: [], 4: []}
    for _ in range(25 * 5):
        _fly(vehicle, 0.2)
        if vehicle.mission.current in pitches:
            pitches[vehicle.mission.current].append(math.degrees(vehicle.gimbal.status.pitch_rad))
    assert pitches[2] and np.median(pitches[2]) == pytest.approx(-45.0, abs=1.0)
    assert pitches[4] and pitches[4][-1] == pytest.approx(math.degrees(CAMERA_TILT_RAD), abs=0.1)


@pytest.mark.slow
def test_malformed_gimbal_messages_leave_the_gimbal_where_it_was(sitl_factory):
    from vehicle_time import within

    from groundstation.mavlink_client import MavlinkClient

    vehicle = sitl_factory(extra=["--world", "paper-room"])
    client = MavlinkClient(vehicle.pymavlink_url, vehicle.sysid, connect_timeout=30)
    mav, target = client.conn.mav, (vehicle.sysid, 1)

    def pitch_deg(msg) -> float:
        return math.degrees(euler_from_quat(np.array(msg.q, float))[1])

    try:
        nan, inf = math.nan, math.inf
        mav.gimbal_manager_set_attitude_send(*target, 0, 1, [inf, nan, 1e38, -1e38], inf, nan, 0)
        mav.gimbal_manager_set_attitude_send(*target, 0, 1, [0.0] * 4, nan, nan, nan)
        mav.gimbal_manager_set_pitchyaw_send(*target, 0xFFFFFFFF, 1, inf, -inf, nan, nan)
        configure = mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE
        ack = client.command(configure, 1e30, -1e30, inf, nan, 0, 0, 1, timeout=6.0)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        ack = client.command(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, inf, nan, timeout=6.0)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        interval = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
        status_id = mavlink.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS
        ack = client.command(interval, status_id, nan, timeout=6.0)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_DENIED
        # As QGroundControl asks when it misses the status: 0.2 Hz.
        ack = client.command(interval, status_id, 5e6, timeout=6.0)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        client.wait_sim(1.0)
        status = within(client, "GIMBAL_DEVICE_ATTITUDE_STATUS", 5.0)
        assert status is not None
        assert pitch_deg(status) == pytest.approx(math.degrees(CAMERA_TILT_RAD), abs=0.1)
        # ... and it still answers a good one.
        mav.gimbal_manager_set_pitchyaw_send(*target, 0, 1, math.radians(-30), 0.0, nan, nan)
        client.wait_sim(1.0)
        status = within(client, "GIMBAL_DEVICE_ATTITUDE_STATUS", 5.0)
        assert pitch_deg(status) == pytest.approx(-30.0, abs=0.5)
    finally:
        client.close()
