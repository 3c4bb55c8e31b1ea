"""PX4's flight modes as MAVLink carries them in HEARTBEAT.custom_mode and DO_SET_MODE.

PX4 packs its mode into the 32-bit custom_mode as a union (src/modules/commander/
px4_custom_mode.h): bytes 0-1 reserved, byte 2 the main mode, byte 3 the sub mode (used by
AUTO only). Main modes: MANUAL=1, ALTCTL=2, POSCTL=3, AUTO=4, ACRO=5, OFFBOARD=6,
STABILIZED=7; AUTO sub modes: READY=1, TAKEOFF=2, LOITER=3, MISSION=4, RTL=5, LAND=6.
Only the modes the mock autopilot flies are listed here.
"""

from __future__ import annotations

from enum import Enum

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128


class Px4Mode(Enum):
    """A PX4 flight mode; the value is its (main mode, sub mode) pair."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    AUTO_TAKEOFF = (4, 2)
    AUTO_LOITER = (4, 3)
    AUTO_LAND = (4, 6)
    OFFBOARD = (6, 0)
    STABILIZED = (7, 0)

    @property
    def custom_mode(self) -> int:
        """The HEARTBEAT.custom_mode word: main mode in byte 2, sub mode in byte 3."""
        main, sub = self.value
        return (main << 16) | (sub << 24)

    @property
    def is_manual(self) -> bool:
        """The pilot's sticks set the attitude directly; no position estimate is needed."""
        return self in (Px4Mode.MANUAL, Px4Mode.STABILIZED)

    @property
    def is_auto(self) -> bool:
        """PX4's AUTO main mode: the autopilot flies, the sticks are ignored."""
        return self.value[0] == 4

    @property
    def needs_position(self) -> bool:
        """PX4 refuses these modes (and arming in them) without a horizontal position."""
        return self in (Px4Mode.POSCTL, Px4Mode.AUTO_TAKEOFF, Px4Mode.AUTO_LOITER)

    @classmethod
    def from_main_sub(cls, main: int, sub: int) -> Px4Mode | None:
        """The mode DO_SET_MODE(param2=main, param3=sub) asks for, None if not flown here.

        Sub modes only matter for AUTO, as in PX4 (MAVSDK sends sub 0 for the others).
        """
        if main != 4:
            sub = 0
        for mode in cls:
            if mode.value == (main, sub):
                return mode
        return None

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> Px4Mode | None:
        """Decode HEARTBEAT.custom_mode (or SET_MODE.custom_mode); None if not flown here."""
        return cls.from_main_sub((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)
