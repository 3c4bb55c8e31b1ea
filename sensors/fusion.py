"""Fusion of the LIDAR wall distance with the UWB position into one world position.

All fusions work in the wall frame (sensors.geometry) with its origin at the world's: a
rotation of world NED about down that puts the wall's normal on the first axis:
q = (n . p, along the wall, down). The LIDAR measures only q[0]
(q[0] = wall offset - wall distance); the UWB measures all three.

- ``KalmanFusion``: a constant-velocity Kalman filter fed at the LIDAR's 100 Hz. Its state is
  the body origin's position and velocity in the wall frame (and the accelerometer's bias).
  Because the LIDAR sees one axis and the UWB noise is isotropic, the filter splits exactly
  into three independent filters, one per axis: the same estimate as the full one for a
  fraction of the arithmetic. The
  LIDAR noise comes from the fit's sigma; UWB fixes are gated by their Mahalanobis distance
  (chi-square, 3 dof), so spikes do not come through; after ``reset_after`` rejections in a
  row the filter restarts from the UWB (it, not the UWB, was wrong) and counts a reset.
  Given the autopilot's accelerometer (``on_accel``), the prediction integrates the measured
  acceleration and needs only the accelerometer's small noise (``imu_accel_noise``) instead
  of the unknown acceleration's (``accel_noise``), and each axis learns the accelerometer's
  bias (a random walk, ``imu_bias_drift``) from the position measurements; a restart keeps
  the biases. The velocity then follows the IMU, and a burst of consistent UWB errors
  (multipath) moves the position a little and the velocity hardly, where the unaided filter
  turned it into a phantom velocity and then gated the good fixes that followed. Without a
  fresh sample (``imu_stale_s``) it predicts as without the IMU.
- ``BlendFusion``: the paper's idea, a weighted mean of the LIDAR and UWB wall coordinates
  with no memory. ``fuzzy_weight`` is the paper's fuzzy-logic weight (the rule base below);
  ``lidar`` and ``uwb`` are the single-source baselines (weight 1 and 0).

Both run on plain floats (NumPy's per-call overhead dwarfs 3-element arithmetic). Queries at
time t: ``fused`` (the whole state as tuples), ``state`` (the same as arrays), ``position``
(position and wall distance alone, for the replay) and ``wall_distance`` (with its variance,
for the estimator's prediction gate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class WallPose:
    """A vertical wall in world NED: n . p = offset_m on it, n unit, horizontal, pointing from
    the room into the wall (default: the plane north = 0 with the room south of it)."""

    normal_ned: tuple[float, float, float] = (1.0, 0.0, 0.0)
    offset_m: float = 0.0

    @property
    def heading_rad(self) -> float:
        """Heading (clockwise from north) a vehicle faces when square to the wall."""
        return math.atan2(self.normal_ned[1], self.normal_ned[0])

    @property
    def to_wall_frame(self) -> np.ndarray:
        """Rows: the wall normal, the along-wall axis (normal turned 90 deg right), down."""
        n, e = self.normal_ned[0], self.normal_ned[1]
        return np.array([[n, e, 0.0], [-e, n, 0.0], [0.0, 0.0, 1.0]])


class Fused(NamedTuple):
    """FusedState as plain tuples: position and velocity (world NED, m, m/s), covariance rows
    (m^2), wall distance (m) and its variance (m^2)."""

    position_ned: Vec3
    velocity_ned: Vec3
    covariance_ned: tuple[Vec3, Vec3, Vec3]
    wall_distance_m: float
    wall_distance_var_m2: float


@dataclass(frozen=True)
class FusedState:
    """Body-origin position and velocity in world NED (m, m/s), covariance (3x3, m^2), and the
    wall distance (m) with its variance (m^2), known even when the along-wall and down axes
    are not (NaN)."""

    position_ned: np.ndarray
    velocity_ned: np.ndarray
    covariance_ned: np.ndarray
    wall_distance_m: float
    wall_distance_var_m2: float


class _Axis:
    """One axis of the Kalman filter: x = (p, v, bias), P = [[a, b, d], [b, c, e], [d, e, f]].

    A constant-velocity model whose acceleration, when the IMU gives one, is the measured
    one less the accelerometer's bias (world frame, m/s^2), a random walk learnt from the
    position measurements. Without the IMU the bias is not in the model: it stays as it is.
    """

    __slots__ = ("p", "v", "bias", "a", "b", "c", "d", "e", "f")

    def __init__(
        self, p: float, variance: float, velocity_variance: float, bias: tuple[float, float]
    ):
        """At rest at p (variance m^2; velocity_variance m^2/s^2), with the bias (m/s^2) and
        its variance."""
        self.p, self.v, self.bias = p, 0.0, bias[0]
        self.a, self.b, self.c = variance, 0.0, velocity_variance
        self.d, self.e, self.f = 0.0, 0.0, bias[1]

    def predicted(self, dt: float, q: float, accel: float = 0.0, accel_s: float = 0.0) -> tuple:
        """(p, v, a, b, c, d, e) after dt s of white acceleration noise of density q
        (m^2/s^3) and the measured acceleration accel (m/s^2) during the first accel_s
        (<= dt) of them; the bias and f do not change."""
        a, b, c, d, e = self.a, self.b, self.c, self.d, self.e
        pp = self.p + dt * self.v
        if accel_s:  # x' = F x + G u with F = [[1, dt, -g], [0, 1, -accel_s], [0, 0, 1]]
            g = accel_s * (dt - 0.5 * accel_s)
            known = accel - self.bias
            f = self.f
            r0 = (a + dt * b - g * d, b + dt * c - g * e, d + dt * e - g * f)
            r1 = (b - accel_s * d, c - accel_s * e, e - accel_s * f)
            a = r0[0] + dt * r0[1] - g * r0[2]
            b = r0[1] - accel_s * r0[2]
            c = r1[1] - accel_s * r1[2]
            d, e = r0[2], r1[2]
            pp += known * g
            v = self.v + known * accel_s
        else:
            a, b, d = a + dt * (2 * b + dt * c), b + dt * c, d + dt * e
            v = self.v
        return pp, v, a + q * dt**3 / 3, b + q * dt**2 / 2, c + q * dt, d, e

    def predict(
        self, dt: float, q: float, drift: float, accel: float = 0.0, accel_s: float = 0.0
    ) -> None:
        """predicted(), kept; the bias random walk of density drift (m^2/s^5) added."""
        self.p, self.v, self.a, self.b, self.c, self.d, self.e = self.predicted(
            dt, q, accel, accel_s
        )
        self.f += drift * dt

    def update(self, z: float, r: float) -> None:
        a, b, d = self.a, self.b, self.d
        s = a + r
        ka, kb, kd = a / s, b / s, d / s
        y = z - self.p
        self.p += ka * y
        self.v += kb * y
        self.bias += kd * y
        self.a, self.b, self.d = a - ka * a, b - ka * b, d - ka * d
        self.c, self.e, self.f = self.c - kb * b, self.e - kb * d, self.f - kd * d


_NO_ACCEL: Vec3 = (0.0, 0.0, 0.0)

# chi-square 99.9 % quantile, 3 degrees of freedom: the default UWB gate.
CHI2_3DOF_999 = 16.27


class KalmanFusion:
    """Constant-velocity Kalman filter in the wall frame (see the module docstring)."""

    name = "kalman"

    def __init__(
        self,
        wall: WallPose,
        *,
        accel_noise: float = 0.1,
        uwb_sigma_m: float = 0.10,
        uwb_gate_chi2: float = CHI2_3DOF_999,
        uwb_robust_k: float = 1.0,
        reset_after: int = 25,
        velocity_sigma_mps: float = 1.0,
        imu_accel_noise: float = 0.01,
        imu_stale_s: float = 0.1,
        imu_bias_sigma_mps2: float = 0.2,
        imu_bias_drift: float = 3e-3,
    ):
        self.wall = wall
        self.q = accel_noise  # white-acceleration density, m^2/s^3
        self.q_imu = imu_accel_noise  # the same, left over when the IMU gives the acceleration
        self.imu_stale_s = imu_stale_s
        self.bias_drift = imu_bias_drift  # the accelerometer bias' random walk, m^2/s^5
        # Each axis' bias and its variance (m/s^2, m^2/s^4) to start from: kept by restart().
        self._biases = [(0.0, imu_bias_sigma_mps2**2)] * 3
        self.uwb_variance = uwb_sigma_m**2
        self.gate = uwb_gate_chi2
        self.robust_k = uwb_robust_k  # 0: every fix within the gate counts fully
        self.reset_after = reset_after
        self.velocity_variance = velocity_sigma_mps**2
        self.axes: list[_Axis | None] = [None, None, None]
        self.t = -math.inf
        self.resets = 0
        self.uwb_rejected = 0
        self._rejected_in_row = 0
        self._accel = _NO_ACCEL  # wall frame, m/s^2
        self._accel_t = -math.inf

    def _motion(self, dt: float) -> tuple[Vec3, float, float]:
        """For a prediction dt s on from self.t: the IMU's last acceleration (wall frame,
        m/s^2), for how long of dt it still holds (until imu_stale_s after its sample), and
        the noise density (m^2/s^3): the IMU's if it holds throughout, else accel_noise."""
        fresh_s = self._accel_t + self.imu_stale_s - self.t
        if fresh_s <= 0.0:
            return _NO_ACCEL, 0.0, self.q
        return self._accel, min(dt, fresh_s), self.q_imu if dt <= fresh_s else self.q

    def _advance(self, t: float) -> None:
        if t > self.t:
            dt = t - self.t if math.isfinite(self.t) else 0.0
            accel, accel_s, q = self._motion(dt)
            for axis, a in zip(self.axes, accel, strict=True):
                if axis is not None:
                    axis.predict(dt, q, self.bias_drift, a, accel_s)
            self.t = t

    def on_accel(self, t: float, accel_ned) -> None:
        """The vehicle's acceleration (world NED, m/s^2, gravity removed) measured at t (s):
        the prediction from t on integrates it."""
        self._advance(t)
        self._accel = _to_wall_frame(self.wall, accel_ned)
        self._accel_t = t

    def _measure(self, k: int, z: float, r: float) -> None:
        axis = self.axes[k]
        if axis is None:
            self.axes[k] = _Axis(z, r, self.velocity_variance, self._biases[k])
        else:
            axis.update(z, r)

    def on_wall(self, t: float, distance_m: float, variance_m2: float, sigma_m: float) -> None:
        """A LIDAR wall distance (m, body origin to wall) with its variance (m^2) at t (s);
        sigma_m (the fit's quality) is already in the variance."""
        self._advance(t)
        self._measure(0, self.wall.offset_m - distance_m, variance_m2)

    def on_uwb(self, t: float, position_ned) -> bool:
        """A UWB body-origin position (world NED, m) at t (s); False when gated out."""
        self._advance(t)
        q = _to_wall_frame(self.wall, position_ned)
        axes = self.axes
        if all(axis is not None for axis in axes):
            d2 = sum((q[k] - axes[k].p) ** 2 / (axes[k].a + self.uwb_variance) for k in range(3))
            if d2 > self.gate:
                self.uwb_rejected += 1
                self._rejected_in_row += 1
                if self._rejected_in_row < self.reset_after:
                    return False
                self.restart()
        self._rejected_in_row = 0
        for k in range(3):
            self._measure(k, q[k], self._robust_variance(k, q[k]))
        return True

    def _robust_variance(self, k: int, z: float) -> float:
        """The UWB variance for axis k, inflated by (nu / uwb_robust_k)^2 when the fix lies
        nu > uwb_robust_k standard deviations of its innovation away: a multipath burst (fixes
        consistently off by 0.4 m) then moves the estimate far less, while fixes within the
        noise count fully. The gate above still drops what is plainly wrong."""
        axis, r = self.axes[k], self.uwb_variance
        if axis is None or not self.robust_k:
            return r
        nu = abs(z - axis.p) / math.sqrt(axis.a + r)
        return r if nu <= self.robust_k else r * (nu / self.robust_k) ** 2

    def restart(self) -> None:
        """Forget the motion (the next measurements start it again), keep the accelerometer's
        biases (the IMU's, not the position's), and count a reset."""
        self._biases = [
            start if axis is None else (axis.bias, axis.f)
            for axis, start in zip(self.axes, self._biases, strict=True)
        ]
        self.axes = [None, None, None]
        self._rejected_in_row = 0
        self.resets += 1

    def wall_distance(self, t: float) -> tuple[float, float] | None:
        """The wall distance (m) and its variance (m^2) predicted to t (s)."""
        axis = self.axes[0]
        if axis is None:
            return None
        dt = max(t - self.t, 0.0)
        accel, accel_s, q = self._motion(dt)
        p, _, var, *_ = axis.predicted(dt, q, accel[0], accel_s)
        return self.wall.offset_m - p, var

    def along_wall(self, t: float) -> tuple[float, float] | None:
        """The body origin's along-wall coordinate (m, wall frame: + to the right facing the
        wall) and its variance (m^2) predicted to t (s); None while unknown."""
        axis = self.axes[1]
        if axis is None:
            return None
        dt = max(t - self.t, 0.0)
        accel, accel_s, q = self._motion(dt)
        p, _, var, *_ = axis.predicted(dt, q, accel[1], accel_s)
        return p, var

    def position(self, t: float) -> tuple[Vec3, float] | None:
        """fused(t)'s position (world NED, m) and wall distance (m) alone."""
        axes = self.axes
        if axes[0] is None:
            return None
        dt = max(t - self.t, 0.0)
        accel, accel_s, _ = self._motion(dt)
        g = accel_s * (dt - 0.5 * accel_s)
        q = [
            math.nan if axis is None else axis.p + dt * axis.v + (a - axis.bias) * g
            for axis, a in zip(axes, accel, strict=True)
        ]
        return _vector_to_ned(self.wall, q), self.wall.offset_m - q[0]

    def fused(self, t: float) -> Fused | None:
        """The state predicted to t (s); unknown axes are NaN with infinite variance."""
        if self.axes[0] is None:
            return None
        dt = max(t - self.t, 0.0)
        accel, accel_s, q = self._motion(dt)
        p, v, var = [math.nan] * 3, [math.nan] * 3, [math.inf] * 3
        for k, axis in enumerate(self.axes):
            if axis is not None:
                p[k], v[k], var[k], *_ = axis.predicted(dt, q, accel[k], accel_s)
        return _to_ned(self.wall, p, v, var)

    def state(self, t: float) -> FusedState | None:
        """fused(t) as arrays."""
        return _as_arrays(self.fused(t))


