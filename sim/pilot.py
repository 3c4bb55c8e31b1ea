"""A scripted RC transmitter: switch positions and stick values over time -> RC_CHANNELS.

Keyframes ``(t, {"mode_switch": ..., "roll": ..., ...})`` set values at time t; a value not
named keeps the one before it. Sticks either hold each value until the next keyframe or
ramp linearly towards it; the mode switch always jumps. Before the first keyframe the
transmitter is at rest: Manual, sticks centred, throttle down.

Stick signs: +1 is roll right, pitch forward (towards the tool), yaw clockwise; throttle
0..1 is down..up. Each maps to a higher pulse (1000-2000 us, centre 1500); unused channels
read 65535 as in MAVLink RC_CHANNELS.
"""

from __future__ import annotations

import bisect
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

MODES = ("manual", "manual_horizontal", "auto_horizontal")
STICKS = ("roll", "pitch", "throttle", "yaw")
UNUSED_US = 65535
CHANNEL_COUNT = 18


@dataclass(frozen=True)
class ChannelMap:
    """1-based RC channel numbers and the three pulse widths of the mode switch."""

    roll: int = 1
    pitch: int = 2
    throttle: int = 3
    yaw: int = 4
    mode_switch: int = 5
    mode_us: tuple[int, int, int] = (1100, 1500, 1900)  # manual, manual_h, auto_h

    def __post_init__(self):
        numbers = (self.roll, self.pitch, self.throttle, self.yaw, self.mode_switch)
        if len(set(numbers)) != 5 or not all(1 <= n <= CHANNEL_COUNT for n in numbers):
            raise ValueError(f"RC channels must be 5 distinct numbers in 1..18, got {numbers}")


@dataclass(frozen=True)
class PilotInputs:
    """What the pilot's hands do at one instant (sticks normalised, see the module doc)."""

    mode_switch: str = "manual"
    roll: float = 0.0
    pitch: float = 0.0
    throttle: float = 0.0
    yaw: float = 0.0


REST = PilotInputs()
DEFAULT_CHANNELS = ChannelMap()


def _check(t: float, values: Mapping[str, float | str]) -> None:
    for key, value in values.items():
        if key == "mode_switch":
            if value not in MODES:
                raise ValueError(
                    f"keyframe at t={t}: mode_switch must be one of {MODES}, got {value!r}"
                )
        elif key in STICKS:
            low = 0.0 if key == "throttle" else -1.0
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not low <= value <= 1
            ):
                raise ValueError(f"keyframe at t={t}: {key} must be in [{low:g}, 1], got {value!r}")
        else:
            raise ValueError(f"keyframe at t={t}: unknown input {key!r}")


class RcScript:
    """The transmitter's inputs over time, from keyframes in increasing time order."""

    def __init__(
        self,
        keyframes: Sequence[tuple[float, Mapping[str, float | str]]],
        *,
        interpolation: str = "linear",
        channel_map: ChannelMap = DEFAULT_CHANNELS,
    ):
        if interpolation not in ("linear", "hold"):
            raise ValueError(f"interpolation must be 'linear' or 'hold', got {interpolation!r}")
        times = [float(t) for t, _ in keyframes]
        if any(b <= a for a, b in zip(times, times[1:], strict=False)):
            raise ValueError(f"keyframe times must increase strictly, got {times}")
        frames, current = [], REST
        for t, values in keyframes:
            _check(t, values)
            current = PilotInputs(**{**current.__dict__, **values})
            frames.append(current)
        self.times, self.frames = times, frames
        self.linear = interpolation == "linear"
        self.channel_map = channel_map

    def inputs_at(self, t: float) -> PilotInputs:
        i = bisect.bisect_right(self.times, t) - 1
        if i < 0:
            return REST
        frame = self.frames[i]
        if not self.linear or i + 1 == len(self.frames):
            return frame
        after, (t0, t1) = self.frames[i + 1], self.times[i : i + 2]
        a = (t - t0) / (t1 - t0)
        ramp = {s: (1 - a) * getattr(frame, s) + a * getattr(after, s) for s in STICKS}
        return PilotInputs(mode_switch=frame.mode_switch, **ramp)

    def channels_at(self, t: float) -> tuple[int, ...]:
        """The 18 RC_CHANNELS values (us) at time t (s)."""
        return to_channels(self.inputs_at(t), self.channel_map)


def to_channels(inputs: PilotInputs, channel_map: ChannelMap) -> tuple[int, ...]:
    channels = [UNUSED_US] * CHANNEL_COUNT
    for stick in ("roll", "pitch", "yaw"):
        channels[getattr(channel_map, stick) - 1] = round(1500 + 500 * getattr(inputs, stick))
    channels[channel_map.throttle - 1] = round(1000 + 1000 * inputs.throttle)
    mode_us = channel_map.mode_us[MODES.index(inputs.mode_switch)]
    channels[channel_map.mode_switch - 1] = mode_us
    return tuple(channels)


def from_channels(channels: Sequence[int], channel_map: ChannelMap) -> PilotInputs:
    """The inverse of to_channels; the switch reads its nearest position."""

    def stick(number: int) -> float:
        return min(max((channels[number - 1] - 1500) / 500, -1.0), 1.0)

    switch_us = channels[channel_map.mode_switch - 1]
    nearest = min(range(3), key=lambda i: abs(channel_map.mode_us[i] - switch_us))
    return PilotInputs(
        mode_switch=MODES[nearest],
        roll=stick(channel_map.roll),
        pitch=stick(channel_map.pitch),
        throttle=min(max((channels[channel_map.throttle - 1] - 1000) / 1000, 0.0), 1.0),
        yaw=stick(channel_map.yaw),
    )
