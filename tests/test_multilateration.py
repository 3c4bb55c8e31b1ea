"""Robust multilateration against ground truth, with Pozyx-class ranging noise.

Tolerances: with independent range noise sigma, the least-squares position error has
covariance sigma^2 (J^T J)^-1, so its RMS norm is sigma * GDOP (GDOP = sqrt(trace((J^T J)^-1)),
which the result reports). A 3-D Gaussian error exceeds 4 sigma * GDOP with probability
below 1e-4 even when one axis dominates, hence the per-fix bound below.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.config import load_config
from sensors.multilateration import as_fix, multilaterate
from sensors.pozyx import anchors_ned
from sensors.readings import UwbRanges

ANCHORS = anchors_ned(load_config().uwb)  # the paper's lab: five anchors at different heights
IDS = tuple(ANCHORS)
SIGMA = 0.05  # m: per-range noise, Pozyx two-way ranging class (about 10 cm 2-sigma)
BOUND_SIGMAS = 4.0


def true_ranges(p, anchors=ANCHORS) -> np.ndarray:
    return np.array([np.linalg.norm(anchors[i] - p) for i in anchors])


def random_position(rng) -> np.ndarray:
    """Anywhere in the lab's flight volume (world NED): 0.3-3.5 m from the wall."""
    return np.array([rng.uniform(-3.5, -0.3), rng.uniform(-1.5, 1.5), rng.uniform(-3.0, -0.5)])


def fix(ranges, anchors=ANCHORS, **kw):
    return multilaterate(UwbRanges(0.0, tuple(anchors), tuple(ranges)), anchors, **kw)


def error(result, truth) -> float:
    return float(np.linalg.norm(np.asarray(result.position_ned) - truth))


@given(st.floats(-3.5, -0.3), st.floats(-1.5, 1.5), st.floats(-3.0, -0.5))
def test_noise_free_ranges_give_the_exact_position(n, e, d):
    truth = np.array([n, e, d])
    result = fix(true_ranges(truth))
    assert error(result, truth) < 1e-4
    assert result.rejected_ids == () and result.residual_rms_m < 1e-4


def test_accuracy_with_noise_matches_the_gdop_prediction():
    rng = np.random.default_rng(11)
    ratios = []
    for _ in range(200):
        truth = random_position(rng)
        result = fix(true_ranges(truth) + rng.normal(0.0, SIGMA, 5), range_sigma_m=SIGMA)
        assert error(result, truth) <= BOUND_SIGMAS * SIGMA * result.gdop
        ratios.append(error(result, truth) ** 2 / (SIGMA * result.gdop) ** 2)
    # E[|err|^2] = (sigma GDOP)^2 for an efficient unbiased solver; the mean of 200 such ratios
    # has a standard deviation below 0.1, so [0.6, 1.5] fails a biased or wasteful solver.
    assert 0.6 < np.mean(ratios) < 1.5


def test_one_long_range_among_five_is_rejected_in_the_working_area():
    # The paper's working positions, 1-3 m from the wall at 1.5 m height; each anchor in turn
    # gets a +1 m multipath-long range. The previous fix (here truth + 0.1 m) is the prior.
    rng = np.random.default_rng(12)
    for north in (-1.0, -1.5, -2.0, -2.5, -3.0):
        for east in (-0.5, 0.0, 0.5):
            truth = np.array([north, east, -1.5])
            for j, biased in enumerate(IDS):
                ranges = true_ranges(truth) + rng.normal(0.0, SIGMA, 5)
                ranges[j] += 1.0
                prior = truth + rng.normal(0.0, 0.1, 3)
                result = fix(ranges, initial_ned=prior, range_sigma_m=SIGMA)
                assert result.rejected_ids == (biased,)
                assert error(result, truth) <= BOUND_SIGMAS * SIGMA * result.gdop