def _to_wall_frame(wall: WallPose, p) -> Vec3:
    """World NED -> wall frame (WallPose.to_wall_frame @ p)."""
    n, e = wall.normal_ned[0], wall.normal_ned[1]
    return (n * p[0] + e * p[1], n * p[1] - e * p[0], float(p[2]))


def _scaled(weight: float, value: float) -> float:
    """weight * value, 0 for a zero weight even when the value is unknown (NaN or inf)."""
    return weight * value if weight else 0.0


def _vector_to_ned(wall: WallPose, x) -> Vec3:
    """A wall-frame vector in NED. An unknown axis (NaN) spoils only the NED axes it maps to:
    with the wall north = 0, an unknown along-wall axis leaves north known."""
    n, e = wall.normal_ned[0], wall.normal_ned[1]
    x0, x1 = x[0], x[1]
    return (
        (n * x0 if n else 0.0) - (e * x1 if e else 0.0),
        (e * x0 if e else 0.0) + (n * x1 if n else 0.0),
        x[2],
    )


def _to_ned(wall: WallPose, q, v, var) -> Fused:
    """Wall frame -> NED (see _vector_to_ned); unknown axes have infinite variance."""
    n, e = wall.normal_ned[0], wall.normal_ned[1]
    # R^T diag(var) R for R a rotation about down: the horizontal block mixes the two axes.
    nn = _scaled(n * n, var[0]) + _scaled(e * e, var[1])
    ee = _scaled(e * e, var[0]) + _scaled(n * n, var[1])
    ne = _scaled(n * e, var[0]) - _scaled(n * e, var[1])
    return Fused(
        _vector_to_ned(wall, q),
        _vector_to_ned(wall, v),
        ((nn, ne, 0.0), (ne, ee, 0.0), (0.0, 0.0, var[2])),
        wall.offset_m - q[0],
        var[0],
    )


