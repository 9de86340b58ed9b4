"""The flight log: the ULog writer read back by pyulog and its console tools, the logger's
start and stop rules (SDLOG_MODE), its topics and logged strings in flights flown
in-process, and a mission flown over MAVLink whose ULog agrees with its tlog.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from autopilot.control.pida import PIDA, PIDAGains, pida_terms
from autopilot.guidance.ppn import los_rate, ppn_acceleration
from autopilot.logging.logged_topics import DEFAULT_TOPICS, FORMATS, logged_topics
from autopilot.logging.logger import FlightLogger, log_path
from autopilot.logging.ulog_writer import (
    DEFAULT_SYSTEM,
    Field,
    Format,
    ULogWriter,
    data_records,
)
from autopilot.vehicle.topics import PublishedTopics
from autopilot.vehicle.vehicle import Vehicle
from common.records import ManualControlSetpoint, Severity

BIN = Path(sys.executable).parent

#: The PX4 topics every flight's log holds (the issue's list).
FLIGHT_TOPICS = (
    "vehicle_local_position", "vehicle_global_position", "vehicle_attitude",
    "vehicle_attitude_setpoint", "vehicle_rates_setpoint", "vehicle_angular_velocity",
    "actuator_motors", "actuator_outputs", "sensor_combined", "vehicle_gps_position",
    "battery_status", "vehicle_status", "position_setpoint_triplet",
    "vehicle_local_position_setpoint", "pida_status",
)  # fmt: skip


# --- the writer -------------------------------------------------------------------------------

POINT = Format("point", (Field("uint64_t", "timestamp"), Field("float", "x"),
                         Field("int32_t", "k")))  # fmt: skip
PAIR = Format("pair", (Field("uint64_t", "timestamp"), Field("point", "a"),
                       Field("float", "v", 3), Field("bool", "ok")))  # fmt: skip


def _write_sample_log(path: Path) -> None:
    w = ULogWriter(path, 1_000_000)
    w.info("sys_name", "PX4")
    w.info("ver_data_format", 2, "uint32_t")
    w.info("time_ref_utc", -3600, "int32_t")
    w.info_multiple("boot_console_output", "first part ")
    w.info_multiple("boot_console_output", "second part", continued=True)
    w.format(POINT)
    w.format(PAIR)
    w.parameter("MPC_XY_P", 0.95, is_int=False)
    w.parameter("SDLOG_MODE", 1, is_int=True)
    w.parameter_default("SDLOG_MODE", 0, is_int=True, types=DEFAULT_SYSTEM)
    w.add_subscription(0, "point")
    w.add_subscription(1, "pair", multi_id=2)
    points = data_records(POINT.dtype(), 0, 3)
    points["fields"]["timestamp"] = [1_000_000, 1_100_000, 1_200_000]
    points["fields"]["x"] = [0.5, 1.5, 2.5]
    points["fields"]["k"] = [-1, 0, 7]
    w.data(points)
    pairs = data_records(PAIR.dtype({"point": POINT}), 1, 2)
    pairs["fields"]["timestamp"] = [1_050_000, 1_150_000]
    pairs["fields"]["a"]["x"] = [9.0, 8.0]
    pairs["fields"]["v"] = [[1, 2, 3], [4, 5, 6]]
    pairs["fields"]["ok"] = [True, False]
    w.data(pairs)
    w.logged_string(int(Severity.WARNING), 1_120_000, "Low battery")
    w.sync()
    w.parameter("MPC_XY_P", 1.25, is_int=False)
    w.dropout(35)
    w.close()


def test_pyulog_reads_every_kind_of_message(tmp_path):
    path = tmp_path / "sample.ulg"
    _write_sample_log(path)
    u = ULog(str(path))
    assert u.start_timestamp == 1_000_000
    assert u.msg_info_dict["sys_name"] == "PX4"
    assert u.msg_info_dict["ver_data_format"] == 2
    assert u.msg_info_dict["time_ref_utc"] == -3600
    assert u.msg_info_multiple_dict["boot_console_output"] == [["first part ", "second part"]]
    assert u.initial_parameters == {"MPC_XY_P": pytest.approx(0.95), "SDLOG_MODE": 1}
    assert u.has_default_parameters
    assert u.get_default_parameters(0) == {"SDLOG_MODE": 0}
    point = u.get_dataset("point").data
    assert list(point["timestamp"]) == [1_000_000, 1_100_000, 1_200_000]
    assert list(point["x"]) == [0.5, 1.5, 2.5] and list(point["k"]) == [-1, 0, 7]
    pair = u.get_dataset("pair", 2)
    assert pair.multi_id == 2
    assert list(pair.data["a.x"]) == [9.0, 8.0]
    assert list(pair.data["v[2]"]) == [3.0, 6.0] and list(pair.data["ok"]) == [1, 0]
    (message,) = u.logged_messages
    assert (message.log_level_str(), message.timestamp, message.message) == (
        "WARNING", 1_120_000, "Low battery"
    )  # fmt: skip
    assert u.changed_parameters == [(1_200_000, "MPC_XY_P", pytest.approx(1.25))]
    assert [(d.timestamp, d.duration) for d in u.dropouts] == [(1_200_000, 35)]
    assert u.file_corruption is False


def test_pyulog_console_tools_read_the_file(tmp_path):
    path = tmp_path / "sample.ulg"
    _write_sample_log(path)

    def run(tool: str, *args: str) -> str:
        done = subprocess.run([str(BIN / tool), *args, str(path)], capture_output=True,
                              text=True, timeout=60)  # fmt: skip
        assert done.returncode == 0, done.stderr
        return done.stdout

    info = run("ulog_info")
    assert "sys_name: PX4" in info and re.search(r"point \(0, 16\)\s+3\s", info)
    params = run("ulog_params")
    assert "MPC_XY_P,0.949999988079071,1.25" in params and "SDLOG_MODE,1" in params
    assert "Low battery" in run("ulog_messages")
    run("ulog2csv", "-o", str(tmp_path))
    csv = (tmp_path / "sample_pair_2.csv").read_text().splitlines()
    assert csv[0].startswith("timestamp,a.timestamp,a.x,a.k,v[0],v[1],v[2],ok")
    assert len(csv) == 3


def test_every_logged_topic_has_a_format_with_a_timestamp_first():
    for name in DEFAULT_TOPICS:
        fmt = FORMATS[name]
        assert fmt.fields[0] == Field("uint64_t", "timestamp"), name
        assert fmt.dtype(FORMATS).itemsize > 8
    assert {"vehicle_attitude", "vehicle_rates_setpoint"} <= set(logged_topics(1))
    high_rate = logged_topics(1 | 1 << 4)
    assert high_rate["vehicle_attitude"].interval_ms == 0
    assert logged_topics(1)["vehicle_attitude"].interval_ms == 50  # PX4's default profile
    assert "vehicle_attitude" not in logged_topics(0) and "pida_status" in logged_topics(0)


def test_log_names_are_px4s():
    utc = time.mktime((2026, 3, 4, 5, 6, 7, 0, 0, 0)) - time.timezone
    assert log_path(Path("log"), utc) == Path("log/2026-03-04/05_06_07.ulg")


def test_pida_terms_make_the_output():
    gains = PIDAGains(*(np.array([[1.3, 0.4, 0.2, 0.01, 0.02]]).T[:, :, None]))
    pida = PIDA(gains, 0.004, (1, 1), -5.0, 5.0)
    for k in range(200):
        u = pida.step(np.array([[0.5 * math.sin(k / 15.0)]]))
        terms = pida_terms(pida.packed_state(), pida.packed_gains())
        assert terms.shape == (1, 1, 4)
        assert float(np.clip(terms.sum(), -5.0, 5.0)) == pytest.approx(float(u[0, 0]), abs=1e-12)


# --- the logger on an in-process vehicle --------------------------------------------------------


class _Flight:
    """A vehicle and its logger, flown tick by tick as the process's scheduler flies them."""

    def __init__(self, tmp_path: Path, mode: int = 0) -> None:
        self.vehicle = v = Vehicle(seed=3)
        v.params.set("SDLOG_MODE", mode)
        self.log_dir = tmp_path / "log"
        self.logger = FlightLogger(v, self.log_dir, 1_798_000_000.0, sysid=1)

    def fly(self, seconds: float) -> None:
        v = self.vehicle
        for _ in range(round(seconds * 50)):
            v.navigation_tick()
            self.logger.tick()
            v.outbox.log_messages.clear()  # as the MAVLink side takes them
            v.physics_ticks(10)

    def files(self) -> list[Path]:
        return sorted(self.log_dir.rglob("*.ulg"))


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """A flight from the ground: 2 s, arm, takeoff, a parameter change from a client and one
    from the vehicle itself, land, disarm, 3 s on the ground."""
    f = _Flight(tmp_path_factory.mktemp("flight"))
    f.fly(2.0)
    before = f.files()
    v = f.vehicle
    v.params.set("MIS_TAKEOFF_ALT", 4.0)
    assert v.arm().accepted and v.takeoff(None).accepted
    arm_s = v.time_s
    f.fly(8.0)
    v.params.set("MPC_XY_P", 1.1)
    f.logger.param_changed("MPC_XY_P")
    f.fly(1.0)
    v.params.set("MPC_XY_CRUISE", 6.0)  # no notice: found at the next flush
    assert v.land().accepted
    f.fly(12.0)
    assert not v.armed
    disarm_files = f.files()
    f.fly(3.0)
    return f, before, arm_s, disarm_files


