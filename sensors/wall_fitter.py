"""A LIDAR cycle's wall fit: its believability, the distance with a known normal, and the
WallEstimate it gives.

Frames as in sensors/estimator.py: beams as hit points and directions (x, y, ax, ay) in the
levelled frame, the filtered wall normal n = (c, s) there; ranges and distances in m.
"""

from __future__ import annotations

import math
import statistics

from sensors import wallfit
from sensors.estimate import WallEstimate
from sensors.readings import AttitudeSample


class WallFitter:
    """What makes a fit of the mounts' ranges believable, and the fit with a known normal."""

    def __init__(
        self, mounts: wallfit.Mounts, sigma_range_m: float, max_incidence_deg, agree_m: float
    ):
        self._mounts = mounts
        self._sigma_range_m = sigma_range_m
        self._max_incidence_rad = math.radians(max_incidence_deg)
        self._min_facing = math.cos(self._max_incidence_rad)
        self._agree_m = agree_m

    def believable(self, fit) -> bool:
        """Consistent with the range noise, and facing every beam within the max incidence."""
        if not wallfit.is_consistent(fit, self._sigma_range_m):
            return False
        if isinstance(fit, wallfit.LineFit):
            return fit.facing >= self._min_facing
        return wallfit.faces_beams(fit, self._mounts.directions, self._max_incidence_rad)

    def variance(self, fit) -> float:
        """The variance (m^2) of the fit's distance: the range noise's or the residuals'
        spread, the larger, over the beams used."""
        used = sum(fit.used)
        redundancy = used - fit.parameters
        spread = fit.sigma_m**2 / redundancy if redundancy > 0 else 0.0
        return max(self._sigma_range_m**2, spread) / used

    def refit(self, d: list[float], fit, fit_of, expected):
        """fit, the fit of d, if believable, else the believable one without one reading
        (wallfit.reject_one with fit_of; expected(): the predicted ranges, or None)."""
        if fit is not None and not self.believable(fit):
            fit = wallfit.reject_one(fit_of, d, self.believable, expected())
        return fit

    def agreeing(self, offsets: list[float]) -> list[bool]:
        """Beams whose own wall offset (n . p_i, n known) is within agree_m of the median:
        with the normal known, each beam measures D alone, and the median outvotes one bad."""
        valid = [o == o for o in offsets]
        if not any(valid):
            return valid
        median = statistics.median(o for o in offsets if o == o)
        gate = self._agree_m
        return [o == o and abs(o - median) <= gate for o in offsets]

    def with_normal(self, d: list[float], beams, fit, normal) -> wallfit.LineFit | None:
        """The wall offset D with the filtered normal n (levelled): the mean of n . p_i over
        the fit's beams (or, without a fit, the agreeing ones); sigma as the paper's."""
        c, s = normal
        if fit is not None:  # its beams are valid ones
            used = fit.used
            known = wallfit.mean_offset(
                [c * x + s * y for (x, y, _, _), u in zip(beams, used, strict=True) if u]
            )
        else:
            offsets = [
                c * x + s * y if r == r else math.nan
                for (x, y, _, _), r in zip(beams, d, strict=True)
            ]
            used = tuple(self.agreeing(offsets))
            known = wallfit.mean_offset([o for o, u in zip(offsets, used, strict=True) if u])
        if known is None:
            return None
        distance, sigma = known
        return wallfit.LineFit(normal, distance, sigma, used, math.nan, 1)


def wall_estimate_of(
    t: float, fit, attitude: AttitudeSample | None, reason: str, mounts, tool_tip, tool_axis
) -> WallEstimate:
    """The WallEstimate (body frame) of a cycle at t (s) with its fit (levelled LineFit or
    PlaneFit; None: no wall, for reason) at attitude; the tool tip (m) and axis in the body."""
    if fit is None:
        nan = math.nan
        used = (False,) * len(mounts.positions)
        return WallEstimate(t, nan, nan, (nan,) * 3, nan, nan, used, False, reason)
    a = attitude
    frame = mounts.levelled(*((0.0, 0.0) if a is None else (a.roll_rad, a.pitch_rad)))
    if isinstance(fit, wallfit.LineFit):
        normal = frame.to_body((*fit.normal, 0.0))
        fit = wallfit.PlaneFit(normal, fit.distance_m, fit.sigma_m, fit.used, 1)
    tool_gap, _ = wallfit.tool_distances(fit, tool_tip, tool_axis)
    yaw = frame.yaw(fit.normal)
    return WallEstimate(t, fit.distance_m, yaw, fit.normal, fit.sigma_m, tool_gap, fit.used, True)