def _as_arrays(fused: Fused | None) -> FusedState | None:
    if fused is None:
        return None
    position, velocity, covariance, distance, variance = fused
    return FusedState(
        np.array(position), np.array(velocity), np.array(covariance), distance, variance
    )


def _ramp(x: float, lo: float, hi: float) -> float:
    """Membership rising linearly from 0 at lo to 1 at hi."""
    return min(max((x - lo) / (hi - lo), 0.0), 1.0)


# The fuzzy rule base: (sigma is small?, distance is near?) -> LIDAR weight (zero-order Sugeno).
FUZZY_RULES = {(True, True): 0.99, (True, False): 0.6, (False, True): 0.3, (False, False): 0.05}
# "small" is 1 below 8 cm, 0 above 20 cm: with 4 beams (3 redundant) and 2.5 cm range noise
# sigma is ~4.3 cm and below 8.4 cm 99 % of the time; one bad beam makes it decimetres.
SIGMA_SMALL_M = (0.08, 0.20)
DISTANCE_NEAR_M = (3.0, 6.0)  # "near" is 1 within 3 m, 0 beyond 6 m (TFMini's +/-6 cm band)


def fuzzy_weight(sigma_m: float, distance_m: float) -> float:
    """The LIDAR's weight for the wall coordinate, from the fit's sigma and the distance (m).

    Memberships are complementary ramps: small(sigma) = 1 - ramp(sigma; 8 cm, 20 cm), near(D)
    = 1 - ramp(D; 3 m, 6 m); without redundancy (sigma NaN) sigma is half small. Four rules
    (product AND, weighted mean): small and near -> 0.99 (the fit is good and the UWB is at
    its worst, biased towards the wall); small and far -> 0.6; large and near -> 0.3 (a bad
    fit near a wall: an edge, an opening); large and far -> 0.05.
    """
    small = 0.5 if math.isnan(sigma_m) else 1.0 - _ramp(sigma_m, *SIGMA_SMALL_M)
    near = 1.0 - _ramp(distance_m, *DISTANCE_NEAR_M)
    return sum(
        weight * (small if s else 1 - small) * (near if n else 1 - near)
        for (s, n), weight in FUZZY_RULES.items()
    )


