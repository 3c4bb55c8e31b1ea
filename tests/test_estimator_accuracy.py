"""The issue's Targets on generated data (fewer samples than bench/estimator.py).

Tolerances are the Targets, which follow from the sensor specs: TFMini +/-6 cm ~ 3 sigma, so a
4-beam mean has sigma ~1 cm per cycle and a filter over 100 Hz cycles should be well inside
1 cm; the UWB is ~0.1 m off near the wall, hence "10 times better". The generator's truth is
the wall distance of the body origin.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.config import load_config
from sensors.config import Section
from sensors.estimator import Estimator, EstimatorSettings, read_estimator_settings
from sensors.readings import AttitudeSample, LidarSample, UwbFix
from sim import estimator_data

CONFIG = load_config()


def run(recording, **settings):
    estimator = Estimator(CONFIG, EstimatorSettings(**settings))
    return recording.replay(estimator), estimator


@pytest.mark.parametrize("distance", [1.0, 2.0, 3.0])
def test_static_mae_within_1_cm_and_ten_times_better_than_uwb(distance):
    recording = estimator_data.static(CONFIG, distance, samples=800, seed=11)
    nwps = np.mean(recording.wall_errors(run(recording)[0]))
    uwb = np.mean(recording.wall_errors(run(recording, fusion="uwb")[0]))
    assert nwps <= 0.01
    assert nwps <= uwb / 10


@pytest.mark.parametrize("speed, yaw_deg", [(0.2, 0), (0.5, 0), (0.2, 20), (0.5, 20)])
def test_approach_p95_within_3_cm_and_no_sample_beyond_6(speed, yaw_deg):
    recording = estimator_data.approach(CONFIG, speed, yaw_deg, seed=12)
    errors = recording.wall_errors(run(recording)[0])
    assert not np.isnan(errors).any()
    assert np.percentile(errors, 95) <= 0.03
    assert errors.max() <= 0.06


def test_dead_sensor_and_beam_through_an_opening():
    recording = estimator_data.faults(CONFIG, seed=13)
    out, estimator = run(recording)
    assert np.percentile(recording.wall_errors(out), 95) <= 0.03
    assert estimator.estimate(recording.t[-1]).lidars_used == (True, False, True, False)


def test_stuck_sensor_is_dropped():
    recording = estimator_data.approach(CONFIG, 0.3, seed=14)
    stuck_from = np.flatnonzero(recording.has_lidar & (recording.t > 2.0))
    recording.lidar_m[stuck_from, 0] = recording.lidar_m[stuck_from[0], 0]  # s1 freezes
    out, estimator = run(recording)
    assert estimator.counts["lidar_stuck"] > 0
    assert estimator.estimate(recording.t[-1]).lidars_used[0] is False
    assert np.percentile(recording.wall_errors(out), 95) <= 0.03


def test_relative_yaw_sign_vehicle_turned_right():
    # Vehicle heading +20 deg (turned right in NED); the wall normal (north) is to its left,
    # so it must yaw left: relative yaw -20 deg. 1 deg: the bias of per-unit LIDAR offsets.
    recording = estimator_data.approach(CONFIG, 0.5, 20, seed=15)
    out, estimator = run(recording)
    assert out[-1, 2] == pytest.approx(math.radians(-20), abs=math.radians(1))
    assert estimator.estimate(recording.t[-1]).yaw_rad == pytest.approx(math.radians(20), abs=0.02)


def test_health_follows_the_sources():
    recording = estimator_data.static(CONFIG, 2.0, samples=100, seed=16)
    _, estimator = run(recording)
    end = float(recording.t[-1])
    assert estimator.estimate(end).healthy
    stale = estimator.estimate(end + 1.0)
    assert not stale.healthy and stale.reset_counter == 0
    assert Estimator(CONFIG).estimate(0.0).healthy is False  # nothing heard yet


def test_filter_restarts_when_the_uwb_keeps_disagreeing():
    # Consistent LIDAR, then UWB fixes 3 m along the wall for 1.2 s (the filter's along-wall
    # axis is what is wrong): after uwb_reset_after gated fixes the filter restarts, once.
    estimator = Estimator(CONFIG)
    for k in range(200):
        t = k / 100
        for i in range(4):
            estimator.on_lidar(LidarSample(t, i, 2.0 + 0.01 * (k % 3), 100, True))
        if k % 4 == 0:
            along = 0.0 if t < 0.8 else 3.0
            estimator.on_uwb(UwbFix(t, (-2.0, along, -1.65)))
    final = estimator.estimate(2.0)
    assert final.reset_counter == 1
    assert final.position_ned[1] == pytest.approx(3.0, abs=0.3)
    assert final.wall_distance_m == pytest.approx(2.01, abs=0.02)


def test_default_config_has_the_default_settings():
    problems: list[str] = []  # load_config raises ConfigError otherwise
    settings = CONFIG.estimator
    # The survey of the paper's lab (its wall's ends) is the site's, not a default.
    surveyed = dataclasses.replace(EstimatorSettings(), wall_extent_m=(-2.0, 2.0))
    assert problems == [] and settings == surveyed


def test_bad_settings_name_the_key():
    problems: list[str] = []
    raw = {"fusion": "magic", "sigma_range_m": -1, "wall_normal_ned": [0, 0, 1], "sigmaa": 1}
    read_estimator_settings(Section(raw, "estimator", problems))
    text = "\n".join(problems)
    for key in ("[estimator].fusion", "[estimator].sigma_range_m", "[estimator].wall_normal_ned"):
        assert key in text
    assert "[estimator].sigmaa: unknown key" in text


def test_after_every_lidar_fell_silent_the_first_cycle_waits_for_all_of_them():
    # Rows of four equal ranges, 1 cm closer each 10 ms, a 0.5 s gap (> lidar_stale_s) in the
    # middle. Each cycle must fit one row's samples: the distance is that row's range exactly.
    # (Were the first sample back fitted alone, every later cycle would mix sensor 1 of one row
    # with sensors 2-4 of the row before, 1 cm apart.)
    estimator = Estimator(CONFIG)
    times = [k / 100 for k in range(50)] + [1.0 + k / 100 for k in range(50)]
    for k, t in enumerate(times):
        range_m = 2.0 - 0.01 * k
        for i in range(4):
            estimator.on_lidar(LidarSample(t, i, range_m, 100, True))
        wall = estimator.wall_estimate
        assert (wall.t, wall.distance_m) == pytest.approx((t, range_m), abs=1e-9), t


@pytest.mark.parametrize("jump", [0.89, -2.5])
def test_a_heading_reset_of_the_autopilot_keeps_the_world_heading_and_the_wall(jump):
    # Square to the wall 2 m away, the autopilot's yaw at 0.1 rad, then in one 10 ms sample at
    # 0.1 + jump (its EKF's heading reset; measured on the real PX4 SIH: 0.89 rad): the world
    # heading stays, so the wall's prediction does too and every beam is still fitted.
    estimator = Estimator(CONFIG)
    for k in range(300):
        t = k / 100
        yaw = 0.1 + (jump if t >= 1.5 else 0.0)
        estimator.on_attitude(AttitudeSample(t, 0.0, 0.0, yaw))
        for i in range(4):
            estimator.on_lidar(LidarSample(t, i, 2.0 + 0.005 * (k % 3), 100, True))
        if k % 4 == 0:
            estimator.on_uwb(UwbFix(t, (-2.0, 0.0, -1.65)))
        if k == 149:
            before = estimator.estimate(t).yaw_rad
    final = estimator.estimate(3.0)
    assert estimator.counts["heading_resets"] == 1
    assert final.yaw_rad == pytest.approx(before, abs=0.01) and abs(final.yaw_rad) < 0.02
    assert final.wall_valid and all(final.lidars_used)
    assert final.wall_distance_m == pytest.approx(2.005, abs=0.01)


def test_a_fast_turn_between_distant_samples_is_not_a_heading_reset():
    estimator = Estimator(CONFIG)
    estimator.on_attitude(AttitudeSample(0.0, 0.0, 0.0, 0.0))
    estimator.on_attitude(AttitudeSample(0.5, 0.0, 0.0, 1.0))  # 2 rad/s over a 0.5 s gap
    assert estimator.counts["heading_resets"] == 0
