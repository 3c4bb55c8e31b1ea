"""The wall-plane fits against hand-worked geometry, the paper's closed form, and noise bounds."""

from __future__ import annotations

import math
from functools import partial

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from sensors.wallfit import (
    MIN_SPREAD_M,
    beam_points,
    faces_beams,
    fit_plane_closed_form,
    fit_plane_levelled,
    fit_plane_lsq,
    fit_plane_with_normal,
    is_consistent,
    levelling_rotation,
    reject_one,
    relative_yaw,
    tool_distances,
)

U, V = 0.20, 0.15  # the paper's rectangle (Fig. 1)
POSITIONS = np.array([[0, U, 0], [0, -U, 0], [0, U, -V], [0, -U, -V]], float)
FORWARD = np.tile([1.0, 0.0, 0.0], (4, 1))


def body_normal(yaw: float, roll: float = 0.0, pitch: float = 0.0) -> np.ndarray:
    """Normal (body FRD) of a vertical wall whose levelled normal is at relative yaw."""
    levelled = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    return levelling_rotation(roll, pitch).T @ levelled


def ranges_to(normal: np.ndarray, distance: float, positions=POSITIONS, directions=FORWARD):
    """Exact beam ranges to the plane n . p = D: d_i = (D - n . s_i) / (n . a_i)."""
    return (distance - positions @ normal) / (directions @ normal)


def test_wall_at_2_m_yawed_10_deg_hand_worked():
    # Normal to the vehicle's right by 10 deg: the right sensors (y = +u) are nearer the wall.
    yaw = math.radians(10)
    right = (2.0 - U * math.sin(yaw)) / math.cos(yaw)
    left = (2.0 + U * math.sin(yaw)) / math.cos(yaw)
    d = np.array([right, left, right, left])
    for fit in (
        fit_plane_lsq(POSITIONS, FORWARD, d),
        fit_plane_levelled(POSITIONS, FORWARD, d, 0, 0),
    ):
        assert fit.distance_m == pytest.approx(2.0, abs=1e-12)
        assert fit.normal == pytest.approx([math.cos(yaw), math.sin(yaw), 0.0], abs=1e-12)
        assert fit.sigma_m == pytest.approx(0.0, abs=1e-12)
        assert relative_yaw(fit.normal, 0, 0) == pytest.approx(yaw, abs=1e-12)


def test_yaw_sign_vehicle_turned_right_must_turn_left():
    # Wall north = 0 (normal heading 0 in NED); vehicle heading +15 deg (turned right, FRD/NED).
    # World->body rotation by -heading: the normal appears to the vehicle's left.
    heading = math.radians(15)
    normal = np.array([math.cos(-heading), math.sin(-heading), 0.0])
    fit = fit_plane_levelled(POSITIONS, FORWARD, ranges_to(normal, 1.5), 0, 0)
    assert relative_yaw(fit.normal, 0, 0) == pytest.approx(-heading, abs=1e-12)


def test_closed_form_equals_general_fit():
    rng = np.random.default_rng(1)
    for _ in range(50):
        d = rng.uniform(0.3, 6.0) + rng.normal(0, 0.05, 4)
        general = fit_plane_lsq(POSITIONS, FORWARD, d)
        closed = fit_plane_closed_form(*d, U, V)
        assert closed.normal == pytest.approx(general.normal, abs=1e-9)
        assert closed.distance_m == pytest.approx(general.distance_m, abs=1e-9)
        assert closed.sigma_m == pytest.approx(general.sigma_m, abs=1e-9)


def test_three_valid_sensors_estimate_without_sigma():
    d = ranges_to(body_normal(0.1), 2.0)
    d[2] = math.nan
    fit = fit_plane_lsq(POSITIONS, FORWARD, d)
    assert fit.distance_m == pytest.approx(2.0, abs=1e-12)
    assert math.isnan(fit.sigma_m)
    assert fit.used == (True, True, False, True)
    d[3] = -1.0  # negative ranges are invalid too
    assert fit_plane_lsq(POSITIONS, FORWARD, d) is None