class BlendFusion:
    """A memoryless weighted mean of the latest LIDAR and UWB wall coordinates.

    weight(sigma, distance) -> LIDAR weight in 0..1. Velocity is the smoothed finite
    difference of successive blended positions (time constant velocity_tau_s).
    """

    def __init__(
        self,
        wall: WallPose,
        name: str,
        weight,
        *,
        uwb_sigma_m: float = 0.10,
        stale_s: float = 0.2,
        velocity_tau_s: float = 0.1,
    ):
        self.wall, self.name, self.weight = wall, name, weight
        self.uwb_variance = uwb_sigma_m**2
        self.stale_s = stale_s
        self.velocity_tau_s = velocity_tau_s
        self.resets = 0
        self.uwb_rejected = 0
        self._lidar: tuple[float, float, float, float] | None = None  # t, D, variance, sigma
        self._uwb: tuple[float, Vec3] | None = None  # t, wall-frame position
        self._last: tuple[float, list[float]] | None = None
        self._velocity = [0.0, 0.0, 0.0]

    def on_wall(self, t: float, distance_m: float, variance_m2: float, sigma_m: float) -> None:
        self._lidar = (t, distance_m, variance_m2, sigma_m)
        self._track(t)

    def on_uwb(self, t: float, position_ned) -> bool:
        self._uwb = (t, _to_wall_frame(self.wall, position_ned))
        self._track(t)
        return True

    def on_accel(self, t: float, accel_ned) -> None:
        """The blend has no motion model: the acceleration is not used."""

    def _blend(self, t: float) -> tuple[list[float], list[float]] | None:
        q, var = [math.nan] * 3, [math.inf] * 3
        if self._uwb is not None and t - self._uwb[0] <= self.stale_s:
            q, var = list(self._uwb[1]), [self.uwb_variance] * 3
        if self._lidar is not None and t - self._lidar[0] <= self.stale_s:
            _, distance, lidar_var, sigma = self._lidar
            w = self.weight(sigma, distance)
            if math.isnan(q[0]) and w > 0:  # no UWB: the LIDAR alone
                w = 1.0
            if w > 0:
                lidar_q = self.wall.offset_m - distance
                q[0] = lidar_q if w == 1.0 else w * lidar_q + (1 - w) * q[0]
                var[0] = w * w * lidar_var + (0.0 if w == 1.0 else (1 - w) ** 2 * var[0])
        return None if math.isnan(q[0]) else (q, var)

    def _track(self, t: float) -> None:
        blended = self._blend(t)
        if blended is None:
            return
        if self._last is not None and t > self._last[0]:
            dt = t - self._last[0]
            alpha = dt / (self.velocity_tau_s + dt)
            self._velocity = [
                v + alpha * ((q - last) / dt - v)
                for v, q, last in zip(self._velocity, blended[0], self._last[1], strict=True)
            ]
        self._last = (t, blended[0])

    def wall_distance(self, t: float) -> tuple[float, float] | None:
        """The wall distance (m) and its variance (m^2) at t (s)."""
        blended = self._blend(t)
        return None if blended is None else (self.wall.offset_m - blended[0][0], blended[1][0])

    def along_wall(self, t: float) -> tuple[float, float] | None:
        """The along-wall coordinate (m, the UWB's) and its variance (m^2) at t (s)."""
        blended = self._blend(t)
        if blended is None or math.isnan(blended[0][1]):
            return None
        return blended[0][1], blended[1][1]

    def position(self, t: float) -> tuple[Vec3, float] | None:
        """fused(t)'s position (world NED, m) and wall distance (m) alone."""
        blended = self._blend(t)
        if blended is None:
            return None
        q = blended[0]
        return _vector_to_ned(self.wall, q), self.wall.offset_m - q[0]

    def fused(self, t: float) -> Fused | None:
        blended = self._blend(t)
        if blended is None:
            return None
        return _to_ned(self.wall, blended[0], self._velocity, blended[1])

    def state(self, t: float) -> FusedState | None:
        """fused(t) as arrays."""
        return _as_arrays(self.fused(t))


FUSIONS = ("kalman", "fuzzy", "lidar", "uwb")


def make_fusion(
    name: str, wall: WallPose, *, uwb_sigma_m: float, stale_s: float, **kalman_options
) -> KalmanFusion | BlendFusion:
    """A fusion by name (one of FUSIONS); kalman_options are KalmanFusion's other keywords,
    which the blends do not have."""
    if name == "kalman":
        return KalmanFusion(wall, uwb_sigma_m=uwb_sigma_m, **kalman_options)
    weights = {"fuzzy": fuzzy_weight, "lidar": lambda s, d: 1.0, "uwb": lambda s, d: 0.0}
    if name not in weights:
        raise ValueError(f"unknown fusion {name!r}, expected one of {', '.join(FUSIONS)}")
    return BlendFusion(wall, name, weights[name], uwb_sigma_m=uwb_sigma_m, stale_s=stale_s)