def test_a_log_from_arming_to_disarming(flown):
    f, before, arm_s, files = flown
    assert before == []
    assert len(files) == 1 and files == f.files()
    assert not f.logger.logging and "Not logging" in f.logger.status()
    u = ULog(str(files[0]))
    assert u.file_corruption is False
    assert u.start_timestamp == round(arm_s * 1e6)
    status = u.get_dataset("vehicle_status").data
    assert status["arming_state"][0] == 2 and status["arming_state"][-1] == 1
    assert u.last_timestamp < round(f.vehicle.time_s * 1e6) - 2_000_000  # closed at disarm
    assert re.fullmatch(r"\d{4}-\d\d-\d\d/\d\d_\d\d_\d\d\.ulg",
                        files[0].relative_to(f.log_dir).as_posix())  # fmt: skip


def test_the_log_holds_the_topics_at_px4s_rates(flown):
    f, _, _, files = flown
    u = ULog(str(files[0]))
    names = {d.name for d in u.data_list}
    assert set(FLIGHT_TOPICS) <= names
    for name, interval_ms in DEFAULT_TOPICS.items():
        if name not in names or name == "vehicle_status":
            continue
        t = u.get_dataset(name).data["timestamp"].astype(float)
        assert np.min(np.diff(t)) >= max(interval_ms, 20) * 1e3 - 1, name
    lp = u.get_dataset("vehicle_local_position").data
    assert -lp["z"].min() == pytest.approx(4.0, abs=0.5)
    assert lp["xy_valid"].all() and lp["ref_lat"][0] == pytest.approx(f.vehicle.origin.lat_deg)
    gp = u.get_dataset("vehicle_global_position").data
    assert gp["lat"][0] == pytest.approx(f.vehicle.origin.lat_deg, abs=1e-5)
    motors = u.get_dataset("actuator_motors").data
    assert 0.3 < np.median(motors["control[0]"]) < 0.7 and np.isnan(motors["control[4]"]).all()


