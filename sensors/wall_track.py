"""The wall the LIDAR cycles hold: the latest cycle's fit, or why it has none, and for how long.

Times in s; a cycle's ranges d in m (NaN invalid or dropped).
"""

from __future__ import annotations

import math

from sensors.estimate import WallEstimate
from sensors.readings import AttitudeSample

# Why the wall is lost (NwpsEstimate.wall_reason).
WALL_JUMPED = "ranges off the predicted wall"  # every beam: another surface, or none
WALL_OFF_SURVEY = "beams off the surveyed wall"
WALL_INCONSISTENT = "inconsistent ranges"
WALL_NO_RANGES = "no valid ranges"
WALL_STALE = "no wall fit"


class WallTrack:
    """The outcome of each LIDAR cycle of m sensors: held (a fit) or lost (a reason)."""

    def __init__(self, m: int, lidar_stale_s: float, wall_lost_cycles: int):
        self._m = m
        self._stale_s = lidar_stale_s
        self._lost_cycles = wall_lost_cycles
        # The latest cycle as (t, fit, attitude, reason), its WallEstimate once built.
        self.latest: WallEstimate | tuple | None = None
        self.sigma_m = math.nan
        self.lidars_used: tuple[bool, ...] = ()
        self.held_t = -math.inf  # last valid wall estimate
        self.without_fit = 0  # LIDAR cycles in a row without a fit
        self._lost_reason = WALL_STALE

    def hold(self, t: float, fit, attitude: AttitudeSample | None) -> None:
        """A cycle at t with its fit (wallfit.LineFit or PlaneFit) at attitude."""
        self.without_fit = 0
        self.latest = (t, fit, attitude, "")
        self.sigma_m, self.lidars_used = fit.sigma_m, fit.used
        self.held_t = t

    def lose(self, t: float, d: list[float], attitude, reason: str = "") -> None:
        """A cycle at t without a fit, for reason (a WALL_* one; "": told from d)."""
        if not reason:
            reason = WALL_INCONSISTENT if any(r == r for r in d) else WALL_NO_RANGES
        self.latest = (t, None, attitude, reason)
        self.sigma_m, self.lidars_used = math.nan, (False,) * self._m
        self.without_fit += 1
        self._lost_reason = reason

    def fresh(self, t: float) -> bool:
        """A cycle held the wall within the LIDAR's stale time of t."""
        return t - self.held_t <= self._stale_s

    def resumed(self, t: float, uwb_t: float) -> bool:
        """The LIDARs fell silent with the wall in view, and no UWB fix (at uwb_t) since."""
        return self.without_fit == 0 and t - self.held_t > self._stale_s and uwb_t <= self.held_t

    def status(self, t: float) -> tuple[bool, str]:
        """Whether the LIDARs hold the wall at t, and if not why (a WALL_* reason): lost after
        wall_lost_cycles cycles in a row without a fit, or no fit for the stale time."""
        if self.without_fit >= self._lost_cycles:
            return False, self._lost_reason
        if not t - self.held_t <= self._stale_s:
            return False, WALL_STALE
        return True, ""
