"""Log download (LOG_REQUEST_LIST / LOG_ENTRY / LOG_REQUEST_DATA / LOG_DATA /
LOG_REQUEST_END / LOG_ERASE) as PX4: the service alone over a folder of files, then a
vehicle's logs listed and downloaded byte-identical by MAVSDK's ``log_files`` (classic
``mavsdk_grpc`` and native ``mavsdk``) and by ``pida-gcs log``, erased, asked for what does
not exist, and telemetry flowing while a log downloads.
"""

from __future__ import annotations

import asyncio
import datetime
import itertools
import os
import random
import threading
import time
from collections import deque
from pathlib import Path

import pytest
from gcs_runner import run_gcs
from mavsdk_helpers import classic_system, native_system
from mavsdk_helpers import wait_for as _wait
from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink.log_transfer import LOG_DATA_LEN, LogTransferService, list_logs
from groundstation.mavlink_client import MavlinkClient

#: What the tests put in a vehicle's log folder: (date folder, file name, size in bytes),
#: written out of order; sizes below, at and above one piece, one MAVSDK chunk (128
#: pieces) and about a megabyte, most not a multiple of 90.
LOGS = (
    ("2026-12-25", "08_00_00.ulg", 1_000_003),
    ("2026-12-24", "10_15_00.ulg", 11_521),
    ("2026-12-24", "09_00_00.ulg", 1),
    ("2026-12-24", "09_30_00.ulg", 90),
    ("2026-12-24", "09_45_00.ulg", 91),
    ("2026-12-25", "07_00_00.ulg", 11_520),
    ("2026-12-25", "07_30_00.ulg", 100_007),
)
#: The id the vehicle gives each size (sorted by folder, then name).
ID_OF = {size: i for i, (_, _, size) in enumerate(sorted(LOGS))}
ONE_BYTE, BIG = ID_OF[1], ID_OF[1_000_003]
#: The first bytes of a ULog file (magic and version), as the logger writes them.
ULOG_MAGIC = b"ULog\x01\x12\x35\x01"


def write_logs(log_dir: Path, logs=LOGS, seed: int = 0) -> list[bytes]:
    """Write ULog-like files of ``logs`` under ``log_dir``; their contents in the order the
    vehicle lists them (date folder, then file name)."""
    rng = random.Random(seed)
    by_path = {}
    for folder, name, size in logs:
        body = ULOG_MAGIC + rng.randbytes(max(size - len(ULOG_MAGIC), 0))
        path = log_dir / folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(body[:size])
        by_path[(folder, name)] = body[:size]
    return [by_path[key] for key in sorted(by_path)]


def utc_date(path: Path) -> str:
    """A file's modification time as MAVSDK writes LOG_ENTRY.time_utc."""
    t = datetime.datetime.fromtimestamp(int(path.stat().st_mtime), datetime.UTC)
    return t.strftime("%Y-%m-%dT%H:%M:%SZ")


# -- the service alone ---------------------------------------------------------------------


class _Link:
    """What the service uses of a UdpLink: a name, a packer, a send queue."""

    def __init__(self, name: str = "api") -> None:
        self.name = name
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.queue: deque = deque()

    def send(self, msg, to=None, addresses=None) -> None:
        self.queue.append((msg, to))

    def take(self) -> list:
        out = list(self.queue)
        self.queue.clear()
        return out


class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


ADDR = ("127.0.0.1", 14540)


def _service(tmp_path: Path):
    clock = _Clock()
    return LogTransferService(tmp_path, clock), _Link(), clock


def _request_list(start: int = 0, end: int = 0xFFFF):
    return mavlink.MAVLink_log_request_list_message(1, 1, start, end)


def _request_data(log_id: int, ofs: int, count: int):
    return mavlink.MAVLink_log_request_data_message(1, 1, log_id, ofs, count)


