"""The MAVLink shell (SERIAL_CONTROL, PX4's nsh over MAVLink) and its console.

Console and protocol: an in-process vehicle (``VehicleHost``) whose endpoint's shell is
driven through a fake link, stepped by hand. Over the wire: PX4's ``mavlink_shell.py``
protocol from pymavlink, MAVSDK's ``shell`` plugin through the classic (``mavsdk_grpc``)
and the native (``mavsdk`` 4.x) bindings, MAVProxy's ``nsh`` module, and a shell session
re-flown from its replay log.
"""

from __future__ import annotations

import asyncio
import re
import struct
import subprocess
import sys
import time

import pytest
from mavproxy_helpers import MavproxySession, needs_mavproxy
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink.params import ParamService
from autopilot.mavlink.shell import CHUNK, DEVICE, ERASE_EOL, PROMPT, MavlinkShell
from autopilot.params.registry import ParamType
from autopilot.vehicle.host import VehicleHost
from groundstation.mavlink_client import MavlinkClient
from groundstation.sitl import free_instance, instance_ports

RESPOND = mavlink.SERIAL_CONTROL_FLAG_RESPOND
EXCLUSIVE = mavlink.SERIAL_CONTROL_FLAG_EXCLUSIVE
REPLY = mavlink.SERIAL_CONTROL_FLAG_REPLY
#: The end of every answer: the prompt and readline's erase to end of line.
PROMPT_END = PROMPT + ERASE_EOL
#: What a MAVSDK client receives of the prompt (it removes " \x1b[K").
MAVSDK_PROMPT = PROMPT.rstrip()


class FakeLink:
    """What the shell sends through: a link's name, its packer and what was sent."""

    name = "fake"

    def __init__(self) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.sent: list[tuple[object, object]] = []

    def send(self, msg, to=None, addresses=None) -> None:
        self.sent.append((msg, to))


class Harness:
    """One in-process vehicle and a client typing into its shell from ``ADDR``."""

    ADDR = ("127.0.0.1", 40000)

    def __init__(self, host: VehicleHost) -> None:
        self.host = host
        self.link = FakeLink()
        self.client = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        self.shell: MavlinkShell = host.endpoint.shell

    def message(self, data: bytes, flags: int = RESPOND | EXCLUSIVE, device: int = DEVICE):
        msg = self.client.serial_control_encode(
            device, flags, 0, 0, len(data), list(data) + [0] * (CHUNK - len(data))
        )
        msg.pack(self.client)  # as it arrives: with its frame
        return msg

    def type(self, text: str, flags: int = RESPOND | EXCLUSIVE) -> None:
        data = text.encode()
        for i in range(0, max(len(data), 1), CHUNK):
            self.shell.handle(self.message(data[i : i + CHUNK], flags), self.ADDR, self.link,
                              (245, 190))  # fmt: skip

    def step(self, ticks: int = 1) -> None:
        """``ticks`` navigation periods of the vehicle, each with its MAVLink tick."""
        for _ in range(ticks):
            self.host.physics_ticks(10)
            self.host.navigation_tick()
            self.host.mavlink_tick(1.0)

    def replies(self) -> list:
        """The shell's answers sent since the last call."""
        out = [m for m, _ in self.link.sent if m.get_type() == "SERIAL_CONTROL"]
        self.link.sent.clear()
        return out

    def output(self, ticks_limit: int = 200) -> str:
        """What the shell printed, stepping until its prompt comes back (and all is sent)."""
        text = ""
        for _ in range(ticks_limit):
            text += "".join(bytes(m.data[: m.count]).decode() for m in self.replies())
            session = next(iter(self.shell.sessions.values()))[0]
            if text.endswith(PROMPT_END) and not session.output:
                return text
            time.sleep(0.001)  # the answers are paced on the wall clock
            self.step()
        raise AssertionError(f"no prompt after {text!r}")

    def run(self, line: str) -> str:
        """The output of ``line`` (echo and prompt removed)."""
        self.type(line + "\n")
        text = self.output()
        assert text.startswith(line + "\n"), text  # echoed as typed
        return text[len(line) + 1 : -len(PROMPT_END)]


