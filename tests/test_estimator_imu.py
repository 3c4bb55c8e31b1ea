"""The autopilot's accelerometer into the estimator: the rotation to world NED, hand-worked."""

from __future__ import annotations

import math

import pytest

from companion.config import load_config
from sensors.estimator import Estimator, body_to_ned
from sensors.geometry import GRAVITY_MPS2
from sensors.readings import AccelSample, AttitudeSample

G = GRAVITY_MPS2


def test_at_rest_level_the_acceleration_is_zero():
    assert body_to_ned((0.0, 0.0, -G), 0.0, 0.0, 1.0) == pytest.approx((0.0, 0.0, 0.0))


@pytest.mark.parametrize(
    ("roll", "pitch", "yaw", "expected"),
    [
        # rolled 30 deg right, the thrust holding the height: right (east) at g tan 30
        (math.radians(30), 0.0, 0.0, (0.0, G * math.tan(math.radians(30)), 0.0)),
        # the same facing east: right is south
        (math.radians(30), 0.0, math.pi / 2, (-G * math.tan(math.radians(30)), 0.0, 0.0)),
        # nose down 10 deg facing north: forward (north) at g tan 10
        (0.0, math.radians(-10), 0.0, (G * math.tan(math.radians(10)), 0.0, 0.0)),
    ],
)
def test_a_tilted_thrust_that_holds_the_height_accelerates_sideways(roll, pitch, yaw, expected):
    thrust = G / (math.cos(roll) * math.cos(pitch))  # its vertical part carries the weight
    assert body_to_ned((0.0, 0.0, -thrust), roll, pitch, yaw) == pytest.approx(expected, abs=1e-9)


def test_level_thrusters_accelerate_along_the_body_axes_turned_to_the_heading():
    # Facing east, level: 1 m/s^2 forward (body x) is east, 1 m/s^2 right (body y) is south.
    a = body_to_ned((1.0, 1.0, -G), 0.0, 0.0, math.pi / 2)
    assert a == pytest.approx((-1.0, 1.0, 0.0), abs=1e-9)


def test_the_estimator_uses_the_accelerometer_only_once_it_knows_the_attitude():
    estimator = Estimator(load_config())
    estimator.on_accel(AccelSample(0.0, (0.0, 1.0, -G)))
    assert estimator.fusion._accel_t == -math.inf  # no attitude: nothing to rotate by
    estimator.on_attitude(AttitudeSample(0.1, 0.0, 0.0, 0.0))
    estimator.on_accel(AccelSample(0.1, (0.0, 1.0, -G)))
    assert estimator.fusion._accel_t == 0.1
    # the default wall is north = 0: its frame is (north, east, down)
    assert estimator.fusion._accel == pytest.approx((0.0, 1.0, 0.0))
