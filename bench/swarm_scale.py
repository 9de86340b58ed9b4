"""Swarm benchmarks: ``pida-swarm N`` for N = 1, 10, 100, measured in one run.

For each N, a ``pida-swarm N`` (real time, default streams, fresh parameters) is started
on instances 0..N-1 and measured from outside, as a user sees it:

- wall seconds from the command's start until it prints that all N vehicles are ready;
- resident memory of the swarm (its process and any children, from ``/proc``), and per
  vehicle beyond the first: ``(RSS(N) - RSS(1)) / (N - 1)``;
- the real-time factor: for a window of ``WINDOW_S`` wall seconds after all are ready,
  the simulated time each vehicle's ``ATTITUDE`` stream advances (its ``time_boot_ms``)
  over the wall time, read as QGroundControl receives them: on UDP 14550, where every
  vehicle's GCS link sends its default streams; the slowest vehicle's and the median are
  printed. Nothing listens on the API links' ports (14540+k), as when no MAVSDK script
  is connected.

The frames are read by their MAVLink v2 header alone, so that listening to a hundred
vehicles costs the swarm's two cores little.
"""

from __future__ import annotations

import argparse
import os
import select
import signal
import socket
import statistics
import struct
import subprocess
import sys
import time
from pathlib import Path

FIRST_INSTANCE = 0
#: Where QGroundControl listens: every vehicle's GCS link sends there.
GCS_PORTS = (14550,)
WINDOW_S = 10.0
ATTITUDE = 30
MAGIC_V2 = 0xFD


def _rss_mb(pid: int) -> float:
    """Resident memory of ``pid`` and its descendants, MB."""
    total = 0
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            with open(f"/proc/{p}/statm") as f:
                total += int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
            with open(f"/proc/{p}/task/{p}/children") as f:
                todo += [int(c) for c in f.read().split()]
        except (OSError, ValueError):
            continue
    return total / 1e6


def _attitude_times(data: bytes, out: dict[int, int]) -> None:
    """Each ATTITUDE frame's system id -> time_boot_ms in one datagram (v2 frames)."""
    i = 0
    while i + 10 <= len(data):
        if data[i] != MAGIC_V2:
            i += 1
            continue
        length = data[i + 1]
        sysid = data[i + 5]
        msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        payload = data[i + 10 : i + 10 + length]
        if msgid == ATTITUDE:
            out[sysid] = struct.unpack("<I", (payload + bytes(4))[:4])[0]
        i += 12 + length + (13 if data[i + 2] & 1 else 0)


def _drain(sock: socket.socket) -> list[bytes]:
    """Every datagram waiting on ``sock``."""
    out = []
    while True:
        try:
            out.append(sock.recv(65536))
        except BlockingIOError:
            return out


def measure(n: int, speed_factor: float = 1.0, python: str = sys.executable) -> dict:
    """Start ``pida-swarm n``; time to ready, memory, real-time factor (module docstring)."""
    socks = []
    for port in GCS_PORTS:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        sock.bind(("127.0.0.1", port))
        sock.setblocking(False)
        socks.append(sock)
    t0 = time.monotonic()
    proc = subprocess.Popen(
        [python, "-m", "autopilot.vehicle.swarm", str(n), "--first-instance",
         str(FIRST_INSTANCE), "--ephemeral-params", "--speed-factor", f"{speed_factor:g}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        ready_s = None
        while ready_s is None:
            line = proc.stdout.readline()
            if not line:
                raise RuntimeError(f"swarm {n} exited: {proc.stderr.read()[-500:]}")
            if line.startswith("pida-swarm: ready"):
                ready_s = time.monotonic() - t0
        for sock in socks:  # what queued up during the start is not the window's
            _drain(sock)
        first: dict[int, tuple[float, int]] = {}
        last: dict[int, tuple[float, int]] = {}
        seen: dict[int, int] = {}
        end = time.monotonic() + WINDOW_S
        while (now := time.monotonic()) < end:
            ready, _, _ = select.select(socks, [], [], 0.1)
            for sock in ready:
                for data in _drain(sock):
                    seen.clear()
                    _attitude_times(data, seen)
                    stamp = time.monotonic()
                    for sysid, ms in seen.items():
                        first.setdefault(sysid, (stamp, ms))
                        last[sysid] = (stamp, ms)
        rss = _rss_mb(proc.pid)
        factors = []
        for sysid, (w0, ms0) in first.items():
            w1, ms1 = last[sysid]
            if w1 - w0 > 0.5 * WINDOW_S:
                factors.append((ms1 - ms0) * 1e-3 / (w1 - w0))
        del now
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(120)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        for sock in socks:
            sock.close()
    return {
        "n": n,
        "ready_s": ready_s,
        "rss_mb": rss,
        "heard": len(factors),
        "rtf_min": min(factors) if factors else float("nan"),
        "rtf_median": statistics.median(factors) if factors else float("nan"),
    }


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(prog="python -m bench.swarm_scale")
    p.add_argument("--sizes", default="1,10,100", help="swarm sizes, comma-separated")
    p.add_argument("--python", default=sys.executable, help="interpreter of the swarm")
    args = p.parse_args(argv)
    rows = [measure(int(n), python=args.python) for n in args.sizes.split(",")]
    base = rows[0]["rss_mb"] if rows[0]["n"] == 1 else float("nan")
    print(f"Swarm (pida-swarm N, real time, default streams; code in {Path.cwd().name})\n")
    print("| N | s to all ready | RSS MB | MB per vehicle beyond the first | "
          "heard | real-time factor, slowest | median |")  # fmt: skip
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        per = (r["rss_mb"] - base) / (r["n"] - 1) if r["n"] > 1 else float("nan")
        print(f"| {r['n']} | {r['ready_s']:.1f} | {r['rss_mb']:.0f} | {per:.1f} | "
              f"{r['heard']} | {r['rtf_min']:.2f} | {r['rtf_median']:.2f} |")  # fmt: skip
    return rows


if __name__ == "__main__":
    main()
