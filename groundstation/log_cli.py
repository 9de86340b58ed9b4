"""``pida-gcs log ...``: the vehicle's flight logs (ULog), listed, downloaded and plotted.

    log list                      id, date (UTC) and size of each log on the vehicle
    log download N [-o FILE]      log N to FILE (default log_N_DATE.ulg here)
    log plot FILE.ulg [-o DIR]    PNG plots of a ULog (default DIR: FILE's name less .ulg,
                                  with -plots); needs no vehicle

The download is the MAVLink log protocol as MAVSDK's ``log_files`` runs it: LOG_REQUEST_LIST
for the entries, then LOG_REQUEST_DATA for one chunk of ``CHUNK_PIECES`` 90-byte pieces at
a time, the first missing range of a chunk asked again when its last piece came or the
vehicle fell silent for ``SILENCE_S``, and LOG_REQUEST_END when done.

Exit status as the rest of ``pida-gcs``: 0 done, 1 refused (no such log, a file that is
not a ULog), 2 bad usage, 3 timeout.
"""

from __future__ import annotations

import argparse
import datetime
import time
from dataclasses import dataclass
from pathlib import Path

from groundstation.mavlink_client import MavlinkClient

EXIT_REFUSED, EXIT_USAGE, EXIT_TIMEOUT = 1, 2, 3
#: Bytes one LOG_DATA carries at most.
PIECE = 90
#: Pieces asked for in one LOG_REQUEST_DATA (MAVSDK's TABLE_BINS).
CHUNK_PIECES = 128
#: Wall seconds without an answer before asking again (MAVSDK's default timeout).
SILENCE_S = 0.5
#: Silences (of ``SILENCE_S`` each) in one chunk or list before giving up.
TRIES = 10
LAST_LOG = 0xFFFF


class LogCommandError(Exception):
    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class LogEntry:
    """One log on the vehicle: its id, size (bytes) and time (Unix s, UTC)."""

    id: int
    size_bytes: int
    time_utc: int

    @property
    def date(self) -> str:
        """The time as ISO 8601 in UTC (MAVSDK's form)."""
        t = datetime.datetime.fromtimestamp(self.time_utc, datetime.UTC)
        return t.strftime("%Y-%m-%dT%H:%M:%SZ")


def _output_file(text: str) -> Path:
    path = Path(text)
    if not path.parent.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: no such directory {path.parent}")
    return path


