"""Messages from the drivers to the estimator: plain frozen data, SI units, timestamps in s.

Timestamps are the companion's monotonic clock at arrival (the drivers take it as an
argument), so the estimator never reads a clock itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class LidarSample:
    """One TFMini measurement along its beam. range_m is NaN when valid is False.

    reason explains an invalid sample: "weak", "saturated", "ambient", "no_target",
    "out_of_range", "" when valid.
    """

    t: float
    index: int  # position of the sensor in the configuration's [[lidars]] list
    range_m: float
    strength: int
    valid: bool
    reason: str = ""

    @staticmethod
    def invalid(t: float, index: int, strength: int, reason: str) -> LidarSample:
        return LidarSample(t, index, math.nan, strength, False, reason)


@dataclass(frozen=True)
class UwbFix:
    """A UWB position of the tag in world NED (m), already converted from the Pozyx frame."""

    t: float
    position_ned: Vec3
    source: str = "pozyx"  # "pozyx" (the tag's own solution) or "multilateration"


@dataclass(frozen=True)
class UwbRanges:
    """Two-way-ranging distances (m) from the tag to surveyed anchors, at one instant."""

    t: float
    anchor_ids: tuple[int, ...]
    ranges_m: tuple[float, ...]
    rssi_dbm: tuple[float, ...] = ()


@dataclass(frozen=True)
class AttitudeSample:
    """Vehicle attitude from the autopilot: roll, pitch, yaw (rad), body FRD w.r.t. world NED."""

    t: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


@dataclass(frozen=True)
class AccelSample:
    """The autopilot's accelerometer: specific force (m/s^2, body FRD), what an IMU measures
    (about (0, 0, -9.81) level at rest), as HIGHRES_IMU (PX4) or SCALED_IMU (ArduPilot)
    report it."""

    t: float
    specific_force_frd: Vec3
