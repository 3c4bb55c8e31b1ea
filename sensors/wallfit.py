"""The wall seen by m single-point LIDARs: plane fits in the body frame.

Two fits of the beam points p_i = s_i + d_i a_i (body FRD, m):

- ``fit_plane_lsq``: the paper's free 3-D fit (Orjales et al. 2021, eqs. 1-11), any m >= 3
  sensors in any geometry, and ``fit_plane_closed_form``, its closed form for the 4-sensor
  rectangle (eqs. 12-14).
- ``fit_plane_levelled``: the wall is vertical and the autopilot knows roll and pitch, so the
  points are rotated into the levelled frame (body FRD with roll and pitch undone, yaw kept) and
  a vertical plane (2 parameters: a line in the horizontal plane) is fitted. The paper's sensor
  rectangle is only v = 0.15 m tall: the free fit turns range noise into a wall pitch of
  ~ sigma_range / v (0.13 rad for 2 cm) and, since D = d cos(tilt), under-reads the distance by
  ~ d tilt^2 / 2 (~2.5 cm at 3 m). The levelled fit has no pitch to get wrong.

A plane is n . p = D in body FRD, n unit from the body origin towards the wall, D > 0 the
perpendicular distance from the body origin. Relative yaw is the angle of n in the levelled
frame, atan2(n_y, n_x): 0 when square, positive when the wall normal points to the vehicle's
right, i.e. the vehicle must yaw right (positive yaw in FRD/NED) to face the wall squarely.

Fault tolerance here is per snapshot: invalid ranges (NaN, inf, <= 0) are dropped, and
``reject_one`` finds the one sensor whose removal makes the fit consistent (leave-one-out).
History-based checks (stuck readings, disagreement with the prediction) live in the estimator.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

# 99.9 % quantiles of chi-square with 1..6 degrees of freedom: the consistency test below.
_CHI2_999 = (10.83, 13.82, 16.27, 18.47, 20.52, 22.46)
# The beam points must spread at least this far (m, RMS) across the beams in each direction
# the plane needs (2 for the free fit, 1 for the levelled one). Spread along the beams is range
# noise, not a baseline: two sensors stacked one above the other leave the levelled fit with
# no sideways baseline, whatever they read, and its yaw undefined.
MIN_SPREAD_M = 0.05


@dataclass(frozen=True)
class PlaneFit:
    """A fitted wall: normal (3,) unit in body FRD pointing to the wall, n . p = distance_m.

    sigma_m is the paper's quality (eq. 11): the root-sum-square of the point-to-plane
    residuals, NaN when there is no redundancy (as many sensors as parameters: 3 for the free
    fit, 2 for the levelled one). used marks the sensors that entered the fit.
    """

    normal: np.ndarray
    distance_m: float
    sigma_m: float
    used: tuple[bool, ...]
    parameters: int  # 3 for the free fit, 2 for the levelled one, 1 for a known normal

    @property
    def redundancy(self) -> int:
        return sum(self.used) - self.parameters


def beam_points(positions: np.ndarray, directions: np.ndarray, distances: np.ndarray) -> np.ndarray:
    """Eq. 3: the wall points hit by each beam (body FRD, m), one row per sensor."""
    return np.asarray(positions, float) + np.asarray(distances, float)[:, None] * np.asarray(
        directions, float
    )


def valid_ranges(distances: np.ndarray) -> np.ndarray:
    """Mask of usable ranges: finite and positive."""
    d = np.asarray(distances, float)
    with np.errstate(invalid="ignore"):
        return np.isfinite(d) & (d > 0)


def _solve(design: np.ndarray, directions: np.ndarray) -> np.ndarray | None:
    """x* = (A^T A)^-1 A^T b with b = 1 (eq. 9), None when degenerate.

    design: the beam points A (rows), directions: their beams, in the same frame.
    """
    beam = directions.sum(axis=0)
    beam /= math.sqrt(beam @ beam)
    centred = design - design.mean(axis=0)
    across = centred - np.outer(centred @ beam, beam)
    # Eigenvalues of the across-beam scatter, ascending: the beam direction gives one ~0.
    spread = np.linalg.eigvalsh(across.T @ across / len(design))
    if spread[1] < MIN_SPREAD_M**2:
        return None
    try:
        return np.linalg.solve(design.T @ design, design.sum(axis=0))
    except np.linalg.LinAlgError:  # the plane passes through the origin
        return None


def _plane(x: np.ndarray, design: np.ndarray, used: np.ndarray, parameters: int) -> PlaneFit:
    """Eqs. 10-11 from the solution x* (whose length is 3, padded if needed)."""
    norm = float(np.linalg.norm(x))
    residual = design @ x[: design.shape[1]] - 1.0
    redundant = int(used.sum()) > parameters
    sigma = float(np.linalg.norm(residual)) / norm if redundant else math.nan
    return PlaneFit(x / norm, 1.0 / norm, sigma, tuple(bool(u) for u in used), parameters)


def fit_plane_lsq(
    positions: np.ndarray, directions: np.ndarray, distances: np.ndarray
) -> PlaneFit | None:
    """The paper's free fit (eqs. 1-11) for any m >= 3 sensors.

    positions (m, 3) and directions (m, 3, unit) of the sensors in body FRD (m); distances (m,)
    measured ranges (m), invalid ones (NaN, inf, <= 0) dropped. None when fewer than 3 remain
    or the points do not define a plane.
    """
    used = valid_ranges(distances)
    if used.sum() < 3:
        return None
    design = beam_points(positions, directions, distances)[used]
    x = _solve(design, np.asarray(directions, float)[used])
    return None if x is None else _plane(x, design, used, 3)


def fit_plane_closed_form(
    d1: float, d2: float, d3: float, d4: float, u: float, v: float
) -> PlaneFit:
    """Eqs. 12-14 as printed: the rectangle s1=(0,u,0), s2=(0,-u,0), s3=(0,u,-v), s4=(0,-u,-v)
    (body FRD, m), all aiming along +x, ranges d1..d4 (m), all valid."""
    r1, r2 = d1 + d2, d3 + d4
    r3 = d1 - d2 + d3 - d4
    r4 = d1 * d1 + d2 * d2 + d3 * d3 + d4 * d4
    r5 = 4 * r1 / (4 * r4 - r3 * r3 - 2 * r2 * r2)
    x = np.array([r5, -r3 * r5 / (4 * u), (r2 * r5 / 2 - 1) / v])
    design = np.array([[d1, u, 0.0], [d2, -u, 0.0], [d3, u, -v], [d4, -u, -v]])
    return _plane(x, design, np.ones(4, bool), 3)


@lru_cache(maxsize=8)  # a LIDAR cycle asks for the same attitude several times
def levelling_rotation(roll_rad: float, pitch_rad: float) -> np.ndarray:
    """R such that v_levelled = R @ v_body: undoes roll then pitch (ZYX Euler, yaw kept).

    The returned array is shared (cached) and read-only.
    """
    cr, sr, cp, sp = (
        math.cos(roll_rad),
        math.sin(roll_rad),
        math.cos(pitch_rad),
        math.sin(pitch_rad),
    )
    pitch = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    roll = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    rotation = pitch @ roll
    rotation.flags.writeable = False
    return rotation


def fit_plane_levelled(
    positions: np.ndarray,
    directions: np.ndarray,
    distances: np.ndarray,
    roll_rad: float,
    pitch_rad: float,
) -> PlaneFit | None:
    """A vertical wall fitted in the levelled frame; the result is expressed in body FRD.

    Same inputs as fit_plane_lsq plus the vehicle's roll and pitch (rad, body FRD w.r.t. NED).
    Needs 2 valid sensors spread sideways; sigma_m needs 3.
    """
    used = valid_ranges(distances)
    if used.sum() < 2:
        return None
    rotation = levelling_rotation(roll_rad, pitch_rad)
    levelled = beam_points(positions, directions, distances)[used] @ rotation.T
    design = levelled[:, :2]
    x = _solve(design, (np.asarray(directions, float)[used] @ rotation.T)[:, :2])
    if x is None:
        return None
    fit = _plane(np.array([x[0], x[1], 0.0]), design, used, 2)
    return PlaneFit(rotation.T @ fit.normal, fit.distance_m, fit.sigma_m, fit.used, 2)


def fit_plane_with_normal(
    positions: np.ndarray, directions: np.ndarray, distances: np.ndarray, normal: np.ndarray
) -> PlaneFit | None:
    """The wall offset when its normal (unit, body FRD) is known: D = mean of n . p_i.

    For sensors whose fit is degenerate (e.g. two stacked beams) but whose normal the estimator
    already knows from history. None without a valid range.
    """
    used = valid_ranges(distances)
    if not used.any():
        return None
    offsets = beam_points(positions, directions, distances)[used] @ normal
    distance = float(offsets.mean())
    sigma = float(np.linalg.norm(offsets - distance)) if used.sum() > 1 else math.nan
    return PlaneFit(np.asarray(normal, float), distance, sigma, tuple(bool(u) for u in used), 1)


def relative_yaw(normal_body: np.ndarray, roll_rad: float, pitch_rad: float) -> float:
    """Yaw (rad) the vehicle must turn to face the wall: atan2 of the levelled normal.

    Positive when the wall normal (body FRD) points to the vehicle's right.
    """
    n = levelling_rotation(roll_rad, pitch_rad) @ np.asarray(normal_body, float)
    return math.atan2(n[1], n[0])


def tool_distances(
    fit: PlaneFit, tool_tip: np.ndarray, tool_axis: np.ndarray
) -> tuple[float, float]:
    """Distance (m) from the tool tip (body FRD) to the wall along the normal and along the
    tool axis (unit, body FRD); the latter is inf when the tool does not point at the wall."""
    normal_gap = fit.distance_m - float(fit.normal @ tool_tip)
    facing = float(fit.normal @ tool_axis)
    return normal_gap, normal_gap / facing if facing > 1e-6 else math.inf


def is_consistent(fit: PlaneFit, sigma_range_m: float) -> bool:
    """Whether sigma is what range noise alone explains (chi-square, 99.9 %).

    Under noise of sigma_range_m per beam, (sigma / sigma_range)^2 ~ chi-square with
    (sensors - parameters) degrees of freedom. True when there is no redundancy to test.
    """
    dof = fit.redundancy
    if dof <= 0 or math.isnan(fit.sigma_m):
        return True
    limit = _CHI2_999[min(dof, len(_CHI2_999)) - 1]
    return (fit.sigma_m / sigma_range_m) ** 2 <= limit


def faces_beams(fit: PlaneFit, directions: np.ndarray, max_incidence_rad: float) -> bool:
    """Whether every used beam (directions (m, 3), body FRD) meets the plane within
    max_incidence_rad of square on: a single-point LIDAR gets no return at grazing incidence,
    so a fit claiming one is wrong (e.g. a beam through an opening taken for the wall)."""
    cosines = np.asarray(directions, float)[np.array(fit.used)] @ fit.normal
    return bool(np.all(cosines >= math.cos(max_incidence_rad)))


Fit = Callable[[np.ndarray], "PlaneFit | None"]


def reject_one(
    fit: Fit,
    distances: np.ndarray,
    accept: Callable[[PlaneFit], bool],
    predicted_m: np.ndarray | None = None,
) -> PlaneFit | None:
    """The fit without the one sensor that disagrees with the others (leave-one-out).

    fit maps ranges (m,) to a PlaneFit (the geometry bound, e.g. with functools.partial);
    accept says whether a fit is believable (e.g. is_consistent with the range noise). A
    sensor is a candidate when the fit without it is accepted. With the paper's rectangle
    several candidates always remain (the two sensors of a column are interchangeable); then
    predicted_m (ranges expected from the estimator's history) picks the one farthest from its
    prediction. None when no candidate, or several and no prediction.
    """
    d = np.asarray(distances, float)
    candidates = []
    for i in np.flatnonzero(valid_ranges(d)):
        without = d.copy()
        without[i] = math.nan
        result = fit(without)
        if result is not None and accept(result):
            candidates.append((i, result))
    if len(candidates) == 1:
        return candidates[0][1]
    if not candidates or predicted_m is None:
        return None
    return max(candidates, key=lambda c: abs(d[c[0]] - predicted_m[c[0]]))[1]
