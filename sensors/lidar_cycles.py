"""LIDAR samples grouped into cycles: the set of samples since the last one.

A cycle is complete as soon as every sensor heard from within the stale time has reported (or
one reports twice). Times in s, ranges in m (NaN, inf or <= 0: invalid).
"""

from __future__ import annotations

import math


class LidarCycles:
    """Samples of m sensors in, each complete cycle out as (t, d): its time and the ranges in
    sensor order, NaN for a sensor that did not report or an invalid range (counted in
    counts["lidar_invalid"]). The cycles are returned, not called back: no reference cycle
    with the estimator (the replay runs without the cycle collector)."""

    def __init__(self, m: int, stale_s: float, counts: dict):
        self._m = m
        self._stale_s = stale_s
        self._counts = counts
        self._pending: dict[int, float] = {}  # sensor -> range (NaN when invalid)
        self._pending_t = -math.inf
        self._heard = [-math.inf] * m  # last sample of each sensor, valid or not
        # The first LIDAR sample, or the first after every sensor fell silent: for a stale time
        # from then every sensor counts as alive, so the first cycle waits for all of them.
        self._first_t = -math.inf

    def add(self, t: float, index: int, range_m: float) -> list[tuple[float, list[float]]]:
        """Sensor index's sample at t (ignored for an unknown sensor); the cycles it completes,
        in time order."""
        cycles = []
        if not 0 <= index < self._m:
            return cycles
        pending = self._pending
        if index in pending:
            cycles.append(self._complete())
        pending[index] = range_m
        if t > self._pending_t:
            self._pending_t = t
        if max(self._heard) < t - self._stale_s:  # a (re)start: see _first_t
            self._first_t = t
        self._heard[index] = t
        if len(pending) == self._m:
            cycles.append(self._complete())
            return cycles
        # Before the first stale time every sensor counts as alive; later, a silent one does
        # not hold the cycle back.
        since = t - self._stale_s
        if self._first_t >= since:
            return cycles
        for i, heard in enumerate(self._heard):
            if heard >= since and i not in pending:
                return cycles
        cycles.append(self._complete())
        return cycles

    def take_whole(self, t: float, invalid: int) -> bool:
        """Whether a sample of every sensor at t (invalid of them invalid), given one by one in
        sensor order, is one cycle and nothing else: then it is taken (the caller fits it);
        otherwise nothing is, and the caller adds the samples one by one."""
        m = self._m
        # One cycle when every prefix of the samples would wait for the last sensor.
        since = t - self._stale_s
        if max(self._heard) < since:
            self._first_t = t
        if self._pending or not (m == 1 or self._first_t >= since or self._heard[-1] >= since):
            return False
        self._heard = [t] * m
        if invalid:
            self._counts["lidar_invalid"] += invalid
        return True

    def _complete(self) -> tuple[float, list[float]]:
        """The samples since the last cycle, as a cycle (a sensor that did not report: NaN)."""
        d = [math.nan] * self._m
        for i, r in self._pending.items():
            if 0.0 < r < math.inf:
                d[i] = r
            else:
                self._counts["lidar_invalid"] += 1
        t = self._pending_t
        self._pending.clear()
        self._pending_t = -math.inf
        return t, d
