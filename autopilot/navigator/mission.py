"""Missions: the stored plans (mission, geofence, rally) and the executor of the mission.

Items are kept exactly as uploaded (MAVLink MISSION_ITEM_INT fields), so a download
returns them unchanged; ``mission_check`` decides what may be stored. The executor walks
the mission's items in AUTO.MISSION, PX4 style for a multicopter:

- NAV_WAYPOINT: fly there facing the waypoint (or the heading ``param4``, deg), count it
  reached within ``param2`` m (NAV_ACC_RAD if 0) horizontally and NAV_MC_ALT_RAD
  vertically (and turned to ``param4`` if given), hold ``param1`` s. With no hold time
  it is flown through: the vehicle keeps the speed the turn to the next waypoint allows
  instead of stopping.
- NAV_TAKEOFF: climb to its altitude; NAV_LAND: fly over its position (if it has one) and
  land; NAV_RETURN_TO_LAUNCH: return and land.
- NAV_LOITER_TIME: fly to its position and wait ``param1`` s; NAV_LOITER_UNLIM: fly there
  and stay; NAV_DELAY: wait ``param1`` s where it is.
- DO_CHANGE_SPEED: horizontal speed ``param2`` m/s (-1: back to MPC_XY_CRUISE);
  DO_JUMP: to item ``param1``, ``param2`` times (negative: for ever), then on;
  DO_SET_HOME: home here (``param1`` = 1) or at the item's position.
- Camera and gimbal items are announced in a status text. With a camera (``camera``, set
  by the vehicle's host with ``--world``) IMAGE_START_CAPTURE takes ``param3`` photos
  (0: until stopped) ``param2`` s apart, IMAGE_STOP_CAPTURE stops them,
  DO_SET_CAM_TRIGG_DIST takes a photo every ``param1`` m (0 stops; ``param3`` 1: one at
  once) and SET_CAMERA_MODE sets mode ``param2``; items with bad values are skipped;
  leaving the mission stops the triggering and the interval it started (PX4). A region
  of interest (DO_SET_ROI_LOCATION, or DO_SET_ROI in location mode) turns the vehicle's
  nose to it for the rest of the mission, over any waypoint heading, as PX4 points a
  multicopter without a gimbal; DO_SET_ROI_NONE ends it.

A mission started on the ground with no takeoff item first climbs to MIS_TAKEOFF_ALT.
After the last item the vehicle holds where the mission left it (or stays landed) and the
mission is COMPLETE. Altitudes: frames 0/5 are AMSL, 3/6 above home, 10/11 above the
terrain, which is flat at home altitude here.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import Protocol

import numpy as np

from autopilot.navigator.navigator import Navigator, Phase
from autopilot.params.registry import ParamRegistry
from autopilot.services import mission_check as mc
from autopilot.services.mission_check import (
    DO_CHANGE_SPEED,
    DO_JUMP,
    DO_SET_HOME,
    NAV_DELAY,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_UNLIM,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
)
from autopilot.services.mission_store import MissionItem, MissionState, MissionStore
from common.geodesy import GeoPoint

#: Frame 2 (MAV_FRAME_MISSION) keeps x/y as plain integers rather than degE7.
FRAME_MISSION = mc.FRAME_MISSION
#: A waypoint this close (m, horizontally) is not worth turning to face.
FACE_MIN_DISTANCE_M = 2.0
#: Items that take no time, done in one navigation tick at most (a DO_JUMP loop of
#: such items otherwise never yields).
MAX_INSTANT_ITEMS = 16


class MissionActions(Protocol):
    """What mission items ask of the rest of the vehicle."""

    def change_speed(self, speed: float) -> object:
        """Horizontal speed in m/s; negative or NaN: back to the default."""

    def set_home(self, use_current: bool, lat: float, lon: float, alt_amsl: float) -> object:
        """Home here, or at ``lat``/``lon`` (deg) and ``alt_amsl`` (m)."""


class MissionCamera(Protocol):
    """What camera items ask of the vehicle's camera (``autopilot.vehicle.camera_capture``)."""

    def start_capture(self, interval_s: float, count: int) -> None: ...
    def stop_capture(self) -> None: ...
    def set_trigger_distance(self, distance_m: float, trigger_now: bool = False) -> None: ...
    def set_mode(self, mode: int) -> bool: ...


