"""Several vehicles on one machine (``pida-swarm``), and several clients on one vehicle."""

from __future__ import annotations

import asyncio
import math
import queue
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

from groundstation.mavlink_client import MavlinkClient, mavlink, mavutil
from groundstation.sitl import free_instance_run, instance_ports, udp_port_free

# mavsdk_grpc locates its bundled mavsdk_server with a deprecated importlib call.
pytestmark = [pytest.mark.slow, pytest.mark.filterwarnings("ignore::DeprecationWarning")]

COUNT = 3


def _start_swarm(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "autopilot.vehicle.swarm", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _read_until(proc: subprocess.Popen, text: str, timeout_s: float = 90.0) -> list[str]:
    """Lines of ``proc``'s stdout up to the first containing ``text`` (read in a thread:
    several lines can arrive at once, which ``select`` on a buffered pipe would miss)."""
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(x) for x in proc.stdout], daemon=True).start()
    seen: list[str] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            seen.append(lines.get(timeout=0.2))
        except queue.Empty:
            if proc.poll() is not None and lines.empty():
                break
            continue
        if text in seen[-1]:
            return seen
    raise AssertionError(f"no {text!r} line; got {seen}")


def test_swarm_starts_vehicles_with_own_ids_ports_and_homes_and_stops_them():
    base = free_instance_run(COUNT)
    proc = _start_swarm(str(COUNT), "--first-instance", str(base), "--speed-factor", "5",
                        "--ephemeral-params")  # fmt: skip
    try:
        lines = _read_until(proc, f"{COUNT} vehicles")
        assert sum("pida-sitl: ready" in line for line in lines) == COUNT
        longitudes = []
        for k in range(COUNT):
            conn = mavutil.mavlink_connection(f"udpin:0.0.0.0:{instance_ports(base + k)[2]}")
            try:
                hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
                assert hb is not None and hb.get_srcSystem() == base + k + 1
                pos = conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=10)
                assert pos.get_srcSystem() == base + k + 1
                longitudes.append(pos.lon * 1e-7)
            finally:
                conn.close()
        # Homes 3 m apart eastwards (GPS noise is well under a metre).
        east_m = [(lon - longitudes[0]) * 111320 * 0.6767 for lon in longitudes]
        for k, e in enumerate(east_m):
            assert e == pytest.approx(3.0 * k, abs=1.0)
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 0
        proc.stdout.close()
        proc.stderr.close()
    assert all(udp_port_free(p) for k in range(COUNT) for p in instance_ports(base + k))


def test_swarm_refuses_a_taken_instance_and_stops_the_others():
    base = free_instance_run(2)
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("0.0.0.0", instance_ports(base + 1)[0]))
    try:
        proc = _start_swarm("2", "--first-instance", str(base), "--ephemeral-params")
        _out, err = proc.communicate(timeout=90)
    finally:
        blocker.close()
    assert proc.returncode == 2
    (error,) = [line for line in err.splitlines() if line.startswith("pida-swarm: error")]
    assert error.startswith("pida-swarm: error: vehicle 1:") and "in use" in error
    assert all(udp_port_free(p) for p in instance_ports(base))


async def _mavsdk_takeoff_and_land(url: str) -> float:
    """Classic MAVSDK: arm, take off to 5 m, land; returns the highest altitude seen."""
    from mavsdk_helpers import classic_system
    from mavsdk_helpers import first as _first
    from test_vehicle_mavsdk import _ready_to_fly

    async with classic_system(url) as drone:
        await _first(drone.telemetry.health(), _ready_to_fly, 30)
        await drone.action.set_takeoff_altitude(5.0)
        await drone.action.arm()
        await drone.action.takeoff()
        top = await _first(drone.telemetry.position(), lambda p: p.relative_altitude_m > 4.7, 30)
        await drone.action.land()
        await _first(drone.telemetry.armed(), lambda a: not a, 60)
        return top.relative_altitude_m


