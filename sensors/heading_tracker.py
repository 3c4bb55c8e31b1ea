"""The vehicle's attitude and the true heading's offset from the autopilot's, learnt from the
LIDAR wall fit's yaw.

The fit's yaw is filtered as that offset (time constant yaw_time_constant_s), so the vehicle's
own yawing passes at once while fit noise is averaged. Angles in rad, headings world NED (from
north, + clockwise seen from above), times in s.
"""

from __future__ import annotations

import math

from sensors.geometry import wrap_angle
from sensors.readings import AttitudeSample

# A yaw change between two attitude samples faster than this is the autopilot resetting its
# heading estimate, not a turn: the real PX4 SIH's EKF2 jumped 0.89 rad in one sample on the
# ground ("heading estimate not stable"), and the LIDAR fit, predicted on the old heading,
# was gated out for the rest of the flight.
HEADING_RESET_RATE_RAD_S = 10.0
HEADING_RESET_MIN_RAD = 0.1


def _heading_reset(previous: AttitudeSample, sample: AttitudeSample) -> bool:
    jump = abs(wrap_angle(sample.yaw_rad - previous.yaw_rad))
    return jump > max(HEADING_RESET_MIN_RAD, HEADING_RESET_RATE_RAD_S * (sample.t - previous.t))


class HeadingTracker:
    """The autopilot's latest attitude sample (None before any), and the true heading - the
    autopilot's: 0 (trust the autopilot) until the LIDAR fits it. The wall: its normal (world
    NED, north and east) and heading."""

    def __init__(self, wall_normal_ne, wall_heading_rad: float, time_constant_s: float):
        self.attitude: AttitudeSample | None = None
        self.offset_rad = 0.0
        self._wall_normal = wall_normal_ne
        self._wall_heading = wall_heading_rad
        self._time_constant_s = time_constant_s
        self.fit_t = -math.inf  # the latest fit's time
        self._fits = 0

    def on_attitude(self, sample: AttitudeSample) -> bool:
        """The autopilot's next attitude sample; whether its heading was reset."""
        previous, self.attitude = self.attitude, sample
        if previous is None:  # keep the heading learnt so far (against a yaw of 0)
            self.offset_rad = wrap_angle(self.offset_rad - sample.yaw_rad)
        elif _heading_reset(previous, sample):  # the world heading stays where it was
            jump = wrap_angle(sample.yaw_rad - previous.yaw_rad)
            self.offset_rad = wrap_angle(self.offset_rad - jump)
            return True
        return False

    def best(self) -> float:
        """The best heading: the autopilot's, corrected by the filtered offset."""
        a = self.attitude
        return (0.0 if a is None else a.yaw_rad) + self.offset_rad

    def levelled_normal(self) -> tuple[float, float]:
        """The filtered wall normal in the levelled frame (x, y; a vertical wall has no z)."""
        n, e = self._wall_normal
        heading = self.best()
        cy, sy = math.cos(heading), math.sin(heading)
        return cy * n + sy * e, cy * e - sy * n

    def on_fit(self, t: float, fit_yaw: float) -> None:
        """A wall fit's relative yaw (levelled frame) at t."""
        autopilot = 0.0 if self.attitude is None else self.attitude.yaw_rad
        measured = wrap_angle(self._wall_heading - fit_yaw - autopilot)
        # A first-order filter, started as a running mean: the first fit replaces the
        # autopilot's heading, the first n fits weigh 1/n each until the time constant rules.
        self._fits += 1
        dt = t - self.fit_t if math.isfinite(self.fit_t) else 0.0
        alpha = max(dt / (self._time_constant_s + dt), 1.0 / self._fits)
        self.offset_rad = wrap_angle(
            self.offset_rad + alpha * wrap_angle(measured - self.offset_rad)
        )
        self.fit_t = t

    def now(self) -> tuple[float, float]:
        """The world heading and the relative yaw, NaN before any attitude or fit."""
        if self.attitude is None and not math.isfinite(self.fit_t):
            return math.nan, math.nan
        heading = wrap_angle(self.best())
        return heading, wrap_angle(self._wall_heading - heading)
