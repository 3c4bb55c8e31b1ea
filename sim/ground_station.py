"""A scripted ground station (pymavlink): the scenario's arm / take-off / land actions and, for
an autopilot outside this process, the scenario's transmitter as RC_CHANNELS_OVERRIDE.

``sim/sitl.py`` uses it beside the mock PX4 (whose RC it sets in process); `nwps pilot`
plays a whole scenario to an autopilot SITL (PX4 SIH), which has no RC receiver.
"""

from __future__ import annotations

import argparse
import math
import time

from pymavlink import mavutil

from sim.scenario import GcsAction, Scenario, load_scenario, scenario_names

RC_PERIOD_S = 0.05  # 20 Hz of RC_CHANNELS_OVERRIDE
PX4_GCS_URL = "udpout:127.0.0.1:18570"  # PX4 SITL's ground-station link (it sends to 14550)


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
            "takeoff": (mav.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, math.nan, 0, 0, altitude]),
            "land": (mav.MAV_CMD_NAV_LAND, [0, 0, 0, math.nan, 0, 0, 0]),
        }
        command, params = commands[action.command]
        self.connection.mav.command_long_send(1, 1, command, 0, *params)

    def send_rc(self, channels_us) -> None:
        """RC_CHANNELS_OVERRIDE of channels 1-8 (us; 65535: not overridden), the MAVLink 1
        form pymavlink sends by default: sticks and the mode switch (channel 5) are in it."""
        self.connection.mav.rc_channels_override_send(1, 1, *[int(c) for c in channels_us[:8]])

    def close(self) -> None:
        self.connection.close()


def play(scenario: Scenario, station: GroundStation, *, clock=time.monotonic, sleep=time.sleep):
    """The scenario's pilot and actions, in real time from now, over ``station``."""
    actions = list(scenario.actions)
    start = next_heartbeat = clock()
    while (t := clock() - start) < scenario.duration_s:
        if scenario.pilot is not None:
            station.send_rc(scenario.pilot.channels_at(t))
        while actions and t >= actions[0].t:
            station.send_action(actions.pop(0))
        if clock() >= next_heartbeat:
            station.heartbeat()
            next_heartbeat += 1.0
        sleep(RC_PERIOD_S)


def main(argv: list[str]) -> int:
    """`nwps pilot SCENARIO [--url URL]`: a scenario's transmitter and ground-station actions
    to an autopilot SITL, with `nwps run --virtual-world SCENARIO` beside it."""
    parser = argparse.ArgumentParser(
        prog="nwps pilot",
        description="fly a scenario's transmitter (RC_CHANNELS_OVERRIDE) and ground-station "
        "actions against an autopilot SITL, with `nwps run --virtual-world SCENARIO` beside it",
    )
    parser.add_argument("scenario", help=f"one of: {', '.join(scenario_names())}, or a file")
    parser.add_argument("--url", default=PX4_GCS_URL, help=f"pymavlink URL (default {PX4_GCS_URL})")
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario)
    station = GroundStation(args.url, takeoff_amsl=False)
    print(f"nwps pilot: {scenario.name}, {scenario.duration_s:.0f} s, to {args.url}")
    try:
        play(scenario, station)
    finally:
        station.close()
    return 0
