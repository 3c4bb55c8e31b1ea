"""PX4 custom flight modes as MAVLink carries them (HEARTBEAT.custom_mode, DO_SET_MODE).

custom_mode holds the main mode in bits 16-23 and the sub mode in bits 24-31
(PX4 src/modules/commander/px4_custom_mode.h).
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


def custom_mode(name: str) -> int:
    main, sub = PX4_MODES[name]
    return (main << 16) | (sub << 24)


def mode_name(custom: int) -> str:
    """The PX4 mode name of a HEARTBEAT custom_mode, or "UNKNOWN"."""
    main, sub = (custom >> 16) & 0xFF, (custom >> 24) & 0xFF
    for name, (m, s) in PX4_MODES.items():
        if m == main and (s == sub or (s == 0 and main != 4)):
            return name
    return "UNKNOWN"


def mode_name_from_mavsdk(flight_mode) -> str:
    """MAVSDK's telemetry FlightMode enum -> PX4 mode name (MAVSDK calls AUTO.LOITER HOLD)."""
    name = getattr(flight_mode, "name", str(flight_mode))
    return name if name in PX4_MODES else "UNKNOWN"
