"""Rotor aerodynamics near surfaces, and wind: pure functions of geometry and thrust.

The magnitudes are deliberately small (a few per cent of hover thrust at most), as the
measurements in the literature are:

- Ground effect, Cheeseman and Bennett (1955), which Sanchez-Cuevas et al. 2018
  ("Characterization of the aerodynamic ground effect and its influence in multirotor
  control", Int. J. Aerospace Eng.) found to hold per rotor on multirotors:
  T_IGE / T_OGE = 1 / (1 - (R / 4z)^2), z the rotor height above the floor, R its radius.
- Wall effect. Tanabe et al. 2018 (J. Robot. Mechatron. 30(3), 344: multiple rotors near a
  side wall) measured an attraction towards the wall close to it; Conyers et al. 2019
  ("Empirical evaluation of ground, ceiling, and wall effect for small-scale rotorcraft")
  found the wall force small, a few per cent of thrust; Sanchez-Cuevas et al. 2018 showed it
  scales with the distance normalised by the rotor radius. Our model: attraction that decays
  within ~1 R of the rotor tips, a weaker repulsion reaching further out (~3 R), so the sign
  changes with distance; tilting the thrust towards the wall adds attraction, tilting away
  removes it; close in, a moment that tilts the vehicle towards the wall (the rotors nearest
  the wall lose lift).

Frames: world NED for positions, forces and moments; thrust in N.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sensors.config import setting
from sim.physics.world import Plane


@dataclass(frozen=True)
class AeroParams:
    """Surface-interaction parameters; defaults are the X930 with 12-inch propellers."""

    rotor_radius_m: float = 0.1524  # 12" propeller
    rotor_tip_radius_m: float = 0.60  # arm 0.4475 m (895 mm frame) + R: where the wake meets a wall
    arm_m: float = 0.4475  # lever arm of the rotors nearest the wall, for the moment
    rotor_plane_z_m: float = -0.05  # rotor discs above the centre of mass (body FRD z)
    ground_min_height_ratio: float = 0.5  # z/R below which Cheeseman-Bennett is clamped (1.33)
    wall_attraction: float = 0.04  # attraction at the rotor tips, fraction of thrust (Tanabe)
    wall_attraction_length_r: float = 1.0  # its decay length, in rotor radii
    wall_repulsion: float = 0.01  # fraction of thrust (Conyers: a few per cent at most)
    wall_repulsion_length_r: float = 3.0
    wall_tilt_gain: float = 0.10  # extra attraction per unit sin(tilt towards the wall)
    wall_moment: float = 0.01  # fraction of thrust x arm at the rotor tips
    wall_range_r: float = 12.0  # beyond this the wall has no effect at all


X930_AERO = AeroParams()


def ground_effect_ratio(rotor_height_m: float, p: AeroParams) -> float:
    """Cheeseman-Bennett T_IGE / T_OGE for rotors rotor_height_m above a floor (m)."""
    if rotor_height_m <= 0:
        rotor_height_m = 0.0
    z = max(rotor_height_m, p.ground_min_height_ratio * p.rotor_radius_m)
    return 1.0 / (1.0 - (p.rotor_radius_m / (4.0 * z)) ** 2)


def wall_normal_force(tip_gap_m: float, sin_tilt_towards: float, thrust_n: float, p: AeroParams):
    """Force along the wall normal (N), positive = attraction towards the wall.

    tip_gap_m is the gap between the rotor tips and the wall; sin_tilt_towards the component
    of the thrust direction along the normal pointing into the wall.
    """
    x = max(tip_gap_m, 0.0) / p.rotor_radius_m
    if x > p.wall_range_r:
        return 0.0
    close = math.exp(-x / p.wall_attraction_length_r)
    far = math.exp(-x / p.wall_repulsion_length_r)
    attraction = (p.wall_attraction + p.wall_tilt_gain * sin_tilt_towards) * close
    return thrust_n * (attraction - p.wall_repulsion * far)


def wall_moment(tip_gap_m: float, thrust_n: float, p: AeroParams) -> float:
    """Magnitude (N m) of the moment tilting the thrust towards the wall."""
    x = max(tip_gap_m, 0.0) / p.rotor_radius_m
    if x > p.wall_range_r:
        return 0.0
    return thrust_n * p.arm_m * p.wall_moment * math.exp(-x / p.wall_attraction_length_r)


_UP_NED = np.array([0.0, 0.0, -1.0])


def wall_effects(
    planes: tuple[Plane, ...],
    centre_ned: np.ndarray,
    thrust_dir_ned: np.ndarray,
    thrust_n: float,
    p: AeroParams,
) -> tuple[np.ndarray, np.ndarray]:
    """Sum over the vertical solid planes: (force, moment), both world NED (N, N m).

    thrust_dir_ned is the unit thrust direction (body -z in world NED). A plane counts where
    the foot of the perpendicular from the centre is solid, so an opening removes the effect.
    """
    force = np.zeros(3)
    moment = np.zeros(3)
    for plane in planes:
        n = np.asarray(plane.normal)
        if abs(n[2]) > 0.3:
            continue  # floors and ceilings: ground effect, not wall effect
        distance = plane.signed_distance(centre_ned)
        gap = distance - p.rotor_tip_radius_m
        if gap / p.rotor_radius_m > p.wall_range_r or distance < 0:
            continue
        if not plane.solid_at(centre_ned + distance * n):
            continue
        force += wall_normal_force(gap, float(thrust_dir_ned @ n), thrust_n, p) * n
        axis = np.cross(_UP_NED, n)
        norm = np.linalg.norm(axis)
        if norm > 1e-9:
            moment += wall_moment(gap, thrust_n, p) * axis / norm
    return force, moment


@dataclass(frozen=True)
class WindParams:
    """Steady wind, Dryden-like turbulence (first-order filtered noise) and 1-cosine gusts.

    Orders of magnitude for a light outdoor day at 20 m (the paper's traverse): a 1 m/s mean,
    turbulence sigma ~0.3 m/s with a ~2 s correlation time, occasional gusts of ~1.5 m/s
    lasting 2-4 s. Indoors all zero.
    """

    steady_ned_mps: tuple[float, float, float] = setting(
        (0.0, 0.0, 0.0), unit="m/s", help="the mean wind, NED"
    )
    turbulence_sigma_mps: float = setting(0.0, unit="m/s", min=0.0)
    turbulence_time_s: float = setting(2.0, unit="s", positive=True, help="its correlation time")
    gust_rate_per_s: float = setting(
        0.0, unit="1/s", min=0.0, help="mean number of gusts per second (Poisson)"
    )
    gust_amplitude_mps: float = setting(0.0, unit="m/s", min=0.0, help="peak of the largest gust")
    gust_duration_s: float = setting(3.0, unit="s", positive=True)

    @property
    def calm(self) -> bool:
        return (
            not any(self.steady_ned_mps)
            and self.turbulence_sigma_mps == 0
            and (self.gust_rate_per_s == 0 or self.gust_amplitude_mps == 0)
        )


CALM = WindParams()


class Wind:
    """Seeded wind field, advanced in time order: ``step(t, dt)`` gives the wind at t (NED)."""

    def __init__(self, params: WindParams, rng: np.random.Generator):
        self.params = params
        self.rng = rng
        self.turbulence = np.zeros(3)
        self.gusts: list[tuple[float, np.ndarray]] = []  # (start time, peak vector)

    def step(self, t: float, dt: float) -> np.ndarray:
        p = self.params
        if p.calm:
            return np.zeros(3)
        a = math.exp(-dt / p.turbulence_time_s)
        noise = self.rng.standard_normal(3) * np.array([1.0, 1.0, 0.3])
        self.turbulence = (
            a * self.turbulence + p.turbulence_sigma_mps * math.sqrt(1 - a * a) * noise
        )
        if self.rng.random() < p.gust_rate_per_s * dt:
            heading = self.rng.uniform(0, 2 * math.pi)
            peak = p.gust_amplitude_mps * self.rng.uniform(0.5, 1.0)
            self.gusts.append((t, peak * np.array([math.cos(heading), math.sin(heading), 0.0])))
        self.gusts = [(t0, g) for t0, g in self.gusts if t - t0 < p.gust_duration_s]
        gust = sum(
            (one_minus_cosine(t - t0, p.gust_duration_s) * g for t0, g in self.gusts), np.zeros(3)
        )
        return np.asarray(p.steady_ned_mps) + self.turbulence + gust


def one_minus_cosine(elapsed_s: float, duration_s: float) -> float:
    """The discrete gust shape 0..1..0 over duration_s (0 outside)."""
    if not 0.0 <= elapsed_s <= duration_s:
        return 0.0
    return 0.5 * (1.0 - math.cos(2.0 * math.pi * elapsed_s / duration_s))
