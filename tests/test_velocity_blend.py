"""The rates the MPC acts on: the autopilot's velocity, its slow bias removed by the NWPS's,
with one time constant per wall axis (companion/core.py VelocityBlend)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.config import load_config
from companion.core import CompanionCore, VelocityBlend


def test_each_wall_axis_takes_out_a_bias_step_at_its_own_time_constant():
    blend = VelocityBlend((0.5, 2.0, 2.0))  # normal, right, down
    truth = np.array([0.1, -0.3, 0.0])
    blend.update(0.0, truth, truth)  # no bias yet
    bias = np.array([0.2, 0.2, 0.2])  # the autopilot's EKF velocity drifts off at once
    dt = 0.02
    for k in range(1, 26):  # 0.5 s at 50 Hz
        v = blend.update(k * dt, truth, truth + bias)
    left = (v - truth) / bias  # the share of the bias still in the output
    assert left[0] == pytest.approx((1 - dt / 0.5) ** 25, rel=1e-9)  # ~ e^-1
    assert left[1] == left[2] == pytest.approx((1 - dt / 2.0) ** 25, rel=1e-9)  # ~ e^-0.25
    assert math.exp(-1.0) == pytest.approx(left[0], abs=0.01)


def test_the_core_blends_with_the_configured_time_constants():
    settings = load_config().mpc
    core = CompanionCore(load_config())
    normal, along = settings.rate_blend_normal_s, settings.rate_blend_along_s
    assert normal < along  # the LIDARs' rate is the better one along the wall normal
    assert core.velocity.tau.tolist() == [normal, along, along]


def test_without_the_autopilots_velocity_the_nwps_one_is_used_as_it_is():
    blend = VelocityBlend((0.5, 2.0, 2.0))
    nwps = np.array([0.4, 0.0, -0.1])
    assert blend.update(0.0, nwps, None).tolist() == nwps.tolist()