@pytest.fixture
def shell():
    host = VehicleHost(instance=free_instance())
    try:
        h = Harness(host)
        h.step(50)  # a second: estimate, GPS and home ready
        h.type("\n")
        greeting = h.output()
        assert greeting.startswith("\nNuttShell (NSH)") and greeting.endswith(PROMPT_END)
        yield h
    finally:
        host.close()


def _field(text: str, name: str) -> float:
    match = re.search(rf"^    {name}: (\S+)", text, re.MULTILINE)
    assert match, f"{name} not in {text!r}"
    return float(match.group(1))


# -- the protocol ---------------------------------------------------------------------------


def test_answers_are_replies_of_at_most_70_bytes_to_the_requester(shell):
    shell.type("param show\n")
    text, replies = "", []
    for _ in range(400):
        batch = [(m, to) for m, to in shell.link.sent if m.get_type() == "SERIAL_CONTROL"]
        shell.link.sent.clear()
        replies += batch
        text += "".join(bytes(m.data[: m.count]).decode() for m, _ in batch)
        if text.endswith(PROMPT_END):
            break
        time.sleep(0.001)
        shell.step()
    assert text.endswith(PROMPT_END) and len(replies) > 10
    for msg, to in replies:
        assert msg.device == DEVICE and msg.flags == REPLY and 0 < msg.count <= CHUNK
        assert to == shell.ADDR
        assert all(b == 0 for b in msg.data[msg.count :])
        frame = msg.pack(shell.link.mav)
        assert frame[10 + 79 : 10 + 81] == bytes([245, 190])  # the target extension
        decoded = mavlink.MAVLink(None).parse_buffer(frame)[0]
        assert bytes(decoded.data[: decoded.count]) == bytes(msg.data[: msg.count])
    assert f" {len(shell.host.vehicle.params)}/" in text


def test_replies_and_other_devices_are_ignored(shell):
    shell.shell.handle(
        shell.message(b"help\n", REPLY | RESPOND), shell.ADDR, shell.link, (245, 190)
    )
    shell.shell.handle(shell.message(b"help\n", RESPOND, device=0), shell.ADDR, shell.link,
                       (245, 190))  # fmt: skip
    shell.step(3)
    assert shell.replies() == []


def test_a_message_for_another_system_is_ignored(shell):
    msg = shell.message(b"help\n")
    frame = bytearray(msg.get_msgbuf())
    # The MAVLink 2 extension (target system 42, component 1) after the 79-byte payload.
    payload = bytes(frame[10 : 10 + frame[1]]).ljust(79, b"\0") + bytes([42, 1])
    frame = frame[:1] + bytes([len(payload)]) + frame[2:10] + payload + b"\0\0"

    class Addressed:
        device, flags, count, data = msg.device, msg.flags, msg.count, msg.data

        def get_msgbuf(self):
            return bytes(frame)

    shell.shell.handle(Addressed(), shell.ADDR, shell.link, (245, 190))
    shell.step(2)
    assert shell.replies() == []


def test_without_respond_commands_run_unanswered_and_an_empty_message_ends_the_shell(shell):
    shell.type("commander arm\n", flags=0)  # a script that does not read the answers
    shell.step(3)
    assert shell.host.vehicle.armed and shell.replies() == []
    # MAVSDK sends a long command in pieces, RESPOND on the last one only: one line.
    line = "param show " + "X" * 70
    shell.type(line[:CHUNK], flags=0)
    shell.step(2)
    assert shell.replies() == []
    shell.type(line[CHUNK:] + "\n")
    text = shell.output()
    assert text.startswith(line[CHUNK:] + "\nSymbols: ") and " : " not in text  # no X*
    shell.shell.handle(shell.message(b"", 0), shell.ADDR, shell.link, (245, 190))
    assert shell.shell.sessions == {}
    shell.type("\n")
    assert shell.output().startswith("\nNuttShell (NSH)")  # a new shell


def test_line_editing_backspace_crlf_and_history(shell):
    shell.type("hepl\x7f\x7flp\r\n")
    text = shell.output()
    assert text.startswith("hepl" + "\b" + ERASE_EOL + "\b" + ERASE_EOL + "lp\n")
    assert "Builtin Apps:" in text and text.count(PROMPT_END) == 1  # \r\n ran it once
    shell.type("\x1b[A")  # arrow up: the last line again
    shell.step()
    recalled = "".join(bytes(m.data[: m.count]).decode() for m in shell.replies())
    assert recalled == "help"
    shell.type("\n")
    assert "Builtin Apps:" in shell.output()


