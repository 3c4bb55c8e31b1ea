"""mpc/delay.py: commands that act a dead time late through a lag, and the state predicted
over that dead time (propulsion = "tilt")."""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest

from companion.config import load_config
from mpc.controller import MpcState
from mpc.delay import LaggedForces, predict
from mpc.model import ThrusterModel

VEHICLE = load_config().vehicle
FRICTIONLESS = ThrusterModel.from_vehicle(
    dataclasses.replace(
        VEHICLE, drag_linear_n_s_per_m=(0.0, 0.0), drag_quadratic_n_s2_per_m2=(0.0, 0.0)
    )
)


def test_a_command_acts_after_the_dead_time_then_through_the_lag():
    lag = LaggedForces(0.1, 0.05, 2)
    lag.advance(0.0)
    lag.command(0.0, (1.0, -2.0))
    assert lag.advance(0.05) == (0.0, 0.0)  # still in flight
    f = lag.advance(0.15)
    assert f == pytest.approx((1 - math.exp(-1), -2 * (1 - math.exp(-1))))
    assert lag.advance(0.15) == f  # no time, no change
    lag.reset()
    assert lag.advance(1.0) == (0.0, 0.0)


def test_commands_in_flight_take_over_at_their_own_times():
    lag = LaggedForces(0.1, 0.05, 1)
    lag.advance(0.0)
    lag.command(0.0, (1.0,))
    lag.command(0.02, (0.0,))  # acts from 0.07: the first acted for 0.02 s only
    (f,) = lag.advance(0.2)
    expected = (1 - math.exp(-0.2)) * math.exp(-1.3)
    assert f == pytest.approx(expected)


def test_the_path_over_the_dead_time_is_what_advance_will_give():
    lag = LaggedForces(0.1, 0.08, 1)
    lag.advance(0.0)
    lag.command(0.0, (2.0,))
    lag.advance(0.03)
    lag.command(0.03, (-1.0,))
    path = lag.path(4)
    before = lag.forces
    ahead = [copy.deepcopy(lag).advance(0.03 + 0.02 * (k + 1)) for k in range(4)]
    assert lag.forces == before  # path() changes nothing
    assert [f for (f,) in path] == pytest.approx([f for (f,) in ahead])


def test_without_dead_time_the_path_is_the_present():
    lag = LaggedForces(0.1, 0.0, 2)
    lag.advance(0.0)
    lag.command(0.0, (1.0, 1.0))
    assert lag.path(3) == [(0.0, 0.0)] * 3


def test_prediction_integrates_a_constant_force_exactly():
    m = FRICTIONLESS.n_thrusters
    forces = np.zeros(m)
    forces[0] = forces[1] = 1.0  # the two x thrusters: 2 N towards the wall
    push = float((FRICTIONLESS.allocation @ forces)[0])
    state = MpcState(1.0, 0.2, 0.1, 0.05, 0.0, tuple(forces))
    ahead = predict(FRICTIONLESS, state, [tuple(forces)] * 4, 0.08, np.zeros(2))
    a = push / FRICTIONLESS.mass_kg  # towards the wall: v_x += a, d falls
    assert ahead.distance_m == pytest.approx(1.0 - 0.1 * 0.08 - 0.5 * a * 0.08**2)
    assert ahead.vx_mps == pytest.approx(0.1 + a * 0.08)
    assert ahead.distance_rate_mps == pytest.approx(-0.1 - a * 0.08)
    assert ahead.along_m == pytest.approx(0.2 + 0.05 * 0.08)
    assert ahead.vy_mps == pytest.approx(0.05)
    assert predict(FRICTIONLESS, state, [], 0.08, np.zeros(2)) == state
