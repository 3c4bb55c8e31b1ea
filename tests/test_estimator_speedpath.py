"""The float fast paths equal straightforward NumPy reference computations of the same fits,
and the batch replay equals the online calls.

wallfit solves the normal equations in closed form and takes the spread test from the scatter's
invariants; the references below are the textbook versions (np.linalg.lstsq, eigvalsh on the
across-beam scatter, explicit rotation matrices). Both are exact algebra, so they agree to
rounding: 1e-9 is far above it (conditioning ~1e4 here) and far below any sensor effect. The
batch replay (sensors.estimator_batch.run_rows) computes the levelled frames and fits of many rows
at once on NumPy columns, by the functions the online path calls on one cycle's floats: the
same arithmetic, so the two agree to rounding as well.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from companion.config import load_config
from sensors import estimator_batch, wallfit
from sensors.estimator import Estimator, EstimatorSettings
from sensors.estimator_batch import run_rows
from sensors.fusion import BlendFusion, KalmanFusion, WallPose, fuzzy_weight
from sensors.readings import AttitudeSample, LidarSample, UwbFix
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
        expected = (
            e.t, e.wall_distance_m, e.wall_yaw_rad, e.sigma_m, *e.position_ned, e.healthy,
            e.wall_valid,
        )  # fmt: skip
        np.testing.assert_allclose(row, np.array(expected, float), rtol=0, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(m=st.integers(2, 6), n=st.integers(1, 12), seed=st.integers(0, 2**32 - 1))
def test_fits_on_columns_equal_the_fits_of_one_cycle(m, n, seed):
    # The batch replay fits n cycles at once (xp=np); the online path fits one (floats).
    rng, positions, directions = layout(seed, m)
    mounts = wallfit.Mounts.of(positions, directions)
    roll, pitch = rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n)
    yaw, distance = rng.uniform(-0.5, 0.5, n), rng.uniform(0.5, 6.0, n)
    ranges = np.empty((n, m))
    for k in range(n):
        normal = reference_levelling(roll[k], pitch[k]).T @ [np.cos(yaw[k]), np.sin(yaw[k]), 0]
        ranges[k] = noisy_ranges(rng, normal, distance[k], positions, directions, k % 3)
    columns = mounts.levelled(roll, pitch, np)
    fits = wallfit.fit_lines(columns.horizontal, list(ranges.T), np)
    for k in range(n):
        frame = mounts.levelled(float(roll[k]), float(pitch[k]))
        np.testing.assert_allclose(
            [[c[k] for c in h] for h in columns.horizontal], frame.horizontal, atol=TOL
        )
        one = wallfit.fit_line(frame.horizontal, ranges[k].tolist())
        assert bool(fits.ok[k]) == (one is not None)
        assert tuple(bool(u[k]) for u in fits.used) == tuple(
            np.isfinite(ranges[k]) & (ranges[k] > 0)
        )
        if one is not None:
            row = (fits.nx[k], fits.ny[k], fits.distance_m[k], fits.sigma_m[k], fits.facing[k])
            expected = (*one.normal, one.distance_m, one.sigma_m, one.facing)
            np.testing.assert_allclose(row, expected, rtol=0, atol=TOL)
            assert one.used == tuple(bool(u[k]) for u in fits.used)


def irregular_log(seed: int):
    """The faults recording made untidy: rows missing some LIDAR samples (cycles that span
    rows), invalid samples of every kind, and a 0.5 s LIDAR gap (stale sensors)."""
    recording = estimator_data.faults(CONFIG, seed=seed)
    rng = np.random.default_rng(seed)
    lidar_m = recording.lidar_m.copy()
    present = np.repeat(recording.has_lidar[:, None], 4, axis=1)
    partial = recording.has_lidar & (rng.random(len(recording.t)) < 0.05)
    present[partial] = rng.random((int(partial.sum()), 4)) < 0.6
    invalid = present & (rng.random(lidar_m.shape) < 0.02)
    lidar_m[invalid] = rng.choice([np.inf, -1.0, 0.0, np.nan], int(invalid.sum()))
    gap = (recording.t > 2.0) & (recording.t < 2.5)
    present[gap] = False
    lidar_m[~present] = np.nan
    return recording.t, lidar_m, present, recording.uwb_ned, recording.attitude


def online_rows(estimator: Estimator, t, lidar_m, present, uwb_ned, attitude) -> np.ndarray:
    """What the companion does, row by row: the sample objects in, estimate(t) out."""
    out = []
    for k, tk in enumerate(t.tolist()):
        if not np.isnan(attitude[k]).any():
            estimator.on_attitude(AttitudeSample(tk, *attitude[k].tolist()))
        if not np.isnan(uwb_ned[k]).any():
            estimator.on_uwb(UwbFix(tk, tuple(uwb_ned[k].tolist())))
        for i in np.flatnonzero(present[k]).tolist():
            r = float(lidar_m[k, i])
            valid = 0 < r < math.inf
            sample = (
                LidarSample(tk, i, r, 100, True) if valid else LidarSample.invalid(tk, i, 0, "weak")
            )
            estimator.on_lidar(sample)
        e = estimator.estimate(tk)
        out.append(
            (tk, e.wall_distance_m, e.wall_yaw_rad, e.sigma_m, *e.position_ned, e.healthy)
            + (e.wall_valid,)
        )
    return np.array(out, float)


@pytest.mark.parametrize(
    "settings_",
    [EstimatorSettings(), EstimatorSettings(fit="free"), EstimatorSettings(fusion="fuzzy")],
)
def test_batch_replay_equals_the_online_calls_row_by_row(settings_, monkeypatch):
    monkeypatch.setattr(estimator_batch, "_CHUNK_ROWS", 97)  # many chunk boundaries
    log = irregular_log(seed=41)
    batch_estimator, online_estimator = Estimator(CONFIG, settings_), Estimator(CONFIG, settings_)
    batch = run_rows(batch_estimator, *log)
    online = online_rows(online_estimator, *log)
    np.testing.assert_allclose(batch, online, rtol=0, atol=TOL)
    assert batch_estimator.counts == online_estimator.counts
    assert batch_estimator.counts["lidar_gated"] > 0 and batch_estimator.counts["lidar_invalid"] > 0
    walls = [e.wall_estimate for e in (batch_estimator, online_estimator)]
    assert walls[0].used == walls[1].used and walls[0].valid == walls[1].valid
    numbers = [(w.t, w.distance_m, w.yaw_rad, *w.normal_body, w.sigma_m) for w in walls]
    np.testing.assert_allclose(*numbers, rtol=0, atol=TOL)


def fed(settings_: EstimatorSettings, lidar_t: float, uwb_t: float, attitude_t: float):
    """An estimator given one LIDAR cycle (a wall 2 m ahead), one UWB fix and one attitude
    sample at those times, in time order."""
    estimator = Estimator(CONFIG, settings_)
    for t, source in sorted([(lidar_t, "lidar"), (uwb_t, "uwb"), (attitude_t, "attitude")]):
        if source == "lidar":
            for i in range(4):
                estimator.on_lidar(LidarSample(t, i, 2.0, 100, True))
        elif source == "uwb":
            estimator.on_uwb(UwbFix(t, (-2.0, 0.0, -1.5)))
        else:
            estimator.on_attitude(AttitudeSample(t, 0.0, 0.0, 0.0))
    return estimator


@pytest.mark.parametrize("fit", ["levelled", "free"])
@pytest.mark.parametrize("fusion", ["kalman", "fuzzy", "lidar", "uwb"])
def test_healthy_needs_the_sources_of_its_fusion(fusion, fit):
    # healthy() decides once which sources a configuration needs: every fusion but "uwb"
    # needs the LIDAR, every one but "lidar" the UWB, and the levelled fit (not the UWB
    # alone) the attitude. Each source is heard fresh (0.05 s before the query) or stale
    # (1 s before, beyond every stale time).
    for fresh in itertools.product([True, False], repeat=3):
        times = [0.95 if f else 0.0 for f in fresh]
        estimator = fed(EstimatorSettings(fusion=fusion, fit=fit), *times)
        lidar_ok, uwb_ok, attitude_ok = fresh
        expected = (
            (lidar_ok or fusion == "uwb")
            and (uwb_ok or fusion == "lidar")
            and (attitude_ok or fusion == "uwb" or fit == "free")
        )
        assert estimator.healthy(1.0) == expected, fresh
