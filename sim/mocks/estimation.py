"""The mock autopilot's state estimate: the Estimator (its EKF stand-in, per NED axis), the IMU's
bias and noise it predicts with, and what corrects it: external vision (VISION_POSITION_ESTIMATE,
ODOMETRY) and the height sensors (barometer, rangefinder).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

VISION_TIMEOUT_S = 0.5  # no vision for longer: the next one is a jump, not a correction
HEIGHT_SENSOR_PERIOD_S = 0.02  # barometer / rangefinder at 50 Hz
BARO_NOISE_M, RANGE_NOISE_M = 0.05, 0.02  # 1-sigma: a good baro indoors, a TFMini-class ranger
IMU_BIAS_MPS2 = 0.03  # residual accelerometer bias after calibration, 1 sigma per axis
IMU_NOISE_MPS2 = 0.1  # white accelerometer noise per 2 ms sample (~4.5 mm/s^2/sqrt(Hz))
IMU_SAMPLE_S = 0.002  # the sample IMU_NOISE_MPS2 is given for
VISION_ESTIMATORS = (
    mavlink.MAV_ESTIMATOR_TYPE_UNKNOWN,
    mavlink.MAV_ESTIMATOR_TYPE_VISION,
    mavlink.MAV_ESTIMATOR_TYPE_VIO,
    mavlink.MAV_ESTIMATOR_TYPE_MOCAP,
)
ODOMETRY_FRAMES = (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_FRD)
COV_DIAGONAL = (0, 6, 11)  # x, y, z variances in a 21-element upper-triangular covariance


@dataclass
class Estimator:
    """The mock's EKF stand-in: an alpha-beta filter per NED axis (world NED, m, m/s).

    Prediction integrates the acceleration it is given (the truth's plus an IMU's bias and
    noise).
    Horizontal position exists only while vision arrives; the vertical always has a source.
    """

    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vision_t: float = -math.inf
    vision_reset_counter: int = -1
    xy_valid: bool = False
    z_from_vision: bool = False

    def predict(self, accel_ned: np.ndarray, dt: float) -> None:
        self.velocity = self.velocity + accel_ned * dt
        self.position = self.position + self.velocity * dt

    def correct(self, axes: Sequence[int], measured: np.ndarray, alpha: float, dt: float) -> None:
        """Pull the given axes towards a measurement; dt is the time since the previous one."""
        # The IMU is good (small bias and noise), so the velocity needs only a light trim:
        # beta well below the critically damped alpha^2 / (2 - alpha) keeps noise out.
        beta = alpha * alpha / 8.0
        for i in axes:
            error = measured[i] - self.position[i]
            self.position[i] += alpha * error
            self.velocity[i] += beta * error / max(dt, 0.01)

    def fuse_vision(
        self,
        t: float,
        position_ned: np.ndarray,
        alpha: np.ndarray,
        reset_counter: int,
        ev_ctrl: int,
    ) -> None:
        """A vision position (world NED, m); alpha per axis from its covariance."""
        horizontal, vertical = bool(ev_ctrl & 1), bool(ev_ctrl & 2)
        fresh = t - self.vision_t > VISION_TIMEOUT_S or reset_counter != self.vision_reset_counter
        axes = [i for i, use in ((0, horizontal), (1, horizontal), (2, vertical)) if use]
        if fresh:  # first sample, after a timeout or a reset: jump to it
            self.position[axes] = position_ned[axes]
        else:
            for i in axes:
                self.correct([i], position_ned, float(alpha[i]), t - self.vision_t)
        self.vision_t, self.vision_reset_counter = t, reset_counter
        self.xy_valid = self.xy_valid or horizontal

    def expire(self, t: float, dead_reckoning_s: float) -> bool:
        """Drop the horizontal position dead_reckoning_s after the vision stopped; True if it
        just became invalid."""
        if self.xy_valid and t - self.vision_t > dead_reckoning_s:
            self.xy_valid = False
            return True
        return False

    def vision_fresh(self, t: float) -> bool:
        return t - self.vision_t <= VISION_TIMEOUT_S


class EstimationMixin:
    """MockPx4's estimator inputs: vision and height fused into ``estimator``, the IMU's
    error added to the acceleration it predicts with."""

    def _alpha(self, variances: Sequence[float]) -> np.ndarray:
        """Per-axis vision gain: lower for a larger reported variance (a loose weighting)."""
        r0 = float(self._param("EKF2_EVP_NOISE")) ** 2
        r = np.array([v if math.isfinite(v) and v > 0 else r0 for v in variances])
        return 0.3 * r0 / (r0 + r)

    def _on_vision_position_estimate(self, msg, now: float) -> None:
        cov = msg.covariance
        variances = [cov[i] for i in COV_DIAGONAL] if math.isfinite(cov[0]) else [math.nan] * 3
        self._fuse_vision(now, (msg.x, msg.y, msg.z), variances, msg.reset_counter)

    def _on_odometry(self, msg, now: float) -> None:
        if msg.frame_id not in ODOMETRY_FRAMES or msg.estimator_type not in VISION_ESTIMATORS:
            self.dropped["ODOMETRY frame or estimator type"] += 1
            return
        cov = msg.pose_covariance
        variances = [cov[i] for i in COV_DIAGONAL] if math.isfinite(cov[0]) else [math.nan] * 3
        self._fuse_vision(now, (msg.x, msg.y, msg.z), variances, msg.reset_counter)

    def _fuse_vision(self, now: float, xyz, variances, reset_counter: int) -> None:
        if not all(math.isfinite(v) for v in xyz):
            self.dropped["vision not finite"] += 1
            return
        ev_ctrl = int(self._param("EKF2_EV_CTRL"))
        if int(self._param("EKF2_HGT_REF")) != 3:
            ev_ctrl &= ~2  # vision height only when it is the height reference
        was_valid = self.estimator.xy_valid
        self.estimator.fuse_vision(
            now, np.array(xyz), self._alpha(variances), reset_counter, ev_ctrl
        )
        if self.estimator.xy_valid and not was_valid:
            self._statustext(now, "Vision position fused: local position valid")

    def _fuse_height(self, t: float) -> None:
        down = self.truth.position_ned[2]
        clearance = -down - self.rest_height_m
        self._range_m = max(0.0, clearance + self._rng.normal(0.0, RANGE_NOISE_M))
        vision_z = int(self._param("EKF2_HGT_REF")) == 3 and int(self._param("EKF2_EV_CTRL")) & 2
        if vision_z and self.estimator.vision_fresh(t):
            return  # vision carries the height
        if int(self._param("EKF2_HGT_REF")) == 2:
            measured = -(self._range_m + self.rest_height_m)
        else:
            measured = down + self._rng.normal(0.0, BARO_NOISE_M)
        if self._height_unset:  # the first sample initialises the height, as an EKF does
            self.estimator.position[2], self._height_unset = measured, False
        self.estimator.correct([2], np.array([0.0, 0.0, measured]), 0.05, HEIGHT_SENSOR_PERIOD_S)

    def _imu_error(self) -> np.ndarray:
        return self._imu_bias + self._rng.normal(0.0, IMU_NOISE_MPS2, 3)