def _log_id(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a log id: {text!r}") from None
    if not 0 <= value < LAST_LOG:
        raise argparse.ArgumentTypeError(f"log id {value} out of range 0..{LAST_LOG - 1}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="log_action", metavar="ACTION", required=True)
    sub.add_parser("list", help="the logs on the vehicle")
    s = sub.add_parser("download", help="download one log")
    s.add_argument("id", type=_log_id, metavar="N")
    s.add_argument("-o", "--output", type=_output_file, metavar="FILE")
    s = sub.add_parser("plot", help="plot a ULog file (no vehicle needed)")
    s.add_argument("ulog", type=Path, metavar="FILE.ulg")
    s.add_argument("-o", "--output", type=Path, metavar="DIR")
    s.set_defaults(needs_vehicle=False)


def run(client: MavlinkClient | None, args) -> None:
    """Run ``args.log_action``; raises ``LogCommandError``."""
    {"list": _list, "download": _download, "plot": _plot}[args.log_action](client, args)


# -- the protocol -------------------------------------------------------------------------


def list_entries(client: MavlinkClient) -> list[LogEntry]:
    """Every log on the vehicle, by id; missing entries are asked for again."""
    entries: dict[int, LogEntry] = {}
    total: int | None = None
    start, end = 0, LAST_LOG
    for _ in range(TRIES):
        client.conn.mav.log_request_list_send(client.target, 1, start, end)
        while True:
            msg = client.recv("LOG_ENTRY", SILENCE_S, _from_vehicle(client))
            if msg is None:
                break
            if msg.num_logs == 0:
                return []
            total = msg.num_logs
            if msg.id < total:
                entries[msg.id] = LogEntry(msg.id, msg.size, msg.time_utc)
            if len(entries) == total:
                return [entries[i] for i in range(total)]
        if total is not None:
            start = min(i for i in range(total) if i not in entries)
            end = start
            while end + 1 < total and end + 1 not in entries:
                end += 1
    raise LogCommandError("log list: no answer from the vehicle", EXIT_TIMEOUT)


def download(client: MavlinkClient, entry: LogEntry, progress=None) -> bytes:
    """The bytes of ``entry``, chunk by chunk (see module docstring); ``progress`` is
    called with the bytes received so far after each chunk."""
    data = bytearray(entry.size_bytes)
    chunk_bytes = CHUNK_PIECES * PIECE
    for chunk_start in range(0, entry.size_bytes, chunk_bytes):
        chunk_end = min(chunk_start + chunk_bytes, entry.size_bytes)
        _download_chunk(client, entry, data, chunk_start, chunk_end)
        if progress is not None:
            progress(chunk_end)
    client.conn.mav.log_request_end_send(client.target, 1)
    return bytes(data)


def _download_chunk(
    client: MavlinkClient, entry: LogEntry, data: bytearray, start: int, end: int
) -> None:
    """Fill ``data[start:end]``: the chunk asked for, then its first missing range again
    each time the last piece asked for came or the vehicle fell silent, as MAVSDK."""
    missing = set(range(start, end, PIECE))
    is_data = _from_vehicle(client)
    ask_from, ask_end, silences = start, end, 0
    while missing:
        client.conn.mav.log_request_data_send(
            client.target, 1, entry.id, ask_from, ask_end - ask_from
        )
        while missing:
            msg = client.recv("LOG_DATA", SILENCE_S, is_data)
            if msg is None:
                silences += 1
                if silences >= TRIES:
                    raise LogCommandError(
                        f"log {entry.id}: no data from offset {min(missing)} on (timed out)",
                        EXIT_TIMEOUT,
                    )
                break
            ofs, count = msg.ofs, msg.count
            if msg.id != entry.id or ofs not in missing:
                continue
            if count != min(PIECE, entry.size_bytes - ofs):
                continue  # not a piece of the file as listed
            data[ofs : ofs + count] = bytes(msg.data[:count])
            missing.discard(ofs)
            if missing and ofs + PIECE >= ask_end:
                break  # the last piece asked for came: ask for what is missing
        if missing:
            ask_from = ask_end = min(missing)
            while ask_end in missing:
                ask_end += PIECE
            ask_end = min(ask_end, end)


def _from_vehicle(client: MavlinkClient):
    return lambda m: m.get_srcSystem() == client.target and m.get_srcComponent() == 1


# -- the commands -------------------------------------------------------------------------


def _list(client: MavlinkClient, _args) -> None:
    entries = list_entries(client)
    if not entries:
        print("no logs on the vehicle")
        return
    print(f"{'id':>4}  {'date (UTC)':20}  {'size (bytes)':>12}")
    for e in entries:
        print(f"{e.id:>4}  {e.date:20}  {e.size_bytes:>12}")


def _download(client: MavlinkClient, args) -> None:
    entries = list_entries(client)
    if args.id >= len(entries):
        raise LogCommandError(f"no log {args.id} (the vehicle has {len(entries)})", EXIT_REFUSED)
    entry = entries[args.id]
    path = args.output
    if path is None:
        path = Path(f"log_{entry.id}_{entry.date.replace(':', '-').rstrip('Z')}.ulg")
    t0 = time.monotonic()
    data = download(client, entry)
    wall_s = time.monotonic() - t0
    part = path.with_name(path.name + ".part")
    part.write_bytes(data)
    part.replace(path)
    rate = f", {len(data) / wall_s / 1e3:.0f} kB/s" if wall_s > 0 and data else ""
    print(f"log {entry.id}: {len(data)} bytes -> {path} ({wall_s:.1f} s{rate})")


def _plot(_client, args) -> None:
    try:
        from groundstation.ulog_plots import UlogPlotError, plot_ulog
    except ImportError as exc:
        raise LogCommandError(f"log plot needs matplotlib and pyulog: {exc}", EXIT_USAGE) from None
    out = args.output
    if out is None:
        out = args.ulog.with_name(args.ulog.stem + "-plots")
    try:
        written = plot_ulog(args.ulog, out)
    except UlogPlotError as exc:
        raise LogCommandError(str(exc), EXIT_REFUSED) from None
    for path in written:
        print(path)
