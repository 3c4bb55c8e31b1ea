"""The mock PX4's attitude response against the real PX4 v1.16 SIH's (../shared/sitl).

One short flight of bench/px4_attitude_steps.py (5 deg roll and pitch doublets, sent through
the companion's own link as MAVSDK's SET_ATTITUDE_TARGET) on the real firmware, the same
program on the mock PX4, both fitted with a dead time + second order. The fits are on the
attitude each autopilot controls (ATTITUDE: its estimate), which the estimate's own wander
(measured separately, sim.mocks.attitude_error.PX4_SIH_ATTITUDE_ERROR) does not blur.

Tolerances: the spread of the real firmware's own figures over four flights of the full
bench program on this 2-core machine (63 % at 186-201 ms, overshoot 10-14 %), doubled for
one short flight under load.
"""

from __future__ import annotations

import math

import pytest

from bench.px4_attitude_steps import Segment, fly_mock_px4, fly_real_px4, identify, model_residual

pytestmark = pytest.mark.real_sitl
INSTANCE = 4
PROGRAM = [Segment(0.6)] + [
    Segment(0.8, **{axis: value})
    for axis in ("roll_deg", "pitch_deg")
    for value in (5.0, 0.0, -5.0, 0.0)
]


def test_the_mock_px4_responds_to_attitude_setpoints_as_the_real_one(tmp_path):
    recording = fly_real_px4(PROGRAM, tmp_path, INSTANCE, None, print)
    real = identify(recording, PROGRAM)
    mock = identify(fly_mock_px4(PROGRAM), PROGRAM)
    for axis in ("roll", "pitch"):
        r, m = real["axes_estimate"][axis], mock["axes_estimate"][axis]
        assert r["rms_residual"] < math.radians(0.5), axis  # the model fits the firmware
        # The mock's response, flown on the real flight's setpoints, predicts the real
        # attitude within 0.5 deg RMS (10 % of the 5 deg steps; the real fit's own: 0.1-0.2).
        assert model_residual(m, recording, PROGRAM, axis) < math.radians(0.5), axis
        # One doublet trades dead time against frequency, so the figures of the step are
        # compared, not the parameters: 63 % time and overshoot.
        assert m["t63_s"] == pytest.approx(r["t63_s"], abs=0.03), axis
        assert m["overshoot_pct"] == pytest.approx(r["overshoot_pct"], abs=8.0), axis
        assert m["gain"] == pytest.approx(r["gain"], abs=0.05), axis
