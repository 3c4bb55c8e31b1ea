"""The evaluation campaign (sim/campaigns/evaluate.py, sim/campaigns/report.py): the quick
campaign end to end, its numbers against the truth and the physics, and the statistics
helpers."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.cli import main as nwps
from companion.config import load_config
from sensors.geometry import GRAVITY_MPS2
from sim.campaigns import evaluate
from sim.physics.aero import X930_AERO

NWPS, PAPER_NWPS, UWB = evaluate.NWPS, evaluate.PAPER_NWPS, evaluate.UWB


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    out = tmp_path_factory.mktemp("evaluate")
    assert nwps(["evaluate", "paper", "--out", str(out), "--quick", "--jobs", "2"]) == 0
    return out, json.loads((out / "results.json").read_text())


# --- the files ----------------------------------------------------------------------------


def test_report_shows_every_figure_and_the_paper_beside_ours(campaign):
    out, results = campaign
    report = (out / "report.md").read_text()
    images = re.findall(r"!\[[^]]*\]\(([^)]+)\)", report)
    assert len(images) >= 7
    for name in images:
        assert (out / name).stat().st_size > 10_000, name  # a drawn PNG, not an empty canvas
    assert "| Test (paper section) | Paper | This project (simulated) |" in report
    assert "122 mm" in report and "118 / 89 mm" in report
    assert results["final"]["source"] == "simtime" and results["final"]["sitl"] is None
    assert results["meta"]["plan"]["sitl"] is False


def test_results_hold_stats_for_every_test_and_estimator(campaign):
    _, results = campaign
    tables = [
        results["static"]["overall"],
        results["dynamic"]["overall"],
        *results["static"]["by_distance_m"].values(),
        *results["dynamic"]["by_speed_mps"].values(),
        results["final"]["simtime"]["estimators"],
    ]
    for table in tables:
        assert set(table) == set(evaluate.VARIANTS)
        for stats in table.values():
            assert 0 <= stats["mean"] <= stats["p95"] <= stats["max"]
            low, high = stats["mean_ci95"]  # two seeds in the quick campaign
            assert low <= stats["mean"] <= high
    assert results["traverse"]["tilt"]["monte_carlo"]["seeds"] == 1  # QUICK: one wind seed


# --- the numbers against the truth --------------------------------------------------------


def test_static_nwps_within_1cm_and_uwb_of_the_papers_order(campaign):
    _, results = campaign
    for distance, row in results["static"]["by_distance_m"].items():
        # The Kalman filter averages 4 beams of sigma 2 cm (TFMini +/-6 cm as 3 sigma) over
        # many cycles: far below the 1 cm issue Target.
        assert row[NWPS]["mean"] <= 0.01, distance
        assert abs(row[NWPS]["estimate_mean_m"] - float(distance)) <= 0.01
        # The LIDAR alone, one cycle: the mean of 4 beams, sigma 2 cm / sqrt(4) = 1 cm plus
        # the whole-cm steps, so an MAE of sqrt(2 / pi) * 1 cm = 0.8 cm (0.6-1.1 allowing
        # the per-unit biases and the quick campaign's few samples).
        assert 0.006 <= row["lidar/levelled"]["mean"] <= 0.011, distance
    uwb = results["static"]["overall"][UWB]["mean"]
    # The paper's 122 mm within a factor of 3: the model's bias is 5-12 cm towards the wall,
    # its noise 3-7 cm per axis, plus spikes of 0.3-1 m.
    assert 0.122 / 3 <= uwb <= 0.122 * 3
    assert results["static"]["overall"][NWPS]["mean"] <= uwb / 10


def test_dynamic_nwps_beats_the_uwb_and_the_papers_fusion(campaign):
    _, results = campaign
    overall = results["dynamic"]["overall"]
    assert overall[NWPS]["max"] <= 0.06  # the estimator's approach Target
    assert overall[NWPS]["p95"] <= overall[UWB]["p95"] / 5
    assert overall[NWPS]["p95"] <= overall[PAPER_NWPS]["p95"]


def test_traverse_thrusters_stay_level_tilting_pitches_as_drag_demands(campaign):
    # Both flown by the companion's core against the mock PX4, whose attitude estimate errs
    # as the real PX4 SIH's (sigma 0.9 deg roll, 0.55 deg pitch) and which holds level on it.
    _, results = campaign
    vehicle = load_config().vehicle
    thrusters = results["traverse"]["thrusters"]["seed0"]
    assert thrusters["max_tilt_deg"] < 3 * math.hypot(0.9, 0.55)  # level but for that error
    # Full stick is full forward thrust, balancing the drag c1 v + c2 v^2; a 0.8 m/s gust
    # over 3 s of the leg's 7 s second half moves its mean speed up to 0.35 m/s.
    c1, c2 = vehicle.drag_linear_n_s_per_m[0], vehicle.drag_quadratic_n_s2_per_m2[0]
    thrust = sum(t.max_forward_n for t in vehicle.thrusters if abs(t.axis[0]) > 0.9)
    expected = (-c1 + math.sqrt(c1 * c1 + 4 * c2 * thrust)) / (2 * c2)
    for leg in thrusters["legs"]:
        assert leg["speed_mps"] == pytest.approx(expected, abs=0.35)
        assert leg["pitch_steady_deg"] < 3 * 0.55
    tilt = results["traverse"]["tilt"]["seed0"]
    out = tilt["legs"][0]
    # Position mode at 2.87 m/s by tilting: tan(pitch) = drag(v) / (m g); wind and the
    # attitude error within 1 deg.
    v = out["speed_mps"]
    assert v == pytest.approx(2.87, abs=0.35)
    steady = math.degrees(math.atan((c1 * v + c2 * v * v) / (vehicle.mass_kg * GRAVITY_MPS2)))
    assert out["pitch_steady_deg"] == pytest.approx(steady, abs=1.0)
    assert out["pitch_peak_deg"] > out["pitch_steady_deg"]
    assert out["tool_displacement_steady_m"] > 0.05  # the paper: 89 mm


def test_final_test_holds_1m_and_nwps_tracks_the_truth(campaign):
    _, results = campaign
    flight = results["final"]["simtime"]["flight"]
    assert flight["hold_distance_m"] == pytest.approx(1.0, abs=0.02)
    # The companion's own estimate closes the loop: its error (mean 3-4 mm) is in the hold.
    assert abs(flight["hold_error_mean_m"]) < 0.01 and flight["hold_error_rms_m"] < 0.02
    assert flight["min_tool_gap_m"] > 0.15  # tool 0.8 m long, held 1 m off: 0.2 m
    assert flight["max_tilt_horizontal_deg"] < 3 * math.hypot(0.9, 0.55)  # level, as above
    estimators = results["final"]["simtime"]["estimators"]
    assert estimators[NWPS]["mean"] <= estimators[UWB]["mean"] / 10


def test_sensitivity_follows_the_scaled_parameter(campaign):
    _, results = campaign
    sens = results["sensitivity"]
    lidar = [sens["lidar_sigma"][f]["approach"][NWPS]["p95"] for f in ("x0.5", "x1", "x2")]
    assert lidar[0] < lidar[1] < lidar[2]
    uwb = [sens["uwb_multipath"][f]["static"][UWB]["mean"] for f in ("x0", "x1", "x2")]
    assert uwb[0] < uwb[1] < uwb[2]
    # The NWPS takes its wall distance from the LIDAR: the UWB bias barely moves it.
    nwps_uwb = [sens["uwb_multipath"][f]["static"][NWPS]["mean"] for f in ("x0", "x2")]
    assert nwps_uwb[1] == pytest.approx(nwps_uwb[0], rel=0.2)
    assert set(sens["wall_effect"]) == {"x1"}  # QUICK: the final test once


# --- helpers ------------------------------------------------------------------------------


def test_ci95_is_the_t_interval():
    low, high = evaluate.ci95([1.0, 2.0, 3.0])  # mean 2, sd 1, t(2 dof) = 4.303
    assert (low, high) == pytest.approx((2 - 4.303 / math.sqrt(3), 2 + 4.303 / math.sqrt(3)))
    assert evaluate.ci95([1.0]) is None
    assert evaluate.t975(1000) == pytest.approx(1.962, abs=1e-3)
    assert evaluate.t975(31) < evaluate.t975(30)


@given(
    st.lists(st.floats(-1e3, 1e3), min_size=2, max_size=40),
    st.floats(0.1, 10.0),
)
def test_ci95_contains_the_mean_and_scales_with_the_data(values, scale):
    low, high = evaluate.ci95(values)
    mean = float(np.mean(values))
    assert low <= mean + 1e-6 and mean - 1e-6 <= high
    low_s, high_s = evaluate.ci95([scale * v for v in values])
    assert high_s - low_s == pytest.approx(scale * (high - low), rel=1e-6, abs=1e-6)


def test_hold_rows_need_a_still_setpoint_for_the_settle_time():
    t = np.arange(0.0, 10.0, 0.5)
    setpoint = np.where(t < 2.0, np.nan, np.where(t < 4.0, 2.0 - (t - 2.0) / 2, 1.0))
    rows = evaluate.hold_rows(t, setpoint, settle_s=3.0)
    assert np.array_equal(t[rows], t[t >= 7.0])  # still from 4 s (the last move at 4 s) on


def test_legs_are_the_spans_of_a_constant_nonzero_stick():
    t = np.arange(0.0, 6.0, 1.0)
    assert evaluate.legs(t, np.array([0, 1, 1, -1, -1, 0.0])) == [(1.0, 2.0), (3.0, 4.0)]


def test_wall_effect_scales_only_the_wall_coefficients():
    off = evaluate.wall_effect(0.0)
    assert off.wall_attraction == off.wall_repulsion == off.wall_tilt_gain == 0.0
    assert off.wall_moment == 0.0
    assert off.ground_min_height_ratio == X930_AERO.ground_min_height_ratio
    assert evaluate.wall_effect(2.0).wall_attraction == 2 * X930_AERO.wall_attraction


def test_bad_arguments_are_one_line_errors(tmp_path, capsys):
    assert nwps(["evaluate", "paper", "--out", str(tmp_path), "--seeds", "0"]) == 2
    assert capsys.readouterr().err.strip().count("\n") == 0
    with pytest.raises(SystemExit):
        nwps(["evaluate", "everything", "--out", str(tmp_path)])
