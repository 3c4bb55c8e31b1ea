"""Wall edges (issue 12, item 6): the beams leave the wall (its end, a doorway, a pillar, a
recess) and the estimator must never publish a valid wall estimate taken from another surface.

Replays of sim.estimator_data.along_wall (the vehicle sliding along edges_world()'s wall at
1 m, 0.3 m/s) against the truth. Tolerances: a valid wall distance is never off by more than
one TFMini's own accuracy band, +/-6 cm at 0.3-6 m (docs/drivers.md); the wall is reported lost
within wall_lost_cycles + 1 LIDAR cycles (10 ms each) of every beam having left it, and
whenever every beam has been on the wall for 0.5 s the estimate holds it (no good data
rejected).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.config import load_config
from sensors.estimator import Estimator
from sensors.estimator_batch import OUTPUT_COLUMNS, run_rows
from sim import estimator_data
from sim.scenario import load_scenario

CONFIG = load_config()
SETTINGS = CONFIG.estimator
SURVEYED = dataclasses.replace(SETTINGS, wall_extent_m=estimator_data.EDGES_WALL_EAST_M)
UNSURVEYED = dataclasses.replace(SETTINGS, wall_extent_m=(-math.inf, math.inf))
TFMINI_ACCURACY_M = 0.06
LIDAR_PERIOD_S = 0.01
WALL_VALID = OUTPUT_COLUMNS.index("wall_valid")


def held_for(flags: np.ndarray, t: np.ndarray, seconds: float) -> np.ndarray:
    """Where flags (at the rows t) has been true for the last `seconds`."""
    since, out = -math.inf, np.zeros(len(flags), bool)
    for k, (flag, tk) in enumerate(zip(flags, t, strict=True)):
        since = (tk if since == -math.inf else since) if flag else -math.inf
        out[k] = flag and tk - since >= seconds - 1e-9
    return out


def replay(settings, **path):
    recording = estimator_data.along_wall(CONFIG, **path)
    out = recording.replay(Estimator(CONFIG, settings))
    rows = recording.has_lidar & (recording.t >= 0.2)
    t = recording.t[rows]
    on = recording.beams_on_wall[rows]
    return t, out[rows], recording.truth_distance_m[rows], on


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("yaw_deg", [0.0, 10.0])
@pytest.mark.parametrize(
    "settings, stop_m",
    [(SURVEYED, 3.6), (UNSURVEYED, 2.7)],
    ids=["surveyed, off the end", "unsurveyed, to the end"],
)
def test_no_valid_wall_estimate_from_another_surface(settings, stop_m, yaw_deg, seed):
    t, out, truth, on = replay(settings, yaw_deg=yaw_deg, seed=seed, stop_m=stop_m)
    valid = out[:, WALL_VALID].astype(bool)
    error = np.abs(out[:, 1] - truth)
    assert (~on.all(axis=1)).sum() > 300  # the path does leave the wall (>= 3 s)
    assert np.max(error[valid]) <= TFMINI_ACCURACY_M
    # Lost within the bound of every beam having left the wall...
    bound_s = (settings.wall_lost_cycles + 1) * LIDAR_PERIOD_S
    gone = held_for(~on.any(axis=1), t, bound_s)
    assert gone.sum() > 100 and not valid[gone].any()
    # ... and held again once every beam has been back on it for 0.5 s.
    back = held_for(on.all(axis=1), t, 0.5)
    assert back.sum() > 300 and valid[back].all()


def test_the_wall_lost_is_said_and_why():
    recording = estimator_data.along_wall(CONFIG, stop_m=3.6)
    estimator = Estimator(CONFIG, SURVEYED)
    present = np.repeat(recording.has_lidar[:, None], 4, axis=1)
    end = recording.truth_position_ned[:, 1] >= 3.4  # every footprint past the surveyed end
    rows = (recording.lidar_m, present, recording.uwb_ned, recording.attitude)
    run_rows(estimator, recording.t, *rows)
    e = estimator.estimate(float(recording.t[-1]))
    assert end[-1] and not e.wall_valid
    assert e.wall_reason == "beams off the surveyed wall"
    assert math.isfinite(e.wall_distance_m)  # the UWB + IMU prediction, flagged: not a NaN
    assert e.wall_distance_m == pytest.approx(recording.truth_distance_m[-1], abs=0.3)


@pytest.mark.parametrize(
    "east, surface, range_m",
    [
        (-2.0, "wall", 1.0),
        (-0.1, "beyond_wall", 4.0),  # through the doorway
        (1.2, "pillar0", 0.7),  # 0.3 m proud
        (2.3, "recess1", 1.3),  # 0.3 m deep
        (3.2, "beyond_wall", 4.0),  # past the wall's end (east 3 m)
    ],
)
def test_the_wall_features_scenario_has_its_doorway_pillar_recess_and_end(east, surface, range_m):
    world = load_scenario("wall_features", CONFIG).world
    hit = world.raycast(np.array([-1.0, east, -1.5]), np.array([1.0, 0.0, 0.0]))
    assert hit.plane.name == surface and hit.range_m == pytest.approx(range_m)


def test_along_limits_keep_every_footprint_on_the_surveyed_wall():
    # Square to the wall at 1 m: the footprints are the mounts' +/-0.2 m; the body origin may
    # go no nearer the ends than 0.2 m + the margin + 3 sigma of its along-wall position.
    recording = estimator_data.static(CONFIG, 1.0, samples=300)
    estimator = Estimator(CONFIG, SETTINGS)
    recording.replay(estimator)
    t = float(recording.t[-1])
    three_sigma = 3.0 * math.sqrt(estimator.fusion.along_wall(t)[1])
    lo, hi = estimator.estimate(t).along_limits_m
    inside = 0.2 + SETTINGS.wall_edge_margin_m + three_sigma
    wall_lo, wall_hi = SETTINGS.wall_extent_m
    assert (lo, hi) == pytest.approx((wall_lo + inside, wall_hi - inside), abs=0.01)
    assert 0.0 < three_sigma < 0.3


def test_a_lidar_silence_does_not_let_another_surface_in():
    # The companion stalls (a loaded machine): no LIDAR cycle for 0.5 s, and when they come
    # back every beam reads 1.5 m further (another surface). The UWB spoke meanwhile, so the
    # first cycle back is measured against the prediction, not fitted as at the start.
    recording = estimator_data.static(CONFIG, 1.2, samples=400)
    lidar = recording.lidar_m.copy()
    present = np.repeat(recording.has_lidar[:, None], 4, axis=1)
    silent = (recording.t >= 2.0) & (recording.t < 2.5)
    present[silent] = False
    lidar[recording.t >= 2.5] += 1.5
    estimator = Estimator(CONFIG, SETTINGS)
    out = run_rows(estimator, recording.t, lidar, present, recording.uwb_ned, recording.attitude)
    valid = out[:, WALL_VALID].astype(bool)
    rows = recording.has_lidar & (recording.t >= 0.2)
    assert np.max(np.abs(out[rows & valid, 1] - recording.truth_distance_m[rows & valid])) <= 0.06
    assert not valid[recording.t >= 2.5 + (SETTINGS.wall_lost_cycles + 1) * LIDAR_PERIOD_S].any()
