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

Speed: the estimator runs these fits at 100 Hz on 3-4 sensors, where NumPy's per-call overhead
is larger than the arithmetic. So the fits are plain float arithmetic on tuples (the normal
equations solved in closed form, the spread test from the scatter's invariants), over a
``Mounts`` geometry converted once; the ``fit_plane_*`` functions take arrays and convert.
The levelling and the levelled fit are written once for both uses: on the floats of one
cycle (``SCALAR`` operations, online) and on NumPy columns of many cycles (``np``, the batch
replay), with the same arithmetic in the same order.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from functools import lru_cache
from types import SimpleNamespace
from typing import NamedTuple

import numpy as np

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]  # rows

# 99.9 % quantiles of chi-square with 1..6 degrees of freedom: the consistency test below.
_CHI2_999 = (10.83, 13.82, 16.27, 18.47, 20.52, 22.46)
# The beam points must spread at least this far (m, RMS) across the beams in each direction
# the plane needs (2 for the free fit, 1 for the levelled one). Spread along the beams is range
# noise, not a baseline: two sensors stacked one above the other leave the levelled fit with
# no sideways baseline, whatever they read, and its yaw undefined.
MIN_SPREAD_M = 0.05
_MIN_SPREAD2 = MIN_SPREAD_M**2


class PlaneFit(NamedTuple):
    """A fitted wall: normal (unit, body FRD) pointing to the wall, n . p = distance_m.

    sigma_m is the paper's quality (eq. 11): the root-sum-square of the point-to-plane
    residuals, NaN when there is no redundancy (as many sensors as parameters: 3 for the free
    fit, 2 for the levelled one). used marks the sensors that entered the fit.
    """

    normal: Vec3
    distance_m: float
    sigma_m: float
    used: tuple[bool, ...]
    parameters: int  # 3 for the free fit, 2 for the levelled one, 1 for a known normal

    @property
    def redundancy(self) -> int:
        return sum(self.used) - self.parameters


def _mul(r: Mat3, v: Sequence[float]) -> Vec3:
    """r @ v for a 3x3 matrix given as rows."""
    x, y, z = v
    return (
        r[0][0] * x + r[0][1] * y + r[0][2] * z,
        r[1][0] * x + r[1][1] * y + r[1][2] * z,
        r[2][0] * x + r[2][1] * y + r[2][2] * z,
    )


def _mul_transposed(r: Mat3, v: Sequence[float]) -> Vec3:
    """r.T @ v for a 3x3 matrix given as rows."""
    x, y, z = v
    return (
        r[0][0] * x + r[1][0] * y + r[2][0] * z,
        r[0][1] * x + r[1][1] * y + r[2][1] * z,
        r[0][2] * x + r[1][2] * y + r[2][2] * z,
    )


def _vectors(rows) -> tuple[Vec3, ...]:
    return tuple(tuple(row) for row in np.asarray(rows, float).reshape(-1, 3).tolist())


def _floats(values) -> list[float]:
    return np.asarray(values, float).tolist() if isinstance(values, np.ndarray) else list(values)


def _valid(r: float) -> bool:
    """A usable range: finite and positive."""
    return 0.0 < r < math.inf


def _where(condition, x, y):
    return x if condition else y


# The few NumPy functions the shared fits use, for the plain floats of one cycle; or pass the
# module numpy itself, for columns (n,) of n cycles.
SCALAR = SimpleNamespace(cos=math.cos, sin=math.sin, sqrt=math.sqrt, minimum=min, where=_where)


def _levelling_of(roll_rad, pitch_rad, xp=SCALAR) -> Mat3:
    """Rows of R with v_levelled = R @ v_body: pitch @ roll (ZYX Euler, yaw kept); floats or
    NumPy columns (xp=np)."""
    cr, sr = xp.cos(roll_rad), xp.sin(roll_rad)
    cp, sp = xp.cos(pitch_rad), xp.sin(pitch_rad)
    return ((cp, sp * sr, sp * cr), (0.0 * cr, cr, -sr), (-sp, cp * sr, cp * cr))


_levelling = lru_cache(maxsize=8)(_levelling_of)  # a cycle asks for one attitude several times


def levelling_rotation(roll_rad: float, pitch_rad: float) -> np.ndarray:
    """R such that v_levelled = R @ v_body: undoes roll then pitch (ZYX Euler, yaw kept)."""
    return np.array(_levelling(float(roll_rad), float(pitch_rad)))


