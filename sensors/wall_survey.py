"""The surveyed wall's geometry against the beams: footprints, edges, along-wall limits.

Pure: every method takes the state it needs (heading, filtered normal, beams) as arguments.
Frames as in sensors/estimator.py: the levelled frame (x, y horizontal, the body origin at 0),
a beam as its hit point and direction (x, y, ax, ay) there, the filtered wall normal n = (c, s)
in it; "along the wall" is the wall frame's y (m, + to the right facing the wall).
"""

from __future__ import annotations

import math


class WallSurvey:
    """The surveyed wall: its normal (world NED, horizontal) and its ends along it (m)."""

    def __init__(self, normal_ne: tuple[float, float], extent_m: tuple[float, float], margin_m):
        self._normal = normal_ne
        self.extent_m = extent_m
        self.edge_margin_m = margin_m
        lo, hi = extent_m
        self.surveyed = math.isfinite(lo) or math.isfinite(hi)

    def along_axis(self, heading: float) -> tuple[float, float]:
        """(a, b) such that a x + b y is a levelled-frame offset (x, y) from the body origin
        (m) along the wall (wall frame y, + right facing it), at heading (rad)."""
        c, s = math.cos(heading), math.sin(heading)
        n, e = self._normal
        return n * s - e * c, n * c + e * s

    def off_survey(self, d: list[float], beams, along: tuple[float, float], heading) -> list[int]:
        """Drop (NaN in d) the beams whose hit point is off the surveyed wall or within 3 sigma
        of its ends; the dropped ones. along: the body origin along the wall and its 3 sigma
        (m), at heading (rad)."""
        position, three_sigma = along
        lo, hi = self.extent_m
        a, b = self.along_axis(heading)
        off = []
        for i, ((x, y, _, _), r) in enumerate(zip(beams, d, strict=True)):
            if r == r:
                foot = position + a * x + b * y
                if not lo + three_sigma <= foot <= hi - three_sigma:
                    off.append(i)
                    d[i] = math.nan
        return off

    def footprints(self, distance: float, normal, horizontal, heading) -> list[float]:
        """Each beam's footprint on a wall at distance (m, along the levelled normal), along the
        wall from the body origin (m), at heading (rad); NaN for a beam that does not meet it.
        horizontal: the mounts' (sx, sy, ax, ay) in the levelled frame (Levelled.horizontal)."""
        c, s = normal
        a, b = self.along_axis(heading)
        feet = []
        for sx, sy, ax, ay in horizontal:
            facing = c * ax + s * ay
            r = (distance - c * sx - s * sy) / facing if facing > 0.0 else math.nan
            feet.append(a * (sx + r * ax) + b * (sy + r * ay) if r > 0.0 else math.nan)
        return feet

    @staticmethod
    def side(dropped: list[int], feet: list[float]) -> int:
        """+1 / -1 when the dropped beams' footprints lie right / left of the body origin."""
        offset = sum(feet[i] for i in dropped if feet[i] == feet[i])
        return int(offset > 0.0) - int(offset < 0.0)

    def along_limits(self, feet: list[float], three_sigma: float) -> tuple[float, float]:
        """The body origin's along-wall range (m) that keeps every footprint (m, footprints)
        edge_margin_m + three_sigma inside the surveyed ends; (-inf, inf) without one."""
        feet = [f for f in feet if f == f]
        if not feet:
            return -math.inf, math.inf
        margin = self.edge_margin_m + three_sigma
        lo, hi = self.extent_m
        return lo - min(feet) + margin, hi - max(feet) - margin


def predicted_ranges(d: list[float], beams, distance: float, normal) -> list[float]:
    """Each valid beam's expected range (m) on a wall at distance (m) with the levelled normal
    (c, s), NaN for the invalid ones: its range less its error (n . p_i - D) / (n . a_i)."""
    c, s = normal
    ranges = []
    for (x, y, ax, ay), r in zip(beams, d, strict=True):
        facing = c * ax + s * ay
        off = (c * x + s * y - distance) / facing if facing else math.inf
        ranges.append(r - off if r == r else math.nan)
    return ranges
