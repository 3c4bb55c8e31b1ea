"""Measurement models of the NWPS sensors: a TFMini LIDAR and a Pozyx-like UWB tag.

Pure apart from their seeded ``numpy.random.Generator`` (and the UWB spike state, advanced by
the timestamps passed in): the same seed gives the same stream. Geometry is the caller's: the
LIDAR model takes the true range and the incidence of its beam
(``sim.physics.world.World.raycast``), the UWB model the true tag position and the wall it is
near (world NED, m). Rates are the caller's business too (100 Hz LIDAR, 25 Hz UWB in the paper).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from sim.physics.world import Plane

WEAK_CODE_CM = 0xFFFF  # the original TFMini's distance field when the return is too weak


@dataclass
class TfminiModel:
    """A Benewake TFMini (original) as its datasheet describes it.

    - Noise: +/-6 cm from 0.3 to 6 m and +/-1 % beyond, each read as 3 sigma, so
      sigma = 2 cm up to 6 m and range / 300 beyond.
    - A fixed bias per unit (bias_m; drawn from N(0, bias_sigma_m) when None).
    - Whole-centimetre output, beyond 12 m clamped to 1200 cm (the manual's rule).
    - Strength ~ strength_at_1m * cos(incidence) / range^2 with 10 % scatter, capped at the
      reliable band's 2000; below min_strength (20) the sensor reports the weak code 65535.
    - Dropouts: with probability dropout_probability a frame is weak whatever the target.
    """

    rng: np.random.Generator
    bias_m: float | None = None
    bias_sigma_m: float = 0.003
    sigma_near_m: float = 0.02
    relative_sigma_far: float = 0.01 / 3
    near_limit_m: float = 6.0
    strength_at_1m: float = 8000.0
    min_strength: int = 20
    dropout_probability: float = 0.001

    def __post_init__(self):
        if self.bias_m is None:
            self.bias_m = float(self.rng.normal(0.0, self.bias_sigma_m))

    def sigma_m(self, true_range_m: float) -> float:
        """The model's range noise (1 sigma, m) at a given true range."""
        if true_range_m <= self.near_limit_m:
            return self.sigma_near_m
        return self.relative_sigma_far * true_range_m

    def measure(self, true_range_m: float, cos_incidence: float) -> tuple[int, int]:
        """(distance_cm, strength) as the sensor's frame carries them.

        true_range_m is inf (or NaN) when the beam hits nothing; cos_incidence is 1 square on.
        """
        if not math.isfinite(true_range_m) or true_range_m <= 0:
            return WEAK_CODE_CM, int(self.rng.integers(0, self.min_strength))
        spread = 1.0 + 0.1 * self.rng.standard_normal()
        strength = self.strength_at_1m * max(cos_incidence, 0.0) / true_range_m**2 * spread
        strength = int(min(max(strength, 0.0), 2000.0))
        if strength < self.min_strength or self.rng.random() < self.dropout_probability:
            return WEAK_CODE_CM, min(strength, self.min_strength - 1)
        noisy = true_range_m + self.bias_m + self.sigma_m(true_range_m) * self.rng.standard_normal()
        return int(min(max(round(noisy * 100.0), 0), 1200)), strength


@dataclass
class UwbModel:
    """A Pozyx-like UWB tag near a wall (world NED, m).

    Multipath near the wall makes the tag's solution read too close to it (the paper: the UWB
    underestimates the distance to the wall; ~0.12 m mean error near it):
    - bias towards the wall: bias_at_wall_m * exp(-w / decay_m) along the wall normal, w the
      tag's distance from the wall (0.12 m at 0.7 m, 0.05 m at 3 m with the defaults);
    - noise per axis: sigma_m + sigma_near_wall_m * exp(-w / decay_m);
    - spikes: bursts starting at spike_rate_hz (Poisson), lasting spike_duration_s, offsetting
      the solution by spike_magnitude_m in a random horizontal direction (the paper's Fig. 5);
    - no fix with probability dropout_probability.

    For raw ranges (measure_ranges) multipath means longer paths: each range gets an excess
    of up to range_excess_at_wall_m * exp(-w / decay_m) plus noise range_sigma_m; during a
    spike one anchor's range is spike_magnitude_m too long (a non-line-of-sight path).
    """

    rng: np.random.Generator
    sigma_m: float = 0.03
    sigma_near_wall_m: float = 0.04
    bias_at_wall_m: float = 0.16
    decay_m: float = 2.5
    spike_rate_hz: float = 0.4
    spike_duration_s: tuple[float, float] = (0.04, 0.25)
    spike_magnitude_m: tuple[float, float] = (0.3, 1.0)
    dropout_probability: float = 0.01
    range_sigma_m: float = 0.03
    range_excess_at_wall_m: float = 0.3
    _last_t: float | None = None
    _spike_end: float = -math.inf
    _spike: np.ndarray | None = None

    def _advance(self, t: float) -> np.ndarray | None:
        """The spike offset active at time t (a horizontal NED vector, m), or None."""
        elapsed = 0.0 if self._last_t is None else max(t - self._last_t, 0.0)
        # Only a spike that started within its longest duration can still be on: after a gap
        # in the fixes (an outage), the chance of one is that window's, not the whole gap's.
        elapsed = min(elapsed, self.spike_duration_s[1])
        self._last_t = t
        if t >= self._spike_end:
            self._spike = None
            if self.rng.random() < -math.expm1(-self.spike_rate_hz * elapsed):
                self._spike_end = t + self.rng.uniform(*self.spike_duration_s)
                heading = self.rng.uniform(0, 2 * math.pi)
                size = self.rng.uniform(*self.spike_magnitude_m)
                self._spike = size * np.array([math.cos(heading), math.sin(heading), 0.0])
        return self._spike

    def _nearness(self, true_tag_ned: np.ndarray, wall: Plane | None) -> float:
        """exp(-w / decay_m), w the tag's distance from the wall; 0 with no wall (outdoors)."""
        if wall is None:
            return 0.0
        return math.exp(
            -max(wall.signed_distance(np.asarray(true_tag_ned, float)), 0.0) / self.decay_m
        )

    def measure(self, true_tag_ned: np.ndarray, wall: Plane | None, t: float) -> np.ndarray | None:
        """The tag's own position solution (world NED, m) at time t (s), or None (no fix);
        wall None (outdoors): no multipath."""
        spike = self._advance(t)
        if self.rng.random() < self.dropout_probability:
            return None
        near = self._nearness(true_tag_ned, wall)
        bias = 0.0 if wall is None else self.bias_at_wall_m * near * np.asarray(wall.normal, float)
        noise = (self.sigma_m + self.sigma_near_wall_m * near) * self.rng.standard_normal(3)
        position = np.asarray(true_tag_ned, float) + bias + noise
        return position if spike is None else position + spike

    def measure_ranges(
        self, true_tag_ned: np.ndarray, anchors_ned: Mapping[int, np.ndarray], wall: Plane, t: float
    ) -> dict[int, float]:
        """Two-way-ranging distances (m) from the tag (world NED) to each anchor, by id."""
        spike = self._advance(t)
        near = self._nearness(true_tag_ned, wall)
        tag = np.asarray(true_tag_ned, float)
        ranges = {}
        for anchor_id, anchor in anchors_ned.items():
            if self.rng.random() < self.dropout_probability:
                continue
            excess = self.range_excess_at_wall_m * near * self.rng.random()
            noise = self.range_sigma_m * self.rng.standard_normal()
            ranges[anchor_id] = float(np.linalg.norm(tag - np.asarray(anchor))) + excess + noise
        if spike is not None and ranges:
            victim = list(ranges)[int(self.rng.integers(len(ranges)))]
            ranges[victim] += float(np.linalg.norm(spike))
        return ranges


@dataclass
class ImuModel:
    """The autopilot's own sensors for an external-simulator interface (PX4's HIL_SENSOR):
    white noise per sample on the truth, figures from the datasheets of the parts a flight
    controller carries, at a 250 Hz sample (125 Hz bandwidth):
    - accelerometer (ICM-42688-P, 70 ug/sqrt(Hz)): 70e-6 * 9.81 * sqrt(125) = 7.7 mm/s^2;
    - gyroscope (ICM-42688-P, 0.0028 deg/s/sqrt(Hz)): 0.031 deg/s = 5.5e-4 rad/s;
    - magnetometer (IST8310, 3 mG RMS at its 200 Hz rate): 0.003 gauss;
    - barometer (MS5611 at OSR 4096, 0.012 mbar RMS): 0.012 hPa (about 10 cm).
    """

    rng: np.random.Generator
    accel_sigma_mps2: float = 0.0077
    gyro_sigma_rad_s: float = 5.5e-4
    mag_sigma_gauss: float = 0.003
    baro_sigma_hpa: float = 0.012

    def sample(self, specific_force_frd, rates_frd, field_frd, pressure_hpa: float):
        """(accelerometer m/s^2, gyroscope rad/s, magnetometer gauss: body FRD; pressure hPa)
        from the truth; one draw of the generator for all ten."""
        z = self.rng.standard_normal(10)
        return (
            np.asarray(specific_force_frd, float) + self.accel_sigma_mps2 * z[0:3],
            np.asarray(rates_frd, float) + self.gyro_sigma_rad_s * z[3:6],
            np.asarray(field_frd, float) + self.mag_sigma_gauss * z[6:9],
            pressure_hpa + self.baro_sigma_hpa * float(z[9]),
        )