class Levelled(NamedTuple):
    """The mounts seen in the levelled frame of one attitude, as the vertical-wall fit needs
    them: each sensor's levelled position (x, y) and beam (x, y), m. rotation: v_levelled =
    rotation @ v_body. Mounts.levelled(..., xp=np) gives one of NumPy columns (n attitudes)."""

    rotation: Mat3
    horizontal: tuple[tuple[float, float, float, float], ...]

    def to_levelled(self, v_body: Sequence[float]) -> Vec3:
        return _mul(self.rotation, v_body)

    def to_body(self, v_levelled: Sequence[float]) -> Vec3:
        return _mul_transposed(self.rotation, v_levelled)

    def yaw(self, normal_body: Sequence[float]) -> float:
        """Relative yaw (rad) of a wall normal given in body FRD (see the module)."""
        (r00, r01, r02), (r10, r11, r12), _ = self.rotation
        x, y, z = normal_body
        return math.atan2(r10 * x + r11 * y + r12 * z, r00 * x + r01 * y + r02 * z)


class Mounts(NamedTuple):
    """The sensors in one frame: positions (m) and unit beam directions, one per sensor."""

    positions: tuple[Vec3, ...]
    directions: tuple[Vec3, ...]

    @classmethod
    def of(cls, positions, directions) -> Mounts:
        """From (m, 3) arrays or sequences."""
        return cls(_vectors(positions), _vectors(directions))

    def levelled(self, roll_rad: float, pitch_rad: float, xp=SCALAR) -> Levelled:
        """These mounts (body FRD) in the levelled frame of the given attitude (rad); with
        xp=np, of attitude columns (n,): a Levelled of columns."""
        r = (
            _levelling(roll_rad, pitch_rad)
            if xp is SCALAR
            else _levelling_of(roll_rad, pitch_rad, xp)
        )
        (r00, r01, r02), (r10, r11, r12), _ = r
        return Levelled(
            r,
            tuple(
                (
                    r00 * sx + r01 * sy + r02 * sz,
                    r10 * sx + r11 * sy + r12 * sz,
                    r00 * ax + r01 * ay + r02 * az,
                    r10 * ax + r11 * ay + r12 * az,
                )
                for (sx, sy, sz), (ax, ay, az) in zip(self.positions, self.directions, strict=True)
            ),
        )


def beam_points(positions: np.ndarray, directions: np.ndarray, distances: np.ndarray) -> np.ndarray:
    """Eq. 3: the wall points hit by each beam (body FRD, m), one row per sensor."""
    return np.asarray(positions, float) + np.asarray(distances, float)[:, None] * np.asarray(
        directions, float
    )


def _sigma(residual2: float, norm: float, sensors: int, parameters: int) -> float:
    """Eq. 11 from the summed squared residuals of A x* = 1 and |x*|; NaN without redundancy."""
    return math.sqrt(residual2) / norm if sensors > parameters else math.nan


def fit_free(mounts: Mounts, distances: Sequence[float]) -> PlaneFit | None:
    """The paper's free fit (eqs. 1-11) of ranges (m, NaN = invalid) from mounts (body FRD)."""
    used = tuple(_valid(r) for r in distances)
    m = sum(used)
    if m < 3:
        return None
    points, beams = [], []
    for (sx, sy, sz), (ax, ay, az), r, ok in zip(
        mounts.positions, mounts.directions, distances, used, strict=True
    ):
        if ok:
            points.append((sx + r * ax, sy + r * ay, sz + r * az))
            beams.append((ax, ay, az))
    if not _spread_across_3d(points, beams, m):
        return None
    # Normal equations (A^T A) x = A^T 1 (eq. 9), solved by the adjugate.
    a = b = c = d = e = f = r0 = r1 = r2 = 0.0
    for x, y, z in points:
        a += x * x
        b += x * y
        c += x * z
        d += y * y
        e += y * z
        f += z * z
        r0 += x
        r1 += y
        r2 += z
    c00, c01, c02 = d * f - e * e, c * e - b * f, b * e - c * d
    c11, c12, c22 = a * f - c * c, b * c - a * e, a * d - b * b
    det = a * c00 + b * c01 + c * c02
    if det == 0.0:  # the plane passes through the origin
        return None
    x0 = (c00 * r0 + c01 * r1 + c02 * r2) / det
    x1 = (c01 * r0 + c11 * r1 + c12 * r2) / det
    x2 = (c02 * r0 + c12 * r1 + c22 * r2) / det
    residual2 = sum((x * x0 + y * x1 + z * x2 - 1.0) ** 2 for x, y, z in points)
    norm = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    return PlaneFit(
        (x0 / norm, x1 / norm, x2 / norm), 1.0 / norm, _sigma(residual2, norm, m, 3), used, 3
    )


