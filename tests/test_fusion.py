"""The Kalman filter and the fuzzy blend on hand-made measurement streams."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from sensors.fusion import (
    BlendFusion,
    KalmanFusion,
    WallPose,
    _Axis,
    fuzzy_weight,
    make_fusion,
)

WALL = WallPose()  # north = 0


def feed_approach(fusion, rng, *, speed=0.4, seconds=4.0, spikes=()):
    """LIDAR at 100 Hz (sigma 1 cm), UWB at 25 Hz (sigma 10 cm); truth north = -3 + speed t."""
    for k in range(int(seconds * 100)):
        t = k / 100
        north = -3.0 + speed * t
        fusion.on_wall(t, -north + rng.normal(0, 0.01), 0.01**2, 0.02)
        if k % 4 == 0:
            uwb = np.array([north, 0.5, -1.5]) + rng.normal(0, 0.1, 3)
            if k in spikes:
                uwb[0] += 1.0
            fusion.on_uwb(t, uwb)
    return -3.0 + speed * seconds


def test_kalman_tracks_position_and_velocity():
    fusion = KalmanFusion(WALL)
    north = feed_approach(fusion, np.random.default_rng(0))
    state = fusion.state(4.0)
    # LIDAR 1 cm per sample at 100 Hz: the filtered normal axis is well inside 1 cm; the
    # along-wall axis has only the UWB (10 cm at 25 Hz): a few cm after 4 s.
    assert state.position_ned[0] == pytest.approx(north, abs=0.01)
    velocity_sigma = math.sqrt(fusion.axes[0].c)  # the filter's own steady-state velocity noise
    assert state.velocity_ned[0] == pytest.approx(0.4, abs=4 * velocity_sigma)
    assert velocity_sigma < 0.1
    assert state.position_ned[1] == pytest.approx(0.5, abs=0.1)
    assert state.covariance_ned[0, 0] < 0.01**2 < state.covariance_ned[1, 1]


def test_kalman_gates_uwb_spikes():
    fusion = KalmanFusion(WALL)
    feed_approach(fusion, np.random.default_rng(1), spikes=(200, 204, 208))
    assert fusion.uwb_rejected >= 3
    assert fusion.resets == 0


def test_kalman_restarts_when_every_uwb_fix_disagrees():
    fusion = KalmanFusion(WALL, reset_after=5)
    fusion.on_uwb(0.0, np.array([-2.0, 0.0, -1.5]))
    fusion.on_wall(0.0, 2.0, 1e-4, 0.01)
    for k in range(1, 7):  # the vehicle was really 3 m further along the wall
        fusion.on_uwb(k * 0.04, np.array([-2.0, 3.0, -1.5]))
    assert fusion.resets == 1
    assert fusion.state(0.3).position_ned[1] == pytest.approx(3.0)


def test_wall_pose_is_a_parameter():
    # A wall facing north-east: n = (cos 45, sin 45, 0), 2 m from the origin along n.
    n = (math.sqrt(0.5), math.sqrt(0.5), 0.0)
    wall = WallPose(n, 2.0)
    assert wall.heading_rad == pytest.approx(math.pi / 4)
    fusion = KalmanFusion(wall)
    p = np.array([0.3, -0.1, -1.0])  # n . p = 0.14, so 1.86 m from the wall
    fusion.on_uwb(0.0, p)
    for k in range(50):
        fusion.on_wall(k * 0.01, 2.0 - float(np.dot(n, p)), 1e-4, 0.01)
    assert fusion.state(0.5).position_ned == pytest.approx(p, abs=1e-3)


def test_blends_single_sources():
    lidar = make_fusion("lidar", WALL, uwb_sigma_m=0.1, stale_s=0.2, accel_noise=1)
    uwb = make_fusion("uwb", WALL, uwb_sigma_m=0.1, stale_s=0.2, accel_noise=1)
    for fusion in (lidar, uwb):
        fusion.on_uwb(0.0, np.array([-1.9, 0.2, -1.5]))
        fusion.on_wall(0.0, 2.0, 1e-4, 0.01)
    assert lidar.state(0.0).position_ned == pytest.approx([-2.0, 0.2, -1.5])
    assert uwb.state(0.0).position_ned == pytest.approx([-1.9, 0.2, -1.5])
    assert uwb.state(1.0) is None  # both sources stale


def test_fuzzy_trusts_a_good_fit_near_the_wall():
    assert fuzzy_weight(0.02, 1.0) >= 0.95
    assert fuzzy_weight(0.3, 1.0) < 0.35
    assert fuzzy_weight(0.02, 10.0) < fuzzy_weight(0.02, 2.0)
    fusion = BlendFusion(WALL, "fuzzy", fuzzy_weight)
    fusion.on_uwb(0.0, np.array([-1.8, 0.0, -1.5]))
    fusion.on_wall(0.0, 2.0, 1e-4, 0.02)
    assert fusion.state(0.0).position_ned[0] == pytest.approx(-2.0, abs=0.2 * 0.01 + 1e-9)


@given(
    sigma=st.floats(0, 1),
    more=st.floats(0, 1),
    distance=st.floats(0.3, 12),
    farther=st.floats(0, 12),
)
def test_fuzzy_weight_is_a_monotone_weight(sigma, more, distance, farther):
    w = fuzzy_weight(sigma, distance)
    assert 0.0 <= w <= 1.0
    assert fuzzy_weight(sigma + more, distance) <= w + 1e-12  # worse fit: less LIDAR
    assert fuzzy_weight(sigma, distance + farther) <= w + 1e-12  # farther: less LIDAR


# --- the accelerometer as the filter's input --------------------------------------------------


def hover_with_burst(fusion, rng, *, imu: bool, burst_m=0.4, seconds=13.0):
    """A vehicle hovering at north -1.5, east 0: LIDAR at 100 Hz, UWB at 25 Hz (10 cm), the
    accelerometer at 50 Hz (bias 0.05 m/s^2, noise 0.03 m/s^2: a calibrated MEMS IMU at
    hover); at 10 s (the filter settled) a multipath burst of 7 consistent UWB fixes burst_m
    along the wall (the soak's failure). Returns the largest along-wall velocity error from
    the burst on (m/s)."""
    worst = 0.0
    for k in range(int(seconds * 100)):
        t = k / 100
        if imu and k % 2 == 0:
            fusion.on_accel(t, np.array([0.05, 0.05, -0.05]) + rng.normal(0, 0.03, 3))
        fusion.on_wall(t, 1.5 + rng.normal(0, 0.01), 0.01**2, 0.02)
        if k % 4 == 0:
            along = burst_m if 1000 <= k < 1028 else 0.0
            fusion.on_uwb(t, np.array([-1.5, along, -1.0]) + rng.normal(0, 0.1, 3))
        if t >= 10.0:
            worst = max(worst, abs(fusion.fused(t).velocity_ned[1]))
    return worst


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_the_accelerometer_keeps_a_multipath_burst_out_of_the_velocity(seed):
    plain = hover_with_burst(
        KalmanFusion(WALL, uwb_robust_k=0), np.random.default_rng(seed), imu=False
    )
    aided = hover_with_burst(KalmanFusion(WALL), np.random.default_rng(seed), imu=True)
    # 0.4 m over 0.28 s read as motion is ~1.4 m/s: the plain unaided filter believes about
    # half of it (0.72 m/s in the soak). Aided (and with the robust UWB weights), the velocity
    # moves only as far as imu_accel_noise lets the UWB teach it: the error (its steady noise,
    # ~0.1 m/s, included) stays under the pilot's full sideways speed in Auto-horizontal
    # (0.3 m/s) and half the plain one.
    assert plain > 0.5
    assert aided < min(0.3, plain / 2)


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_robust_uwb_weights_alone_keep_part_of_a_burst_out(seed):
    """Without the IMU: fixes many sigma off their prediction count less (uwb_robust_k)."""
    plain = hover_with_burst(
        KalmanFusion(WALL, uwb_robust_k=0), np.random.default_rng(seed), imu=False
    )
    robust = hover_with_burst(KalmanFusion(WALL), np.random.default_rng(seed), imu=False)
    assert robust < 0.8 * plain


def test_fixes_within_the_noise_count_fully():
    """Robust weights leave a fix within uwb_robust_k sigma as the plain filter has it."""
    fusions = [KalmanFusion(WALL, uwb_robust_k=k) for k in (0.0, 1.0)]
    for f in fusions:
        f.on_uwb(0.0, (-1.5, 0.0, -1.0))
        f.on_uwb(0.04, (-1.5, 0.05, -1.0))  # 5 cm: within 1 sigma of its innovation (0.14 m)
    a, b = (f.state(0.04).position_ned for f in fusions)
    assert np.allclose(a, b)


def test_the_filter_integrates_a_measured_acceleration():
    fusion = KalmanFusion(WALL)
    fusion.on_uwb(0.0, (-1.5, 0.0, -1.0))
    fusion.on_wall(0.0, 1.5, 1e-4, 0.01)
    for k in range(51):  # 1 m/s^2 along the wall (east) for 1 s, no other measurement
        fusion.on_accel(k * 0.02, (0.0, 1.0, 0.0))
    state = fusion.state(1.0)
    assert state.velocity_ned[1] == pytest.approx(1.0, abs=1e-9)
    assert state.position_ned[1] == pytest.approx(0.5, abs=1e-9)
    assert state.velocity_ned[0] == pytest.approx(0.0, abs=1e-12)


def test_a_stale_accelerometer_is_not_integrated():
    fusion = KalmanFusion(WALL, imu_stale_s=0.1)
    fusion.on_uwb(0.0, (-1.5, 0.0, -1.0))
    fusion.on_accel(0.0, (0.0, 1.0, 0.0))
    # 1 m/s^2 for the 0.1 s it holds, then coasting at 0.1 m/s: 5 mm + 0.9 s * 0.1 m/s.
    assert fusion.state(0.05).position_ned[1] == pytest.approx(0.5 * 0.05**2)
    predicted = fusion.state(1.0)
    assert predicted.velocity_ned[1] == pytest.approx(0.1)
    assert predicted.position_ned[1] == pytest.approx(0.005 + 0.09)
    fusion.on_wall(1.0, 1.5, 1e-4, 0.01)  # the filter moving on to 1 s: the same motion
    assert (fusion.axes[1].p, fusion.axes[1].v) == pytest.approx((0.095, 0.1))


def _random_axis(rng):
    axis = _Axis(*rng.normal(0, 1, 1), 0.5, 0.8, (0.0, 0.05))
    axis.v, axis.bias = rng.normal(0, 1, 2)
    m = rng.normal(0, 0.3, (3, 3))
    (axis.a, axis.b, axis.d), (_, axis.c, axis.e), (*_, axis.f) = m @ m.T + 0.1 * np.eye(3)
    return axis


def _state(axis):
    x = np.array([axis.p, axis.v, axis.bias])
    P = np.array([[axis.a, axis.b, axis.d], [axis.b, axis.c, axis.e], [axis.d, axis.e, axis.f]])
    return x, P


@given(
    st.floats(0.001, 0.5),
    st.floats(0.0, 1.0),
    st.floats(-3.0, 3.0),
    st.floats(1e-4, 1.0),
    st.integers(0, 2**31),
)
def test_an_axis_is_the_textbook_kalman_filter(dt, held, accel, r, seed):
    """predict and update in scalars equal x' = F x + G u, P' = F P F^T + Q and the standard
    update, with F = [[1, dt, -g], [0, 1, -tau], [0, 0, 1]] for the tau of dt the IMU holds."""
    rng = np.random.default_rng(seed)
    axis, (q, drift) = _random_axis(rng), (0.05, 1e-3)
    x, P = _state(axis)
    tau = held * dt
    g = tau * (dt - tau / 2)
    F = np.array([[1, dt, -g], [0, 1, -tau], [0, 0, 1]])
    Q = q * np.array([[dt**3 / 3, dt**2 / 2, 0], [dt**2 / 2, dt, 0], [0, 0, 0]])
    Q[2, 2] = drift * dt
    x, P = F @ x + np.array([g, tau, 0]) * accel, F @ P @ F.T + Q
    axis.predict(dt, q, drift, accel, tau)
    got_x, got_P = _state(axis)
    assert got_x == pytest.approx(x, abs=1e-9)
    assert got_P == pytest.approx(P, abs=1e-9)
    z = float(rng.normal(0, 1))
    k = P[:, 0] / (P[0, 0] + r)
    axis.update(z, r)
    got_x, got_P = _state(axis)
    assert got_x == pytest.approx(x + k * (z - x[0]), abs=1e-9)
    assert got_P == pytest.approx(P - np.outer(k, P[0]), abs=1e-9)


def test_the_filter_learns_the_accelerometer_bias():
    rng = np.random.default_rng(7)
    fusion = KalmanFusion(WALL)
    bias = np.array([-0.1, 0.15, 0.05])  # 0.15 m/s^2: about 0.9 deg of attitude error
    for k in range(3000):  # 30 s hovering still at (-1.5, 0, -1)
        t = k / 100
        if k % 2 == 0:
            fusion.on_accel(t, bias + rng.normal(0, 0.03, 3))
        fusion.on_wall(t, 1.5 + rng.normal(0, 0.01), 0.01**2, 0.02)
        if k % 4 == 0:
            fusion.on_uwb(t, np.array([-1.5, 0.0, -1.0]) + rng.normal(0, 0.1, 3))
    learnt = [axis.bias for axis in fusion.axes]
    # The LIDAR axis (1 cm at 100 Hz) pins it within mm/s^2; the UWB axes (10 cm at 25 Hz)
    # within a few cm/s^2 after 30 s (the filter's own sigma, 0.025, is the bound: it also
    # allows for the bias drifting).
    assert learnt[0] == pytest.approx(bias[0], abs=0.01)
    for k in (1, 2):
        assert learnt[k] == pytest.approx(bias[k], abs=math.sqrt(fusion.axes[k].f))
    assert abs(fusion.state(30.0).velocity_ned[1]) < 0.05  # unlearnt: 0.1 m/s and more
    kept = [(axis.bias, axis.f) for axis in fusion.axes]
    fusion.restart()  # the motion is forgotten, the accelerometer's bias is not
    fusion.on_uwb(30.0, (-1.5, 0.0, -1.0))
    assert [(axis.bias, axis.f) for axis in fusion.axes] == kept
