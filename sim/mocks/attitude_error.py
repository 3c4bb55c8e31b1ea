"""The attitude-estimate error of the mock's EKF (estimate - truth, rad): its parameters, the real
PX4 SIH's as measured, and the smooth random process that draws it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AttitudeErrorParams:
    """The EKF's attitude error (estimate - truth) per axis roll, pitch, yaw: mean_rad plus a
    first-order Gauss-Markov process of standard deviation sigma_rad, correlation time tau_s."""

    mean_rad: tuple[float, float, float]
    sigma_rad: tuple[float, float, float]
    tau_s: tuple[float, float, float]


# Measured on the real PX4 v1.16 SIH in offboard attitude steps of up to 8 deg (bench/
# px4_attitude_steps.py, docs/px4_sih.md; two flights): ATTITUDE - HIL_STATE_QUATERNION over
# 30 s had a std of 0.9-1.0 deg in roll, 0.55 in pitch (each wandering over seconds), and in
# yaw a mean of +7 to +8 deg (std 2, max 11-12). PX4 holds a setpoint on its estimate, so the
# true attitude is off by this error: the yaw by 8 deg, as the hold flight drifted.
PX4_SIH_ATTITUDE_ERROR = AttitudeErrorParams(
    mean_rad=(0.0, 0.0, math.radians(7.5)),
    sigma_rad=(math.radians(0.9), math.radians(0.55), math.radians(2.0)),
    tau_s=(3.0, 3.0, 10.0),
)
NO_ATTITUDE_ERROR = AttitudeErrorParams((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 1.0, 1.0))


class AttitudeError:
    """The current attitude-estimate error (rad, roll, pitch, yaw), from its own generator.

    The wander is smooth, as an EKF's error is (it comes from slowly estimated biases, not
    from white noise): a Gauss-Markov process of correlation time tau filtered once more by
    a first-order lag of the same tau, scaled so that its standard deviation is sigma (the
    cascade halves the variance). It starts at a draw from its stationary distribution."""

    def __init__(self, p: AttitudeErrorParams, rng: np.random.Generator):
        self.mean, self.sigma = np.array(p.mean_rad), np.array(p.sigma_rad)
        self.tau, self.rng = np.array(p.tau_s), rng
        self._drive = math.sqrt(2.0) * self.sigma * rng.standard_normal(3)
        self._wander = self._drive.copy()
        self.value = self.mean + self._wander

    def step(self, dt: float) -> None:
        if not self.sigma.any():
            return
        decay = np.exp(-dt / self.tau)
        noise = math.sqrt(2.0) * self.sigma * np.sqrt(1.0 - decay**2)
        self._drive = decay * self._drive + noise * self.rng.standard_normal(3)
        self._wander = decay * self._wander + (1.0 - decay) * self._drive
        self.value = self.mean + self._wander
