"""The shared geometry (sensors/geometry.py): the rotation, its angles, wrapping."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from sensors.geometry import rotation_from_rpy, rpy_from_rotation, wrap_angle

angles = st.floats(-3.0, 3.0)


@given(roll=st.floats(-1.5, 1.5), pitch=st.floats(-1.5, 1.5), yaw=angles)
def test_the_rotation_is_proper_and_its_angles_come_back(roll, pitch, yaw):
    r = rotation_from_rpy(roll, pitch, yaw)
    assert r @ r.T == pytest.approx(np.eye(3), abs=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
    assert rpy_from_rotation(r) == pytest.approx((roll, pitch, yaw), abs=1e-9)


def test_frd_to_ned_by_hand():
    # Facing east, level: forward is east, right is south, down is down.
    r = rotation_from_rpy(0.0, 0.0, math.pi / 2)
    assert r @ [1, 0, 0] == pytest.approx([0, 1, 0], abs=1e-12)
    assert r @ [0, 1, 0] == pytest.approx([-1, 0, 0], abs=1e-12)
    # Nose up 30 deg facing north: forward points up (negative down).
    r = rotation_from_rpy(0.0, math.radians(30), 0.0)
    assert r @ [1, 0, 0] == pytest.approx([math.cos(math.radians(30)), 0, -0.5], abs=1e-12)


@given(a=st.floats(-100.0, 100.0))
def test_a_wrapped_angle_is_in_range_and_the_same_direction(a):
    w = wrap_angle(a)
    assert -math.pi <= w < math.pi
    assert (math.cos(w), math.sin(w)) == pytest.approx((math.cos(a), math.sin(a)), abs=1e-9)


def test_wrap_works_on_arrays_as_on_numbers():
    a = np.array([0.0, 3.5, -3.5, 7.0])
    assert wrap_angle(a) == pytest.approx([wrap_angle(float(x)) for x in a])