def test_pyulog_console_tools_read_a_flight(flown, tmp_path):
    _, _, _, files = flown
    path = str(files[0])

    def run(tool: str, *args: str) -> str:
        done = subprocess.run([str(BIN / tool), *args, path], capture_output=True, text=True,
                              timeout=120)  # fmt: skip
        assert done.returncode == 0, done.stderr
        return done.stdout

    info = run("ulog_info")
    assert all(name in info for name in FLIGHT_TOPICS) and "ver_hw: PX4_SITL" in info
    assert "MIS_TAKEOFF_ALT,4" in run("ulog_params")
    assert "Landing detected" in run("ulog_messages")
    run("ulog2csv", "-o", str(tmp_path))
    csv = sorted(p.name for p in tmp_path.glob("*.csv"))
    assert all(any(n.endswith(f"_{name}_0.csv") for n in csv) for name in FLIGHT_TOPICS), csv


def test_pida_status_holds_each_channel_and_its_terms(flown):
    _, _, _, files = flown
    d = ULog(str(files[0])).get_dataset("pida_status").data
    for ch in ("roll", "pitch", "yaw", "altitude"):
        terms = sum(d[f"{ch}_{k}"] for k in "pida")
        assert np.allclose(np.clip(terms, -1e3, 1e3), d[f"{ch}_output"], atol=2e-3), ch
        wrapped = np.angle(np.exp(1j * (d[f"{ch}_setpoint"] - d[f"{ch}_measurement"])))
        error = wrapped if ch == "yaw" else d[f"{ch}_setpoint"] - d[f"{ch}_measurement"]
        assert np.allclose(error, d[f"{ch}_error"], atol=1e-4), ch
    assert d["altitude_setpoint"].max() == pytest.approx(4.0, abs=0.2)