def _drain(service, link, clock) -> list:
    """Everything the service sends, the wall clock moving on between pumps."""
    out = link.take()
    for _ in range(100_000):
        clock.now += 0.01
        service.tick()
        got = link.take()
        if not got and not service._transfers:
            return out
        out += got
    raise AssertionError("the service never finished")


def test_entries_in_name_order_with_ids_sizes_times(tmp_path):
    contents = write_logs(tmp_path / "log")
    (tmp_path / "log" / "stray.ulg").write_bytes(b"x")  # PX4 lists date folders only
    (tmp_path / "log" / "2026-12-24" / "notes.txt").write_bytes(b"x")
    service, link, clock = _service(tmp_path)
    service.handle(_request_list(), ADDR, link)
    sent = _drain(service, link, clock)
    entries = [m for m, _ in sent]
    assert [e.id for e in entries] == list(range(len(contents)))
    assert {e.num_logs for e in entries} == {len(contents)}
    assert {e.last_log_num for e in entries} == {len(contents) - 1}
    assert [e.size for e in entries] == [len(c) for c in contents]
    paths = sorted((tmp_path / "log").glob("*/*.ulg"))
    assert [e.time_utc for e in entries] == [int(p.stat().st_mtime) for p in paths]
    assert {to for _, to in sent} == {ADDR}  # to the requester only


def test_a_range_of_entries_and_no_logs(tmp_path):
    write_logs(tmp_path / "log")
    service, link, clock = _service(tmp_path)
    service.handle(_request_list(2, 4), ADDR, link)
    entries = [m for m, _ in _drain(service, link, clock)]
    assert [(e.id, e.last_log_num) for e in entries] == [(2, 4), (3, 4), (4, 4)]
    service.handle(_request_list(50, 60), ADDR, link)  # beyond the logs: no answer
    assert _drain(service, link, clock) == []
    empty, link, clock = _service(tmp_path / "nothing")
    empty.handle(_request_list(), ADDR, link)
    (entry,) = [m for m, _ in _drain(empty, link, clock)]
    assert (entry.id, entry.num_logs) == (0, 0)


@pytest.mark.parametrize("index", range(len(LOGS)))
def test_data_in_90_byte_pieces_to_the_end(tmp_path, index):
    contents = write_logs(tmp_path / "log")
    service, link, clock = _service(tmp_path)
    service.handle(_request_list(), ADDR, link)
    _drain(service, link, clock)
    size = len(contents[index])
    service.handle(_request_data(index, 0, 0xFFFFFFFF), ADDR, link)
    pieces = [m for m, _ in _drain(service, link, clock)]
    assert [p.ofs for p in pieces] == list(range(0, size, LOG_DATA_LEN))
    assert all(p.count == LOG_DATA_LEN for p in pieces[:-1])
    assert pieces[-1].count == size - pieces[-1].ofs
    assert b"".join(bytes(p.data[: p.count]) for p in pieces) == contents[index]
    assert {p.id for p in pieces} == {index}


def test_a_range_is_sent_in_whole_pieces_and_replaced_by_a_new_request(tmp_path):
    contents = write_logs(tmp_path / "log")
    service, link, clock = _service(tmp_path)
    service.handle(_request_data(BIG, 900, 100), ADDR, link)  # not listed yet: listed now
    pieces = [m for m, _ in _drain(service, link, clock)]
    assert [p.ofs for p in pieces] == [900, 990]  # 100 bytes: two whole pieces, as PX4
    service.handle(_request_data(BIG, 0, 90 * 1000), ADDR, link)
    service.handle(_request_data(BIG, 450, 90), ADDR, link)  # before the first is done
    pieces = [m for m, _ in _drain(service, link, clock)]
    assert pieces[-1].ofs == 450 and len(pieces) < 1000
    assert bytes(pieces[-1].data) == contents[BIG][450:540]


