"""The companion's own configuration sections, validated with companion.config.Section:
[link] (the autopilot connection and loop timing) and [log]."""

from __future__ import annotations

from dataclasses import dataclass

from companion.config import Config, ConfigError, Section


@dataclass(frozen=True)
class LinkSettings:
    url: str = "serial:///dev/ttyAMA0:921600"  # a real vehicle: the autopilot's TELEM port
    autopilot: str = "px4"
    connect_timeout_s: float = 10.0
    heartbeat_timeout_s: float = 3.0  # as MAVSDK's is_connected
    control_rate_hz: float = 50.0
    poll_period_s: float = 0.002  # LIDAR UART polling; sets the frame-to-command latency floor
    telemetry_rate_hz: float = 10.0  # DISTANCE_SENSOR and NAMED_VALUE_FLOAT to the GCS


def parse_link_settings(config: Config) -> LinkSettings:
    problems: list[str] = []
    s = Section(config.extra.get("link", {}), "link", problems)
    d = LinkSettings()
    settings = LinkSettings(
        url=s.string("url", d.url),
        autopilot=s.string("autopilot", d.autopilot, choices=("px4",)),
        connect_timeout_s=s.number("connect_timeout_s", d.connect_timeout_s, positive=True),
        heartbeat_timeout_s=s.number("heartbeat_timeout_s", d.heartbeat_timeout_s, positive=True),
        control_rate_hz=s.number("control_rate_hz", d.control_rate_hz, min=5.0, max=200.0),
        poll_period_s=s.number("poll_period_s", d.poll_period_s, min=0.0005, max=0.02),
        telemetry_rate_hz=s.number("telemetry_rate_hz", d.telemetry_rate_hz, min=0.5, max=50.0),
    )
    s.finish()
    if problems:
        raise ConfigError(config.source, problems)
    return settings
