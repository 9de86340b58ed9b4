"""Many vehicles in one process: N hosted vehicles on one lockstep scheduler.

``SwarmProcess`` runs what N ``pida-sitl`` processes would, in one: every vehicle is a
``autopilot.vehicle.host.VehicleHost`` with its own instance number, links, system id,
parameters, home, seed and flight stack, so that every client sees N separate PX4
vehicles. One scheduler paces them all in simulated time (the swarm's ``speed_factor``);
on each of its ticks every vehicle takes its navigation step, its MAVLink step and its
stretch of the compiled closed loop, and while it waits for the wall clock it answers the
sockets that have traffic, whichever vehicle they belong to.

A vehicle shares nothing with the others but the clock: its failures, modes and crashes
are its own. Should one raise, it alone is stopped (its links closed, one line on
stderr) and the others fly on.
"""

from __future__ import annotations

import contextlib
import select
import sys
import threading
import time
from collections.abc import Callable

from autopilot.vehicle.core import PHYSICS_HZ, POSITION_HZ
from autopilot.vehicle.host import VehicleHost
from autopilot.vehicle.process import MAVLINK_HZ, PACE_EVERY
from autopilot.vehicle.scheduler import LockstepScheduler


class SwarmProcess:
    """N vehicles flown by one scheduler (see module docstring)."""

    def __init__(self, hosts: list[VehicleHost], speed_factor: float = 1.0, prog: str = "") -> None:
        self.hosts = list(hosts)
        #: The vehicles still flying (one that raised is taken out).
        self.active = list(hosts)
        #: (host, why) of every vehicle stopped by an error.
        self.failed: list[tuple[VehicleHost, str]] = []
        self.prog = prog
        self._stop = threading.Event()
        self._by_fd: dict[int, VehicleHost] = {}
        for host in self.hosts:
            for fd in host.fileno_list():
                self._by_fd[fd] = host
        self._fds = list(self._by_fd)
        self.scheduler = sched = LockstepScheduler(
            PHYSICS_HZ, speed_factor, wait=self._wait, pace_every=PACE_EVERY
        )
        for host in self.hosts:
            host.endpoint.step = lambda: sched.step_count
        sched.every("navigation", POSITION_HZ, self._navigation)
        sched.every("mavlink", MAVLINK_HZ, self._mavlink)
        sched.every("closed loop", PHYSICS_HZ, self._physics_tick, batch=self._physics_ticks)

    # -- the scheduler's tasks, once per vehicle -------------------------------------------

    def _each(self, fn: Callable[[VehicleHost], None]) -> None:
        for host in self.active:
            try:
                fn(host)
            except Exception as exc:  # one vehicle's fault stays its own
                self._fail(host, exc)

    def _navigation(self) -> None:
        self._each(VehicleHost.navigation_tick)

    def _mavlink(self) -> None:
        factor = self.scheduler.recent_speed_factor
        self._each(lambda host: host.mavlink_tick(factor))

    def _physics_tick(self) -> None:
        self._each(lambda host: host.physics_ticks(1))

    def _physics_ticks(self, n: int) -> None:
        self._each(lambda host: host.physics_ticks(n))

    def _fail(self, host: VehicleHost, exc: BaseException) -> None:
        why = f"{type(exc).__name__}: {exc}"
        self.failed.append((host, why))
        self.active = [h for h in self.active if h is not host]
        for fd in host.fileno_list():
            self._by_fd.pop(fd, None)
        self._fds = list(self._by_fd)
        sys.stderr.write(
            f"{self.prog}: error: instance {host.instance} (sysid {host.sysid}) stopped: {why}\n"
        )
        with contextlib.suppress(OSError):
            host.close()

    # -- pacing ---------------------------------------------------------------------------

    def _wait(self, timeout_s: float) -> None:
        """Answer the sockets with traffic; block on them for up to ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            ready, _, _ = select.select(self._fds, [], [], max(timeout_s, 0.0))
            polled: set[int] = set()
            for fd in ready:
                host = self._by_fd.get(fd)
                if host is None or id(host) in polled:
                    continue
                polled.add(id(host))
                try:
                    host.poll()
                except Exception as exc:
                    self._fail(host, exc)
            timeout_s = deadline - time.monotonic()
            if timeout_s <= 0 or self._stop.is_set():
                return

    def stop(self) -> None:
        self._stop.set()

    def warm_up(self) -> None:
        """First heartbeats and the first step (it loads the compiled kernels)."""
        if self.scheduler.step_count == 0:
            self._each(lambda host: host.endpoint.send_heartbeats())
            self.scheduler.step()

    def run(self, until_s: float = float("inf")) -> None:
        self.warm_up()
        try:
            self.scheduler.run(lambda: not self._stop.is_set() and bool(self.active), until_s)
        finally:
            self.close()

    def close(self) -> None:
        for host in self.active:
            host.close()
        self.active = []
