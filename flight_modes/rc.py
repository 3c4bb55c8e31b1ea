"""The pilot's transmitter as seen in RC_CHANNELS: sticks, the mode switch, RC loss. Pure.

Sticks are normalised from microseconds to -1..1 (+1 = stick right / forward / up, after the
optional per-axis reversal), then a deadband around the centre and an expo curve are applied.
A channel value of 0, 65535 (MAVLink "unused") or outside 800-2200 us makes that input
invalid (None) instead of being read as a deflection.

The 3-position mode switch is decoded by two thresholds and debounced: a new position is
accepted only after it has been read in `debounce_samples` consecutive samples spanning at
least `debounce_s` seconds (set either to 1 / 0 to use only the other criterion).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import StrEnum

from sensors.config import MILLISECONDS, setting

VALID_US = (800, 2200)  # anything else is a receiver / autopilot "no value" code
AXES = ("roll", "pitch", "throttle", "yaw")


class SwitchPosition(StrEnum):
    MANUAL = "manual"
    MANUAL_HORIZONTAL = "manual_horizontal"
    AUTO_HORIZONTAL = "auto_horizontal"


@dataclass(frozen=True)
class RcConfig:
    """Channel numbers are 1-based as on the transmitter; 0 disables the contact channel."""

    roll_channel: int = setting(1, min=1, help="the roll stick's channel")
    pitch_channel: int = setting(2, min=1, help="the pitch stick's channel")
    throttle_channel: int = setting(3, min=1, help="the throttle stick's channel")
    yaw_channel: int = setting(4, min=1, help="the yaw stick's channel")
    mode_channel: int = setting(5, min=1, help="the 3-position mode switch's channel")
    contact_channel: int = setting(
        0, min=0, help="optional 2-position switch: high = contact requested (0: none)"
    )
    trims_us: tuple[float, float, float, float] = setting(
        (1500.0, 1500.0, 1500.0, 1500.0), unit="us", help="stick centres, in AXES order"
    )
    min_us: float = setting(1000.0, unit="us", min=800, max=2200, help="stick full low")
    max_us: float = setting(2000.0, unit="us", min=800, max=2200, help="stick full high")
    reversed_axes: tuple[str, ...] = setting(
        (), choices=AXES, help='real transmitters often need ["pitch"]: docs'
    )
    deadband: float = setting(0.05, min=0.0, max=0.5, help="fraction of full deflection")
    expo: float = setting(0.3, min=0.0, max=1.0, help="0 = linear, 1 = cubic")
    switch_low_us: float = setting(1300.0, unit="us", min=800, max=2200, help="below: MANUAL")
    switch_high_us: float = setting(
        1700.0, unit="us", min=800, max=2200, help="above: AUTO_HORIZONTAL (and contact)"
    )
    debounce_samples: int = setting(3, min=1, help="a switch position must be read this often")
    debounce_s: float = setting(
        0.05,
        unit="ms",
        min=0.0,
        max=2000.0,
        key="debounce_ms",
        conversion=MILLISECONDS,
        help="... over at least this long",
    )
    timeout_s: float = setting(
        0.5, unit="s", positive=True, help="no RC_CHANNELS for longer than this = RC lost"
    )


@dataclass(frozen=True)
class RcFrame:
    """One RC_CHANNELS message: arrival time (s, companion clock), chanN_raw (us), chancount."""

    t: float
    channels_us: tuple[int, ...]
    chancount: int


@dataclass(frozen=True)
class Sticks:
    """Normalised sticks in -1..1, None where the channel is invalid.

    roll +1 = right, pitch +1 = forward, throttle +1 = up, yaw +1 = clockwise (as seen from
    above), matching body FRD velocities and NED yaw.
    """

    roll: float | None = 0.0
    pitch: float | None = 0.0
    throttle: float | None = 0.0
    yaw: float | None = 0.0


def channel_us(frame: RcFrame, channel: int) -> int | None:
    """The raw value of a 1-based channel, None when absent or a no-value code."""
    if channel < 1 or channel > min(frame.chancount, len(frame.channels_us)):
        return None
    value = frame.channels_us[channel - 1]
    return value if VALID_US[0] <= value <= VALID_US[1] else None


def shape(x: float, deadband: float, expo: float) -> float:
    """Deadband around 0 (rescaled so full deflection stays 1), then expo; odd, -1..1."""
    x = max(-1.0, min(1.0, x))
    magnitude = max(0.0, abs(x) - deadband) / (1.0 - deadband)
    return math.copysign((1.0 - expo) * magnitude + expo * magnitude**3, x)


def normalise(us: float, trim_us: float, min_us: float, max_us: float) -> float:
    """Microseconds to -1..1 with the trim as centre; each side scaled to its own end."""
    span = (max_us - trim_us) if us >= trim_us else (trim_us - min_us)
    return max(-1.0, min(1.0, (us - trim_us) / span))


def decode_sticks(config: RcConfig, frame: RcFrame) -> Sticks:
    channels = (
        config.roll_channel,
        config.pitch_channel,
        config.throttle_channel,
        config.yaw_channel,
    )
    values = {}
    for axis, channel, trim in zip(AXES, channels, config.trims_us, strict=True):
        us = channel_us(frame, channel)
        if us is None:
            values[axis] = None
            continue
        x = shape(normalise(us, trim, config.min_us, config.max_us), config.deadband, config.expo)
        values[axis] = -x if axis in config.reversed_axes else x
    return Sticks(**values)


def switch_position(low_us: float, high_us: float, us: int | None) -> SwitchPosition | None:
    """Decode a 3-position switch; None for a missing or invalid value."""
    if us is None or not VALID_US[0] <= us <= VALID_US[1]:
        return None
    if us < low_us:
        return SwitchPosition.MANUAL
    if us > high_us:
        return SwitchPosition.AUTO_HORIZONTAL
    return SwitchPosition.MANUAL_HORIZONTAL


def contact_requested(config: RcConfig, frame: RcFrame) -> bool:
    """The optional contact switch is high; False when disabled or invalid."""
    us = channel_us(frame, config.contact_channel)
    return us is not None and us > config.switch_high_us


def rc_lost(config: RcConfig, last: RcFrame | None, now: float) -> bool:
    """RC is lost when RC_CHANNELS stopped (> timeout_s), or the last one carries nothing usable.

    "Nothing usable": chancount 0, or every mapped channel (sticks and mode switch) invalid,
    which is what receivers report in their own failsafe.
    """
    if last is None or now - last.t > config.timeout_s or last.chancount == 0:
        return True
    mapped = (
        config.roll_channel,
        config.pitch_channel,
        config.throttle_channel,
        config.yaw_channel,
        config.mode_channel,
    )
    return all(channel_us(last, c) is None for c in mapped)


@dataclass(frozen=True)
class SwitchDebouncer:
    """Debounced mode switch. `position` is None until a first position has been accepted."""

    low_us: float = 1300.0
    high_us: float = 1700.0
    samples: int = 3
    min_s: float = 0.05
    position: SwitchPosition | None = None
    candidate: SwitchPosition | None = None
    candidate_count: int = 0
    candidate_since: float = 0.0

    def update(self, t: float, us: int | None) -> SwitchDebouncer:
        """Feed one raw sample (us; None or invalid: ignored, the accepted position stays)."""
        position = switch_position(self.low_us, self.high_us, us)
        if position is None:
            return self
        if position == self.position:
            return replace(self, candidate=None, candidate_count=0)
        if position != self.candidate:
            state = replace(self, candidate=position, candidate_count=1, candidate_since=t)
        else:
            state = replace(self, candidate_count=self.candidate_count + 1)
        if state.candidate_count >= self.samples and t - state.candidate_since >= self.min_s:
            return replace(state, position=position, candidate=None, candidate_count=0)
        return state


def debouncer(config: RcConfig) -> SwitchDebouncer:
    """A fresh debouncer for the configured mode switch; feed it channel_us(mode_channel)."""
    return SwitchDebouncer(
        config.switch_low_us, config.switch_high_us, config.debounce_samples, config.debounce_s
    )
