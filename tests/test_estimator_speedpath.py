"""The float fast paths equal straightforward NumPy reference computations of the same fits.

wallfit solves the normal equations in closed form and takes the spread test from the scatter's
invariants; the references below are the textbook versions (np.linalg.lstsq, eigvalsh on the
across-beam scatter, explicit rotation matrices). Both are exact algebra, so they agree to
rounding: 1e-9 is far above it (conditioning ~1e4 here) and far below any sensor effect.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from companion.config import load_config
from sensors import wallfit
from sensors.estimator import Estimator, EstimatorSettings, run_rows
from sensors.fusion import BlendFusion, KalmanFusion, WallPose, fuzzy_weight
from sim import estimator_data

CONFIG = load_config()
TOL = 1e-9


def reference_fit(points: np.ndarray, beams: np.ndarray, across_dims: int):
    """Eqs. 9-11 by least squares on A x = 1, and the across-beam spread (RMS^2) the fit
    needs: the smallest non-trivial eigenvalue of the scatter with the mean beam removed."""
    beam = beams.sum(axis=0) / np.linalg.norm(beams.sum(axis=0))
    centred = points - points.mean(axis=0)
    across = centred - np.outer(centred @ beam, beam)
    spread = np.linalg.eigvalsh(across.T @ across / len(points))[len(beam) - across_dims]
    x = np.linalg.lstsq(points, np.ones(len(points)), rcond=None)[0]
    norm = np.linalg.norm(x)
    residual = np.linalg.norm(points @ x - 1.0) / norm
    return spread, x / norm, 1.0 / norm, residual


def layout(seed: int, m: int):
    """Sensors within 0.3 m of the body origin, beams within ~25 deg of +x (body FRD)."""
    rng = np.random.default_rng(seed)
    positions = rng.uniform(-0.3, 0.3, (m, 3))
    directions = np.array([1.0, 0.0, 0.0]) + rng.uniform(-0.45, 0.45, (m, 3)) * [0, 1, 1]
    return rng, positions, directions / np.linalg.norm(directions, axis=1)[:, None]


def noisy_ranges(rng, normal, distance, positions, directions, invalid: int):
    d = (distance - positions @ normal) / (directions @ normal) + rng.normal(
        0, 0.03, len(positions)
    )
    d[rng.choice(len(d), invalid, replace=False)] = rng.choice([math.nan, math.inf, -1.0, 0.0])
    return d


@settings(max_examples=200, deadline=None)
@given(
    normal=st.tuples(st.floats(0.6, 1.0), st.floats(-0.5, 0.5), st.floats(-0.4, 0.4)),
    distance=st.floats(0.5, 8.0),
    m=st.integers(3, 7),
    invalid=st.integers(0, 2),
    seed=st.integers(0, 2**32 - 1),
)
def test_free_fit_equals_least_squares(normal, distance, m, invalid, seed):
    rng, positions, directions = layout(seed, m)
    n = np.array(normal) / np.linalg.norm(normal)
    d = noisy_ranges(rng, n, distance, positions, directions, invalid)
    fit = wallfit.fit_plane_lsq(positions, directions, d)
    used = np.isfinite(d) & (d > 0)
    if used.sum() < 3:
        assert fit is None
        return
    points = positions[used] + d[used, None] * directions[used]
    spread, ref_n, ref_d, ref_sigma = reference_fit(points, directions[used], 2)
    assume(abs(spread - wallfit.MIN_SPREAD_M**2) > 1e-9)  # not on the refusal boundary
    if spread < wallfit.MIN_SPREAD_M**2:
        assert fit is None
        return
    assert fit.used == tuple(used)
    assert fit.normal == pytest.approx(ref_n, abs=TOL)
    assert fit.distance_m == pytest.approx(ref_d, abs=TOL)
    if used.sum() > 3:
        assert fit.sigma_m == pytest.approx(ref_sigma, abs=TOL)
    else:
        assert math.isnan(fit.sigma_m)


@settings(max_examples=200, deadline=None)
@given(
    yaw=st.floats(-0.6, 0.6),
    roll=st.floats(-0.3, 0.3),
    pitch=st.floats(-0.3, 0.3),
    distance=st.floats(0.5, 8.0),
    m=st.integers(2, 6),
    invalid=st.integers(0, 2),
    seed=st.integers(0, 2**32 - 1),
)
def test_levelled_fit_equals_least_squares_in_the_rotated_frame(
    yaw, roll, pitch, distance, m, invalid, seed
):
    rng, positions, directions = layout(seed, m)
    rotation = reference_levelling(roll, pitch)
    n = rotation.T @ [math.cos(yaw), math.sin(yaw), 0.0]  # a vertical wall, in body FRD
    d = noisy_ranges(rng, n, distance, positions, directions, invalid)
    fit = wallfit.fit_plane_levelled(positions, directions, d, roll, pitch)
    used = np.isfinite(d) & (d > 0)
    if used.sum() < 2:
        assert fit is None
        return
    points = (positions[used] + d[used, None] * directions[used]) @ rotation.T
    beams = directions[used] @ rotation.T
    spread, ref_n, ref_d, ref_sigma = reference_fit(points[:, :2], beams[:, :2], 1)
    assume(abs(spread - wallfit.MIN_SPREAD_M**2) > 1e-9)
    if spread < wallfit.MIN_SPREAD_M**2:
        assert fit is None
        return
    assert fit.used == tuple(used)
    assert fit.normal == pytest.approx(rotation.T @ [*ref_n, 0.0], abs=TOL)
    assert fit.distance_m == pytest.approx(ref_d, abs=TOL)
    assert wallfit.relative_yaw(fit.normal, roll, pitch) == pytest.approx(
        math.atan2(ref_n[1], ref_n[0]), abs=TOL
    )
    if used.sum() > 2:
        assert fit.sigma_m == pytest.approx(ref_sigma, abs=TOL)
    else:
        assert math.isnan(fit.sigma_m)


def reference_levelling(roll: float, pitch: float) -> np.ndarray:
    """v_levelled = R_y(pitch) R_x(roll) v_body, written out as matrices."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    pitch_matrix = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    roll_matrix = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return pitch_matrix @ roll_matrix


