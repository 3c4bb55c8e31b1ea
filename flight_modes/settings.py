"""[modes], [modes.rc] and [modes.altitude] of the configuration, validated into dataclasses.

Every problem names its key (sensors.config.Section); defaults are the dataclasses' own.
Files hold degrees and milliseconds where the key says so; the dataclasses hold SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flight_modes.altitude import AltitudeConfig
from flight_modes.modes import ModesConfig
from flight_modes.rc import AXES, RcConfig
from mpc.settings import MpcSettings
from mpc.settings import load_settings as load_mpc_settings
from sensors.config import Config, ConfigError, Section

MAX_CHANNEL = 18  # RC_CHANNELS carries chan1..chan18


@dataclass(frozen=True)
class FlightModesConfig:
    modes: ModesConfig
    rc: RcConfig
    altitude: AltitudeConfig
    max_tilt_rad: float  # propulsion = "tilt": attitude limit for the horizontal force
    # propulsion = "tilt": the autopilot's attitude response as a dead time (s; the real PX4
    # SIH's 45 ms, plus the link's and the sensors' latency) and then a first-order lag (s;
    # 2 zeta / wn: 2 * 0.6 / 11.7 = 0.1 s): mpc/delay.py
    tilt_dead_time_s: float
    tilt_time_constant_s: float
    # propulsion = "tilt": the MPC's disturbance observer gain per tick ([mpc].observer_gain
    # is the thrusters'): the attitude-estimate error it learns wanders over seconds
    tilt_observer_gain: float
    estimate_max_age_s: float  # an estimate older than this is stale (unhealthy)


def _rc(s: Section) -> RcConfig:
    d = RcConfig()
    channels = {
        name: s.integer(
            f"{name}_channel", getattr(d, f"{name}_channel"), min=0 if name == "contact" else 1
        )
        for name in (*AXES, "mode", "contact")
    }
    for name, channel in channels.items():
        if channel > MAX_CHANNEL:
            s.fail(f"{name}_channel", f"expected 1..{MAX_CHANNEL}, got {channel}")
    used = [c for c in channels.values() if c]
    if len(set(used)) != len(used):
        s.fail("", f"two functions share an RC channel: {channels}")
    reversed_axes = s._get("reversed_axes", [])
    if not isinstance(reversed_axes, list) or any(a not in AXES for a in reversed_axes):
        s.fail("reversed_axes", f"expected a list of {', '.join(AXES)}, got {reversed_axes!r}")
        reversed_axes = []
    rc = RcConfig(
        **{f"{name}_channel": c for name, c in channels.items()},
        trims_us=s.vector("trims_us", d.trims_us, n=4),
        min_us=s.number("min_us", d.min_us, min=800, max=2200),
        max_us=s.number("max_us", d.max_us, min=800, max=2200),
        reversed_axes=tuple(reversed_axes),
        deadband=s.number("deadband", d.deadband, min=0.0, max=0.5),
        expo=s.number("expo", d.expo, min=0.0, max=1.0),
        switch_low_us=s.number("switch_low_us", d.switch_low_us, min=800, max=2200),
        switch_high_us=s.number("switch_high_us", d.switch_high_us, min=800, max=2200),
        debounce_samples=s.integer("debounce_samples", d.debounce_samples, min=1),
        debounce_s=s.number("debounce_ms", d.debounce_s * 1000, min=0.0, max=2000.0) / 1000,
        timeout_s=s.number("timeout_s", d.timeout_s, positive=True),
    )
    if not all(rc.min_us < trim < rc.max_us for trim in rc.trims_us):
        s.fail("trims_us", f"each trim must lie inside min_us..max_us, got {rc.trims_us}")
    if not rc.switch_low_us < rc.switch_high_us:
        s.fail("switch_high_us", "must be above switch_low_us")
    s.finish()
    return rc


def _altitude(s: Section) -> AltitudeConfig:
    d = AltitudeConfig()
    names = (
        "hover_thrust", "kp_per_s2", "ki_per_s3", "kd_per_s", "max_climb_mps", "max_error_m",
        "max_accel_mps2", "max_integral_mps2", "min_thrust", "max_thrust",
    )  # fmt: skip
    values = {
        n: s.number(n, getattr(d, n), min=0.0, max=1.0 if "thrust" in n else None) for n in names
    }
    a = AltitudeConfig(**values)
    if not a.min_thrust < a.hover_thrust < a.max_thrust:
        s.fail("hover_thrust", "must lie between min_thrust and max_thrust")
    s.finish()
    return a


def _modes(s: Section, tool_reach_m: float, tool_clearance_m: float) -> ModesConfig:
    d = ModesConfig()
    m = ModesConfig(
        max_speed_mps=s.number("max_speed_mps", d.max_speed_mps, positive=True),
        velocity_frame=s.string("velocity_frame", d.velocity_frame, choices=("body", "wall")),
        max_yaw_rate_rad_s=math.radians(
            s.number("max_yaw_rate_deg_s", math.degrees(d.max_yaw_rate_rad_s), min=0.0)
        ),
        max_sideways_speed_mps=s.number(
            "max_sideways_speed_mps", d.max_sideways_speed_mps, min=0.0
        ),
        distance_rate_mps=s.number("distance_rate_mps", d.distance_rate_mps, min=0.0),
        hold_min_m=s.number("hold_min_m", d.hold_min_m, positive=True),
        hold_max_m=s.number("hold_max_m", d.hold_max_m, positive=True),
        tool_reach_m=tool_reach_m,
        tool_clearance_m=tool_clearance_m,
        clearance_margin_m=s.number("clearance_margin_m", d.clearance_margin_m, min=0.0),
        brake_time_s=s.number("brake_time_s", d.brake_time_s, min=0.0),
        offboard_timeout_s=s.number("offboard_timeout_s", d.offboard_timeout_s, positive=True),
        edge_decel_mps2=s.number("edge_decel_mps2", d.edge_decel_mps2, positive=True),
        place_gain_per_s=s.number("place_gain_per_s", d.place_gain_per_s, positive=True),
        place_speed_mps=s.number("place_speed_mps", d.place_speed_mps, min=0.0),
    )
    if not m.hold_max_m >= m.min_hold_m:
        s.fail(
            "hold_max_m",
            f"must be >= {m.min_hold_m:.3f} m (hold_min_m, or tool reach + clearance + margin)",
        )
    return m


def _tool_clearance(config: Config) -> float:
    """[mpc].clearance_m; its default when [mpc] is broken (its own parser reports that)."""
    try:
        return load_mpc_settings(config).clearance_m
    except ConfigError:
        return MpcSettings().clearance_m


def parse_flight_modes(config: Config) -> FlightModesConfig:
    """Read [modes] and its sub-tables; ConfigError lists every bad key."""
    problems: list[str] = []
    s = Section(config.extra.get("modes", {}), "modes", problems)
    rc = _rc(s.table("rc", optional=True))
    altitude = _altitude(s.table("altitude", optional=True))
    # One tool clearance for the whole vehicle: the MPC's constraint ([mpc].clearance_m) is
    # also the modes' limit on the hold distance they may ask for.
    modes = _modes(s, config.vehicle.tool_tip_m[0], _tool_clearance(config))
    result = FlightModesConfig(
        modes=modes,
        rc=rc,
        altitude=altitude,
        max_tilt_rad=math.radians(s.number("max_tilt_deg", 10.0, positive=True, max=30.0)),
        tilt_dead_time_s=s.number("tilt_dead_time_s", 0.07, min=0.0, max=0.5),
        tilt_time_constant_s=s.number("tilt_time_constant_s", 0.10, positive=True, max=2.0),
        tilt_observer_gain=s.number("tilt_observer_gain", 0.05, min=0.0, max=1.0),
        estimate_max_age_s=s.number("estimate_max_age_s", 0.2, positive=True),
    )
    s.finish()
    if problems:
        raise ConfigError(config.source, problems)
    return result
