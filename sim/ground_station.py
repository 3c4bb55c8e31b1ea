"""A scripted ground station (pymavlink): the scenario's arm / take-off / land actions and, for
an autopilot outside this process, the scenario's transmitter as RC_CHANNELS_OVERRIDE.

``sim/sitl.py`` uses it beside the mock PX4 (whose RC it sets in process). `nwps pilot`
(sim/firmware/pilot.py) plays a whole scenario to an autopilot outside this process (a real
SITL, or the mock over the network), waiting for what the autopilot reports.
"""

from __future__ import annotations

import math

from pymavlink import mavutil

from sim.scenario import GcsAction

RC_PERIOD_S = 0.05  # 20 Hz of RC_CHANNELS_OVERRIDE


class GroundStation:
    """One MAVLink connection as a GCS (sysid 255) to the autopilot (sysid 1, compid 1).

    ``takeoff_amsl``: the take-off altitude goes in NAV_TAKEOFF's param7 as AMSL, with local
    down 0 at 0 m AMSL (the mock PX4's convention); False sends NaN, so that a real PX4 climbs
    to its MIS_TAKEOFF_ALT.
    """

    def __init__(self, url: str, *, takeoff_amsl: bool = True):
        self.connection = mavutil.mavlink_connection(url, source_system=255, source_component=190)
        self.takeoff_amsl = takeoff_amsl

    def heartbeat(self) -> None:
        mav = mavutil.mavlink
        self.connection.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def send_action(self, action: GcsAction) -> None:
        mav = mavutil.mavlink
        altitude = action.altitude_m if self.takeoff_amsl else math.nan
        commands = {
            "arm": (mav.MAV_CMD_COMPONENT_ARM_DISARM, [1, 0, 0, 0, 0, 0, 0]),
            "disarm": (mav.MAV_CMD_COMPONENT_ARM_DISARM, [0, 0, 0, 0, 0, 0, 0]),
            # lat/lon NaN: here (PX4 flies to a given place, and 0, 0 is one)
            "takeoff": (mav.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, math.nan, math.nan, math.nan, altitude]),
            "land": (mav.MAV_CMD_NAV_LAND, [0, 0, 0, math.nan, math.nan, math.nan, math.nan]),
        }
        command, params = commands[action.command]
        self.connection.mav.command_long_send(1, 1, command, 0, *params)

    def send_rc(self, channels_us) -> None:
        """RC_CHANNELS_OVERRIDE of channels 1-8 (us; 65535: not overridden), the MAVLink 1
        form pymavlink sends by default: sticks and the mode switch (channel 5) are in it."""
        self.connection.mav.rc_channels_override_send(1, 1, *[int(c) for c in channels_us[:8]])

    def close(self) -> None:
        self.connection.close()
