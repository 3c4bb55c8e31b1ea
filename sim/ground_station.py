"""A scripted ground station (pymavlink): the scenario's arm / take-off / land actions and, for
an autopilot outside this process, the scenario's transmitter as RC_CHANNELS_OVERRIDE.

``sim/sitl.py`` uses it beside the mock PX4 (whose RC it sets in process). `nwps pilot`
plays a whole scenario to an autopilot outside this process (a real SITL, or the mock over
the network) with sim/firmware/pilot.py, which waits for what the autopilot reports.
"""

from __future__ import annotations

import argparse
import math

from pymavlink import mavutil

from companion.cli import UsageError
from sim.scenario import GcsAction, load_scenario, scenario_names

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


def main(argv: list[str]) -> int:
    """`nwps pilot SCENARIO [--url URL] [--autopilot px4|ardupilot]`: a scenario's
    transmitter and ground-station actions to an autopilot SITL, with `nwps run
    --virtual-world SCENARIO` beside it; timed by what the autopilot reports
    (sim/firmware/pilot.py), then it lands and waits for the disarm."""
    from sim.firmware.autopilots import AUTOPILOTS
    from sim.firmware.gcs import Gcs, GcsError
    from sim.firmware.pilot import FirmwarePilot, PilotError

    parser = argparse.ArgumentParser(
        prog="nwps pilot",
        description="fly a scenario's transmitter (RC_CHANNELS_OVERRIDE) and ground-station "
        "actions against an autopilot SITL, with `nwps run --virtual-world SCENARIO` beside it",
    )
    parser.add_argument("scenario", help=f"one of: {', '.join(scenario_names())}, or a file")
    parser.add_argument("--url", default=PX4_GCS_URL, help=f"pymavlink URL (default {PX4_GCS_URL})")
    parser.add_argument("--autopilot", choices=sorted(AUTOPILOTS), default="px4")
    parser.add_argument("--system-id", type=int, default=1, help="the autopilot's MAV_SYS_ID")
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario)
    autopilot = AUTOPILOTS[args.autopilot]()
    gcs = Gcs(args.url, bytewise_params=autopilot.bytewise_params, target_system=args.system_id)
    print(f"nwps pilot: {scenario.name}, {scenario.duration_s:.0f} s, to {args.url}")
    try:
        gcs.wait_for(lambda: gcs.newest("HEARTBEAT") is not None, 30.0, "autopilot heartbeat")
        types = {name: kind for name, (_, kind) in gcs.fetch_params().items()}
        pilot = FirmwarePilot(scenario, gcs, autopilot, types)
        pilot.play()
        disarmed = pilot.land_and_disarm()
    except (GcsError, PilotError) as e:
        raise UsageError(str(e)) from None
    finally:
        gcs.close()
    print(f"nwps pilot: {len(pilot.log)} actions, " + ("disarmed" if disarmed else "still armed"))
    return 0