def test_bad_requests_get_no_data_and_no_crash(tmp_path):
    contents = write_logs(tmp_path / "log")
    service, link, clock = _service(tmp_path)
    service.handle(_request_list(), ADDR, link)
    _drain(service, link, clock)
    for log_id, ofs, count in (
        (len(contents), 0, 90),  # no such log
        (0xFFFF, 0, 0xFFFFFFFF),
        (ONE_BYTE, 1, 90),  # at the end of the file
        (BIG, len(contents[BIG]), 90),
        (BIG, 0xFFFFFFFF, 0xFFFFFFFF),
        (BIG, 0, 0),
    ):
        service.handle(_request_data(log_id, ofs, count), ADDR, link)
        assert _drain(service, link, clock) == []
    service.handle(mavlink.MAVLink_log_entry_message(0, 1, 0, 0, 0), ADDR, link)  # ignored
    assert _drain(service, link, clock) == []


def test_request_end_stops_and_erase_removes_every_log(tmp_path):
    write_logs(tmp_path / "log")
    service, link, clock = _service(tmp_path)
    service.handle(_request_data(BIG, 0, 0xFFFFFFFF), ADDR, link)
    assert link.take()
    service.handle(mavlink.MAVLink_log_request_end_message(1, 1), ADDR, link)
    assert _drain(service, link, clock) == []
    outside = tmp_path / "kept.ulg"
    outside.write_bytes(b"x")
    os.symlink(outside, tmp_path / "log" / "2026-12-24" / "link.ulg")
    service.handle(_request_data(BIG, 0, 0xFFFFFFFF), ADDR, link)
    service.handle(mavlink.MAVLink_log_erase_message(1, 1), ADDR, link)
    link.take()
    assert _drain(service, link, clock) == []
    assert list_logs(tmp_path / "log") == []
    assert list((tmp_path / "log").iterdir()) == []
    assert outside.read_bytes() == b"x"  # a link is removed, never followed


def test_a_log_being_written_is_served_as_listed(tmp_path):
    """The logger's open file is listed with its size then (PX4's stat), and downloads as
    that much of it while it grows."""
    log = tmp_path / "log" / "2026-12-24" / "10_00_00.ulg"
    log.parent.mkdir(parents=True)
    log.write_bytes(ULOG_MAGIC + bytes(1000))
    service, link, clock = _service(tmp_path)
    service.handle(_request_list(), ADDR, link)
    (entry,) = [m for m, _ in _drain(service, link, clock)]
    assert entry.size == 1008
    with log.open("ab") as f:
        f.write(b"more" * 100)
    service.handle(_request_data(0, 0, 0xFFFFFFFF), ADDR, link)
    pieces = [m for m, _ in _drain(service, link, clock)]
    assert sum(p.count for p in pieces) == 1008
    assert b"".join(bytes(p.data[: p.count]) for p in pieces) == log.read_bytes()[:1008]


def test_two_requesters_download_at_once_each_to_itself(tmp_path):
    contents = write_logs(tmp_path / "log")
    service, api, clock = _service(tmp_path)
    gcs, other = _Link("gcs"), ("127.0.0.1", 14550)
    service.handle(_request_data(BIG, 0, 90 * 500), ADDR, api)
    service.handle(_request_data(ID_OF[11_521], 0, 0xFFFFFFFF), other, gcs)
    got = {ADDR: [], other: []}
    for _ in range(10_000):
        clock.now += 0.01
        service.tick()
        for link in (api, gcs):
            for msg, to in link.take():
                got[to].append(msg)
        if not service._transfers:
            break
    assert b"".join(bytes(m.data[: m.count]) for m in got[ADDR]) == contents[BIG][: 90 * 500]
    assert b"".join(bytes(m.data[: m.count]) for m in got[other]) == contents[ID_OF[11_521]]


