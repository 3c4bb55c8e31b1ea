"""ArduCopter's flight modes as the companion names and requests them.

ArduCopter puts its mode number whole into HEARTBEAT.custom_mode and takes it back in
DO_SET_MODE param2 (param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED); the numbers are
ArduCopter/mode.h `enum class Number` (ArduCopter 4.x). Only the modes a pilot or the
companion uses next to a wall are named; the others read "UNKNOWN".

The mock autopilot keeps its own table (sim/mocks/ardupilot.py) on purpose, as for PX4: a wrong
number here must show up as a refused or unknown mode in the tests.
"""

from __future__ import annotations

# name -> (DO_SET_MODE param2, param3): ArduCopter has no sub modes
COPTER_MODES: dict[str, tuple[int, int]] = {
    "STABILIZE": (0, 0),
    "ALT_HOLD": (2, 0),
    "GUIDED": (4, 0),
    "LOITER": (5, 0),
    "LAND": (9, 0),
    "POSHOLD": (16, 0),
    "BRAKE": (17, 0),
    "GUIDED_NOGPS": (20, 0),
}
_BY_NUMBER = {number: name for name, (number, _) in COPTER_MODES.items()}


def mode_name(custom_mode: int) -> str:
    """HEARTBEAT.custom_mode -> ArduCopter mode name, "UNKNOWN" if not listed."""
    return _BY_NUMBER.get(custom_mode, "UNKNOWN")