def test_unknown_command_is_answered_as_nsh(shell):
    assert shell.run("foo bar") == "nsh: foo: command not found\n"


# -- the console ----------------------------------------------------------------------------


def test_help_lists_the_commands(shell):
    text = shell.run("help")
    for name in ("commander", "dmesg", "listener", "logger", "param", "top", "ver"):
        assert f"  {name}\n" in text


def test_ver_all_names_the_px4_version_and_the_git_commit(shell):
    text = shell.run("ver all")
    assert "HW arch: PX4_SITL\n" in text
    assert re.search(r"^PX4 version: Release \d+\.\d+\.\d+ \(\d+\)$", text, re.MULTILINE)
    git = re.search(r"^PX4 git-hash: ([0-9a-f]{40})$", text, re.MULTILINE)
    assert git, text
    assert shell.run("ver git").startswith(f"PX4 git-hash: {git.group(1)}\n")


def test_param_show_filters_as_px4(shell):
    params = shell.host.vehicle.params
    text = shell.run("param show mpc_xy*")
    names = re.findall(r"^x [ +] (\S+) \[(\d+),\d+\] : ", text, re.MULTILINE)
    expected = [n for n in params if n.startswith("MPC_XY")]
    assert [n for n, _ in names] == expected
    assert all(int(i) == params.index(n) for n, i in names)
    assert text.startswith("Symbols: x = used, + = saved, * = unsaved\n")
    assert text.endswith(f"\n {len(params)}/{len(params)} parameters used.\n")
    assert shell.run("param show MPC_XY").count(" : ") == 0  # no wildcard: the full name


def test_param_set_echoes_as_a_client_set_and_refuses_out_of_range(shell):
    params = shell.host.vehicle.params
    name = "MPC_XY_VEL_MAX"
    d = params.definition(name)
    old, new = params[name], (params[name] + d.min) / 2
    broadcasts = []
    shell.shell.console.broadcast_param = broadcasts.append  # the echo to every link
    text = shell.run(f"param set {name} {new}")
    assert text == f"  {name}: curr: {old:.4f} -> new: {new:.4f}\n"
    assert params[name] == pytest.approx(new) and broadcasts == [name]
    assert shell.run(f"param get {name}") == f"{params[name]:.4f}\n"
    text = shell.run(f"param set {name} {d.max + 1}")
    assert text.startswith("ERROR [param] Parameter not set: ") and "outside its range" in text
    assert params[name] == pytest.approx(new) and broadcasts == [name]
    assert (
        shell.run("param set NOT_A_PARAM 1") == "ERROR [param] Parameter NOT_A_PARAM not found.\n"
    )


def test_param_set_of_an_integer_goes_bytewise(shell, monkeypatch):
    params = shell.host.vehicle.params
    name = next(
        n for n in params
        if params.definition(n).type is ParamType.INT32 and n != "MAV_SYS_ID"
        and params.definition(n).max > params[n]
    )  # fmt: skip
    frames = []
    original = ParamService.set

    def spy(self, msg, broadcast, error=None):
        frames.append(bytes(msg.get_msgbuf()))
        return original(self, msg, broadcast, error)

    monkeypatch.setattr(ParamService, "set", spy)
    value = params[name] + 1
    assert shell.run(f"param set {name} {value}").endswith(f"-> new: {value}\n")
    assert params[name] == value
    (frame,) = frames
    assert struct.unpack("<i", frame[10:14])[0] == value  # the integer's bytes, as PX4's


def test_listener_prints_the_local_position_as_px4(shell):
    text = shell.run("listener vehicle_local_position")
    assert text.startswith("\nTOPIC: vehicle_local_position\n vehicle_local_position\n")
    pos = shell.host.vehicle.estimate.position_ned[0]
    for axis, value in zip("xyz", pos, strict=True):
        assert _field(text, axis) == pytest.approx(float(value), abs=1e-5)
    assert re.search(r"^    timestamp: \d+ \(0\.000000 seconds ago\)$", text, re.MULTILINE)
    assert "    xy_valid: True\n" in text