def test_levelled_fit_with_roll_and_pitch():
    roll, pitch, yaw = math.radians(4), math.radians(-6), math.radians(-12)
    normal = body_normal(yaw, roll, pitch)
    d = ranges_to(normal, 2.5)
    fit = fit_plane_levelled(POSITIONS, FORWARD, d, roll, pitch)
    assert fit.distance_m == pytest.approx(2.5, abs=1e-12)
    assert fit.normal == pytest.approx(normal, abs=1e-12)
    assert relative_yaw(fit.normal, roll, pitch) == pytest.approx(yaw, abs=1e-12)
    # Ignoring the attitude reads a tilted wall: the levelled fit depends on it.
    assert fit_plane_levelled(POSITIONS, FORWARD, d, 0, 0).distance_m != pytest.approx(2.5)


def test_levelled_fit_rejects_stacked_sensors():
    # s1 and s3 are one above the other: no sideways baseline, yaw undefined, even when
    # their ranges differ (that is noise along the beams, not a baseline).
    d = np.array([2.0, math.nan, 2.0, math.nan])
    assert fit_plane_levelled(POSITIONS, FORWARD, d, 0.01, 0.01) is None
    assert fit_plane_levelled(POSITIONS, FORWARD, d + [0.1, 0, 0, 0], 0.01, 0.01) is None
    with_normal = fit_plane_with_normal(POSITIONS, FORWARD, d, body_normal(0.0))
    assert with_normal.distance_m == pytest.approx(2.0)


def test_tool_distances():
    yaw = math.radians(10)
    fit = fit_plane_levelled(POSITIONS, FORWARD, ranges_to(body_normal(yaw), 2.0), 0, 0)
    along_normal, along_tool = tool_distances(fit, np.array([0.8, 0, 0]), np.array([1.0, 0, 0]))
    assert along_normal == pytest.approx(2.0 - 0.8 * math.cos(yaw))
    assert along_tool == pytest.approx((2.0 - 0.8 * math.cos(yaw)) / math.cos(yaw))


def test_free_fit_under_reads_at_range_levelled_does_not():
    # Noise sigma = 2 cm (TFMini +/-6 cm as 3 sigma). The free fit's tilt has variance
    # s^2/v^2 + s^2/(4u^2) = 0.0203 rad^2, so D = d cos(tilt) is low by ~ d * 0.0203 / 2 = 3 cm
    # at 3 m; the levelled fit keeps only the yaw term, s^2/(4u^2) -> 0.4 cm.
    rng = np.random.default_rng(7)
    d = 3.0 + rng.normal(0, 0.02, (4000, 4))
    free = np.mean([fit_plane_lsq(POSITIONS, FORWARD, r).distance_m for r in d]) - 3.0
    levelled = (
        np.mean([fit_plane_levelled(POSITIONS, FORWARD, r, 0, 0).distance_m for r in d]) - 3.0
    )
    assert free < -0.02
    assert -0.008 < levelled < 0.0


def test_reject_one_opening_needs_the_prediction_to_break_the_tie():
    truth = ranges_to(body_normal(0.05), 2.0)
    d = truth.copy()
    d[1] += 3.0  # s2 looks through an opening
    levelled = partial(fit_plane_levelled, POSITIONS, FORWARD, roll_rad=0.0, pitch_rad=0.0)
    # Without s2 or without s4 the left column has one point: both fits are consistent.
    consistent = partial(is_consistent, sigma_range_m=0.02)
    assert reject_one(levelled, d, consistent) is None
    fit = reject_one(levelled, d, consistent, predicted_m=truth)
    assert fit.used == (True, False, True, True)
    assert fit.distance_m == pytest.approx(2.0, abs=1e-9)


