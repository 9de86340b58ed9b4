"""The vehicle process: a Vehicle, its MAVLink endpoint and the lockstep scheduler.

``SitlProcess`` is what ``pida-sitl`` runs and what tests can run in-process: it binds the
links (raising ``OSError`` if a port is taken), sends the first heartbeats, then steps
the simulation, paced to ``speed_factor``, until ``stop()``. With a ``params_file`` the
parameters are read from it at start and written back after every change a client makes
(``autopilot.params.persistence``).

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

from autopilot.mavlink.endpoint import MavlinkEndpoint
from autopilot.mavlink.tlog import TlogWriter
from autopilot.params.persistence import ParamFile
from autopilot.services.vehicle_link import VehicleServices
from autopilot.vehicle.core import HOVER_THRUST, PHYSICS_HZ, POSITION_HZ
from autopilot.vehicle.scheduler import LockstepScheduler
from autopilot.vehicle.topics import PublishedTopics
from autopilot.vehicle.vehicle import Vehicle, vehicle_registry
from common.geodesy import PX4_SITL_HOME, GeoPoint
from common.records import Severity

#: Rate of the MAVLink task (streams are due in multiples of its period), Hz.
MAVLINK_HZ = 50.0
#: Physics steps between two waits for the wall clock (and the sockets): one navigation
#: period, so that the closed loop runs as one compiled call between navigation ticks.
PACE_EVERY = round(PHYSICS_HZ / POSITION_HZ)


class SitlProcess:
    def __init__(
        self,
        instance: int = 0,
        speed_factor: float = 1.0,
        home: GeoPoint = PX4_SITL_HOME,
        seed: int = 0,
        log_dir: Path | None = None,
        remote_host: str = "127.0.0.1",
        params_file: Path | None = None,
        world: str | None = None,
        load_params: str | Path | None = None,
    ) -> None:
        self.instance = instance
        params = vehicle_registry(load_params)
        params.set("MAV_SYS_ID", instance + 1)
        self.param_file: ParamFile | None = None
        if params_file is not None:
            self.param_file = ParamFile(params, Path(params_file))
            self.param_file.load()
        self.vehicle = Vehicle(origin=home, seed=seed, params=params)
        self.vehicle.save_params = self._save_params
        self.unix_start_s = time.time()
        self.tlog: TlogWriter | None = None
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(self.unix_start_s))
        self.vision = None
        if world is not None:
            from autopilot.vehicle.vision_task import VisionTask

            vision_log = None
            if log_dir is not None:
                vision_log = Path(log_dir) / f"{stamp}-instance{instance}-vision.npz"
            self.vision = VisionTask(self.vehicle, world, seed=seed, log_path=vision_log)
        if log_dir is not None:
            self.tlog = TlogWriter(
                Path(log_dir) / f"{stamp}-instance{instance}.tlog",
                lambda: self.unix_start_s + self.vehicle.time_s,
            )
        v = self.vehicle
        services = VehicleServices(
            topics=PublishedTopics(v),
            inbox=v.inbox,
            outbox=v.outbox,
            params=v.params,
            missions=v.missions,
            on_param_change=self._param_changed,
            hover_thrust=HOVER_THRUST,
        )
        self.endpoint = MavlinkEndpoint(
            services,
            instance,
            remote_host,
            on_packet=self.tlog.write if self.tlog is not None else None,
        )
        self.endpoint.unix_start_s = self.unix_start_s
        self._fds = self.endpoint.fileno_list()
        self._stop = threading.Event()
        self.scheduler = LockstepScheduler(
            PHYSICS_HZ, speed_factor, wait=self._wait, pace_every=PACE_EVERY
        )
        # Within a step: decide, report the state and the decision at the step's time, then
        # control and move the world on; the closed loop is last, so that it flies from one
        # navigation tick to the next in one compiled call.
        self.scheduler.every("navigation", POSITION_HZ, v.navigation_tick)
        self.scheduler.every("mavlink", MAVLINK_HZ, self._mavlink_tick)
        if self.vision is not None:
            self.scheduler.every("camera", self.vision.rate_hz, self.vision.tick)
        self.scheduler.every("closed loop", PHYSICS_HZ, v.physics_tick, batch=v.physics_ticks)

    def _param_changed(self, name: str) -> None:
        """A client set ``name``: the vehicle takes it, then the file (if any) is rewritten."""
        self.vehicle.on_param_changed(name)
        self._save_params()

    def _save_params(self) -> None:
        """Rewrite the parameter file (if any) with the changed parameters."""
        if self.param_file is None:
            return
        try:
            self.param_file.save()
        except OSError as exc:
            self.vehicle.commander.say(
                Severity.ERROR, f"Parameters not saved to {self.param_file.path}: {exc.strerror}"
            )

    def _mavlink_tick(self) -> None:
        self.vehicle.time_scale = self.scheduler.recent_speed_factor
        self.endpoint.tick()

    def _wait(self, timeout_s: float) -> None:
        """Answer MAVLink traffic; block on the sockets for up to ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            ready, _, _ = select.select(self._fds, [], [], max(timeout_s, 0.0))
            if ready:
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
            self.scheduler.run(lambda: not self._stop.is_set(), until_s)
        finally:
            self.close()

    def close(self) -> None:
        self.endpoint.close()
        if self.vision is not None:
            self.vision.close()
            self.vision = None
        if self.tlog is not None:
            self.tlog.close()
            self.tlog = None