def test_listener_n_records_and_unknown_topics(shell):
    text = shell.run("listener vehicle_attitude -n 3")
    assert [int(n) for n in re.findall(r"TOPIC: vehicle_attitude instance 0 #(\d)", text)] == [
        1, 2, 3,
    ]  # fmt: skip
    stamps = [int(s) for s in re.findall(r"timestamp: (\d+)", text)]
    assert stamps == sorted(set(stamps))  # one record a tick, each newer
    assert "(Roll: " in text
    assert (
        shell.run("listener no_such_topic")
        == "Topic no_such_topic did not match any known topics\n"
    )
    usage = shell.run("listener")
    for name in ("vehicle_local_position", "vehicle_status", "battery_status", "sensor_combined"):
        assert f"   {name}\n" in usage


def test_listener_of_a_long_run_ends_on_a_key(shell):
    shell.type("listener sensor_combined 1000\n")
    shell.step(3)
    shell.type("q")
    text = shell.output()
    assert text.count("TOPIC: sensor_combined") < 20 and text.endswith(PROMPT_END)


def test_commander_arm_and_disarm_through_the_flight_stack(shell):
    vehicle = shell.host.vehicle
    assert "Disarmed" in shell.run("commander status")
    text = shell.run("commander arm")
    assert text.endswith("INFO  [commander] arm: accepted\n") and vehicle.armed
    assert "INFO  [commander] Armed\n" in shell.run("commander status")
    text = shell.run("commander disarm")
    assert text.endswith("INFO  [commander] disarm: accepted\n") and not vehicle.armed
    # The wire saw no COMMAND_ACK of them: their results were the shell's.
    assert not [m for m, _ in shell.link.sent if m.get_type() == "COMMAND_ACK"]
    assert "command denied" not in text
    assert shell.run("commander mode auto:nothing") == (
        "ERROR [commander] argument auto:nothing unsupported.\n"
    )


def test_commander_refusal_prints_the_reason(shell):
    text = shell.run("commander mode offboard")  # no setpoint stream
    assert text == (
        "ERROR [commander] Switching to OFFBOARD denied: no setpoints\n"
        "ERROR [commander] mode offboard: denied\n"
    )
    assert shell.host.vehicle.mode.name != "OFFBOARD"


def test_dmesg_top_and_logger_status(shell):
    shell.run("commander arm")
    shell.run("commander disarm")
    dmesg = shell.run("dmesg")
    assert "INFO  [vehicle] Armed by external command\n" in dmesg
    assert dmesg.index("Armed") < dmesg.index("Disarmed")
    top = shell.run("top once")
    assert re.search(r"^CPU usage: [\d.]+% tasks", top, re.MULTILINE)
    assert re.search(r"^Speed factor: 1\.00 ", top, re.MULTILINE)
    assert shell.run("logger status").startswith(("INFO  [logger]", "ERROR [logger]", "WARN"))


# -- over the wire --------------------------------------------------------------------------


def _wire_output(client: MavlinkClient, timeout_s: float = 30.0) -> str:
    """SERIAL_CONTROL answers until the prompt comes back."""
    text, deadline = "", time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = client.recv("SERIAL_CONTROL", 0.5, lambda m: m.count != 0)
        if m is not None:
            text += bytes(m.data[: m.count]).decode()
            if text.endswith(PROMPT_END):
                return text
    raise AssertionError(f"no prompt after {text!r}")


def _shell_write(client: MavlinkClient, text: str) -> None:
    """As PX4's mavlink_shell.py writes: 70 bytes a message, EXCLUSIVE | RESPOND."""
    data = text.encode()
    while data:
        n = min(len(data), CHUNK)
        client.conn.mav.serial_control_send(
            10, EXCLUSIVE | RESPOND, 0, 0, n, list(data[:n]) + [0] * (CHUNK - n)
        )
        data = data[n:]