@given(roll=st.floats(-1, 1), pitch=st.floats(-1, 1), v=st.tuples(*[st.floats(-5, 5)] * 3))
def test_levelled_frame_rotations(roll, pitch, v):
    rotation = reference_levelling(roll, pitch)
    mounts = wallfit.Mounts.of([v], [[1.0, 0.0, 0.0]])
    frame = mounts.levelled(roll, pitch)
    assert wallfit.levelling_rotation(roll, pitch) == pytest.approx(rotation, abs=1e-15)
    assert frame.to_levelled(v) == pytest.approx(rotation @ v, abs=TOL)
    assert frame.to_body(v) == pytest.approx(rotation.T @ v, abs=TOL)
    x, y = (rotation @ v)[:2]
    assert frame.horizontal[0][:2] == pytest.approx((x, y), abs=TOL)
    assert frame.horizontal[0][2:] == pytest.approx(rotation[:2, 0], abs=TOL)


@given(
    ranges=st.lists(st.floats(-1.0, 8.0) | st.just(math.nan), min_size=4, max_size=4),
    yaw=st.floats(-0.6, 0.6),
)
def test_fit_with_normal_is_the_mean_offset(ranges, yaw):
    positions = np.array([[0, 0.2, 0], [0, -0.2, 0], [0, 0.2, -0.15], [0, -0.2, -0.15]])
    directions = np.tile([1.0, 0.0, 0.0], (4, 1))
    normal = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    d = np.array(ranges)
    fit = wallfit.fit_plane_with_normal(positions, directions, d, normal)
    used = np.isfinite(d) & (d > 0)
    if not used.any():
        assert fit is None
        return
    offsets = wallfit.beam_points(positions, directions, d)[used] @ normal
    assert fit.used == tuple(used)
    assert fit.distance_m == pytest.approx(offsets.mean(), abs=TOL)
    if used.sum() > 1:
        assert fit.sigma_m == pytest.approx(np.linalg.norm(offsets - offsets.mean()), abs=TOL)


def test_fusion_queries_agree_with_the_full_state():
    # position() and wall_distance() are the replay's and the gate's shortcuts into state().
    wall = WallPose((math.sqrt(0.5), math.sqrt(0.5), 0.0), 1.0)  # a wall facing north-east
    rng = np.random.default_rng(3)
    for fusion in (KalmanFusion(wall), BlendFusion(wall, "fuzzy", fuzzy_weight)):
        for k in range(60):
            t = k / 100
            fusion.on_wall(t, 2.0 + rng.normal(0, 0.01), 1e-4, 0.02)
            if k % 4 == 1:
                fusion.on_uwb(t, np.array([-0.7, -0.8, -1.5]) + rng.normal(0, 0.1, 3))
            query = t + 0.004
            state = fusion.state(query)
            position, distance = fusion.position(query)
            assert position == pytest.approx(state.position_ned, abs=1e-12, nan_ok=True)
            assert distance == pytest.approx(state.wall_distance_m, abs=1e-12)
            assert fusion.wall_distance(query) == pytest.approx(
                (state.wall_distance_m, state.wall_distance_var_m2), abs=1e-12
            )


@pytest.mark.parametrize("fusion", ["kalman", "fuzzy"])
def test_replay_rows_are_the_estimates(fusion):
    # run_rows outputs replay_row(t), a shortcut; it must be estimate(t), field for field, at
    # every row. The second estimator is fed the same rows one at a time.
    recording = estimator_data.faults(CONFIG, seed=31)
    rows = recording.replay(Estimator(CONFIG, EstimatorSettings(fusion=fusion)))
    stepped = Estimator(CONFIG, EstimatorSettings(fusion=fusion))
    present = np.repeat(recording.has_lidar[:, None], 4, axis=1)
    for k, row in enumerate(rows):
        one = slice(k, k + 1)
        arrays = (recording.lidar_m, present, recording.uwb_ned, recording.attitude)
        run_rows(stepped, recording.t[one], *(a[one] for a in arrays))
        e = stepped.estimate(row[0])
        expected = (e.t, e.wall_distance_m, e.wall_yaw_rad, e.sigma_m, *e.position_ned, e.healthy)
        np.testing.assert_allclose(row, np.array(expected, float), rtol=0, atol=1e-12)