def _spread_across_3d(points: list[Vec3], beams: list[Vec3], m: int) -> bool:
    """Whether the points spread MIN_SPREAD_M (RMS) in both directions across the mean beam:
    the middle eigenvalue of their across-beam scatter (the smallest is ~0, along the beam)."""
    bx, by, bz = (sum(col) for col in zip(*beams, strict=True))
    length = math.sqrt(bx * bx + by * by + bz * bz)
    if length == 0.0:
        return False
    bx, by, bz = bx / length, by / length, bz / length
    mx, my, mz = (sum(col) / m for col in zip(*points, strict=True))
    sxx = syy = szz = sxy = sxz = syz = 0.0
    for x, y, z in points:
        x, y, z = x - mx, y - my, z - mz
        along = x * bx + y * by + z * bz
        x, y, z = x - along * bx, y - along * by, z - along * bz
        sxx += x * x
        syy += y * y
        szz += z * z
        sxy += x * y
        sxz += x * z
        syz += y * z
    # Eigenvalues 0 <= l1 <= l2: l1 + l2 = trace, l1 l2 = the sum of the principal 2x2 minors.
    trace = (sxx + syy + szz) / m
    minors = (sxx * syy - sxy * sxy + sxx * szz - sxz * sxz + syy * szz - syz * syz) / (m * m)
    if trace <= 0.0:
        return False
    larger = (trace + math.sqrt(max(trace * trace - 4.0 * minors, 0.0))) / 2.0
    return minors / larger >= _MIN_SPREAD2


def levelled_beams(horizontal, distances) -> list[tuple]:
    """Each beam's hit point (x, y) (eq. 3 in the levelled frame) and direction (ax, ay), one
    (x, y, ax, ay) per sensor: horizontal as in Levelled, distances (m); floats or NumPy
    columns (n,)."""
    return [
        (sx + r * ax, sy + r * ay, ax, ay)
        for (sx, sy, ax, ay), r in zip(horizontal, distances, strict=True)
    ]


class LineFit(NamedTuple):
    """The vertical-wall fit in the levelled frame: normal (x, y), unit, towards the wall;
    distance_m, sigma_m and used as in PlaneFit; facing: the smallest cosine between a used
    beam and the normal (how square on the beams meet the wall)."""

    normal: tuple[float, float]
    distance_m: float
    sigma_m: float
    used: tuple[bool, ...]
    facing: float
    parameters: int = 2

    @property
    def redundancy(self) -> int:
        return sum(self.used) - self.parameters

    @property
    def yaw(self) -> float:
        """Relative yaw (rad, see the module)."""
        return math.atan2(self.normal[1], self.normal[0])


class LineFits(NamedTuple):
    """fit_lines' results, each a float (one cycle) or a column (n,) (n cycles): ok says
    whether the fit exists; used holds one entry per sensor."""

    ok: object
    nx: object
    ny: object
    distance_m: object
    sigma_m: object
    used: tuple
    facing: object


def fit_lines(horizontal, distances, xp=SCALAR) -> LineFits:
    """The vertical-wall fit (see fit_levelled) of one cycle or, with xp=np, of n at once.

    horizontal: per sensor its levelled position and beam (x, y, ax, ay) (Levelled.horizontal,
    floats or columns (n,)); distances: per sensor the range (m, NaN/inf/<= 0 invalid).
    An invalid range gets weight 0, and every division a safe divisor, so that one set of
    arithmetic serves a cycle and a column of cycles; ok marks the fits that exist.
    """
    points, used = [], []
    bx = by = count = 0.0
    # Normal equations (A^T A) x = A^T 1 (eq. 9) for the line x0 X + x1 Y = 1.
    a = b = d = r0 = r1 = 0.0
    for (sx, sy, ax, ay), r in zip(horizontal, distances, strict=True):
        ok = (r > 0.0) & (r < math.inf)
        w = ok * 1.0
        r = xp.where(ok, r, 0.0)  # (NaN * 0 is NaN)
        x, y = (sx + r * ax) * w, (sy + r * ay) * w
        points.append((x, y, w, ax, ay))
        used.append(ok)
        bx += ax * w
        by += ay * w
        a += x * x
        b += x * y
        d += y * y
        r0 += x
        r1 += y
        count += w
    # The line needs a sideways baseline: the points' RMS spread across the mean beam.
    length = xp.sqrt(bx * bx + by * by)
    safe_length, safe_count = xp.where(length > 0.0, length, 1.0), xp.where(count, count, 1.0)
    cx, cy, mx, my = -by / safe_length, bx / safe_length, r0 / safe_count, r1 / safe_count
    spread = 0.0
    for x, y, w, _, _ in points:
        across = ((x - mx) * cx + (y - my) * cy) * w
        spread += across * across
    det = a * d - b * b  # 0: the line passes through the origin
    safe_det = xp.where(det != 0.0, det, 1.0)
    x0, x1 = (d * r0 - b * r1) / safe_det, (a * r1 - b * r0) / safe_det
    norm = xp.sqrt(x0 * x0 + x1 * x1)
    safe_norm = xp.where(norm > 0.0, norm, 1.0)
    nx, ny = x0 / safe_norm, x1 / safe_norm
    residual2, facing = 0.0, math.inf
    for x, y, w, ax, ay in points:
        residual = (x * x0 + y * x1 - 1.0) * w
        residual2 += residual * residual
        # The smallest cosine of a used beam: an unused one adds 2, so it is >= 1 (>= any).
        facing = xp.minimum(facing, ax * nx + ay * ny + (1.0 - w) * 2.0)
    ok = (count >= 2.0) & (length > 0.0) & (spread / safe_count >= _MIN_SPREAD2) & (det != 0.0)
    sigma = xp.where(count > 2.0, xp.sqrt(residual2) / safe_norm, math.nan)
    return LineFits(ok, nx, ny, 1.0 / safe_norm, sigma, tuple(used), facing)


