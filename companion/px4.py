"""PX4 custom flight modes as the companion names and requests them (DO_SET_MODE param2 =
main mode, param3 = sub mode; PX4 src/modules/commander/px4_custom_mode.h).

The mock autopilot keeps its own table (sim/px4_modes.py) on purpose: it stands for PX4, so a
mistake here must show up as a refused mode in the tests, not be shared by both sides.
"""

from __future__ import annotations

# name -> (main mode, sub mode)
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "TAKEOFF": (4, 2),
    "HOLD": (4, 3),  # AUTO.LOITER
    "LAND": (4, 6),
    "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0),
}


def mode_name_from_mavsdk(flight_mode) -> str:
    """MAVSDK's telemetry FlightMode enum -> PX4 mode name (MAVSDK calls AUTO.LOITER HOLD)."""
    name = getattr(flight_mode, "name", str(flight_mode))
    return name if name in PX4_MODES else "UNKNOWN"
