"""``pida-gcs``: a command-line ground station for one vehicle.

    pida-gcs [--instance N | --url URL --sysid S] [--signing-key FILE] COMMAND ...

    status [--watch]              mode, armed, landed state, position, battery, health
    arm | disarm [--force]
    takeoff [--alt M] [--arm] [--wait]  M above home (default MIS_TAKEOFF_ALT); --arm
                                  arms after it, as QGC does
    land [--wait] | rtl [--wait] | hold
    goto NORTH EAST UP [--wait]   metres from home (local NED, up positive)
    orbit RADIUS [--speed V] [--direction cw|ccw] [--yaw center|initial|free|tangent]
          [--center N E] [--up U] circle a point (DO_ORBIT; default round where it is)
    mode NAME                     hold, position, altitude, land, rtl, takeoff, mission, ...
    param get NAME | param set NAME VALUE | param list
    param save FILE [--format mavproxy|qgc] | param load FILE   (both formats load)
    mission upload|download FILE.plan | mission start [--wait] | mission pause|clear
                                  QGroundControl plans (see groundstation/mission_cli.py)
    offboard goto NORTH EAST UP [--yaw DEG] | offboard velocity VN VE VUP --for S
                                  streamed setpoints (see groundstation/offboard_cli.py)
    approach start [--distance M] [--n N] [--wait] | approach stop | approach watch
                                  the vision approach (see groundstation/approach_cli.py)
    autotune [--wait] | autotune stop
                                  tune the PIDA gains in flight, as QGC's PID tuning
                                  page (see groundstation/autotune_cli.py)
    log list | log download N [-o FILE] | log plot FILE.ulg [-o DIR]
                                  flight logs (ULog; see groundstation/log_cli.py);
                                  plot needs no vehicle

By default it talks to the GCS link of instance N (it sends to UDP 18570+N, so the
vehicle learns it as a peer and a QGC on 14550 keeps working). Refusals print the
vehicle's reason. Exit status: 0 done, 1 refused or failed, 2 bad usage, 3 timeout (no
vehicle, no answer, or a --wait that did not finish).
"""

from __future__ import annotations

import argparse
import math
import struct
import sys
import time

from common.signing_key import SigningKeyError, read_key_file
from groundstation import approach_cli, autotune_cli, log_cli, mission_cli, offboard_cli
from groundstation.mavlink_client import (
    MavlinkClient,
    float_as_int,
    int_as_float,
    mavlink,
)

PROG = "pida-gcs"
EXIT_OK, EXIT_REFUSED, EXIT_USAGE, EXIT_TIMEOUT = 0, 1, 2, 3

MODES = {
    "position": (3, 0),
    "altitude": (2, 0),
    "manual": (1, 0),
    "stabilized": (7, 0),
    "offboard": (6, 0),
    "takeoff": (4, 2),
    "hold": (4, 3),
    "loiter": (4, 3),
    "mission": (4, 4),
    "rtl": (4, 5),
    "land": (4, 6),
    "approach": (4, 8),
}
MODE_NAMES = {
    (1, 0): "Manual",
    (2, 0): "Altitude",
    (3, 0): "Position",
    (3, 1): "Orbit",
    (4, 1): "Ready",
    (4, 2): "Takeoff",
    (4, 3): "Hold",
    (4, 4): "Mission",
    (4, 5): "Return",
    (4, 6): "Land",
    (4, 8): "Approach",
    (6, 0): "Offboard",
    (7, 0): "Stabilized",
}
LANDED = {0: "undefined", 1: "on ground", 2: "in air", 3: "taking off", 4: "landing"}
RESULTS = {
    1: "temporarily rejected",
    2: "denied",
    3: "unsupported",
    4: "failed",
    5: "in progress",
    6: "cancelled",
}
_nan = math.nan


class GcsError(Exception):
    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:
        sys.stderr.write(f"{PROG}: error: {message}\n")
        raise SystemExit(EXIT_USAGE)


