"""Which sources the estimate relies on, and whether each has reported within its stale time.

The levelled fit needs the attitude, and the fusion the LIDAR, the UWB or both. Times in s.
"""

from __future__ import annotations

import math

from sensors.readings import AttitudeSample
from sensors.wall_track import WallTrack


class SourceHealth:
    """The sources the chosen fusion and fit rely on; uwb_t: the latest UWB fix's time."""

    def __init__(self, fusion: str, levelled_fit: bool, attitude_stale_s, uwb_stale_s):
        self._needs_attitude = fusion != "uwb" and levelled_fit
        self._needs_lidar, self._needs_uwb = fusion != "uwb", fusion != "lidar"
        self._attitude_stale_s = attitude_stale_s
        self._uwb_stale_s = uwb_stale_s
        self.uwb_t = -math.inf

    def healthy(self, t: float, attitude: AttitudeSample | None, wall: WallTrack) -> bool:
        """Every source relied on has reported within its stale time (the LIDARs: a fit)."""
        stale = self._attitude_stale_s
        if self._needs_attitude and (attitude is None or not t - attitude.t <= stale):
            return False
        if self._needs_lidar and not wall.fresh(t):
            return False
        return not self._needs_uwb or t - self.uwb_t <= self._uwb_stale_s

    def position_measured(self, t: float, wall: WallTrack) -> bool:
        """The world position's fix is fresh: the UWB's (the LIDARs' without a UWB)."""
        if self._needs_uwb:
            return t - self.uwb_t <= self._uwb_stale_s
        return wall.fresh(t)