def test_the_published_pida_status_is_the_logged_one(tmp_path):
    f = _Flight(tmp_path)
    v = f.vehicle
    f.fly(0.5)
    assert PublishedTopics(v).pida_status is None  # not flying
    assert v.arm().accepted and v.takeoff(None).accepted
    f.fly(3.0)
    v.navigation_tick()
    f.logger.tick()
    record = PublishedTopics(v).pida_status
    f.logger.close()
    d = ULog(str(f.files()[0])).get_dataset("pida_status").data
    for k, ch in enumerate(("roll", "pitch", "yaw", "altitude")):
        for q in ("setpoint", "measurement", "error", "p", "i", "d", "a", "output"):
            assert d[f"{ch}_{q}"][-1] == pytest.approx(getattr(record, q)[k], abs=1e-6), (ch, q)
    assert PublishedTopics(v).vehicle_rates_setpoint is None  # no offboard rate control


def test_status_texts_and_parameters_are_logged(flown):
    f, _, arm_s, files = flown
    u = ULog(str(files[0]))
    texts = [m.message for m in u.logged_messages]
    assert "Armed by external command" in texts or any("rm" in t for t in texts)
    assert any(t.startswith("[logger] ./log/") for t in texts)
    assert "Landing detected" in texts
    assert len(u.initial_parameters) == len(f.vehicle.params)
    assert u.initial_parameters["MIS_TAKEOFF_ALT"] == 4.0
    changed = {name: (t, v) for t, name, v in u.changed_parameters}
    t_xy, value = changed["MPC_XY_P"]
    assert value == pytest.approx(1.1)
    assert abs(t_xy - round((arm_s + 8.0) * 1e6)) <= 40_000  # logged at the next tick
    assert changed["MPC_XY_CRUISE"][1] == pytest.approx(6.0)
    system, airframe = u.get_default_parameters(0), u.get_default_parameters(1)
    assert system["MIS_TAKEOFF_ALT"] == airframe["MIS_TAKEOFF_ALT"] == 2.5  # changed: defaults
    tuned = f.vehicle.params.definition("PIDA_ROLL_KP")  # the airframe's gains, as they are
    assert system["PIDA_ROLL_KP"] == pytest.approx(tuned.default) and "PIDA_ROLL_KP" not in airframe
    assert u.msg_info_dict["sys_name"] == "PX4" and u.msg_info_dict["ver_hw"] == "PX4_SITL"
    assert re.fullmatch(r"[0-9a-f]{40}", u.msg_info_dict["ver_sw"])
    assert re.fullmatch(r"[0-9a-f]{24}", u.msg_info_dict["sys_uuid"])


def test_boot_logging_starts_before_arming(tmp_path):
    f = _Flight(tmp_path, mode=1)  # SDLOG_MODE 1: from boot until disarm
    f.fly(1.0)
    assert len(f.files()) == 1 and f.logger.logging
    assert "Full File Logging Running" in f.logger.status()
    v = f.vehicle
    assert v.arm().accepted and v.takeoff(None).accepted
    arm_us = round(v.time_s * 1e6)
    f.fly(4.0)
    assert v.land().accepted
    f.fly(12.0)
    assert not v.armed and not f.logger.logging
    u = ULog(str(f.files()[0]))
    status = u.get_dataset("vehicle_status").data
    assert status["timestamp"][0] < arm_us and status["arming_state"][0] == 1
    assert 2 in status["arming_state"]
    # A second flight gets a log of its own, from arming.
    f.fly(1.0)
    assert v.arm().accepted
    f.fly(1.0)
    assert len(f.files()) == 2 and f.logger.logging


