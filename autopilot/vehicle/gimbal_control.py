"""The gimbal manager's flight-stack side: who controls the camera's gimbal and where it
points (PX4's ``gimbal`` module, its MAVLink v2 input and its ROI input).

Inputs, the latest of which holds (as PX4's gimbal manager takes the latest input):

- angles and rates from a client (GIMBAL_MANAGER_SET_ATTITUDE, _SET_PITCHYAW,
  MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW), accepted from the primary or secondary controller,
  or from anyone while no one is in control;
- a region of interest (MAV_CMD_DO_SET_ROI_LOCATION and the mission's ROI items): pitch
  and yaw follow the line of sight to that point; MAV_CMD_DO_SET_ROI_NONE ends it;
- the vision approach (``follow_line_of_sight``): while it runs, it points the pitch at
  the target it tracks and takes precedence; when it ends, the gimbal goes back to the
  last other input;
- otherwise the neutral attitude: ``neutral_pitch_rad`` down the nose, yaw ahead.

MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE sets the controllers: param1..4 the primary and
secondary (system id, component id); -1 leaves one as it is, -2 puts the autopilot itself
in control, -3 releases it if the sender holds it. Angles are PX4's: pitch positive up,
yaw positive right, relative to the heading unless yaw is earth-locked (from north).

``step`` runs at the navigation rate with the vehicle's true attitude (the gimbal is on
the airframe) and publishes ``status`` (``common.records.GimbalStatus``).
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from common.records import GimbalSetpoint, GimbalStatus, Result, VehicleCommand
from common.rotation import euler_from_quat
from sim.gimbal import Gimbal, GimbalLimits, wrap_pi

#: CONFIGURE's special ids (MAVLink: -1 unchanged, -2 the autopilot, -3 release).
_UNCHANGED, _SELF, _RELEASE = -1, -2, -3
_NOBODY = (0, 0)


class GimbalControl:
    """The manager of one gimbal (see the module docstring); ``sysid`` is the vehicle's."""

    def __init__(
        self,
        sysid: int,
        neutral_pitch_rad: float = 0.0,
        limits: GimbalLimits | None = None,
        device_id: int = 1,
    ) -> None:
        self.sysid = sysid
        self.device_id = device_id
        self.neutral_pitch_rad = neutral_pitch_rad
        self.gimbal = Gimbal(limits, pitch_rad=neutral_pitch_rad)
        self.primary: tuple[int, int] = _NOBODY
        self.secondary: tuple[int, int] = _NOBODY
        #: The client input: pitch and yaw (rad, NaN: as it is), their rates (rad/s,
        #: NaN: none) and whether yaw is from north.
        self._angles = (neutral_pitch_rad, 0.0)
        self._rates = (math.nan, math.nan)
        self._yaw_lock = False
        self.roi_ned: np.ndarray | None = None
        #: The ROI came from the mission (and ends when the mission stops flying).
        self.roi_from_mission = False
        #: The approach's pitch (rad) while it points the camera, else None.
        self.approach_pitch_rad: float | None = None
        self.status: GimbalStatus = self._status(0.0, 0.0)

    # -- inputs ---------------------------------------------------------------------------

    def _may_steer(self, sender: tuple[int, int] | None) -> bool:
        if sender is None or self.primary == _NOBODY:
            return True
        return sender in (self.primary, self.secondary)

    def configure(self, cmd: VehicleCommand) -> Result:
        """MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE (see the module docstring)."""
        if not self._for_this_device(cmd.alt):
            return Result.DENIED
        ids = [int(p) if math.isfinite(p) else _UNCHANGED for p in cmd.params]
        sender = cmd.sender or _NOBODY
        self.primary = self._controller(self.primary, ids[0], ids[1], sender)
        self.secondary = self._controller(self.secondary, ids[2], ids[3], sender)
        return Result.ACCEPTED

    def _controller(
        self, now: tuple[int, int], sysid: int, compid: int, sender: tuple[int, int]
    ) -> tuple[int, int]:
        if sysid == _UNCHANGED:
            return now
        if sysid == _SELF:
            return (self.sysid, mavlink.MAV_COMP_ID_AUTOPILOT1)
        if sysid == _RELEASE:
            return _NOBODY if now in (sender, _NOBODY) else now
        if not (0 <= sysid <= 255 and 0 <= compid <= 255):
            return now
        return (sysid, compid)

    def _for_this_device(self, device_id: float) -> bool:
        """A command's gimbal device id: 0 or NaN (all), or this gimbal's."""
        return not math.isfinite(device_id) or int(device_id) in (0, self.device_id)

    def pitch_yaw_command(self, cmd: VehicleCommand) -> Result:
        """MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW: param1 pitch, param2 yaw (deg), param3/4
        their rates (deg/s), param5 the manager flags, param7 the device id."""
        if not self._for_this_device(cmd.alt):
            return Result.DENIED
        if not self._may_steer(cmd.sender):
            return Result.DENIED
        flags = int(cmd.lat) if math.isfinite(cmd.lat) else 0
        pitch, yaw, pitch_rate, yaw_rate = (math.radians(p) for p in cmd.params)
        sender = cmd.sender or _NOBODY
        lock = yaw_in_earth_frame(flags)
        self.take_setpoint(GimbalSetpoint(0.0, sender, pitch, yaw, pitch_rate, yaw_rate, lock))
        return Result.ACCEPTED

    def take_setpoint(self, sp: GimbalSetpoint) -> bool:
        """A client's angles or rates (ignored unless it may steer); whether taken."""
        if not self._may_steer(sp.sender):
            return False
        values = (sp.pitch_rad, sp.yaw_rad, sp.pitch_rate_rad_s, sp.yaw_rate_rad_s)
        if not any(math.isfinite(x) for x in values):
            return False
        self._angles = (sp.pitch_rad, sp.yaw_rad)
        self._rates = (sp.pitch_rate_rad_s, sp.yaw_rate_rad_s)
        self._yaw_lock = sp.yaw_lock
        self.roi_ned = None  # the latest input holds
        return True

    def set_roi(self, roi_ned: np.ndarray | None) -> None:
        """Point at ``roi_ned`` (local NED m) from now on; None: back to the neutral
        attitude (PX4 leaves ROI mode for its default)."""
        if roi_ned is None:
            if self.roi_ned is not None:
                self._angles = (self.neutral_pitch_rad, 0.0)
                self._rates = (math.nan, math.nan)
                self._yaw_lock = False
            self.roi_ned = None
            return
        self.roi_ned = np.asarray(roi_ned, float).copy()

    def follow_line_of_sight(self, pitch_rad: float | None) -> None:
        """The approach points the pitch at this angle (rad, body-relative); None: it
        no longer points the gimbal."""
        if pitch_rad is not None and not math.isfinite(pitch_rad):
            return
        self.approach_pitch_rad = pitch_rad

    # -- dynamics -------------------------------------------------------------------------

    def step(self, dt: float, time_s: float, position_ned, quaternion) -> GimbalStatus:
        """Aim for the input that holds and move ``dt`` s (see the module docstring)."""
        vehicle_yaw = float(euler_from_quat(np.asarray(quaternion, float))[2])
        g = self.gimbal
        pitch, yaw = self._angles
        if self.approach_pitch_rad is not None:
            g.set_target(self.approach_pitch_rad, 0.0)
        elif self.roi_ned is not None:
            d = self.roi_ned - np.asarray(position_ned, float)
            horizontal = math.hypot(d[0], d[1])
            bearing = math.atan2(d[1], d[0])
            g.set_target(math.atan2(-d[2], horizontal), wrap_pi(bearing - vehicle_yaw))
        else:
            pitch_rate, yaw_rate = self._rates
            if self._yaw_lock and math.isfinite(yaw):
                yaw = wrap_pi(yaw - vehicle_yaw)
            # An axis without an angle but with a rate moves its target at that rate.
            if math.isfinite(pitch_rate) and not math.isfinite(pitch):
                pitch = g.target_pitch_rad + pitch_rate * dt
            if math.isfinite(yaw_rate) and not math.isfinite(yaw):
                yaw = g.target_yaw_rad + yaw_rate * dt
            g.set_target(pitch, yaw)
        g.step(dt)
        self.status = self._status(time_s, vehicle_yaw)
        return self.status

    def _status(self, time_s: float, vehicle_yaw: float) -> GimbalStatus:
        g, lim = self.gimbal, self.gimbal.limits
        in_control = self.primary
        if self.approach_pitch_rad is not None:
            in_control = (self.sysid, mavlink.MAV_COMP_ID_AUTOPILOT1)
        return GimbalStatus(
            time_s,
            g.pitch_rad,
            g.yaw_rad,
            wrap_pi(g.yaw_rad + vehicle_yaw),
            float(g.rates_rad_s[0]),
            float(g.rates_rad_s[1]),
            self._yaw_lock or self.roi_ned is not None,
            (lim.pitch_min_rad, lim.pitch_max_rad),
            (lim.yaw_min_rad, lim.yaw_max_rad),
            lim.max_rate_rad_s,
            in_control,
            self.secondary,
            None if self.roi_ned is None else tuple(float(x) for x in self.roi_ned),
            self.device_id,
        )

    def camera_angles(self) -> tuple[float, float]:
        """The gimbal's pitch and yaw relative to the body now (rad), for the camera."""
        return self.gimbal.pitch_rad, self.gimbal.yaw_rad