#: Camera items the executor acts on (MAV_CMD numbers).
IMAGE_START_CAPTURE = 2000
IMAGE_STOP_CAPTURE = 2001
DO_SET_CAM_TRIGG_DIST = 206
SET_CAMERA_MODE = 530


class MissionExecutor:
    """Progress through the mission plan (see module docstring)."""

    def __init__(
        self,
        store: MissionStore,
        params: ParamRegistry,
        say: Callable[[int, str], None] | None = None,
    ) -> None:
        self.store = store
        self.params = params
        self.say = say or (lambda severity, text: None)
        self.current = 0
        self.state = MissionState.NO_MISSION
        self.reached: deque[int] = deque(maxlen=64)  # seqs reached, for MISSION_ITEM_REACHED
        #: True from entering AUTO.MISSION until leaving it.
        self.engaged = False
        self._version = -1
        self._jumps: dict[int, int] = {}  # DO_JUMP seq -> jumps done
        self._item_started = False
        self._hold_until: float | None = None
        self._phase = ""  # sub-step of the current item ("goto", "land", ...)
        self._target = np.zeros(3)
        #: The region of interest the nose points at (local north/east, m), None if none.
        self.roi_ne: np.ndarray | None = None
        #: The camera that camera items drive (None: they are only announced).
        self.camera: MissionCamera | None = None
        self._camera_running = False  # a capture or distance triggering the mission started
        #: Its depth below the local origin (m; a gimbal points at it, ``roi_ned``).
        self.roi_down = 0.0

    # -- plan bookkeeping -----------------------------------------------------------------

    def _sync(self) -> None:
        if self._version != self.store.version:
            self._version = self.store.version
            self.current = 0
            self.roi_ne = None
            self._jumps.clear()
            self._item_started = False
            if not self.store.items():
                self.state = MissionState.NO_MISSION
            elif self.engaged:
                # A new mission while flying one: PX4 flies the new one from its start.
                self.state = MissionState.ACTIVE
            else:
                self.state = MissionState.NOT_STARTED

    @property
    def total(self) -> int:
        return len(self.store.items())

    def has_mission(self) -> bool:
        self._sync()
        return self.total > 0

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the next item flown (MISSION_SET_CURRENT); False if out of range."""
        self._sync()
        if not 0 <= seq < self.total:
            return False
        self.current = seq
        self._item_started = False
        if self.state is MissionState.COMPLETE:
            self.state = MissionState.ACTIVE if self.engaged else MissionState.PAUSED
        return True

    def reset_jumps(self) -> None:
        """Forget the DO_JUMP repeats done so far."""
        self._jumps.clear()

    def pause(self) -> None:
        """Leave AUTO.MISSION; the current item is flown again on resuming. As PX4, the
        distance triggering and the photo interval the mission started stop."""
        self._sync()
        self.engaged = False
        if self.camera is not None and self._camera_running:
            self.camera.set_trigger_distance(0.0)
            self.camera.stop_capture()
            self._camera_running = False
        if self.state is MissionState.ACTIVE:
            self.state = MissionState.PAUSED
            self._item_started = False

    def start(self) -> None:
        """Enter AUTO.MISSION: resume at the current item; a finished mission starts over."""
        self._sync()
        self.engaged = True
        if self.state is MissionState.COMPLETE:
            self.current = 0
            self.roi_ne = None
            self._jumps.clear()
        if self.total:
            self.state = MissionState.ACTIVE
        self._item_started = False

    # -- stepping -------------------------------------------------------------------------

    def update(
        self,
        time_s: float,
        nav: Navigator,
        position: np.ndarray,
        home: GeoPoint,
        home_ned: np.ndarray,
        origin: GeoPoint,
        actions: MissionActions,
    ) -> None:
        """Advance the mission; drives ``nav`` (call in AUTO.MISSION while armed).

        ``position`` is the estimate (local NED about ``origin``, m); ``home_ned`` is home
        in the same frame.
        """
        self._sync()
        if self.state is not MissionState.ACTIVE:
            return
        items = self.store.items()
        for _ in range(MAX_INSTANT_ITEMS):
            if self.current >= len(items):
                self.state = MissionState.COMPLETE
                self.current = len(items) - 1
                self.say(6, "Mission finished")
                return
            item = items[self.current]
            if not self._item_started:
                self._item_started = True
                self._hold_until = None
                ctx = (nav, position, home, home_ned, origin, actions)
                if not self._begin(item, items, *ctx):
                    continue  # done at once (DO_* items); _begin moved on
            if self._progress(item, time_s, nav, position):
                self._next()
                continue
            self._face_roi(nav, position)
            return

    def _next(self) -> None:
        self.reached.append(self.current)
        self.current += 1
        self._item_started = False

    def _item_target(
        self, item: MissionItem, position: np.ndarray, home: GeoPoint, origin: GeoPoint
    ) -> np.ndarray:
        """Where ``item`` is (local NED, m); the current position where it has none."""
        target = np.array(position, dtype=float)
        if item.has_position:
            target[:2] = item.local_ne(origin)
        if math.isfinite(item.z) and item.frame in mc.GLOBAL_FRAMES:
            if item.frame in mc.AMSL_FRAMES:
                target[2] = origin.alt_amsl_m - item.z
            else:
                target[2] = origin.alt_amsl_m - (home.alt_amsl_m + item.z)
        return target

    def _begin(self, item, items, nav, position, home, home_ned, origin, actions) -> bool:
        """Start an item; False if it took no time (and the executor has moved on)."""
        self._target = self._item_target(item, position, home, origin)
        cmd = item.command
        if nav.phase is Phase.GROUND and cmd in (
            NAV_WAYPOINT,
            NAV_LOITER_TIME,
            NAV_LOITER_UNLIM,
            NAV_LAND,
        ):
            # PX4 climbs to MIS_TAKEOFF_ALT first when a mission starts on the ground.
            self._phase = "auto takeoff"
            down = float(home_ned[2]) - float(self.params["MIS_TAKEOFF_ALT"])
            nav.takeoff(position, min(down, self._target[2]) if cmd == NAV_WAYPOINT else down)
            return True
        if cmd == NAV_WAYPOINT:
            self._phase = "goto"
            nav.goto(
                self._target,
                self._heading(item, position),
                self._pass_speed(item, items, position, home, origin) * nav.cruise_speed,
            )
        elif cmd in (NAV_LOITER_TIME, NAV_LOITER_UNLIM):
            self._phase = "goto"
            nav.goto(self._target, self._heading(item, position))
        elif cmd == NAV_TAKEOFF:
            self._phase = "takeoff"
            if nav.phase is Phase.GROUND:
                nav.takeoff(position, self._target[2])
            else:
                # Airborne already: climb to the takeoff altitude if below it, never descend.
                self._target[2] = min(self._target[2], float(position[2]))
                nav.goto(np.array([position[0], position[1], self._target[2]]))
        elif cmd == NAV_LAND:
            if item.has_position:
                self._phase = "land approach"
                nav.goto(np.array([self._target[0], self._target[1], position[2]]))
            else:
                self._phase = "land"
                nav.land(position)
        elif cmd == NAV_RETURN_TO_LAUNCH:
            self._phase = "return"
            if nav.phase is not Phase.GROUND:
                nav.return_to_launch(position, home_ned)
        elif cmd == NAV_DELAY:
            self._phase = "wait"
        elif cmd == DO_JUMP:
            self._jump(item)
            return False
        else:
            self._instant(item, home, origin, actions)
            self._next()
            return False
        return True

    def _face_roi(self, nav: Navigator, position: np.ndarray) -> None:
        if self.roi_ne is None:
            return
        heading = _bearing(self.roi_ne, position)
        if heading is not None and nav.phase is not Phase.GROUND:
            nav.yaw_target = heading

    def _jump(self, item: MissionItem) -> None:
        done = self._jumps.get(item.seq, 0)
        repeat = int(item.param2)
        self.reached.append(item.seq)
        self._item_started = False
        if repeat < 0 or done < repeat:
            self._jumps[item.seq] = done + 1
            self.current = int(item.param1)
        else:
            self.current += 1

    def _instant(self, item: MissionItem, home: GeoPoint, origin: GeoPoint, actions) -> None:
        """Items that take no time: speed, home, payload."""
        cmd = item.command
        if cmd == DO_CHANGE_SPEED:
            kind = int(item.param1) if math.isfinite(item.param1) else 1
            if kind in (0, 1):  # air or ground speed; climb/descent types ignored
                actions.change_speed(item.param2 if item.param2 > 0 else -1.0)
        elif cmd == DO_SET_HOME:
            if item.param1 == 1 or not item.has_position:
                actions.set_home(True, math.nan, math.nan, math.nan)
            else:
                lat, lon, alt = self._item_geodetic(item, home)
                actions.set_home(False, lat, lon, alt)
        elif cmd in mc.PAYLOAD_COMMANDS:
            if cmd == mc.DO_SET_ROI_LOCATION or (cmd == mc.DO_SET_ROI and item.param1 == 3):
                if item.has_position:
                    self.roi_ne = item.local_ne(origin)
                    self.roi_down = origin.alt_amsl_m - self._item_geodetic(item, home)[2]
            elif cmd == mc.DO_SET_ROI_NONE or (cmd == mc.DO_SET_ROI and item.param1 == 0):
                self.roi_ne = None
            params = [p for p in (item.param1, item.param2, item.param3) if math.isfinite(p)]
            shown = ", ".join(f"{p:g}" for p in params)
            self.say(6, f"Mission item {item.seq}: {mc.PAYLOAD_COMMANDS[cmd]} ({shown})")
            if self.camera is not None:
                self._camera_item(item)

    @property
    def roi_ned(self) -> np.ndarray | None:
        """The region of interest in local NED (m), None if none."""
        if self.roi_ne is None:
            return None
        return np.array([self.roi_ne[0], self.roi_ne[1], self.roi_down])

    def _camera_item(self, item: MissionItem) -> None:
        """A camera item for ``camera`` (see the module docstring)."""
        cmd, camera = item.command, self.camera
        if cmd == IMAGE_START_CAPTURE:
            interval, count = item.param2, item.param3
            if not (math.isfinite(interval) and math.isfinite(count)):
                return
            if count < 0 or count != int(count) or interval < 0:
                return
            if int(count) != 1 and interval <= 0:
                return
            camera.start_capture(interval, int(count))
            self._camera_running |= int(count) != 1
        elif cmd == IMAGE_STOP_CAPTURE:
            camera.stop_capture()
        elif cmd == DO_SET_CAM_TRIGG_DIST:
            if math.isfinite(item.param1) and item.param1 >= 0:
                camera.set_trigger_distance(item.param1, item.param3 == 1)
                self._camera_running |= item.param1 > 0
        elif cmd == SET_CAMERA_MODE and math.isfinite(item.param2):
            camera.set_mode(int(item.param2))  # an unknown mode is refused there

    @staticmethod
    def _item_geodetic(item: MissionItem, home: GeoPoint) -> tuple[float, float, float]:
        """Latitude, longitude (deg) and altitude AMSL (m) of a positioned item."""
        alt = home.alt_amsl_m
        if math.isfinite(item.z):
            alt = item.z if item.frame in mc.AMSL_FRAMES else home.alt_amsl_m + item.z
        return item.x * 1e-7, item.y * 1e-7, alt

    def _heading(self, item: MissionItem, position: np.ndarray) -> float | None:
        """Towards the region of interest if there is one, else the item's yaw (param4,
        deg) or, without one, towards the target (rad)."""
        if self.roi_ne is not None:
            return _bearing(self.roi_ne, position)
        if math.isfinite(item.param4):
            return math.radians(item.param4)
        return _bearing(self._target[:2], position)

    def _pass_speed(self, item, items, position, home: GeoPoint, origin: GeoPoint) -> float:
        """Fraction of the cruise speed to keep through a waypoint with no hold time: the
        cosine of the turn to the next waypoint (0 for a right angle or more)."""
        if math.isfinite(item.param1) and item.param1 > 0:
            return 0.0
        nxt = None
        for later in items[item.seq + 1 :]:
            if later.command == NAV_WAYPOINT and later.has_position:
                nxt = later
                break
            if later.command not in (DO_CHANGE_SPEED, *mc.PAYLOAD_COMMANDS):
                return 0.0
        if nxt is None:
            return 0.0
        leg_in = self._target[:2] - np.asarray(position[:2], dtype=float)
        leg_out = self._item_target(nxt, self._target, home, origin)[:2] - self._target[:2]
        n_in, n_out = float(np.hypot(*leg_in)), float(np.hypot(*leg_out))
        if n_in < 1.0 or n_out < 1.0:
            return 0.0
        cos_turn = float(np.dot(leg_in, leg_out)) / (n_in * n_out)
        return max(cos_turn, 0.0)

    def _progress(self, item, time_s: float, nav: Navigator, position: np.ndarray) -> bool:
        """Whether the current item is done."""
        phase = self._phase
        if phase == "auto takeoff":
            if nav.takeoff_done:
                self._item_started = False  # now airborne: begin the item itself
            return False
        if phase == "takeoff":
            return nav.takeoff_done and self._at(self._target, position, vertical_only=True)
        if phase == "goto":
            if item.command == NAV_WAYPOINT:
                radius = item.param2 if math.isfinite(item.param2) else 0.0
                wait = item.param1
            else:
                radius, wait = 0.0, item.param1
            if self._hold_until is None:
                if not self._at(self._target, position, radius=radius):
                    return False
                turning = math.isfinite(item.param4) and nav.yaw_target is not None
                if turning and self.roi_ne is None:
                    return False  # a heading was asked for: reached once turned to it
                if item.command == NAV_LOITER_UNLIM:
                    self._hold_until = math.inf
                else:
                    self._hold_until = time_s + (wait if math.isfinite(wait) and wait > 0 else 0)
            return time_s >= self._hold_until
        if phase == "land approach":
            if self._at(self._target, position, horizontal_only=True):
                self._phase = "land"
                nav.land(position)
            return False
        if phase in ("land", "return"):
            return nav.phase is Phase.GROUND
        if phase == "wait":
            if self._hold_until is None:
                self._hold_until = time_s + max(item.param1, 0.0)
            return time_s >= self._hold_until
        return True

    def _at(
        self,
        target: np.ndarray,
        position: np.ndarray,
        radius: float = 0.0,
        vertical_only: bool = False,
        horizontal_only: bool = False,
    ) -> bool:
        acc_xy = radius if radius > 0 else float(self.params["NAV_ACC_RAD"])
        acc_z = float(self.params["NAV_MC_ALT_RAD"])
        ok_xy = float(np.hypot(*(target[:2] - position[:2]))) <= acc_xy
        ok_z = abs(float(target[2] - position[2])) <= acc_z
        if vertical_only:
            return ok_z
        if horizontal_only:
            return ok_xy
        return ok_xy and ok_z


def _bearing(point_ne: np.ndarray, position: np.ndarray) -> float | None:
    """Bearing (rad from north) from ``position`` to ``point_ne`` (north/east, m); None
    closer than FACE_MIN_DISTANCE_M, where it means nothing to point by."""
    d = np.asarray(point_ne, dtype=float) - np.asarray(position[:2], dtype=float)
    if float(np.hypot(*d)) < FACE_MIN_DISTANCE_M:
        return None
    return math.atan2(float(d[1]), float(d[0]))