def test_boot_until_shutdown_and_disabled(tmp_path):
    f = _Flight(tmp_path / "a", mode=2)
    f.fly(0.5)
    assert f.vehicle.arm().accepted
    f.fly(0.5)
    assert f.vehicle.disarm().accepted
    f.fly(0.5)
    assert f.logger.logging and len(f.files()) == 1  # on until shutdown
    f.logger.close()
    assert not f.logger.logging and ULog(str(f.files()[0])).file_corruption is False
    off = _Flight(tmp_path / "b", mode=-1)
    off.fly(0.5)
    assert off.vehicle.arm().accepted
    off.fly(1.0)
    assert off.files() == [] and "Not logging" in off.logger.status()


def test_sticks_are_logged_while_they_arrive(tmp_path):
    f = _Flight(tmp_path)
    v = f.vehicle
    f.fly(0.5)
    assert v.arm().accepted
    for _ in range(50):  # 1 s of MANUAL_CONTROL, as it arrives from a ground station
        v.manual_input(ManualControlSetpoint(v.time_s, 0.25, -0.5, 0.75, 0.1))
        f.fly(0.02)
    assert v.disarm().accepted
    f.fly(0.1)
    d = ULog(str(f.files()[0])).get_dataset("manual_control_setpoint").data
    assert 4 <= len(d["timestamp"]) <= 6  # PX4's 200 ms interval
    assert d["pitch"][0] == 0.25 and d["roll"][0] == -0.5 and d["yaw"][0] == pytest.approx(0.1)
    assert d["throttle"][0] == pytest.approx(0.5)  # 0..1 as 0.75 is PX4's -1..1 as 0.5
    assert d["valid"].all()


def test_a_log_that_cannot_be_written_leaves_the_vehicle_flying(tmp_path):
    (tmp_path / "log").write_text("not a folder")
    f = _Flight(tmp_path)
    v = f.vehicle
    f.fly(0.5)
    said = []
    v.outbox.log_messages.clear()
    assert v.arm().accepted and v.takeoff(None).accepted
    v.navigation_tick()
    f.logger.tick()
    said += [text for _, text in v.outbox.log_messages]
    assert any(t.startswith("[logger] failed to write") for t in said), said
    f.fly(3.0)
    assert not f.logger.logging and -v.core.truth_position_ned[2] > 1.0


def test_guidance_and_vision_fixes_are_logged_while_they_run(tmp_path):
    from autopilot.vision.perception import TargetMeasurement

    f = _Flight(tmp_path)
    v = f.vehicle
    f.fly(0.5)
    assert v.arm().accepted
    f.fly(0.2)
    approach = v.approach
    approach.start(v.time_s, np.zeros(3))  # (the vehicle's own tick would stop it: not its mode)
    for k in range(3):
        approach.approach.guidance = (np.array([6.0, 2.0, -1.0 - k]), np.array([1.0, 0.5, 0.0]),
                                      np.array([0.2, -0.1, 0.05]))  # fmt: skip
        approach.measurement = TargetMeasurement(
            v.time_s, True, np.array([100.0, 80.0, 140.0, 120.0]), "detector", 0.9, 12.5,
            None, None, np.array([6.0, 2.0, 1.0]), np.array([6.5, 2.0, -1.0]), np.eye(3) * 0.01,
        )  # fmt: skip
        f.logger.tick()
        v.physics_ticks(10)
    published = PublishedTopics(v).ppn_status
    approach.stop()
    assert PublishedTopics(v).ppn_status is None
    f.fly(0.2)
    assert v.disarm().accepted
    f.fly(0.1)
    u = ULog(str(f.files()[0]))
    ppn = u.get_dataset("ppn_status").data
    assert len(ppn["timestamp"]) == 3
    assert ppn["range"][0] == pytest.approx(math.sqrt(36 + 4 + 1), rel=1e-6)
    assert ppn["los_azimuth"][0] == pytest.approx(math.atan2(2.0, 6.0), rel=1e-6)
    assert ppn["acc_cmd[0]"][0] == pytest.approx(0.2)
    assert ppn["nav_constant"][0] == pytest.approx(float(v.params["PPN_N"]))
    assert published.range_m == pytest.approx(ppn["range"][-1], rel=1e-6)
    assert published.acc_ppn == pytest.approx([ppn[f"acc_ppn[{i}]"][-1] for i in range(3)])
    r, vel, n = np.array([6.0, 2.0, -3.0]), np.array([1.0, 0.5, 0.0]), published.nav_constant
    assert published.los_rate == pytest.approx(los_rate(r, vel))
    assert published.acc_ppn == pytest.approx(ppn_acceleration(r, vel, None, n))
    vision = u.get_dataset("vision_target").data
    assert len(vision["timestamp"]) == 3 and vision["source"][0] == 1
    assert vision["box[2]"][0] == 140.0 and vision["position_ned[0]"][0] == 6.5
    assert vision["sigma_ned[0]"][0] == pytest.approx(0.1)
    assert np.isnan(vision["range"][0])  # no camera-frame position: no range