def test_log_plot_of_a_bad_file_is_a_one_line_error(tmp_path, capsys):
    from groundstation.cli import main

    bad = tmp_path / "bad.ulg"
    bad.write_bytes(b"not a log at all")
    header_only = tmp_path / "header.ulg"
    header_only.write_bytes(ULOG_MAGIC + bytes(8))
    for path in (bad, tmp_path / "missing.ulg", header_only):
        assert main(["log", "plot", str(path), "-o", str(tmp_path / "plots")]) == 1
        err = capsys.readouterr().err
        assert err.startswith("pida-gcs: error: ") and err.count("\n") == 1, err
        assert str(path) in err


#: The plots of a flight log (``pida-gcs log plot``).
PLOTS = ("trajectory.png", "attitude.png", "pida.png", "motors.png")


def write_flight_ulog(path: Path, topics: tuple[str, ...], seconds: float = 10.0) -> None:
    """A ULog of a made-up flight with ``topics`` (PX4's formats, as the logger writes
    them) at 50 Hz: a climbing arc, a turning yaw with its setpoint, motor commands, PIDA
    terms, and vehicle_status changing from Hold to Takeoff to Land."""
    import numpy as np

    from autopilot.logging.logged_topics import FORMATS
    from autopilot.logging.ulog_writer import ULogWriter, data_records

    writer = ULogWriter(path, start_us=1_000_000)
    for name in topics:
        writer.format(FORMATS[name])
    for msg_id, name in enumerate(topics):
        writer.add_subscription(msg_id, name)
    t = np.arange(0.0, seconds, 0.02)
    for msg_id, name in enumerate(topics):
        rows = np.arange(len(t)) if name != "vehicle_status" else np.array([0, 100, 300])
        records = data_records(FORMATS[name].dtype(FORMATS), msg_id, len(rows))
        f, tt = records["fields"], t[rows]
        f["timestamp"] = (1_000_000 + tt * 1e6).astype(np.uint64)
        if name in ("vehicle_local_position", "vehicle_local_position_setpoint"):
            f["x"], f["y"], f["z"] = 5 * np.sin(tt / 3), 5 * (1 - np.cos(tt / 3)), -tt
        elif name in ("vehicle_attitude", "vehicle_attitude_setpoint"):
            half = tt / 20
            q = np.column_stack([np.cos(half), 0 * tt, 0 * tt, np.sin(half)])
            f["q" if name == "vehicle_attitude" else "q_d"] = q
        elif name == "actuator_motors":
            f["control"][:, :4] = 0.5 + 0.05 * np.sin(tt)[:, None]
        elif name == "vehicle_status":
            f["nav_state"] = [4, 17, 18]
        elif name == "pida_status":
            for ch in ("roll", "pitch", "yaw", "altitude"):
                for k, term in enumerate(("error", "p", "i", "d", "a", "output")):
                    f[f"{ch}_{term}"] = 0.1 * np.sin(tt + k)
        writer.data(records)
    writer.close()


def test_log_plot_draws_each_plot_with_the_modes(tmp_path):
    from groundstation.ulog_plots import _Log, plot_ulog

    topics = (
        "vehicle_local_position", "vehicle_local_position_setpoint", "vehicle_attitude",
        "vehicle_attitude_setpoint", "actuator_motors", "vehicle_status", "pida_status",
    )  # fmt: skip
    log = tmp_path / "flight.ulg"
    write_flight_ulog(log, topics)
    assert _Log(log).modes() == [(0.0, "Hold"), (2.0, "Takeoff"), (6.0, "Land")]
    written = plot_ulog(log, tmp_path / "plots")
    assert [p.name for p in written] == list(PLOTS)
    assert all(p.stat().st_size > 10_000 for p in written)
    only_status = tmp_path / "status.ulg"
    write_flight_ulog(only_status, ("vehicle_status", "actuator_motors"))
    assert [p.name for p in plot_ulog(only_status, tmp_path / "two")] == ["motors.png"]


