"""Start and stop ``pida-sitl`` vehicle processes on free SITL instances.

``start_vehicle`` picks a free instance: instances 1..9 are tried from a random start,
skipping any whose vehicle ports (14580+N, 18570+N) or client port (14540+N) are taken,
so runs side by side (or a developer's own SITL on instance 0) do not collide; if the
vehicle still loses a race for a port it is started on the next instance. It returns once
the process prints its ready line. The pytest plugin, the benchmarks and the demo use it.
"""

from __future__ import annotations

import os
import random
import select
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

#: A first start after installing compiles the closed-loop kernels (about a minute on a
#: busy 2-core machine) before the vehicle says it is ready; later starts load them.
READY_TIMEOUT_S = 180.0
INSTANCES = range(1, 10)


def udp_port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def instance_ports(instance: int) -> tuple[int, int, int]:
    """(API local, GCS local, API client) UDP ports of an instance; as PX4 SITL, instances
    above 9 all send their API link to 14549."""
    return 14580 + instance, 18570 + instance, 14540 + min(instance, 9)


@dataclass
class SitlVehicle:
    """A running vehicle process and how to reach it."""

    instance: int
    process: subprocess.Popen
    ready_line: str
    started_wall_s: float
    stderr_lines: list[str] = field(default_factory=list)
    #: Where its ``.tlog`` goes, when it was started with ``--log-dir``.
    tlog_dir: Path | None = None
    #: The MAVLink 2 signing key it was started with (``--signing-key``), if any.
    signing_key: bytes | None = None

    @property
    def sysid(self) -> int:
        return self.instance + 1

    @property
    def root_dir(self) -> Path:
        """Its folder, as PX4 SITL's ``rootfs/N`` (flight logs in ``log/``, the FTP root),
        as its ready line names it."""
        return Path(self.ready_line.rsplit(", root ", 1)[1])

    @property
    def client_port(self) -> int:
        """The UDP port a client listens on (the vehicle sends its API link there)."""
        return instance_ports(self.instance)[2]

    @property
    def url(self) -> str:
        """MAVSDK connection URL of the API link."""
        return f"udpin://0.0.0.0:{self.client_port}"

    @property
    def pymavlink_url(self) -> str:
        return f"udpin:0.0.0.0:{self.client_port}"

    def alive(self) -> bool:
        return self.process.poll() is None

    def stop(self, timeout_s: float = 10.0) -> int:
        """SIGTERM, wait, return the exit status (SIGKILL if it does not stop); calling it
        again returns the same status."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        if self.process.stderr is not None and not self.process.stderr.closed:
            self.stderr_lines += self.process.stderr.read().splitlines()
        for pipe in (self.process.stdout, self.process.stderr):
            if pipe is not None and not pipe.closed:
                pipe.close()
        return self.process.returncode


def _start(instance: int, speed_factor: float, extra: list[str]) -> SitlVehicle | None:
    cmd = [
        sys.executable,
        "-m",
        "autopilot.vehicle.cli",
        "--instance",
        str(instance),
        "--speed-factor",
        str(speed_factor),
        # A test or demo starts from the defaults unless it names a parameter file.
        *([] if "--params" in extra else ["--ephemeral-params"]),
        *extra,
    ]
    t0 = time.monotonic()
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ)
    )
    deadline = t0 + READY_TIMEOUT_S
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.1)
        if ready:
            line = proc.stdout.readline()
            if "ready" in line:
                return SitlVehicle(instance, proc, line.strip(), t0)
            if not line and proc.poll() is not None:
                break
        elif proc.poll() is not None:
            break
    err = proc.stderr.read() if proc.poll() is not None else ""
    if proc.poll() is None:
        proc.kill()
        proc.wait()
    proc.stdout.close()
    proc.stderr.close()
    if "in use" in err:
        return None
    raise RuntimeError(f"pida-sitl did not become ready: {err.strip() or 'timeout'}")


def _free_instances() -> Iterator[int]:
    """The instances among 1..9 whose vehicle and client ports are all free, tried from a
    random start (each checked when it is reached)."""
    start = random.randrange(len(INSTANCES))
    for instance in list(INSTANCES)[start:] + list(INSTANCES)[:start]:
        if all(udp_port_free(p) for p in instance_ports(instance)):
            yield instance


def free_instance() -> int:
    """A SITL instance among 1..9 whose vehicle and client ports are all free."""
    for instance in _free_instances():
        return instance
    raise RuntimeError("no free SITL instance among 1..9")


def free_instance_run(count: int) -> int:
    """The first of ``count`` consecutive SITL instances within 1..9 whose ports are all
    free, tried in random order (instances above 9 share the API client port 14549, as in
    PX4 SITL, so a run of them keeps below it)."""
    firsts = list(range(INSTANCES.start, INSTANCES.stop - count + 1))
    random.shuffle(firsts)
    for first in firsts:
        if all(udp_port_free(p) for i in range(count) for p in instance_ports(first + i)):
            return first
    raise RuntimeError(f"no {count} consecutive free SITL instances among 1..9")


def start_vehicle(
    speed_factor: float = 10.0, extra: list[str] | None = None, instance: int | None = None
) -> SitlVehicle:
    """Start a vehicle on a free instance (see module docstring), or on ``instance``, whose
    client port a client may already be listening on."""
    if instance is not None:
        vehicle = _start(instance, speed_factor, extra or [])
        if vehicle is None:
            raise RuntimeError(f"instance {instance}'s vehicle ports are in use")
        return vehicle
    for instance in _free_instances():
        vehicle = _start(instance, speed_factor, extra or [])
        if vehicle is not None:
            return vehicle
    raise RuntimeError("no free SITL instance among 1..9")
