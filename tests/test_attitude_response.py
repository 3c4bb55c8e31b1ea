"""The response fits (sim.attitude_response) on synthetic data of known parameters.

The data are the models' own outputs for a setpoint series like the bench's (doublets sent at
50 Hz, sampled at 100 Hz with jittered times), plus white noise of 0.05 deg (about HIL_STATE_
QUATERNION's float quantisation and the attitude's ripple): the fit must return the parameters
it was made with, to what that noise allows.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.attitude_response import (
    ResponseFit,
    fit_integrating,
    fit_second_order,
    nelder_mead,
    second_order_step,
    simulate,
    step_figures,
)

NOISE_RAD = math.radians(0.05)


def doublets(amplitudes=(0.035, 0.087, 0.14), hold_s=0.8, rate_hz=50.0):
    """0 for 0.5 s, then per amplitude +A, 0, -A, 0 for hold_s each; sent at rate_hz."""
    values = [0.0] * round(0.5 * rate_hz)
    for a in amplitudes:
        for v in (a, 0.0, -a, 0.0):
            values += [v] * round(hold_s * rate_hz)
    t = np.arange(len(values)) / rate_hz
    return t, np.array(values)


def samples(t_end, rng, rate_hz=100.0):
    t = np.arange(0.05, t_end, 1 / rate_hz)
    return np.sort(t + rng.uniform(-0.002, 0.002, len(t)))


@settings(max_examples=25, deadline=None)  # 0.8 s an example: 100 took 78 s of CI's 25 min
@given(
    # From one send period (20 ms) up: PX4 measured 40-50 ms; at a zero delay, the search's
    # boundary, the fit trades delay for wn (wn 5 % high seen at 0 s, 15 rad/s).
    delay=st.floats(0.02, 0.15),
    wn=st.floats(4.0, 30.0),
    zeta=st.floats(0.3, 1.5),
    gain=st.floats(0.8, 1.2),
    seed=st.integers(0, 1000),
)
def test_second_order_fit_returns_the_parameters_it_was_made_with(delay, wn, zeta, gain, seed):
    rng = np.random.default_rng(seed)
    t_sp, u_sp = doublets()
    t = samples(t_sp[-1], rng)
    truth = ResponseFit("second_order", delay, gain, wn_rad_s=wn, zeta=zeta, offset=0.01)
    y = simulate(truth, t_sp, u_sp, t) + rng.normal(0.0, NOISE_RAD, len(t))
    fit = fit_second_order(t_sp, u_sp, t, y)
    assert fit.delay_s == pytest.approx(delay, abs=0.004)  # a fifth of the 20 ms send period
    assert fit.wn_rad_s == pytest.approx(wn, rel=0.05)
    assert fit.zeta == pytest.approx(zeta, rel=0.05, abs=0.02)
    assert fit.gain == pytest.approx(gain, rel=0.01)
    assert fit.offset == pytest.approx(0.01, abs=0.001)
    assert fit.rms_residual == pytest.approx(NOISE_RAD, rel=0.2)


def test_integrating_fit_returns_delay_lag_and_gain():
    rng = np.random.default_rng(1)
    t_sp = np.arange(0.0, 2.0, 0.02)
    u_sp = np.where((t_sp >= 0.5) & (t_sp < 1.0), 0.04, np.where(t_sp >= 1.0, -0.04, 0.0))
    u_sp = np.where(t_sp >= 1.5, 0.0, u_sp)
    t = samples(2.0, rng, rate_hz=50.0)
    truth = ResponseFit("integrating", 0.02, 19.6, lag_s=0.05, offset=-0.1)
    y = simulate(truth, t_sp, u_sp, t) + rng.normal(0.0, 0.005, len(t))  # m/s
    fit = fit_integrating(t_sp, u_sp, t, y)
    assert fit.delay_s == pytest.approx(0.02, abs=0.01)
    assert fit.lag_s == pytest.approx(0.05, abs=0.015)
    assert fit.gain == pytest.approx(19.6, rel=0.03)
    assert fit.offset == pytest.approx(-0.1, abs=0.005)


def test_step_response_is_the_textbook_one():
    t = np.array([-0.1, 0.0, 0.5, 5.0])
    y = second_order_step(t, 4.0, 0.5)
    wd = 4.0 * math.sqrt(0.75)
    assert y[0] == y[1] == 0.0
    expected = 1 - math.exp(-1.0) * (math.cos(wd * 0.5) + 2.0 / wd * math.sin(wd * 0.5))
    assert y[2] == pytest.approx(expected)
    assert y[3] == pytest.approx(1.0, abs=1e-3)
    # critically and over-damped: monotonic, no overshoot, continuous across zeta = 1
    for zeta in (1.0, 1.0 + 1e-5, 2.0):
        assert np.all(np.diff(second_order_step(np.linspace(0, 5, 500), 4.0, zeta)) >= -1e-12)
    assert second_order_step(np.array([0.3]), 4.0, 1.0 - 1e-5)[0] == pytest.approx(
        second_order_step(np.array([0.3]), 4.0, 1.0 + 1e-5)[0], abs=1e-4
    )


def test_step_figures_of_a_known_system():
    figures = step_figures(0.05, 10.0, 0.5)
    assert figures["overshoot_pct"] == pytest.approx(100 * math.exp(-math.pi / math.sqrt(3)), 0.01)
    assert figures["t63_s"] > 0.05
    assert figures["settling_2pct_s"] == pytest.approx(0.05 + 0.81, abs=0.05)  # ~ 4 / (zeta wn)


def test_nelder_mead_finds_the_minimum_of_a_bowl():
    x, value = nelder_mead(lambda p: (p[0] - 1) ** 2 + 10 * (p[1] + 2) ** 2, (0, 0), (1, 1))
    assert x == pytest.approx([1, -2], abs=1e-4) and value < 1e-8