def test_log_plot_without_plotted_topics_is_a_one_line_error(tmp_path, capsys):
    from groundstation.cli import main

    log = tmp_path / "status.ulg"
    write_flight_ulog(log, ("vehicle_status",))
    assert main(["log", "plot", str(log)]) == 1
    err = capsys.readouterr().err
    assert err == f"pida-gcs: error: {log}: none of the plotted topics is in the log\n"


def test_download_bounded_by_the_queue_and_the_wall_rate(tmp_path):
    """However often it is pumped, the service keeps the link's queue short (telemetry
    never dropped by it) and sends at most its byte rate per wall second."""
    write_logs(tmp_path / "log")
    service, link, clock = _service(tmp_path)
    link.queue.extend([("telemetry", None)] * 40)
    service.handle(_request_data(BIG, 0, 0xFFFFFFFF), ADDR, link)
    assert len(link.queue) <= service.QUEUE_SHARE
    for _ in range(1000):  # pumped a thousand times within one wall millisecond
        service.tick()
    assert len(link.queue) <= service.QUEUE_SHARE
    link.take()
    sent, t0 = 0, clock.now
    while clock.now - t0 < 0.2:
        clock.now += 0.001
        service.tick()
        sent += len(link.take())
    frame = 12 + mavlink.MAVLink_log_data_message.unpacker.size
    saved = service.SAVED_BURSTS * service.BURST * frame
    assert sent * frame <= service.RATE_BYTES_S * 0.2 + saved
    assert sent * frame >= 0.5 * service.RATE_BYTES_S * 0.2


# -- through a vehicle ---------------------------------------------------------------------


def _listed(vehicle) -> list[bytes]:
    return write_logs(vehicle.root_dir / "log")


def _paths(vehicle) -> list[Path]:
    """The vehicle's logs now (read again while an erase removes a folder under the scan)."""
    while True:
        try:
            return sorted((vehicle.root_dir / "log").glob("*/*.ulg"))
        except FileNotFoundError:
            continue


@pytest.mark.slow
@pytest.mark.sitl(speed_factor=1)
def test_mavsdk_classic_lists_and_downloads_byte_identical(sitl, tmp_path):
    contents = _listed(sitl)
    asyncio.run(asyncio.wait_for(_classic_download(sitl, contents, tmp_path), 300))


async def _classic_download(sitl, contents: list[bytes], tmp_path: Path) -> None:
    from mavsdk_grpc.log_files import LogFilesError, LogFilesResult

    async with classic_system(sitl.url) as drone:
        entries = await drone.log_files.get_entries()
        assert [e.id for e in entries] == list(range(len(contents)))
        assert [e.size_bytes for e in entries] == [len(c) for c in contents]
        assert [e.date for e in entries] == [utc_date(p) for p in _paths(sitl)]
        for entry in entries:
            out = tmp_path / f"classic-{entry.id}.ulg"
            t0 = time.monotonic()
            async for _progress in drone.log_files.download_log_file(entry, str(out)):
                pass
            wall_s = time.monotonic() - t0
            assert out.read_bytes() == contents[entry.id], f"log {entry.id}"
            if entry.size_bytes > 500_000:
                rate = entry.size_bytes / wall_s
                print(f"classic: {entry.size_bytes} bytes in {wall_s:.2f} s, {rate:.0f} B/s")
        await drone.log_files.erase_all_log_files()
        _wait(lambda: not _paths(sitl), 10, "the logs erased")
        with pytest.raises(LogFilesError) as err:
            await drone.log_files.get_entries()
        assert err.value._result.result == LogFilesResult.Result.NO_LOGFILES