#: The part of the target's offset from the image centre the approach's pointing closes per
#: frame (the gimbal settles well within a frame; the tracker sees the image move less).
LINE_OF_SIGHT_GAIN = 0.5


def line_of_sight_pitch(measurement, pitch_rad: float, fv: float, cv: float) -> float | None:
    """The gimbal pitch (rad) that brings the target's box towards the image's centre
    row: ``pitch_rad`` (the gimbal's now) less ``LINE_OF_SIGHT_GAIN`` of the box centre's
    angle below the optical axis (focal length ``fv`` and centre row ``cv``, px); None
    without a visible box."""
    m = measurement
    if m is None or not m.visible or m.box is None:
        return None
    box = np.asarray(m.box, float)
    if not np.all(np.isfinite(box)):
        return None
    below = math.atan(((box[1] + box[3]) / 2 - cv) / fv)
    return pitch_rad - LINE_OF_SIGHT_GAIN * below


def yaw_in_earth_frame(flags: int) -> bool:
    """Whether GIMBAL_MANAGER_FLAGS put yaw in the earth frame: YAW_IN_EARTH_FRAME, or
    (without either frame flag, the older way) YAW_LOCK."""
    earth = mavlink.GIMBAL_MANAGER_FLAGS_YAW_IN_EARTH_FRAME
    vehicle = mavlink.GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME
    if flags & (earth | vehicle):
        return bool(flags & earth)
    return bool(flags & mavlink.GIMBAL_MANAGER_FLAGS_YAW_LOCK)