def fit_line(horizontal, distances: Sequence[float]) -> LineFit | None:
    """fit_lines of one cycle (floats) as a LineFit, None when the fit does not exist."""
    f = fit_lines(horizontal, distances)
    if not f.ok:
        return None
    return LineFit((f.nx, f.ny), f.distance_m, f.sigma_m, f.used, f.facing)


def fit_levelled(levelled: Levelled, distances: Sequence[float]) -> PlaneFit | None:
    """The vertical-wall fit of ranges (m, NaN = invalid) from mounts already in the levelled
    frame; the result is expressed in body FRD."""
    fit = fit_line(levelled.horizontal, distances)
    if fit is None:
        return None
    normal = _mul_transposed(levelled.rotation, (*fit.normal, 0.0))
    return PlaneFit(normal, fit.distance_m, fit.sigma_m, fit.used, 2)


def wall_offsets(mounts: Mounts, distances: Sequence[float], normal: Sequence[float]) -> list:
    """Each beam's own wall offset n . p_i (m) for a normal (unit, body FRD); NaN where the
    range is invalid."""
    nx, ny, nz = normal
    return [
        sx * nx + sy * ny + sz * nz + r * (ax * nx + ay * ny + az * nz)
        if 0.0 < r < math.inf
        else math.nan
        for (sx, sy, sz), (ax, ay, az), r in zip(
            mounts.positions, mounts.directions, distances, strict=True
        )
    ]


def offset_fit(offsets: Sequence[float]) -> tuple[float, float, tuple[bool, ...]] | None:
    """The wall offset D for a known normal from each beam's own offset n . p_i (m, NaN where
    unused): mean_offset of the known ones, and the beams used. None without an offset."""
    known = mean_offset([o for o in offsets if o == o])
    return None if known is None else (*known, tuple([o == o for o in offsets]))


def mean_offset(offsets: list[float]) -> tuple[float, float] | None:
    """The mean of the beams' own offsets (m) and sigma, the root-sum-square of their
    residuals (NaN for one beam); None without an offset."""
    m = len(offsets)
    if not m:
        return None
    distance = sum(offsets) / m
    if m == 1:
        return distance, math.nan
    return distance, math.sqrt(sum([(o - distance) * (o - distance) for o in offsets]))


def fit_with_normal(mounts: Mounts, distances: Sequence[float], normal: Vec3) -> PlaneFit | None:
    """The wall offset for a known normal (unit, body FRD): D = mean of n . p_i."""
    fit = offset_fit(wall_offsets(mounts, distances, normal))
    return None if fit is None else PlaneFit(normal, fit[0], fit[1], fit[2], 1)


def fit_plane_lsq(positions, directions, distances) -> PlaneFit | None:
    """The paper's free fit (eqs. 1-11) for any m >= 3 sensors.

    positions (m, 3) and directions (m, 3, unit) of the sensors in body FRD (m); distances (m,)
    measured ranges (m), invalid ones (NaN, inf, <= 0) dropped. None when fewer than 3 remain
    or the points do not define a plane.
    """
    return fit_free(Mounts.of(positions, directions), _floats(distances))