def test_mavsdk_and_a_ground_station_on_one_vehicle_at_once(sitl_factory):
    """MAVSDK flies on the API link while a GCS on the GCS link downloads all parameters,
    sets one and asks for the home position: each gets its own answers."""
    pytest.importorskip("mavsdk_grpc")
    vehicle = sitl_factory(speed_factor=5.0)
    gcs = MavlinkClient(
        f"udpout:127.0.0.1:{instance_ports(vehicle.instance)[1]}",
        vehicle.sysid,
        ids=(255, 190),
        connect_timeout=10.0,
    )

    def ground_station() -> dict:
        gcs.conn.mav.param_request_list_send(vehicle.sysid, 1)
        seen, count = set(), None
        deadline = time.monotonic() + 20
        while (count is None or len(seen) < count) and time.monotonic() < deadline:
            msg = gcs.recv("PARAM_VALUE", 2.0)
            if msg is not None:
                count = msg.param_count
                seen.add(msg.param_index)
        echo = gcs.param_set("RTL_RETURN_ALT", 25.0, mavlink.MAV_PARAM_TYPE_REAL32)
        ack = gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        home = gcs.recv("HOME_POSITION", 5.0)
        return {"count": count, "seen": len(seen), "echo": echo, "ack": ack, "home": home}

    async def both():
        flight = asyncio.ensure_future(_mavsdk_takeoff_and_land(vehicle.url))
        station = await asyncio.get_running_loop().run_in_executor(None, ground_station)
        return await flight, station

    try:
        top, station = asyncio.run(both())
    finally:
        gcs.close()
    assert top > 4.7
    assert station["count"] is not None and station["seen"] == station["count"]
    assert station["echo"] is not None and station["echo"].param_value == 25.0
    assert station["ack"].result == mavlink.MAV_RESULT_ACCEPTED
    assert station["home"] is not None
    assert vehicle.alive()


def _sysids_heard(ports: list[int], listen_s: float) -> dict[int, set[int]]:
    """Port -> system ids of the MAVLink frames arriving on it within ``listen_s``."""
    socks = {}
    for port in ports:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", port))
        s.setblocking(False)
        socks[port] = (s, mavlink.MAVLink(None))
    heard: dict[int, set[int]] = {port: set() for port in ports}
    deadline = time.monotonic() + listen_s
    try:
        while time.monotonic() < deadline:
            time.sleep(0.02)
            for port, (s, parser) in socks.items():
                while True:
                    try:
                        data = s.recv(65536)
                    except BlockingIOError:
                        break
                    for msg in parser.parse_buffer(data) or []:
                        heard[port].add(msg.get_srcSystem())
    finally:
        for s, _ in socks.values():
            s.close()
    return heard


async def _fly_mission(url: str, legs: list[tuple[float, float]], alt: float) -> dict:
    """Classic MAVSDK: upload ``legs`` (north, east m from home) at ``alt``, fly them with
    RTL after; the vehicle's MAV_SYS_ID, the items reached and where it landed."""
    from mavsdk_grpc.mission import MissionPlan
    from mavsdk_helpers import classic_system
    from mavsdk_helpers import first as _first
    from test_missions_mavsdk import Home, _wait_finished, _waypoint

    async with classic_system(url) as drone:
        await _first(drone.telemetry.health(), lambda h: h.is_armable, 60)
        sysid = await drone.param.get_param_int("MAV_SYS_ID")
        home = Home(await _first(drone.telemetry.home(), lambda h: True, 10))
        await drone.mission.set_return_to_launch_after_mission(True)
        await drone.action.set_return_to_launch_altitude(alt)
        plan = MissionPlan([_waypoint(home, n, e, alt) for n, e in legs])
        await drone.mission.upload_mission(plan)
        await drone.action.arm()
        await drone.mission.start_mission()
        top = 0.0

        async def climb():
            nonlocal top
            async for p in drone.telemetry.position():
                top = max(top, p.relative_altitude_m)

        watcher = asyncio.ensure_future(climb())
        try:
            await _wait_finished(drone, 240)
            progress = await drone.mission.mission_progress().__anext__()
            await _first(drone.telemetry.armed(), lambda a: not a, 240)
            pv = await _first(drone.telemetry.position_velocity_ned(), lambda pv: True, 10)
        finally:
            watcher.cancel()
        return {
            "sysid": sysid,
            "progress": (progress.current, progress.total),
            "top_m": top,
            "landed_from_home_m": math.hypot(pv.position.north_m, pv.position.east_m),
        }