@pytest.mark.slow
def test_pymavlink_drives_the_shell_as_mavlink_shell_py(sitl_factory):
    vehicle = sitl_factory(speed_factor=1.0)
    client = MavlinkClient(
        f"udpout:127.0.0.1:{instance_ports(vehicle.instance)[1]}", vehicle.sysid, ids=(255, 190)
    )
    try:
        client.wait_armable(30)
        _shell_write(client, "\n")  # mavlink_shell.py: make sure the shell is started
        assert "NuttShell (NSH)" in _wire_output(client)
        _shell_write(client, "listener vehicle_local_position\n")
        text = _wire_output(client)
        assert "TOPIC: vehicle_local_position" in text
        local = client.recv("LOCAL_POSITION_NED", 5)
        assert local is not None
        assert _field(text, "z") == pytest.approx(local.z, abs=0.1)
        _shell_write(client, "param set MPC_XY_VEL_MAX 9.5\n")
        client.last.pop("PARAM_VALUE", None)
        assert "-> new: 9.5000" in _wire_output(client)
        echo = client.last.get("PARAM_VALUE") or client.recv("PARAM_VALUE", 5)
        assert echo is not None and echo.param_id == "MPC_XY_VEL_MAX"  # as a client's set
        assert echo.param_value == pytest.approx(9.5)
        _shell_write(client, "commander arm\n")
        assert "arm: accepted" in _wire_output(client)
        assert client.wait_heartbeat(lambda h: h.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 10)
        _shell_write(client, "commander disarm\n")
        assert "disarm: accepted" in _wire_output(client)
        assert client.wait_heartbeat(
            lambda h: not h.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 10
        )
        _shell_write(client, "nosuchcmd\n")
        assert "nsh: nosuchcmd: command not found\n" in _wire_output(client)
        client.conn.mav.serial_control_send(10, 0, 0, 0, 0, [0] * CHUNK)  # close
    finally:
        client.close()


def _position_fields(text: str) -> tuple[float, float, float]:
    return tuple(_field(text, axis) for axis in "xyz")  # type: ignore[return-value]


async def _classic_shell(url: str) -> dict:
    from mavsdk_grpc.shell import Device
    from mavsdk_helpers import classic_system, first

    async with classic_system(url) as drone:
        await first(drone.telemetry.health(), lambda h: h.is_local_position_ok, 30)
        received: list[str] = []

        async def collect():
            async for r in drone.shell.receive():
                received.append(r.data)

        task = asyncio.ensure_future(collect())
        await asyncio.sleep(0.5)  # subscribed before the first command (MAVSDK sets RESPOND)

        async def run(line: str) -> str:
            received.clear()
            await drone.shell.send(line, Device.SHELL)
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                text = "".join(received)
                if line in text and text.rstrip().endswith(MAVSDK_PROMPT):
                    return text
                await asyncio.sleep(0.05)
            raise AssertionError(f"no prompt after {''.join(received)!r}")

        try:
            listen = await run("listener vehicle_local_position 1")
            pv = await first(drone.telemetry.position_velocity_ned(), lambda p: True, 5)
            result = {
                "listener": listen,
                "telemetry": (pv.position.north_m, pv.position.east_m, pv.position.down_m),
                "set": await run("param set MPC_XY_VEL_MAX 9.5"),
                "get": await run("param get MPC_XY_VEL_MAX"),
                "unknown": await run("nosuchcmd"),
                "param_value": await drone.param.get_param_float("MPC_XY_VEL_MAX"),
            }
        finally:
            task.cancel()
        return result


def _check_mavsdk_results(r: dict) -> None:
    assert "TOPIC: vehicle_local_position" in r["listener"]
    for shell_value, telemetry_value in zip(_position_fields(r["listener"]), r["telemetry"],
                                            strict=True):  # fmt: skip
        assert shell_value == pytest.approx(telemetry_value, abs=0.1)
    assert "-> new: 9.5000" in r["set"]
    assert "\n9.5000\n" in r["get"]
    assert "nsh: nosuchcmd: command not found" in r["unknown"]
    assert r["param_value"] == pytest.approx(9.5)


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@pytest.mark.sitl(speed_factor=1.0)
def test_mavsdk_classic_shell_listener_param_and_unknown_command(sitl):
    pytest.importorskip("mavsdk_grpc")
    _check_mavsdk_results(asyncio.run(_classic_shell(sitl.url)))


