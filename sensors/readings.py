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


# The estimator integrates one accelerometer value per window: the mean of the stream's samples
# in it (companion.link; PX4's HIGHRES_IMU at 250 Hz, docs/companion.md).
ACCEL_WINDOW_S = 0.02


class AccelMean:
    """The accelerometer averaged over windows of window_s: ``add`` returns True when a sample
    completes one (``value`` then holds the mean of its samples): the stream's rate has put
    its samples in it, or window_s (less half a sample period) has passed since the last one
    completed. A stream no faster than 1 / window_s passes through sample by sample."""

    def __init__(self, window_s: float, rate_hz: float):
        self.samples_per_window = max(1, round(window_s * rate_hz))
        self.period_s = 1.0 / rate_hz
        self.span_s = window_s - 0.5 * self.period_s
        self.value: tuple[float, float, float] = (math.nan, math.nan, math.nan)
        self._x = self._y = self._z = 0.0  # the window's sums
        self._n = 0
        self._completed_t = -math.inf

    def add(self, t: float, accel: tuple[float, float, float]) -> bool:
        if self._completed_t == -math.inf:  # the first sample opens the first window
            self._completed_t = t - self.period_s
        x, y, z = accel
        self._x += x
        self._y += y
        self._z += z
        self._n += 1
        if self._n < self.samples_per_window and t - self._completed_t < self.span_s:
            return False
        n = self._n
        self.value = (self._x / n, self._y / n, self._z / n)
        self._x = self._y = self._z = 0.0
        self._n, self._completed_t = 0, t
        return True