# --- a mission over MAVLink, against the tlog -----------------------------------------------------


@pytest.mark.slow
@pytest.mark.sitl(speed_factor=20, params={"MIS_TAKEOFF_ALT": 5.0})
def test_a_mission_flight_leaves_one_ulog_that_agrees_with_the_tlog(sitl):
    from groundstation.flight_log import read_tlog
    from groundstation.mavlink_client import MavlinkClient, mavlink
    from groundstation.mission_transfer import upload
    from groundstation.plan import PlanItem

    client = MavlinkClient(sitl.pymavlink_url, sitl.sysid)
    try:
        client.wait_armable(60.0)
        # LOCAL_POSITION_NED every navigation tick of the vehicle's time, so that each of the
        # log's samples has a tlog message of the same instant.
        interval = client.command(
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000
        )
        assert interval.result == 0
        lat, lon = 473977420, 85455940
        frame = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        items = [
            PlanItem(mavlink.MAV_CMD_NAV_TAKEOFF, frame, x=lat, y=lon, z=5.0),
            PlanItem(mavlink.MAV_CMD_NAV_WAYPOINT, frame, 0, 0.5, 0, math.nan, lat + 1500, lon, 5),
            PlanItem(mavlink.MAV_CMD_NAV_LAND, frame, x=lat + 1500, y=lon, z=0.0),
        ]
        upload(client, items, 0)
        assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
        assert client.set_mode(4, 4).result == 0
        armed = client.wait_heartbeat(lambda m: m.base_mode & 128, 30.0)
        assert armed is not None
        landed = client.wait_heartbeat(lambda m: not m.base_mode & 128, 240.0)
        assert landed is not None, "the mission did not end disarmed"
        logs = sorted((sitl.root_dir / "log").glob("*/*.ulg"))
        assert len(logs) == 1 and re.fullmatch(r"\d{4}-\d\d-\d\d", logs[0].parent.name)
        u = ULog(str(logs[0]))  # complete as soon as the vehicle is disarmed
    finally:
        client.close()
    assert sitl[0].stop() == 0
    names = {d.name for d in u.data_list}
    assert set(FLIGHT_TOPICS) <= names, set(FLIGHT_TOPICS) - names
    status = u.get_dataset("vehicle_status").data
    assert 3 in status["nav_state"]  # AUTO_MISSION
    tlog = read_tlog(next(Path(sitl.tlog_dir).glob("*.tlog")), sitl.sysid)
    # The tlog has LOCAL_POSITION_NED every 20 ms of the vehicle's time (asked above), the
    # log vehicle_local_position every 100 ms: at each tlog time within the log, the log's
    # position interpolated between its samples, and exact at the log's own sample times.
    lp = u.get_dataset("vehicle_local_position").data
    t_log = lp["timestamp"] / 1e6
    ulog_ned = np.column_stack((lp["x"], lp["y"], lp["z"]))
    t_tlog = tlog.position_time_s
    inside = (t_tlog >= t_log[0]) & (t_tlog <= t_log[-1])
    assert inside.sum() >= 20
    at = np.column_stack([np.interp(t_tlog[inside], t_log, ulog_ned[:, i]) for i in range(3)])
    assert np.abs(at - tlog.position_ned[inside]).max() <= 0.05
    k = np.searchsorted(t_log, t_tlog[inside]).clip(0, len(t_log) - 1)
    same = np.abs(t_log[k] - t_tlog[inside]) < 1e-3
    assert same.any()
    assert np.abs(ulog_ned[k[same]] - tlog.position_ned[inside][same]).max() <= 1e-4
    assert np.ptp(ulog_ned[:, 0]) > 10.0  # the flight went somewhere
