"""Altitude hold on a simple vertical mass model, and the tilt conversion."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from flight_modes.altitude import AltitudeConfig, start_altitude, step_altitude
from flight_modes.tilt import force_to_attitude, thrust_for_tilt
from sensors.geometry import GRAVITY_MPS2

MASS = 4.5  # kg, the X930 in sitl_configs/x930.toml


def fly(config, hover_true, seconds, throttle=lambda t: 0.0, h0=1.0, target0=None):
    """Vertical mass with a first-order rotor lag (50 ms) and linear drag; control at 50 Hz.

    The real hover thrust (hover_true) differs from the configured one, as a real battery
    does: only the integral term can remove the resulting offset.
    """
    max_thrust_n = MASS * GRAVITY_MPS2 / hover_true
    h, v, thrust_n = h0, 0.0, MASS * GRAVITY_MPS2
    state = start_altitude(0.0, h0 if target0 is None else target0)
    dt, tau, drag = 0.005, 0.05, 0.5
    history = []
    for k in range(round(seconds / dt)):
        t = k * dt
        if k % 4 == 0:
            state, command = step_altitude(config, state, t, h, v, throttle(t))
            history.append((t, h, command, state.target_m))
        thrust_n += (command * max_thrust_n - thrust_n) * dt / tau
        v += (thrust_n - MASS * GRAVITY_MPS2 - drag * v) / MASS * dt
        h += v * dt
    return history


def test_holds_the_height_despite_a_wrong_hover_value():
    config = AltitudeConfig(hover_thrust=0.5)
    history = fly(config, hover_true=0.55, seconds=20.0, target0=1.5)
    late = [h for t, h, _, _ in history if t > 12.0]
    # No noise in the model: the 0.245 m P-only offset (0.1 g / kp) must be gone.
    assert max(abs(h - 1.5) for h in late) < 0.01
    assert all(config.min_thrust <= c <= config.max_thrust for _, _, c, _ in history)


def test_throttle_stick_moves_the_target_at_the_climb_rate():
    config = AltitudeConfig()
    history = fly(config, 0.5, seconds=16.0, throttle=lambda t: 1.0 if 2.0 <= t < 4.0 else 0.0)
    target_end = history[-1][3]
    assert target_end == pytest.approx(1.0 + 2.0 * config.max_climb_mps, abs=0.03)
    assert history[-1][1] == pytest.approx(target_end, abs=0.01)
    assert max(h for _, h, _, _ in history) < target_end + 0.15  # no large overshoot


def test_target_stays_within_reach_of_the_vehicle():
    config = AltitudeConfig()
    state = start_altitude(0.0, 1.0)
    for k in range(1, 200):  # full stick up while the vehicle cannot move (on the ground)
        state, thrust = step_altitude(config, state, k * 0.02, 1.0, 0.0, 1.0)
    assert state.target_m == pytest.approx(1.0 + config.max_error_m)
    assert abs(state.integral_mps2) <= config.max_integral_mps2
    assert thrust == pytest.approx(config.hover_thrust * (1 + config.max_accel_mps2 / GRAVITY_MPS2))


def test_invalid_height_gives_hover_thrust():
    config = AltitudeConfig(hover_thrust=0.45)
    state = start_altitude(0.0, 1.0)
    state, thrust = step_altitude(config, state, 0.02, math.nan, 0.0, None)
    assert thrust == 0.45 and state.target_m == 1.0


def forward_model(roll, pitch, weight):
    """Horizontal force of a tilted vehicle whose vertical thrust component equals its weight."""
    thrust = weight / (math.cos(roll) * math.cos(pitch))
    return -thrust * math.cos(roll) * math.sin(pitch), thrust * math.sin(roll)


@given(
    st.floats(-5.0, 5.0),
    st.floats(-5.0, 5.0),
)
def test_tilt_realises_the_force_or_its_limited_version(fx, fy):
    max_tilt = math.radians(10.0)
    roll, pitch = force_to_attitude((fx, fy), MASS, max_tilt)
    weight = MASS * GRAVITY_MPS2
    gx, gy = forward_model(roll, pitch, weight)
    tilt = math.acos(math.cos(roll) * math.cos(pitch))
    assert tilt <= max_tilt + 1e-9
    limit = weight * math.tan(max_tilt)
    scale = min(1.0, limit / math.hypot(fx, fy)) if (fx or fy) else 1.0
    assert gx == pytest.approx(fx * scale, abs=1e-9)
    assert gy == pytest.approx(fy * scale, abs=1e-9)


def test_tilt_signs_follow_frd():
    roll, pitch = force_to_attitude((2.0, 0.0), MASS, math.radians(10))
    assert pitch < 0 and roll == 0  # forward force: nose down
    roll, pitch = force_to_attitude((0.0, 2.0), MASS, math.radians(10))
    assert roll > 0 and pitch == 0  # force to the right: right wing down
    assert thrust_for_tilt(0.5, 0.1, 0.1) == pytest.approx(0.5 / math.cos(0.1) ** 2)