def mode_name(custom_mode: int) -> str:
    key = ((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)
    if key[0] != 4:
        key = (key[0], 0)
    return MODE_NAMES.get(key, f"unknown ({key[0]}.{key[1]})")


def _refusal(client: MavlinkClient, what: str, result: int) -> GcsError:
    # The vehicle sends its reason as STATUSTEXT right after the ACK.
    text = client.recv("STATUSTEXT", 0.3)
    reason = f": {text.text}" if text is not None else ""
    return GcsError(f"{what} {RESULTS.get(result, f'result {result}')}{reason}", EXIT_REFUSED)


def _command(client: MavlinkClient, what: str, cmd: int, *params: float) -> None:
    ack = client.command(cmd, *params)
    if ack is None:
        raise GcsError(f"{what}: no answer from the vehicle", EXIT_TIMEOUT)
    if ack.result != mavlink.MAV_RESULT_ACCEPTED:
        raise _refusal(client, what, ack.result)


def _wait_for(client: MavlinkClient, kind: str, cond, timeout_s: float, what: str):
    msg = client.recv(kind, timeout_s, cond)
    if msg is None:
        raise GcsError(f"timed out waiting for {what}", EXIT_TIMEOUT)
    return msg


def _wait_disarmed(client: MavlinkClient, timeout_s: float) -> None:
    _wait_for(
        client,
        "HEARTBEAT",
        lambda m: (
            m.get_srcComponent() == 1 and not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        ),
        timeout_s,
        "the vehicle to land and disarm",
    )


def _home(client: MavlinkClient):
    _command(client, "home request", mavlink.MAV_CMD_REQUEST_MESSAGE, 242)
    return _wait_for(client, "HOME_POSITION", None, 3.0, "the home position")


# -- commands ----------------------------------------------------------------------------------


def cmd_status(client: MavlinkClient, args) -> None:
    while True:
        hb = _wait_for(client, "HEARTBEAT", lambda m: m.get_srcComponent() == 1, 3, "status")
        pos = _wait_for(client, "GLOBAL_POSITION_INT", None, 3, "position")
        sys_status = _wait_for(client, "SYS_STATUS", None, 3, "health")
        state = client.recv("EXTENDED_SYS_STATE", 2)
        armed = bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        health = sys_status.onboard_control_sensors_health
        ready = bool(health & mavlink.MAV_SYS_STATUS_PREARM_CHECK)
        landed = LANDED.get(state.landed_state, "?") if state is not None else "?"
        print(
            f"mode {mode_name(hb.custom_mode)} | {'armed' if armed else 'disarmed'} | {landed}"
            f" | lat {pos.lat * 1e-7:.7f} lon {pos.lon * 1e-7:.7f}"
            f" alt {pos.alt * 1e-3:.2f} m (rel {pos.relative_alt * 1e-3:.2f} m)"
            f" | battery {sys_status.voltage_battery * 1e-3:.2f} V"
            f" {sys_status.battery_remaining}% | {'ready to arm' if ready else 'not ready'}"
            f" | time {pos.time_boot_ms * 1e-3:.1f} s",
            flush=True,
        )
        if not args.watch:
            return
        time.sleep(1.0)


def cmd_arm(client: MavlinkClient, _args) -> None:
    _command(client, "arming", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)


def cmd_disarm(client: MavlinkClient, args) -> None:
    _command(
        client, "disarming", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if args.force else 0
    )


def cmd_takeoff(client: MavlinkClient, args) -> None:
    alt = _nan
    if args.alt is not None:
        alt = _home(client).altitude * 1e-3 + args.alt
    _command(client, "takeoff", mavlink.MAV_CMD_NAV_TAKEOFF, _nan, 0, 0, _nan, _nan, _nan, alt)
    if args.arm:
        # QGC's order: the vehicle waits in Takeoff mode and climbs as soon as it is armed.
        cmd_arm(client, args)
    if args.wait:
        hold = (4 << 16) | (3 << 24)
        armed_flag = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        msg = _wait_for(
            client,
            "HEARTBEAT",
            lambda m: (
                m.get_srcComponent() == 1
                and (m.custom_mode == hold or not m.base_mode & armed_flag)
            ),
            args.timeout,
            "the takeoff to finish",
        )
        if not msg.base_mode & armed_flag:
            raise GcsError("takeoff: the vehicle is not armed (or disarmed itself)", EXIT_REFUSED)


def cmd_land(client: MavlinkClient, args) -> None:
    _command(client, "landing", mavlink.MAV_CMD_NAV_LAND, *([_nan] * 7))
    if args.wait:
        _wait_disarmed(client, args.timeout)


def cmd_rtl(client: MavlinkClient, args) -> None:
    _command(client, "return", mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 5)
    if args.wait:
        _wait_disarmed(client, args.timeout)


def cmd_hold(client: MavlinkClient, _args) -> None:
    _command(client, "hold", mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3)


def cmd_mode(client: MavlinkClient, args) -> None:
    main, sub = MODES[args.name]
    _command(client, f"mode {args.name}", mavlink.MAV_CMD_DO_SET_MODE, 1, main, sub)


def _from_home(home, north: float, east: float) -> tuple[int, int]:
    """Latitude and longitude (degE7) of the point ``north``/``east`` metres from home, on
    PX4's spherical projection (small distances)."""
    r = 6371000.0
    lat0 = math.radians(home.latitude * 1e-7)
    lat = home.latitude * 1e-7 + math.degrees(north / r)
    lon = home.longitude * 1e-7 + math.degrees(east / (r * math.cos(lat0)))
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def cmd_goto(client: MavlinkClient, args) -> None:
    home = _home(client)
    lat, lon = _from_home(home, args.north, args.east)
    alt = home.altitude * 1e-3 + args.up
    client.conn.mav.command_int_send(
        client.target, 1, mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_CMD_DO_REPOSITION, 0, 0,
        -1, 1, 0, _nan, lat, lon, alt,
    )  # fmt: skip
    ack = client.recv("COMMAND_ACK", 2.0, lambda m: m.command == mavlink.MAV_CMD_DO_REPOSITION)
    if ack is None:
        raise GcsError("goto: no answer from the vehicle", EXIT_TIMEOUT)
    if ack.result != mavlink.MAV_RESULT_ACCEPTED:
        raise _refusal(client, "goto", ack.result)
    if args.wait:
        target = (args.north + home.x, args.east + home.y, -args.up + home.z)
        _wait_for(
            client,
            "LOCAL_POSITION_NED",
            lambda m: math.dist((m.x, m.y, m.z), target) < 1.0,
            args.timeout,
            "the vehicle to arrive",
        )


#: ``orbit --yaw`` names of MAVLink's ORBIT_YAW_BEHAVIOUR.
ORBIT_YAW = {"center": 0, "initial": 1, "free": 2, "tangent": 3}


def cmd_orbit(client: MavlinkClient, args) -> None:
    """DO_ORBIT round ``--center N E`` (m from home; default: where the vehicle is)."""
    lat = lon = 0  # COMMAND_INT's "here"
    alt = _nan
    if args.center is not None or args.up is not None:
        home = _home(client)
        if args.center is not None:
            lat, lon = _from_home(home, *args.center)
        if args.up is not None:
            alt = home.altitude * 1e-3 + args.up
    radius = args.radius if args.direction == "cw" else -args.radius
    yaw = ORBIT_YAW[args.yaw] if args.yaw is not None else _nan
    ack = client.command_int(
        mavlink.MAV_CMD_DO_ORBIT,
        mavlink.MAV_FRAME_GLOBAL_INT,
        [radius, args.speed, yaw, _nan],
        lat,
        lon,
        alt,
    )
    if ack is None:
        raise GcsError("orbit: no answer from the vehicle", EXIT_TIMEOUT)
    if ack.result != mavlink.MAV_RESULT_ACCEPTED:
        raise _refusal(client, "orbit", ack.result)
    print(f"orbiting: radius {args.radius:g} m {args.direction}")


def _param_value(msg) -> str:
    if msg.param_type == mavlink.MAV_PARAM_TYPE_INT32:
        return str(float_as_int(msg.param_value))
    return f"{msg.param_value:g}"


def _download_params(client: MavlinkClient) -> list:
    """Every PARAM_VALUE of the vehicle's full list, in index order."""
    client.conn.mav.param_request_list_send(client.target, 1)
    seen: dict[int, object] = {}
    count = None
    while count is None or len(seen) < count:
        msg = client.recv("PARAM_VALUE", 3.0)
        if msg is None:
            raise GcsError("parameter list incomplete: timed out", EXIT_TIMEOUT)
        count = msg.param_count
        seen[msg.param_index] = msg
    return [msg for _, msg in sorted(seen.items())]


def _save_params(client: MavlinkClient, path: str, fmt: str) -> None:
    """Write the vehicle's parameters as MAVProxy (``NAME VALUE``) or QGC (tab) lines."""
    params = _download_params(client)
    if fmt == "qgc":
        lines = [
            f"# Onboard parameters for Vehicle {client.target}",
            "#",
            "# Stack: PX4 Pro",
            "# Vehicle: Multi-Rotor",
            "#",
            "# Vehicle-Id Component-Id Name Value Type",
            *(
                f"{client.target}\t1\t{m.param_id}\t{_param_value(m)}\t{m.param_type}"
                for m in params
            ),
        ]
    else:
        lines = [f"{m.param_id:<16} {_param_value(m)}" for m in params]
    try:
        with open(path, "w") as f:
            f.write("\n".join(lines) + "\n")
    except OSError as exc:
        raise GcsError(f"cannot write {path}: {exc.strerror}", EXIT_REFUSED) from None
    print(f"saved {len(params)} parameters to {path}")


def _load_params(client: MavlinkClient, path: str) -> None:
    """Set every parameter of a MAVProxy or QGC file that differs from the vehicle's."""
    from common.param_file import ParamError, read_param_file

    try:
        wanted = read_param_file(path)
    except ParamError as exc:
        raise GcsError(str(exc), EXIT_USAGE) from None
    current = {m.param_id: m for m in _download_params(client)}
    unknown = [name for name in wanted if name not in current]
    refused, changed = [], 0
    for name, value in wanted.items():
        msg = current.get(name)
        if msg is None:
            continue
        int_type = msg.param_type == mavlink.MAV_PARAM_TYPE_INT32
        if int_type and value != int(value):
            refused.append(name)
            continue
        wire = int_as_float(int(value)) if int_type else float(value)
        if struct.pack("<f", msg.param_value) == struct.pack("<f", wire):
            continue
        echo = client.param_set(name, wire, msg.param_type)
        if echo is None or struct.pack("<f", echo.param_value) != struct.pack("<f", wire):
            refused.append(name)
        else:
            changed += 1
    print(f"loaded {path}: {changed} changed, {len(wanted) - changed - len(refused) - len(unknown)}"
          " already set")  # fmt: skip
    problems = []
    if unknown:
        problems.append(f"unknown {', '.join(unknown)}")
    if refused:
        problems.append(f"refused {', '.join(refused)}")
    if problems:
        raise GcsError(f"param load: {'; '.join(problems)}", EXIT_REFUSED)


def cmd_param(client: MavlinkClient, args) -> None:
    if args.action == "list":
        for msg in _download_params(client):
            print(f"{msg.param_id} {_param_value(msg)}")
        return
    if args.action in ("save", "load"):
        if args.name is None:
            raise GcsError(f"param {args.action} needs a FILE", EXIT_USAGE)
        if args.action == "save":
            _save_params(client, args.name, args.format)
        else:
            _load_params(client, args.name)
        return
    if args.name is None:
        raise GcsError(f"param {args.action} needs a NAME", EXIT_USAGE)
    current = client.param_get(args.name)
    if current is None:
        raise GcsError(f"no parameter {args.name} (or no answer)", EXIT_TIMEOUT)
    if args.action == "get":
        print(f"{current.param_id} {_param_value(current)}")
        return
    if args.value is None:
        raise GcsError("param set needs a VALUE", EXIT_USAGE)
    try:
        if current.param_type == mavlink.MAV_PARAM_TYPE_INT32:
            wire = int_as_float(int(args.value))
        else:
            wire = float(args.value)
    except ValueError:
        raise GcsError(f"{args.name}: not a valid value: {args.value!r}", EXIT_USAGE) from None
    echo = client.param_set(args.name, wire, current.param_type)
    if echo is None:
        raise GcsError(f"setting {args.name}: no answer", EXIT_TIMEOUT)
    if struct.pack("<f", echo.param_value) != struct.pack("<f", wire):
        text = client.recv("STATUSTEXT", 0.3)
        why = f": {text.text}" if text is not None else ""
        raise GcsError(f"{args.name} refused, still {_param_value(echo)}{why}", EXIT_REFUSED)
    print(f"{echo.param_id} {_param_value(echo)}")


def cmd_mission(client: MavlinkClient, args) -> None:
    try:
        mission_cli.run(client, args)
    except mission_cli.MissionCommandError as exc:
        raise GcsError(str(exc), exc.code) from None


def cmd_offboard(client: MavlinkClient, args) -> None:
    try:
        offboard_cli.run(client, args)
    except offboard_cli.OffboardCommandError as exc:
        raise GcsError(str(exc), exc.code) from None


def cmd_autotune(client: MavlinkClient, args) -> None:
    try:
        autotune_cli.run(client, args)
    except autotune_cli.AutotuneCommandError as exc:
        raise GcsError(str(exc), exc.code) from None


def cmd_log(client: MavlinkClient | None, args) -> None:
    try:
        log_cli.run(client, args)
    except log_cli.LogCommandError as exc:
        raise GcsError(str(exc), exc.code) from None


def cmd_approach(client: MavlinkClient, args) -> None:
    try:
        approach_cli.run(client, args)
    except approach_cli.ApproachCommandError as exc:
        raise GcsError(str(exc), exc.code) from None


# -- entry point -------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="Command-line ground station for a pida-sitl vehicle.")
    p.add_argument("--instance", type=int, default=0, help="SITL instance (default 0)")
    p.add_argument("--url", help="pymavlink URL instead of the instance's GCS link")
    p.add_argument("--sysid", type=int, help="vehicle system id (default instance + 1)")
    p.add_argument("--timeout", type=float, default=120.0, help="wall seconds for --wait")
    p.add_argument(
        "--signing-key",
        metavar="FILE",
        help="sign every frame with this MAVLink 2 key (32 bytes, or 64 hex digits)",
    )
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    s = sub.add_parser("status")
    s.add_argument("--watch", action="store_true")
    s.set_defaults(fn=cmd_status)
    sub.add_parser("arm").set_defaults(fn=cmd_arm)
    s = sub.add_parser("disarm")
    s.add_argument("--force", action="store_true")
    s.set_defaults(fn=cmd_disarm)
    s = sub.add_parser("takeoff")
    s.add_argument("--alt", type=float, help="metres above home")
    s.add_argument("--arm", action="store_true", help="arm after the takeoff command")
    s.add_argument("--wait", action="store_true")
    s.set_defaults(fn=cmd_takeoff)
    for name, fn in (("land", cmd_land), ("rtl", cmd_rtl)):
        s = sub.add_parser(name)
        s.add_argument("--wait", action="store_true")
        s.set_defaults(fn=fn)
    sub.add_parser("hold").set_defaults(fn=cmd_hold)
    s = sub.add_parser("mode")
    s.add_argument("name", choices=sorted(MODES))
    s.set_defaults(fn=cmd_mode)
    s = sub.add_parser("goto")
    s.add_argument("north", type=float)
    s.add_argument("east", type=float)
    s.add_argument("up", type=float)
    s.add_argument("--wait", action="store_true")
    s.set_defaults(fn=cmd_goto)
    s = sub.add_parser("orbit", help="circle a point (DO_ORBIT)")
    s.add_argument("radius", type=float, help="m")
    s.add_argument("--speed", type=float, default=_nan, help="m/s along the circle")
    s.add_argument("--direction", choices=("cw", "ccw"), default="cw", help="seen from above")
    s.add_argument("--yaw", choices=sorted(ORBIT_YAW), help="nose (default MC_ORBIT_YAW_MOD)")
    s.add_argument("--center", type=float, nargs=2, metavar=("N", "E"), help="m from home")
    s.add_argument("--up", type=float, help="height above home, m (default: current)")
    s.set_defaults(fn=cmd_orbit)
    s = sub.add_parser("param")
    s.add_argument("action", choices=("get", "set", "list", "save", "load"))
    s.add_argument("name", nargs="?", help="parameter NAME (get, set) or FILE (save, load)")
    s.add_argument("value", nargs="?")
    s.add_argument("--format", choices=("mavproxy", "qgc"), default="mavproxy", help="for save")
    s.set_defaults(fn=cmd_param)
    s = sub.add_parser("mission")
    mission_cli.add_arguments(s)
    s.set_defaults(fn=cmd_mission)
    s = sub.add_parser("offboard")
    offboard_cli.add_arguments(s)
    s.set_defaults(fn=cmd_offboard)
    s = sub.add_parser("approach")
    approach_cli.add_arguments(s)
    s.set_defaults(fn=cmd_approach)
    s = sub.add_parser("autotune", help="tune the PIDA gains in flight (DO_AUTOTUNE_ENABLE)")
    autotune_cli.add_arguments(s)
    s.set_defaults(fn=cmd_autotune)
    s = sub.add_parser("log", help="flight logs: list, download, plot")
    s.set_defaults(fn=cmd_log)
    log_cli.add_arguments(s)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not getattr(args, "needs_vehicle", True):  # reads files only (log plot)
        try:
            args.fn(None, args)
        except GcsError as exc:
            sys.stderr.write(f"{PROG}: error: {exc}\n")
            return exc.code
        return EXIT_OK
    url = args.url or f"udpout:127.0.0.1:{18570 + args.instance}"
    sysid = args.sysid if args.sysid is not None else args.instance + 1
    try:
        key = None if args.signing_key is None else read_key_file(args.signing_key)
    except SigningKeyError as exc:
        sys.stderr.write(f"{PROG}: error: {exc}\n")
        return 2
    try:
        client = MavlinkClient(url, sysid, ids=(255, 190), connect_timeout=5.0, signing_key=key)
    except TimeoutError as exc:
        sys.stderr.write(f"{PROG}: error: {exc}\n")
        return EXIT_TIMEOUT
    try:
        args.fn(client, args)
    except GcsError as exc:
        sys.stderr.write(f"{PROG}: error: {exc}\n")
        return exc.code
    except KeyboardInterrupt:
        return EXIT_OK
    finally:
        client.close()
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