@pytest.mark.slow
@pytest.mark.sitl(speed_factor=1)
def test_mavsdk_native_lists_and_downloads_byte_identical(sitl, tmp_path):
    from mavsdk.plugins.log_files import LogFiles, LogFilesError, LogFilesResult
    from mavsdk.plugins.telemetry import Telemetry

    contents = _listed(sitl)
    with native_system(sitl.url) as system:
        log_files = LogFiles(system)
        telemetry = Telemetry(system)
        entries = log_files.get_entries()
        assert [e.id for e in entries] == list(range(len(contents)))
        assert [e.size_bytes for e in entries] == [len(c) for c in contents]
        assert [e.date for e in entries] == [utc_date(p) for p in _paths(sitl)]
        stamps: list[int] = []
        telemetry.subscribe_attitude_quaternion(lambda q, _ud: stamps.append(q.timestamp_us))
        for entry in entries:
            out = tmp_path / f"native-{entry.id}.ulg"
            done = threading.Event()
            results = []

            def on_progress(result, _progress, _ud, results=results, done=done):
                if result != LogFilesResult.NEXT:
                    results.append(result)
                    done.set()

            t0 = time.monotonic()
            first_stamp = len(stamps)
            log_files.download_log_file_async(entry, str(out), on_progress)
            assert done.wait(120), f"log {entry.id}: no end of download"
            wall_s = time.monotonic() - t0
            assert results == [LogFilesResult.SUCCESS]
            assert out.read_bytes() == contents[entry.id], f"log {entry.id}"
            if entry.size_bytes > 500_000:
                print(f"native: {entry.size_bytes} bytes in {wall_s:.2f} s, "
                      f"{entry.size_bytes / wall_s:.0f} B/s")  # fmt: skip
                # Telemetry kept flowing: ATTITUDE_QUATERNION at 50 Hz of vehicle time,
                # no gap of more than a few periods while the megabyte came.
                during = stamps[first_stamp:]
                assert len(during) >= 10
                gaps = [(b - a) * 1e-6 for a, b in itertools.pairwise(during)]
                span = (during[-1] - during[0]) * 1e-6
                assert max(gaps) < 0.2, f"telemetry stalled {max(gaps):.2f} s"
                assert len(during) >= 0.8 * 50 * span
        log_files.erase_all_log_files()
        _wait(lambda: not _paths(sitl), 10, "the logs erased")
        with pytest.raises(LogFilesError) as err:
            log_files.get_entries()
        assert err.value.result == LogFilesResult.NO_LOGFILES


@pytest.mark.slow
@pytest.mark.sitl(speed_factor=1)
def test_pida_gcs_log_list_and_download(sitl, tmp_path):
    contents = _listed(sitl)
    listed = run_gcs(sitl.instance, "log", "list", timeout=60)
    assert listed.returncode == 0, listed.stderr
    rows = listed.stdout.splitlines()[1:]
    assert len(rows) == len(contents)
    for row, data, path in zip(rows, contents, _paths(sitl), strict=True):
        log_id, date, size = row.split()
        assert (int(size), date) == (len(data), utc_date(path))
    for log_id in (0, len(contents) - 1):
        out = tmp_path / f"gcs-{log_id}.ulg"
        got = run_gcs(sitl.instance, "log", "download", str(log_id), "-o", str(out))
        assert got.returncode == 0, got.stderr
        assert out.read_bytes() == contents[log_id]
        print(got.stdout.strip())
    missing = run_gcs(sitl.instance, "log", "download", "99", "-o", str(tmp_path / "x.ulg"))
    assert missing.returncode == 1
    assert "no log 99" in missing.stderr


