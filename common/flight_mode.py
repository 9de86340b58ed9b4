"""Flight modes and their PX4 encoding in HEARTBEAT.custom_mode.

PX4 packs a mode as ``custom_mode = (main << 16) | (sub << 24)``; AUTO modes (main 4) are
told apart by the sub mode. MAVSDK, QGC and MAVProxy all decode it this way.
"""

from __future__ import annotations

from enum import Enum


class FlightMode(Enum):
    """The modes this vehicle knows, valued ``(main, sub)`` as PX4 numbers them."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    #: DO_ORBIT's mode, PX4's POSCTL sub mode ORBIT (MAVSDK reports it as Posctl).
    ORBIT = (3, 1)
    READY = (4, 1)
    TAKEOFF = (4, 2)
    HOLD = (4, 3)  # AUTO.LOITER
    MISSION = (4, 4)
    RTL = (4, 5)
    LAND = (4, 6)
    #: The vision approach (autopilot.guidance.approach), reported as PX4's
    #: AUTO.FOLLOW_TARGET so that MAVSDK's follow_me.start() and QGC's Follow Me reach it.
    APPROACH = (4, 8)
    ACRO = (5, 0)
    OFFBOARD = (6, 0)
    STABILIZED = (7, 0)

    @property
    def main(self) -> int:
        return self.value[0]

    @property
    def sub(self) -> int:
        return self.value[1]

    @property
    def custom_mode(self) -> int:
        """The uint32 HEARTBEAT.custom_mode of this mode."""
        return (self.main << 16) | (self.sub << 24)

    @property
    def is_auto(self) -> bool:
        return self.main == 4

    @property
    def is_manual_input(self) -> bool:
        """Modes flown from sticks (PX4 sets MAV_MODE_FLAG_MANUAL_INPUT_ENABLED for them)."""
        return self.main in (1, 2, 3, 5, 7)

    @classmethod
    def from_px4(cls, main: int, sub: int = 0) -> FlightMode | None:
        """The mode with these PX4 main/sub numbers; None if there is none.

        A sub mode is only meaningful for AUTO (main 4) and POSCTL (main 3, sub 1 is the
        orbit); for the others it is ignored, as PX4 does.
        """
        for mode in cls:
            if mode.main == main and (main not in (3, 4) or mode.sub == sub):
                return mode
        return None

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> FlightMode | None:
        return cls.from_px4((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)