def test_one_process_swarm_of_ten_flies_two_mavsdk_missions_at_once():
    """pida-swarm 10 is one process; MAVSDK flies vehicles 3 and 7 on different missions
    at once, each client on its own port hearing only its own vehicle, while the other
    eight stay disarmed on the ground."""
    pytest.importorskip("mavsdk_grpc")
    count = 10
    ports = [instance_ports(k) for k in range(count)]
    if not all(udp_port_free(p) for trio in ports for p in trio):
        pytest.fail("instances 0..9 must be free for a 10-vehicle swarm")
    proc = _start_swarm(str(count), "--first-instance", "0", "--speed-factor", "2",
                        "--ephemeral-params")  # fmt: skip
    try:
        _read_until(proc, f"{count} vehicles")
        assert len(_children(proc.pid)) == 0  # one process: no vehicle processes
        heard = _sysids_heard([trio[2] for trio in ports], 2.0)
        assert heard == {ports[k][2]: {k + 1} for k in range(count)}

        others = [k for k in range(count) if k not in (3, 7)]
        watch: dict[int, list] = {}
        stop = threading.Event()
        watcher = threading.Thread(target=_watch_ground, args=(others, watch, stop))
        watcher.start()

        async def both():
            return await asyncio.gather(
                _fly_mission(f"udpin://0.0.0.0:{ports[3][2]}", [(15.0, 0.0), (15.0, 15.0)], 10.0),
                _fly_mission(f"udpin://0.0.0.0:{ports[7][2]}", [(0.0, -15.0)], 6.0),
            )

        try:
            three, seven = asyncio.run(both())
        finally:
            stop.set()
            watcher.join()
        assert proc.poll() is None
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 0
        proc.stdout.close()
        proc.stderr.close()
    assert three["sysid"] == 4 and seven["sysid"] == 8
    assert three["progress"] == (2, 2) and seven["progress"] == (1, 1)
    assert three["top_m"] == pytest.approx(10.0, abs=1.5)
    assert seven["top_m"] == pytest.approx(6.0, abs=1.5)
    assert three["landed_from_home_m"] < 2.0 and seven["landed_from_home_m"] < 2.0
    for k in others:  # held on the ground, disarmed, the whole time
        assert watch[k], f"vehicle {k} not heard"
        assert not any(armed for armed, _ in watch[k])
        assert max(alt for _, alt in watch[k]) < 0.5


def _children(pid: int) -> list[int]:
    with open(f"/proc/{pid}/task/{pid}/children") as f:
        return [int(c) for c in f.read().split()]


def _watch_ground(vehicles: list[int], out: dict, stop: threading.Event) -> None:
    """Each vehicle's (armed, relative altitude m) from its GCS link until ``stop``."""
    conns = {}
    for k in vehicles:
        conns[k] = MavlinkClient(
            f"udpout:127.0.0.1:{instance_ports(k)[1]}", k + 1, ids=(255, 190), connect_timeout=10
        )
        out[k] = []
    armed = dict.fromkeys(vehicles, False)
    try:
        while not stop.is_set():
            for k, client in conns.items():
                client._maybe_heartbeat()
                while (msg := client.conn.recv_match(blocking=False)) is not None:
                    if msg.get_srcSystem() != k + 1:
                        out[k].append((True, float("inf")))  # another vehicle: fails the test
                    elif msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                        armed[k] = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                    elif msg.get_type() == "GLOBAL_POSITION_INT":
                        out[k].append((armed[k], msg.relative_alt * 1e-3))
            time.sleep(0.05)
    finally:
        for client in conns.values():
            client.close()
