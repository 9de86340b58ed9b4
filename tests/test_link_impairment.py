"""Seeded link impairment for testing clients (``pida-sitl --link-loss/--link-delay``):
the channel's loss and delay each way, the options, held datagrams delivered on time with
no other traffic, and MAVSDK's mission, parameters and flight through 20 % loss each way.
"""

from __future__ import annotations

import asyncio
import math
import socket
import time

import pytest
from mavsdk_helpers import SimClock, classic_system, first
from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink.impairment import ImpairedChannel, stream_seed
from autopilot.mavlink.link_options import Impairment
from autopilot.params.definitions import default_registry
from autopilot.vehicle import cli
from groundstation.pytest_plugin import start_vehicle

try:
    from mavsdk_grpc.action import ActionError
    from mavsdk_grpc.mission import MissionError
except ImportError:  # the MAVSDK test is skipped
    MissionError = ActionError = None

ADDR = ("127.0.0.1", 14540)


def _datagrams(n: int) -> list[tuple[bytes, tuple[str, int]]]:
    return [(i.to_bytes(4, "little"), ADDR) for i in range(n)]


def _delivered_inbound(channel: ImpairedChannel, n: int) -> list[bytes]:
    return [buf for buf, _ in channel.inbound(_datagrams(n), 0.0)]


# -- the channel ----------------------------------------------------------------------------


def test_loss_rate_each_way_and_repeatable_with_the_seed():
    n = 20_000
    a = ImpairedChannel(Impairment(loss=0.2, seed=7), "api")
    inbound = _delivered_inbound(a, n)
    assert abs(len(inbound) / n - 0.8) < 0.015
    for buf, addr in _datagrams(n):
        a.outbound(buf, addr, 0.0)
    outbound = [buf for buf, _ in a.outbound_due(0.0)]
    assert abs(len(outbound) / n - 0.8) < 0.015
    assert outbound != inbound  # each way its own stream
    again = ImpairedChannel(Impairment(loss=0.2, seed=7), "api")
    assert _delivered_inbound(again, n) == inbound
    assert a.counts == {
        "in_dropped": n - len(inbound),
        "in_delivered": len(inbound),
        "out_dropped": n - len(outbound),
        "out_delivered": len(outbound),
    }


def test_links_and_seeds_lose_different_datagrams():
    n = 2000
    api = _delivered_inbound(ImpairedChannel(Impairment(loss=0.3, seed=1), "api"), n)
    gcs = _delivered_inbound(ImpairedChannel(Impairment(loss=0.3, seed=1), "gcs"), n)
    other = _delivered_inbound(ImpairedChannel(Impairment(loss=0.3, seed=2), "api"), n)
    assert api != gcs and api != other
    assert len({stream_seed(1, "api", "in"), stream_seed(1, "api", "out"),
                stream_seed(1, "gcs", "in"), stream_seed(2, "api", "in")}) == 4  # fmt: skip


def test_no_loss_no_delay_passes_everything_at_once_in_order():
    channel = ImpairedChannel(Impairment(), "api")
    assert channel.inbound(_datagrams(100), 5.0) == _datagrams(100)
    for buf, addr in _datagrams(3):
        channel.outbound(buf, addr, 5.0)
    assert channel.outbound_due(5.0) == _datagrams(3)
    assert channel.next_due() is None


def test_delay_and_jitter_hold_each_datagram_within_its_window():
    channel = ImpairedChannel(Impairment(delay_s=0.1, jitter_s=0.05, seed=3), "api")
    assert channel.inbound(_datagrams(500), 0.0) == []
    first = channel.next_due()
    assert 0.1 <= first <= 0.15
    assert channel.inbound([], 0.0999) == []
    early = channel.inbound([], 0.125)
    rest = channel.inbound([], 0.15)
    assert 0 < len(early) < 500 and len(early) + len(rest) == 500
    assert sorted(early + rest) == sorted(_datagrams(500))
    assert [b for b, _ in early + rest] != [b for b, _ in _datagrams(500)]  # jitter reorders
    assert channel.next_due() is None
    channel.outbound(b"x", ADDR, 1.0)
    assert channel.outbound_due(1.09) == [] and channel.next_due() >= 1.1
    assert channel.outbound_due(1.2) == [(b"x", ADDR)]


