"""The vehicle process: one hosted vehicle and the lockstep scheduler that paces it.

``SitlProcess`` is what ``pida-sitl`` runs and what tests can run in-process: it hosts one
vehicle (``autopilot.vehicle.host.VehicleHost``: the flight stack, its MAVLink links,
raising ``OSError`` if a port is taken, its parameter file and logs), sends the first
heartbeats, then steps the simulation, paced to ``speed_factor``, until ``stop()``. With a
``params_file`` the parameters are read from it at start and written back after every
change a client makes (``autopilot.params.persistence``).

With a ``world`` (a name of ``sim.world.NAMED_WORLDS``) the vehicle carries the stereo
camera and perception (``autopilot.vehicle.vision_task``), run at its own rate after the
physics step, and can fly the vision approach; without one, nothing of the vision stack
(nor torch) is loaded.
"""

from __future__ import annotations

import select
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

from autopilot.mavlink.link_options import LinkOptions
from autopilot.mavlink.timeline import POLL, FlightLog
from autopilot.vehicle.core import PHYSICS_HZ, POSITION_HZ
from autopilot.vehicle.host import VehicleHost
from autopilot.vehicle.scheduler import LockstepScheduler
from common.geodesy import PX4_SITL_HOME, GeoPoint

if TYPE_CHECKING:
    from autopilot.video.video_task import VideoOptions

#: Rate of the MAVLink task (streams are due in multiples of its period), Hz.
MAVLINK_HZ = 50.0
#: Rates the MAVLink task runs at, Hz (each divides the physics rate): the slowest whose
#: period is no longer than the shortest stream interval on any link, so that a stream a
#: client asks for faster than 50 Hz keeps its rate in the vehicle's time. 250 Hz is the
#: IMU's and the attitude loops' rate, the fastest any record changes; as PX4's HIGHRES_IMU
#: goes out only on a new IMU sample, nothing faster has anything new to say.
MAVLINK_RATES_HZ = (MAVLINK_HZ, 100.0, 125.0, 250.0)
#: Physics steps between two waits for the wall clock (and the sockets): one navigation
#: period, so that the closed loop runs as one compiled call between navigation ticks.
PACE_EVERY = round(PHYSICS_HZ / POSITION_HZ)
#: A replay runs unpaced: as fast as the machine goes.
REPLAY_SPEED_FACTOR = 1e9


def mavlink_rate_for(interval_s: float) -> float:
    """The MAVLink task's rate (Hz) for streams as often as every ``interval_s`` (s)."""
    for hz in MAVLINK_RATES_HZ:
        if 1.0 / hz <= interval_s * (1.0 + 1e-9):
            return hz
    return MAVLINK_RATES_HZ[-1]


class SitlProcess:
    def __init__(
        self,
        instance: int = 0,
        speed_factor: float = 1.0,
        home: GeoPoint = PX4_SITL_HOME,
        seed: int = 0,
        log_dir: Path | None = None,
        link_options: LinkOptions | None = None,
        params_file: Path | None = None,
        world: str | None = None,
        load_params: str | Path | None = None,
        replay: FlightLog | None = None,
        root_dir: Path | None = None,
        video: VideoOptions | None = None,
    ) -> None:
        self.instance = instance
        #: The flight this process re-flies (``replay``), else None.
        self.replay = replay
        self.host = host = VehicleHost(
            instance, home, seed, log_dir, link_options, params_file, world, load_params, replay,
            root_dir, video,
        )  # fmt: skip
        self.vehicle = host.vehicle
        self.endpoint = host.endpoint
        self.param_file = host.param_file
        self.unix_start_s = host.unix_start_s
        self._fds = host.fileno_list()
        self._stop = threading.Event()
        self.scheduler = LockstepScheduler(
            PHYSICS_HZ,
            speed_factor if replay is None else REPLAY_SPEED_FACTOR,
            wait=self._wait if replay is None else self._replay_wait,
            pace_every=PACE_EVERY,
        )
        self.endpoint.step = lambda: self.scheduler.step_count
        # Within a step: decide, report the state and the decision at the step's time, then
        # control and move the world on; the closed loop is last, so that it flies from one
        # navigation tick to the next in one compiled call.
        self.scheduler.every("navigation", POSITION_HZ, host.navigation_tick)
        self.scheduler.every("mavlink", MAVLINK_HZ, self._mavlink_tick)
        self.endpoint.on_stream_intervals = self._follow_stream_intervals
        if host.vision is not None:
            self.scheduler.every("camera", host.vision.rate_hz, host.vision.tick)
        self.scheduler.every(
            "closed loop", PHYSICS_HZ, self.vehicle.physics_tick, batch=host.physics_ticks
        )

    @property
    def vision(self):
        return self.host.vision

    @property
    def tlog(self):
        return self.host.tlog

    def _mavlink_tick(self) -> None:
        speed = self.scheduler.recent_speed_factor
        if self.replay is not None:
            call = self.endpoint.timeline.peek()
            speed = call.speed_factor if call is not None else speed
        self.host.mavlink_tick(speed)

    def _follow_stream_intervals(self, shortest_s: float) -> None:
        """Run the MAVLink task as often as the fastest stream needs: only a stream asked
        for faster than 50 Hz speeds it up, until none is that fast any more (at the
        default rates nothing changes). Called from a poll, between two steps."""
        self.scheduler.set_rate("mavlink", mavlink_rate_for(shortest_s))

    def _replay_wait(self, _timeout_s: float) -> None:
        """The polls the recorded flight made at this step, in order."""
        timeline = self.endpoint.timeline
        step = self.scheduler.step_count
        while (call := timeline.peek()) is not None and call.kind == POLL and call.step == step:
            self.endpoint.poll()

    def _wait(self, timeout_s: float) -> None:
        """Answer MAVLink traffic; block on the sockets for up to ``timeout_s``, waking
        when a datagram held by a link's impairment (``--link-delay``) is due."""
        deadline = time.monotonic() + timeout_s
        while True:
            release = self.endpoint.next_release_s()
            if release is not None:
                timeout_s = min(timeout_s, release - time.monotonic())
            ready, _, _ = select.select(self._fds, [], [], max(timeout_s, 0.0))
            if ready or (release is not None and time.monotonic() >= release):
                self.endpoint.poll()
            timeout_s = deadline - time.monotonic()
            if timeout_s <= 0 or self._stop.is_set():
                return

    def stop(self) -> None:
        self._stop.set()

    def warm_up(self) -> None:
        """Take the first simulation step (it loads the compiled kernels), so that once
        the process says it is ready it answers at once."""
        if self.scheduler.step_count == 0:
            self.endpoint.send_heartbeats()
            self.scheduler.step()

    def run(self, until_s: float = float("inf")) -> None:
        self.warm_up()
        try:
            if self.replay is None:
                self.scheduler.run(lambda: not self._stop.is_set(), until_s)
            else:
                end = self.replay.end_step
                if end is None:  # a log cut short: as far as it goes
                    end = self.replay.calls[-1].step if self.replay.calls else 0
                sched = self.scheduler
                sched.run(lambda: sched.step_count < end and not self._stop.is_set())
        finally:
            self.close()

    def close(self) -> None:
        self.host.close()