@pytest.mark.slow
@pytest.mark.sitl(speed_factor=1)
def test_bad_log_requests_leave_the_vehicle_answering(sitl):
    """Out-of-range ids and ranges get no LOG_DATA and no crash; the next good request is
    answered."""
    contents = _listed(sitl)
    client = MavlinkClient(sitl.pymavlink_url, sitl.sysid)
    try:
        mav = client.conn.mav
        mav.log_request_list_send(sitl.sysid, 1, 0xFFFE, 3)
        mav.log_request_list_send(sitl.sysid, 1, 0xFFFF, 0xFFFF)
        mav.log_request_data_send(sitl.sysid, 1, len(contents), 0, 90)
        mav.log_request_data_send(sitl.sysid, 1, 0xFFFF, 0xFFFFFFFF, 0xFFFFFFFF)
        mav.log_request_data_send(sitl.sysid, 1, BIG, 0xFFFFFFFF, 90)
        mav.log_request_data_send(sitl.sysid, 1, ONE_BYTE, 1, 90)
        mav.log_request_end_send(sitl.sysid, 1)
        bad = client.recv(["LOG_DATA", "LOG_ENTRY"], 1.5)
        assert bad is None, bad
        mav.log_request_data_send(sitl.sysid, 1, ONE_BYTE, 0, 90)
        piece = client.recv("LOG_DATA", 5.0)
        assert piece is not None and (piece.id, piece.ofs, piece.count) == (ONE_BYTE, 0, 1)
        assert bytes(piece.data[:1]) == contents[ONE_BYTE]
        assert client.wait_heartbeat(lambda m: True, 5.0) is not None
        assert sitl.alive()
    finally:
        client.close()


# -- a flight's own log ----------------------------------------------------------------------


def _fly_and_land(vehicle) -> Path:
    """Take off to 5 m, land, wait for the disarm and the logger to close the flight's
    ULog; its path."""
    from mavlink_helpers import gcs_client, take_off
    from vehicle_time import heartbeat_within

    client = gcs_client(vehicle)
    try:
        take_off(client, 5.0)
        land = client.command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, float("nan"), 0, 0, 0)
        assert land is not None and land.result == mavlink.MAV_RESULT_ACCEPTED, land
        armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        disarmed = heartbeat_within(client, lambda m: not m.base_mode & armed, 90.0)
        assert disarmed is not None, "the vehicle did not land and disarm"
        client.wait_sim(1.0)
    finally:
        client.close()
    (log,) = _paths(vehicle)
    size = _wait(lambda: log.stat().st_size, 10, "the flight's log written")
    _wait(lambda: (time.sleep(0.2), log.stat().st_size)[1] == size, 10, "the log closed")
    return log


@pytest.mark.slow
@pytest.mark.sitl(speed_factor=10)
def test_a_flights_ulog_downloads_byte_identical_through_both_bindings(sitl, tmp_path):
    """The acceptance case of issue 15: fly, land, and MAVSDK's log_files downloads the
    flight's ULog byte-identical (classic and native bindings); pyulog reads it."""
    from mavsdk.plugins.log_files import LogFiles, LogFilesResult
    from pyulog import ULog

    log = _fly_and_land(sitl)
    original = log.read_bytes()
    assert original.startswith(ULOG_MAGIC)
    ULog(str(log))  # a whole ULog

    async def classic() -> bytes:
        async with classic_system(sitl.url) as drone:
            (entry,) = await drone.log_files.get_entries()
            assert entry.size_bytes == len(original)
            out = tmp_path / "classic.ulg"
            async for _progress in drone.log_files.download_log_file(entry, str(out)):
                pass
            return out.read_bytes()

    assert asyncio.run(asyncio.wait_for(classic(), 120)) == original

    with native_system(sitl.url) as system:
        log_files = LogFiles(system)
        (entry,) = log_files.get_entries()
        out = tmp_path / "native.ulg"
        done, results = threading.Event(), []

        def on_progress(result, _progress, _ud):
            if result != LogFilesResult.NEXT:
                results.append(result)
                done.set()

        log_files.download_log_file_async(entry, str(out), on_progress)
        assert done.wait(120), "no end of download"
        assert results == [LogFilesResult.SUCCESS]
        assert out.read_bytes() == original

    from groundstation.cli import main

    plots = tmp_path / "plots"
    assert main(["log", "plot", str(out), "-o", str(plots)]) == 0
    assert sorted(p.name for p in plots.glob("*.png")) == sorted(PLOTS)