def test_total_loss_delivers_nothing():
    channel = ImpairedChannel(Impairment(loss=1.0), "gcs")
    assert channel.inbound(_datagrams(50), 0.0) == []
    assert channel.next_due() is None


def test_out_of_range_impairment_is_refused():
    with pytest.raises(ValueError):
        ImpairedChannel(Impairment(loss=1.5))
    with pytest.raises(ValueError):
        ImpairedChannel(Impairment(delay_s=-0.1))


# -- the options ----------------------------------------------------------------------------


def _impairment(*argv: str):
    return cli._impairment(cli.build_parser().parse_args(list(argv)))


def test_options_build_the_seeded_impairment():
    assert _impairment() is None
    assert _impairment("--link-loss", "0.2", "--seed", "5") == Impairment(0.2, 0.0, 0.0, 5)
    assert _impairment("--link-delay", "40") == Impairment(0.0, 0.04, 0.0, 0)
    got = _impairment("--link-delay", "40:10", "--link-loss", "0", "--seed", "3")
    assert got == Impairment(0.0, 0.04, 0.01, 3)


@pytest.mark.parametrize(
    "argv",
    [
        ["--link-loss", "1.5"],
        ["--link-loss", "-0.1"],
        ["--link-loss", "nan"],
        ["--link-loss", "lots"],
        ["--link-delay", "40:x"],
        ["--link-delay", "1:2:3"],
        ["--link-delay", "-5"],
        ["--link-delay", "inf"],
    ],
)
def test_bad_impairment_options_are_one_line_errors(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.build_parser().parse_args(argv)
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pida-sitl: error: argument --link-")


# -- a vehicle process ----------------------------------------------------------------------


def _ping_round_trip_s(port: int, timeout_s: float = 3.0) -> float | None:
    """Send one PING to the vehicle's link at ``port`` and nothing else; the wall seconds
    until its answer (None: none within ``timeout_s``)."""
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(0.05)
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        sent = time.monotonic()
        sock.sendto(mav.ping_encode(int(sent * 1e6), 42, 0, 0).pack(mav), ("127.0.0.1", port))
        while time.monotonic() - sent < timeout_s:
            try:
                data, _ = sock.recvfrom(65535)
            except TimeoutError:
                continue
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() == "PING" and msg.seq == 42 and msg.target_system == 255:
                    return time.monotonic() - sent
    return None


@pytest.mark.slow
def test_held_datagrams_are_delivered_on_time_with_no_other_traffic():
    vehicle = start_vehicle(1.0, ["--link-delay", "150"])
    try:
        assert "links impaired" in vehicle.ready_line
        rtt = _ping_round_trip_s(18570 + vehicle.instance)
        assert rtt is not None, "the held PING (or its answer) was never delivered"
        assert 0.3 <= rtt < 0.6
    finally:
        vehicle.stop()
    cut_off = start_vehicle(1.0, ["--link-loss", "1"])
    try:
        assert _ping_round_trip_s(18570 + cut_off.instance, 1.0) is None
    finally:
        cut_off.stop()


# -- MAVSDK through 20 % loss each way ------------------------------------------------------

#: Simulated seconds per wall second of the lossy flight; the protocol steps run on wall
#: clock timers (MAVSDK's and the vehicle's) whatever the speed factor.
LOSSY_SPEED_FACTOR = 10.0
LOSSY_ITEMS = 20
M_PER_DEG = 111_195.0


def _loop_plan(home, mission_module, n: int = LOSSY_ITEMS, radius_m: float = 12.0):
    """``n`` fly-through waypoints on a circle through home, 10..12 m up."""
    item_cls = mission_module.MissionItem
    nan = math.nan
    k = math.cos(math.radians(home.latitude_deg))
    items = []
    for i in range(n):
        a = 2 * math.pi * i / n
        north, east = radius_m * math.sin(a), radius_m * (1 - math.cos(a))
        items.append(
            item_cls(
                home.latitude_deg + north / M_PER_DEG,
                home.longitude_deg + east / (M_PER_DEG * k),
                10.0 + i % 3,
                nan,
                True,
                nan,
                nan,
                item_cls.CameraAction.NONE,
                nan,
                1.0,
                nan,
                nan,
                nan,
                item_cls.VehicleAction.NONE,
            )
        )
    return mission_module.MissionPlan(items)


def _same_items(up, down) -> bool:
    return len(up) == len(down) and all(
        abs(a.latitude_deg - b.latitude_deg) < 2e-7
        and abs(a.longitude_deg - b.longitude_deg) < 2e-7
        and abs(a.relative_altitude_m - b.relative_altitude_m) < 1e-3
        and a.is_fly_through == b.is_fly_through
        for a, b in zip(up, down, strict=True)
    )


#: Tries a script on a radio link gives a transfer (MAVSDK's own retries are inside each).
TRANSFER_TRIES = 5


async def _retried(report: dict, what: str, transfer):
    """``transfer()`` tried up to ``TRANSFER_TRIES`` times when MAVSDK gives up on it
    (a mission transfer or a command), as a script on a lossy link does; the tries go into
    ``report``."""
    for attempt in range(1, TRANSFER_TRIES + 1):
        try:
            result = await transfer()
        except (MissionError, ActionError):
            if attempt == TRANSFER_TRIES:
                raise
            continue
        report[f"{what}_tries"] = attempt
        return result
    raise AssertionError("unreachable")


async def _lossy_session(url: str) -> dict:
    from mavsdk_grpc import mission

    report: dict = {}
    async with classic_system(url) as drone:
        home = await first(drone.telemetry.home(), lambda h: True, 30)
        plan = _loop_plan(home, mission)
        await drone.mission.set_return_to_launch_after_mission(False)
        t0 = time.monotonic()
        await _retried(report, "upload", lambda: drone.mission.upload_mission(plan))
        report["upload_s"] = time.monotonic() - t0
        t0 = time.monotonic()
        downloaded = await _retried(report, "download", drone.mission.download_mission)
        report["download_s"] = time.monotonic() - t0
        report["download_equal"] = _same_items(plan.mission_items, downloaded.mission_items)
        t0 = time.monotonic()
        params = await drone.param.get_all_params()
        report["params_s"] = time.monotonic() - t0
        report["params"] = len(params.int_params) + len(params.float_params)
        await first(drone.telemetry.health(), lambda h: h.is_armable, 30)
        clock = SimClock(drone)
        try:
            await asyncio.wait_for(clock.wait_until(1e-6), 10)  # the first attitude sample
            # Arming and starting are idempotent: a try whose ACK was lost is harmless.
            await _retried(report, "arm", drone.action.arm)
            await _retried(report, "start", drone.mission.start_mission)
            start_s = clock.now_s
            # Flown in simulated time: a slow machine only stretches the wall time.
            while not await drone.mission.is_mission_finished():
                assert clock.now_s - start_s < 150.0, "the mission did not finish"
                await asyncio.sleep(0.1)
            report["flight_sim_s"] = clock.now_s - start_s
            progress = await first(drone.mission.mission_progress(), lambda p: True, 10)
            report["progress"] = (progress.current, progress.total)
        finally:
            clock.cancel()
    return report


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_mavsdk_mission_params_and_flight_through_20_percent_loss(sitl_factory):
    """MAVSDK with its defaults through 20 % loss each way: a 20-item mission uploads and
    downloads equal, all parameters load, and the mission flies to its end.

    A transfer is tried again if MAVSDK gives up on it (``TRANSFER_TRIES``): with its
    defaults (5 tries of 0.5 s per exchange) about one upload in five times out at 20 %
    loss on the vehicle's one final MISSION_ACK, as against PX4 (the plan is stored all
    the same), and about one 20-item download in ten."""
    pytest.importorskip("mavsdk_grpc")
    vehicle = sitl_factory(
        speed_factor=LOSSY_SPEED_FACTOR, extra=["--link-loss", "0.2", "--seed", "1"]
    )
    assert "links impaired: loss 0.2" in vehicle.ready_line
    report = asyncio.run(asyncio.wait_for(_lossy_session(vehicle.url), 150))
    print(report)
    assert report["download_equal"]
    assert report["params"] == len(default_registry())
    assert report["progress"] == (LOSSY_ITEMS, LOSSY_ITEMS)