def fit_plane_levelled(
    positions, directions, distances, roll_rad: float, pitch_rad: float
) -> PlaneFit | None:
    """A vertical wall fitted in the levelled frame; the result is expressed in body FRD.

    Same inputs as fit_plane_lsq plus the vehicle's roll and pitch (rad, body FRD w.r.t. NED).
    Needs 2 valid sensors spread sideways; sigma_m needs 3.
    """
    levelled = Mounts.of(positions, directions).levelled(float(roll_rad), float(pitch_rad))
    return fit_levelled(levelled, _floats(distances))


def fit_plane_with_normal(positions, directions, distances, normal) -> PlaneFit | None:
    """The wall offset when its normal (unit, body FRD) is known: D = mean of n . p_i.

    For sensors whose fit is degenerate (e.g. two stacked beams) but whose normal the estimator
    already knows from history. None without a valid range.
    """
    normal = tuple(_floats(normal))
    return fit_with_normal(Mounts.of(positions, directions), _floats(distances), normal)


def fit_plane_closed_form(
    d1: float, d2: float, d3: float, d4: float, u: float, v: float
) -> PlaneFit:
    """Eqs. 12-14 as printed: the rectangle s1=(0,u,0), s2=(0,-u,0), s3=(0,u,-v), s4=(0,-u,-v)
    (body FRD, m), all aiming along +x, ranges d1..d4 (m), all valid."""
    r1, r2 = d1 + d2, d3 + d4
    r3 = d1 - d2 + d3 - d4
    r4 = d1 * d1 + d2 * d2 + d3 * d3 + d4 * d4
    r5 = 4 * r1 / (4 * r4 - r3 * r3 - 2 * r2 * r2)
    x = (r5, -r3 * r5 / (4 * u), (r2 * r5 / 2 - 1) / v)
    points = ((d1, u, 0.0), (d2, -u, 0.0), (d3, u, -v), (d4, -u, -v))
    residual2 = sum((p[0] * x[0] + p[1] * x[1] + p[2] * x[2] - 1.0) ** 2 for p in points)
    norm = math.sqrt(x[0] ** 2 + x[1] ** 2 + x[2] ** 2)
    used = (True,) * 4
    return PlaneFit(
        (x[0] / norm, x[1] / norm, x[2] / norm),
        1.0 / norm,
        _sigma(residual2, norm, 4, 3),
        used,
        3,
    )


def relative_yaw(normal_body, roll_rad: float, pitch_rad: float) -> float:
    """Yaw (rad) the vehicle must turn to face the wall: atan2 of the levelled normal.

    Positive when the wall normal (body FRD) points to the vehicle's right.
    """
    n = _mul(_levelling(float(roll_rad), float(pitch_rad)), _floats(normal_body))
    return math.atan2(n[1], n[0])


def tool_distances(fit: PlaneFit, tool_tip, tool_axis) -> tuple[float, float]:
    """Distance (m) from the tool tip (body FRD) to the wall along the normal and along the
    tool axis (unit, body FRD); the latter is inf when the tool does not point at the wall."""
    nx, ny, nz = fit.normal
    tx, ty, tz = tool_tip
    ux, uy, uz = tool_axis
    normal_gap = fit.distance_m - float(nx * tx + ny * ty + nz * tz)
    facing = float(nx * ux + ny * uy + nz * uz)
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


def faces_beams(fit: PlaneFit, directions, max_incidence_rad: float) -> bool:
    """Whether every used beam (directions (m, 3), body FRD) meets the plane within
    max_incidence_rad of square on: a single-point LIDAR gets no return at grazing incidence,
    so a fit claiming one is wrong (e.g. a beam through an opening taken for the wall)."""
    nx, ny, nz = fit.normal
    limit = math.cos(max_incidence_rad)
    for (ax, ay, az), ok in zip(directions, fit.used, strict=True):
        if ok and not ax * nx + ay * ny + az * nz >= limit:
            return False
    return True


Fit = Callable[[list[float]], "PlaneFit | None"]


def reject_one(
    fit: Fit,
    distances,
    accept: Callable[[PlaneFit], bool],
    predicted_m=None,
) -> PlaneFit | None:
    """The fit without the one sensor that disagrees with the others (leave-one-out).

    fit maps ranges (m,) to a PlaneFit (the geometry bound, e.g. with functools.partial);
    accept says whether a fit is believable (e.g. is_consistent with the range noise). A
    sensor is a candidate when the fit without it is accepted. With the paper's rectangle
    several candidates always remain (the two sensors of a column are interchangeable); then
    predicted_m (ranges expected from the estimator's history) picks the one farthest from its
    prediction. None when no candidate, or several and no prediction.
    """
    d = _floats(distances)
    candidates = []
    for i, r in enumerate(d):
        if not _valid(r):
            continue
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