@pytest.mark.slow
@pytest.mark.sitl(speed_factor=1.0)
def test_mavsdk_native_shell_listener_param_and_unknown_command(sitl):
    pytest.importorskip("mavsdk")
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.shell import Device, Shell
    from mavsdk.plugins.telemetry import Telemetry
    from mavsdk_helpers import native_system, wait_for

    with native_system(sitl.url) as system:
        telemetry = Telemetry(system)
        shell = Shell(system)
        received: list[str] = []
        shell.subscribe_receive(lambda r, _ud: received.append(r.data))
        wait_for(lambda: telemetry.health().is_local_position_ok, 30, "local position")

        def run(line: str) -> str:
            received.clear()
            shell.send(line, Device.SHELL)
            return wait_for(
                lambda: (t := "".join(received)) and line in t
                and t.rstrip().endswith(MAVSDK_PROMPT) and t,
                30, f"the prompt after {line!r}",
            )  # fmt: skip

        listen = run("listener vehicle_local_position 1")
        pv = telemetry.position_velocity_ned()
        result = {
            "listener": listen,
            "telemetry": (pv.position.north_m, pv.position.east_m, pv.position.down_m),
            "set": run("param set MPC_XY_VEL_MAX 9.5"),
            "get": run("param get MPC_XY_VEL_MAX"),
            "unknown": run("nosuchcmd"),
            "param_value": Param(system).get_param_float("MPC_XY_VEL_MAX"),
        }
    _check_mavsdk_results(result)


def test_commander_takeoff_and_land(shell):
    vehicle = shell.host.vehicle
    shell.run("commander arm")
    assert shell.run("commander takeoff").endswith("INFO  [commander] takeoff: accepted\n")
    shell.step(250)  # 5 s
    assert -vehicle.estimate.position_ned[0][2] > 1.0
    assert "navigation mode: AUTO_" in shell.run("commander status")
    assert shell.run("commander land").endswith("INFO  [commander] land: accepted\n")
    assert "navigation mode: AUTO_LAND\n" in shell.run("commander status")


def test_a_command_waits_while_its_output_is_not_sent(shell):
    session = next(iter(shell.shell.sessions.values()))[0]
    shell.type("listener vehicle_local_position -n 50\n")
    for _ in range(20):
        shell.step()  # no wall time passes: the answers' budget runs out
    assert len(session.output) < 3 * 4096
    assert shell.output().count("TOPIC: vehicle_local_position instance 0") == 50


@pytest.mark.slow
def test_a_shell_session_replays_bit_for_bit(sitl_factory, tmp_path):
    logs = tmp_path / "logs"
    vehicle = sitl_factory(speed_factor=1.0, extra=["--log-dir", str(logs)])
    client = MavlinkClient(
        f"udpout:127.0.0.1:{instance_ports(vehicle.instance)[1]}", vehicle.sysid, ids=(255, 190)
    )
    try:
        client.wait_armable(30)
        for line in ("", "listener vehicle_attitude", "param set MPC_XY_VEL_MAX 9.5",
                     "commander arm", "listener vehicle_local_position -n 3",
                     "commander disarm", "dmesg"):  # fmt: skip
            _shell_write(client, line + "\n")
            _wire_output(client)
    finally:
        client.close()
    assert vehicle.stop() == 0
    (log,) = logs.glob("*.replay")
    (tlog,) = logs.glob("*.tlog")
    out = tmp_path / "again"
    command = [sys.executable, "-m", "autopilot.vehicle.cli", "--replay", str(log)]
    done = subprocess.run(
        [*command, "--log-dir", str(out)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert (out / tlog.name).read_bytes() == tlog.read_bytes()
    recorded = mavutil.mavlink_connection(str(tlog))
    replies = []
    while (m := recorded.recv_match(type="SERIAL_CONTROL")) is not None:
        replies.append(bytes(m.data[: m.count]).decode())
    recorded.close()
    assert "arm: accepted" in "".join(replies)


@pytest.mark.slow
@needs_mavproxy
def test_mavproxy_nsh_module(sitl_factory, tmp_path):
    vehicle = sitl_factory(speed_factor=1.0)
    with MavproxySession(instance_ports(vehicle.instance)[1], tmp_path) as mavproxy:
        mavproxy.wait_for("online system")
        mavproxy.send("module load nsh")
        mavproxy.wait_for("Loaded module nsh")
        mavproxy.send("nsh start")  # MAVProxy's lines end in \r\n; it polls with empty messages
        mavproxy.send("listener vehicle_status")
        mavproxy.wait_for("TOPIC: vehicle_status")
        mavproxy.wait_for("    arming_state: 1")
        mavproxy.send("nosuchcmd")
        mavproxy.wait_for("nsh: nosuchcmd: command not found")
        assert mavproxy.output.count("nsh: nosuchcmd") == 1  # \r\n runs the line once
        mavproxy.send(".")  # leaves the shell
    assert vehicle.alive()