def test_a_wall_the_beams_could_not_see_is_refused():
    # s2 through an opening reads 3 m long: with s4 dead the levelled fit through s1, s2, s3
    # is exact but yawed ~82 deg, where no beam would get a return.
    d = np.array([2.0, 5.0, 2.0, math.nan])
    fit = fit_plane_levelled(POSITIONS, FORWARD, d, 0, 0)
    assert not faces_beams(fit, FORWARD, math.radians(60))
    good = fit_plane_levelled(POSITIONS, FORWARD, ranges_to(body_normal(0.5), 2.0), 0, 0)
    assert faces_beams(good, FORWARD, math.radians(60))


def test_reject_one_unique_with_five_sensors():
    positions = np.vstack([POSITIONS, [0.0, 0.0, -0.3]])
    forward = np.tile([1.0, 0.0, 0.0], (5, 1))
    normal = np.array([math.cos(0.2), math.sin(0.2), 0.0])
    d = ranges_to(normal, 1.2, positions, forward)
    d[0] += 1.0  # a beam through an opening
    consistent = partial(is_consistent, sigma_range_m=0.02)
    fit = reject_one(partial(fit_plane_lsq, positions, forward), d, consistent)
    assert fit.used == (False, True, True, True, True)
    assert fit.distance_m == pytest.approx(1.2, abs=1e-9)


@settings(max_examples=150, deadline=None)
@given(
    yaw=st.floats(-0.5, 0.5),
    roll=st.floats(-0.15, 0.15),
    pitch=st.floats(-0.15, 0.15),
    distance=st.floats(0.5, 8.0),
    noise=st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4),
)
def test_levelled_fit_recovers_a_vertical_wall_within_noise(yaw, roll, pitch, distance, noise):
    # Ranges off by at most delta move each sensor column's point by <= delta, so the yaw by
    # <= 2 delta / (2u) and D by <= delta (at the origin, midway) plus the yaw error times the
    # lever d tan(yaw) of the yawed beams. 20 % margin for the attitude's small asymmetry.
    delta = 0.002
    normal = body_normal(yaw, roll, pitch)
    d = ranges_to(normal, distance) + delta * np.array(noise)
    fit = fit_plane_levelled(POSITIONS, FORWARD, d, roll, pitch)
    yaw_bound = delta / U
    assert abs(fit.distance_m - distance) <= 1.2 * (
        delta + distance * abs(math.tan(yaw)) * yaw_bound
    )
    assert abs(relative_yaw(fit.normal, roll, pitch) - yaw) <= 1.2 * yaw_bound


@settings(max_examples=150, deadline=None)
@given(
    normal=st.tuples(st.floats(0.5, 1.0), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)),
    distance=st.floats(1.0, 10.0),
    m=st.integers(3, 8),
    seed=st.integers(0, 2**32 - 1),
)
def test_free_fit_recovers_any_plane_from_any_geometry(normal, distance, m, seed):
    # Noise-free ranges from random sensor layouts (beams within 25 deg of +x, the wall >= 1 m
    # away so every range is positive) define the plane exactly; the fit must give it back to
    # rounding. Layouts whose hit points spread less than twice MIN_SPREAD_M across the beams
    # are the degenerate ones the fit refuses, so they are not drawn.
    rng = np.random.default_rng(seed)
    n = np.array(normal) / np.linalg.norm(normal)
    positions = rng.uniform(-0.3, 0.3, (m, 3))
    directions = np.array([1.0, 0.0, 0.0]) + rng.uniform(-0.45, 0.45, (m, 3)) * [0, 1, 1]
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    points = beam_points(positions, directions, ranges_to(n, distance, positions, directions))
    beam = directions.mean(axis=0) / np.linalg.norm(directions.mean(axis=0))
    centred = points - points.mean(axis=0)
    across = centred - np.outer(centred @ beam, beam)
    assume(np.linalg.svd(across, compute_uv=False)[1] / math.sqrt(m) >= 2 * MIN_SPREAD_M)
    fit = fit_plane_lsq(positions, directions, ranges_to(n, distance, positions, directions))
    assert fit.distance_m == pytest.approx(distance, abs=1e-9)
    assert fit.normal == pytest.approx(n, abs=1e-9)
