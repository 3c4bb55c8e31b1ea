"""[modes], [modes.rc] and [modes.altitude] of the configuration, validated into dataclasses.

Each setting is declared once, as its dataclass's field (sensors.config.setting: ModesConfig,
RcConfig, AltitudeConfig and FlightModesConfig's own); the generic reader reads them. What
spans several keys of these tables is checked here, what joins them to another section in
the shell's assembly (companion/config.py). Files hold degrees and milliseconds where the key
says so; the dataclasses hold SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flight_modes.altitude import AltitudeConfig
from flight_modes.modes import ModesConfig
from flight_modes.rc import AXES, RcConfig
from sensors.config import DEGREES, Section, read_settings, setting

MAX_CHANNEL = 18  # RC_CHANNELS carries chan1..chan18
CHANNELS = tuple(f"{name}_channel" for name in (*AXES, "mode", "contact"))


@dataclass(frozen=True)
class FlightModesConfig:
    modes: ModesConfig
    rc: RcConfig
    altitude: AltitudeConfig
    max_tilt_rad: float = setting(
        math.radians(10.0),
        unit="deg",
        positive=True,
        max=30.0,
        key="max_tilt_deg",
        conversion=DEGREES,
        help='propulsion = "tilt": attitude limit for the horizontal force',
    )
    # propulsion = "tilt": the autopilot's attitude response as a dead time (s; the real PX4
    # SIH's 45 ms, plus the link's and the sensors' latency) and then a first-order lag (s;
    # 2 zeta / wn: 2 * 0.6 / 11.7 = 0.1 s): mpc/delay.py
    tilt_dead_time_s: float = setting(
        0.07, unit="s", min=0.0, max=0.5, help='propulsion = "tilt": attitude dead time'
    )
    tilt_time_constant_s: float = setting(
        0.10, unit="s", positive=True, max=2.0, help='propulsion = "tilt": attitude lag'
    )
    # propulsion = "tilt": the MPC's disturbance observer gain per tick ([mpc].observer_gain
    # is the thrusters'): the attitude-estimate error it learns wanders over seconds
    tilt_observer_gain: float = setting(
        0.05, min=0.0, max=1.0, help='propulsion = "tilt": the MPC\'s observer gain per tick'
    )
    estimate_max_age_s: float = setting(
        0.2, unit="s", positive=True, help="an estimate older than this is stale (unhealthy)"
    )


def _rc(s: Section) -> RcConfig:
    rc = read_settings(s, RcConfig)
    channels = {key: getattr(rc, key) for key in CHANNELS}
    for key, channel in channels.items():
        if channel > MAX_CHANNEL:
            s.fail(key, f"expected 1..{MAX_CHANNEL}, got {channel}")
    used = [c for c in channels.values() if c]
    if len(set(used)) != len(used):
        named = {key.removesuffix("_channel"): c for key, c in channels.items()}
        s.fail("", f"two functions share an RC channel: {named}")
    if not all(rc.min_us < trim < rc.max_us for trim in rc.trims_us):
        s.fail("trims_us", f"each trim must lie inside min_us..max_us, got {rc.trims_us}")
    if not rc.switch_low_us < rc.switch_high_us:
        s.fail("switch_high_us", "must be above switch_low_us")
    s.finish()
    return rc


def _altitude(s: Section) -> AltitudeConfig:
    a = read_settings(s, AltitudeConfig)
    if not a.min_thrust < a.hover_thrust < a.max_thrust:
        s.fail("hover_thrust", "must lie between min_thrust and max_thrust")
    s.finish()
    return a


def read_flight_modes(
    s: Section, tool_reach_m: float, tool_clearance_m: float
) -> FlightModesConfig:
    """Validate a [modes] table and its sub-tables; problems go to the section's list.

    One tool clearance for the whole vehicle: the MPC's constraint ([mpc].clearance_m) is
    also the modes' limit on the hold distance they may ask for; the tool's reach is the
    vehicle's ``tool_tip_m`` (along body x)."""
    rc = _rc(s.table("rc", optional=True))
    altitude = _altitude(s.table("altitude", optional=True))
    modes = read_settings(
        s, ModesConfig, tool_reach_m=tool_reach_m, tool_clearance_m=tool_clearance_m
    )
    result = read_settings(s, FlightModesConfig, modes=modes, rc=rc, altitude=altitude)
    s.finish()
    return result