def _outlier_trials(seed: int, outlier, prior_sigma: float | None, trials: int = 200) -> float:
    """Fraction of random room positions where the outlier is the one rejected and the fix is
    within the noise bound."""
    rng = np.random.default_rng(seed)
    good = 0
    for k in range(trials):
        truth = random_position(rng)
        ranges = true_ranges(truth) + rng.normal(0.0, SIGMA, 5)
        ranges[k % 5] += outlier(rng)
        prior = None if prior_sigma is None else truth + rng.normal(0.0, prior_sigma, 3)
        result = fix(ranges, initial_ned=prior, range_sigma_m=SIGMA)
        good += (
            result is not None
            and result.rejected_ids == (IDS[k % 5],)
            and error(result, truth) <= BOUND_SIGMAS * SIGMA * result.gdop
        )
    return good / trials


def test_without_a_prior_most_outliers_are_still_handled():
    # Without a prior, five anchors leave positions where a wrong subset, or a second minimum
    # of the right 4-anchor subset, fits the ranges better than the truth does: no solver can
    # tell (see the module docstring). Measured on these seeds: 84.5% for +1 m, 98.5% for spikes.
    assert _outlier_trials(13, lambda rng: 1.0, None) >= 0.8
    assert _outlier_trials(14, lambda rng: rng.uniform(4.0, 8.0), None) >= 0.95


def test_with_the_previous_fix_as_prior_nearly_all_outliers_are_handled():
    # The previous fix 0.1 m off picks the right basin. Measured on this seed: 96.5%.
    assert _outlier_trials(15, lambda rng: 1.0, 0.1) >= 0.95


def test_two_outliers_among_seven_anchors():
    anchors = {**ANCHORS, 7: np.array([-2.0, 2.0, -5.0]), 8: np.array([-2.0, -2.0, -0.3])}
    truth = np.array([-1.2, 0.3, -1.6])
    ranges = true_ranges(truth, anchors)
    ranges[[1, 5]] += (1.5, 2.5)
    result = fix(ranges, anchors, range_sigma_m=SIGMA)
    assert set(result.rejected_ids) == {list(anchors)[1], list(anchors)[5]}
    assert error(result, truth) < 1e-4


def test_height_prior_needs_only_three_ranges():
    truth = np.array([-1.0, 0.4, -1.7])
    three = {i: ANCHORS[i] for i in IDS[:3]}
    result = fix(true_ranges(truth, three), three, known_down_m=-1.7)
    assert error(result, truth) < 1e-4 and result.position_ned[2] == -1.7
    assert fix(true_ranges(truth, three), three) is None  # 3-D needs four


def test_too_few_or_unusable_ranges():
    truth = np.array([-1.0, 0.0, -1.5])
    r = true_ranges(truth)
    assert fix(r[:3], {i: ANCHORS[i] for i in IDS[:3]}) is None
    bad = r.copy()
    bad[[0, 1]] = (math.nan, -2.0)
    assert fix(bad) is None  # 3 usable left
    bad[1] = math.inf
    assert fix(bad) is None
    bad = r.copy()
    bad[0] = math.nan
    result = fix(bad)
    assert result.used_ids == IDS[1:] and result.rejected_ids == IDS[:1]
    assert error(result, truth) < 1e-4


def test_unknown_anchor_ids_are_ignored():
    truth = np.array([-2.0, 0.0, -1.0])
    ranges = UwbRanges(0.0, (*IDS, 999), (*true_ranges(truth), 3.0))
    result = multilaterate(ranges, ANCHORS)
    assert result.used_ids == IDS and result.rejected_ids == (999,)
    assert error(result, truth) < 1e-4


@pytest.mark.parametrize(
    "anchors",
    [
        # all at one height: the tag's mirror image through that plane fits as well
        {
            i: np.array([n, e, -2.0])
            for i, (n, e) in enumerate([(-4, -2), (-4, 2), (0, -2), (0, 2)])
        },
        # all on one line
        {i: np.array([-4.0 + i, 0.0, -1.0 - 0.5 * i]) for i in range(5)},
    ],
)
def test_degenerate_geometry_gives_none(anchors):
    truth = np.array([-1.0, 0.5, -1.0])
    assert fix(true_ranges(truth, anchors), anchors) is None


def test_as_fix():
    truth = np.array([-1.0, 0.5, -1.0])
    uwb = as_fix(fix(true_ranges(truth)), t=2.5)
    assert uwb.t == 2.5 and uwb.source == "multilateration"
    np.testing.assert_allclose(uwb.position_ned, truth, atol=1e-4)
