"""Which of a LIDAR cycle's readings to drop: the stuck ones and those off the predicted wall.

A cycle is the ranges d (m, NaN invalid; a dropped reading becomes NaN in d) with their beams,
each a hit point and direction (x, y, ax, ay) in the levelled frame, and the filtered wall
normal n = (c, s) there, so that n . p_i is beam i's own wall offset (m).
"""

from __future__ import annotations

import math
import statistics


class BeamGate:
    """The history the drops need; counts: the estimator's counters (lidar_stuck, _gated)."""

    def __init__(self, m: int, stuck_cycles: int, gate_m: float, counts: dict):
        self._stuck_cycles = stuck_cycles
        self._gate_m = gate_m
        self._counts = counts
        self._previous = [math.nan] * m  # last valid range, for the stuck test
        self._unchanged = [0] * m
        # Each beam's error (m) while it sees another surface than the wall, NaN on the wall.
        self._other = [math.nan] * m

    def drop_stuck(self, d: list[float]) -> bool:
        """Drop the readings valid and unchanged for stuck_cycles cycles while another's
        changed; whether there were any."""
        previous, unchanged, limit = self._previous, self._unchanged, self._stuck_cycles
        moved, same = False, []  # whether a valid reading changed; the valid unchanged ones
        for i, r in enumerate(d):
            if r != previous[i]:
                if r == r:  # valid
                    previous[i], unchanged[i], moved = r, 0, True
            else:
                same.append(i)
        if moved:
            for i in same:
                unchanged[i] += 1
        dropped = False
        if max(unchanged) >= limit:
            for i, count in enumerate(unchanged):
                if count >= limit:
                    if d[i] == d[i]:
                        self._counts["lidar_stuck"] += 1
                        dropped = True
                    d[i] = math.nan
        return dropped

    def gate(self, d: list[float], beams, normal, predicted) -> list[int]:
        """Drop every beam farther from its prediction than the gate (widened by the
        prediction's own 3-sigma uncertainty, large while only the UWB has spoken): a beam
        through an opening, past the wall's end, on a pillar or in a recess. Returns the
        dropped ones. predicted: the wall distance (m) and its variance (m^2), or None.

        Beam i's error |d_i - predicted range_i| is |n . p_i - D| / |n . a_i| (levelled)."""
        if predicted is None:
            return []
        distance, variance = predicted
        fixed = self._gate_m
        gate = fixed + 3 * math.sqrt(variance)
        c, s = normal
        other = self._other
        m = len(other)
        errors, on_wall = [math.nan] * m, [False] * m
        for i, ((x, y, ax, ay), r) in enumerate(zip(beams, d, strict=True)):
            if r == r:
                error = errors[i] = c * x + s * y - distance
                previous = other[i]
                if previous == previous and abs(error - previous) <= 2 * fixed:
                    continue  # no jump: still the other surface (unless the kept beams say)
                on_wall[i] = abs(error) <= gate * abs(c * ax + s * ay)
        kept = [e for e, on in zip(errors, on_wall, strict=True) if on]
        wall = statistics.median(kept) if kept else math.nan
        gated = []
        for i, error in enumerate(errors):
            if error == error:
                if on_wall[i] or abs(error - wall) <= fixed:
                    other[i] = math.nan
                else:
                    other[i] = error
                    gated.append(i)
                    d[i] = math.nan
        self._counts["lidar_gated"] += len(gated)
        return gated
