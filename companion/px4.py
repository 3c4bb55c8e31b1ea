"""PX4 custom flight modes as the companion names and requests them (DO_SET_MODE param2 =
main mode, param3 = sub mode; PX4 src/modules/commander/px4_custom_mode.h: HEARTBEAT's
custom_mode carries the main mode in byte 2 and the sub mode in byte 3).

The mock autopilot keeps its own table (sim/mocks/px4_modes.py) on purpose: it stands for PX4, so a
mistake here must show up as a refused mode in the tests, not be shared by both sides.
"""

from __future__ import annotations

# name -> (main mode, sub mode)
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "TAKEOFF": (4, 2),
    "HOLD": (4, 3),  # AUTO.LOITER (MAVSDK's name)
    "LAND": (4, 6),
    "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0),
}
_BY_MAIN_SUB = {value: name for name, value in PX4_MODES.items()}


def mode_name(custom_mode: int) -> str:
    """HEARTBEAT.custom_mode -> PX4 mode name, "UNKNOWN" if not listed. Sub modes matter only
    for AUTO (main mode 4), as in PX4."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    return _BY_MAIN_SUB.get((main, sub if main == 4 else 0), "UNKNOWN")
