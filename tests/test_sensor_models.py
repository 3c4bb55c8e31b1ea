"""The simulated TFMini and UWB behave as their datasheets and the paper describe them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.physics.sensor_models import WEAK_CODE_CM, TfminiModel, UwbModel
from sim.physics.world import paper_lab

WALL = paper_lab().wall()  # north = 0, room south of it


def test_tfmini_noise_bias_and_whole_centimetres():
    # +/-6 cm to 6 m read as 3 sigma -> sigma 2 cm; 20000 samples estimate it to ~0.5 %
    # and the mean to 2 cm / sqrt(20000) = 0.014 cm, so 10 % and 0.1 cm are safe bounds.
    model = TfminiModel(np.random.default_rng(3), bias_m=0.01)
    readings = np.array([model.measure(3.0, 1.0) for _ in range(20000)])
    cm, strength = readings[:, 0], readings[:, 1]
    valid = cm != WEAK_CODE_CM
    assert valid.mean() > 0.99  # dropouts are rare (0.1 %)
    assert np.mean(cm[valid]) == pytest.approx(301.0, abs=0.1)
    assert np.std(cm[valid]) == pytest.approx(2.0, rel=0.1)
    assert np.all(strength[valid] >= 20)
    assert all(isinstance(c, int) for c in model.measure(2.0, 1.0))


def test_tfmini_one_percent_beyond_6_m():
    model = TfminiModel(np.random.default_rng(4), bias_m=0.0)
    cm = np.array([model.measure(9.0, 1.0)[0] for _ in range(20000)])
    assert np.std(cm[cm != WEAK_CODE_CM]) == pytest.approx(9.0 / 3, rel=0.1)  # 1 % = 3 sigma


def test_tfmini_invalid_codes():
    model = TfminiModel(np.random.default_rng(5), bias_m=0.0)
    assert model.measure(math.inf, 0.0)[0] == WEAK_CODE_CM  # nothing hit
    assert model.measure(11.0, 0.05)[0] == WEAK_CODE_CM  # grazing at range: too weak
    far = TfminiModel(np.random.default_rng(5), bias_m=0.0, strength_at_1m=1e6)
    assert far.measure(14.0, 1.0)[0] == 1200  # beyond 12 m the original clamps to 1200 cm
    near, far_strength = model.measure(0.5, 1.0)[1], model.measure(8.0, 1.0)[1]
    assert near > far_strength  # strength falls with range


def test_tfmini_same_seed_same_stream():
    a, b = TfminiModel(np.random.default_rng(9)), TfminiModel(np.random.default_rng(9))
    assert [a.measure(2.0, 0.9) for _ in range(50)] == [b.measure(2.0, 0.9) for _ in range(50)]


def _fixes(model: UwbModel, tag: np.ndarray, seconds: float) -> np.ndarray:
    fixes = [model.measure(tag, WALL, k / 25) for k in range(int(seconds * 25))]
    return np.array([f for f in fixes if f is not None])


def test_uwb_biased_towards_the_wall_near_it():
    # The paper: near the wall the UWB under-reads the distance, ~0.12 m on average.
    model = UwbModel(np.random.default_rng(1), spike_rate_hz=0.0)
    near = _fixes(model, np.array([-0.7, 0.0, -1.5]), 200)[:, 0] + 0.7
    far = _fixes(model, np.array([-3.0, 0.0, -1.5]), 200)[:, 0] + 3.0
    assert np.mean(near) == pytest.approx(0.12, abs=0.01)  # north error > 0: towards the wall
    assert 0 < np.mean(far) < np.mean(near)
    assert np.std(near) > np.std(far)  # noisier near the wall


def test_uwb_spikes_come_in_bursts():
    # Bursts at 0.4 /s lasting 0.04-0.25 s: ~6 % of fixes off by 0.3-1 m, several in a row.
    model = UwbModel(np.random.default_rng(2))
    tag = np.array([-2.0, 0.0, -1.5])
    fixes = [model.measure(tag, WALL, k / 25) for k in range(25 * 400)]
    big = np.array([f is not None and np.linalg.norm(f - tag) > 0.3 for f in fixes])
    assert 0.02 < big.mean() < 0.12
    starts = np.count_nonzero(big[1:] & ~big[:-1])
    assert big.sum() / starts > 1.5  # mean burst longer than one fix
    assert max(np.linalg.norm(f - tag) for f in fixes if f is not None) < 1.0 + 0.5


def test_uwb_ranges_are_longer_near_the_wall():
    model = UwbModel(np.random.default_rng(6), spike_rate_hz=0.0, dropout_probability=0.0)
    anchors = {1: np.array([-4.0, -2.0, -2.0]), 2: np.array([-4.0, 2.0, -0.5])}
    tag = np.array([-0.3, 0.0, -1.5])
    excess = [
        r - np.linalg.norm(tag - anchors[i])
        for k in range(2000)
        for i, r in model.measure_ranges(tag, anchors, WALL, k / 25).items()
    ]
    assert np.mean(excess) > 0.05  # multipath: longer paths, never a shortcut on average


def test_an_outage_does_not_store_up_spikes():
    # After 4 s without a fix the chance that a spike is on is that of its longest duration
    # (0.25 s at 0.4 /s: 10 %), not of the whole gap (80 %, as the model first had it).
    tag = np.array([-2.0, 0.0, -1.5])
    spiked = 0
    for seed in range(400):
        model = UwbModel(np.random.default_rng(seed), dropout_probability=0.0)
        model.measure(tag, WALL, 0.0)
        first = model.measure(tag, WALL, 4.0)
        spiked += bool(np.linalg.norm(first - tag) > 0.3)
    assert spiked / 400 < 0.2
