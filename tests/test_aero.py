"""Wall and ground aerodynamics and wind, against their formulas and the literature's sizes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.config import load_config
from sensors.geometry import GRAVITY_MPS2
from sim.interfaces import RotorCommand
from sim.physics.aero import (
    X930_AERO,
    Wind,
    WindParams,
    ground_effect_ratio,
    one_minus_cosine,
    wall_effects,
    wall_moment,
    wall_normal_force,
)
from sim.physics.vehicle import VehicleSim, rng_for
from sim.physics.world import Box, outdoor, paper_lab

VEHICLE = load_config().vehicle
HOVER_N = VEHICLE.mass_kg * GRAVITY_MPS2
R = X930_AERO.rotor_radius_m


def test_ground_effect_follows_cheeseman_bennett():
    for z_over_r in (0.6, 1.0, 2.0, 4.0):
        expected = 1.0 / (1.0 - (1.0 / (4.0 * z_over_r)) ** 2)
        assert ground_effect_ratio(z_over_r * R, X930_AERO) == pytest.approx(expected)
    # Clamped below z = R/2 instead of diverging at R/4.
    assert ground_effect_ratio(0.0, X930_AERO) == pytest.approx(1.0 / (1.0 - 0.25))


def test_ground_effect_lifts_a_hovering_vehicle_per_the_formula():
    sim = VehicleSim(VEHICLE, outdoor(), seed=0, initial_position_ned=(0, 0, -0.5))
    state = sim.step(RotorCommand(0, 0, 0, HOVER_N), (0, 0, 0, 0))
    rotor_height = 0.5 + X930_AERO.rotor_plane_z_m * -1
    expected_up = (ground_effect_ratio(rotor_height, X930_AERO) - 1) * GRAVITY_MPS2
    assert -state.velocity_ned[2] / sim.dt == pytest.approx(expected_up, rel=0.01)


def test_wall_force_turns_from_repulsion_to_attraction_closing_in():
    gaps = np.linspace(0.0, 1.5, 301)
    force = np.array([wall_normal_force(g, 0.0, HOVER_N, X930_AERO) for g in gaps])
    assert force[0] > 0  # attraction at the wall (Tanabe 2018)
    assert np.min(force) < 0  # repulsion further out
    assert np.count_nonzero(np.diff(np.sign(force))) == 1  # one sign change
    crossing = gaps[np.argmax(force < 0)]
    assert 1.0 * R < crossing < 4.0 * R  # the distance scale is the rotor radius
    # A few per cent of hover thrust at most (Conyers 2019): 1-2 N against 44 N.
    assert 1.0 < np.max(np.abs(force)) < 2.0
    assert wall_normal_force(13 * R, 0.0, HOVER_N, X930_AERO) == 0.0


def test_tilting_towards_the_wall_adds_attraction():
    towards, level, away = (
        wall_normal_force(0.1, math.sin(a), HOVER_N, X930_AERO) for a in (0.2, 0.0, -0.2)
    )
    assert towards > level > away


def test_wall_moment_tilts_the_thrust_towards_the_wall():
    lab = paper_lab()  # wall normal +north
    up = np.array([0.0, 0.0, -1.0])
    centre = np.array([-(X930_AERO.rotor_tip_radius_m + 0.05), 0.0, -2.0])
    force, moment = wall_effects(lab.planes, centre, up, HOVER_N, X930_AERO)
    assert force[0] > 0 and force[1:] == pytest.approx([0.0, 0.0])
    # A rotation about -east turns 'up' towards north: nose down, towards the wall.
    assert moment[1] < 0 and moment[0] == pytest.approx(0.0)
    assert -moment[1] == pytest.approx(wall_moment(0.05, HOVER_N, X930_AERO))


def test_an_opening_in_the_wall_removes_the_wall_effect():
    hole = Box((-0.1, -1.0, -3.0), (0.1, 1.0, -1.0))
    centre = np.array([-(X930_AERO.rotor_tip_radius_m + 0.05), 0.0, -2.0])
    force, moment = wall_effects(
        paper_lab(wall_holes=(hole,)).planes, centre, np.array([0, 0, -1.0]), HOVER_N, X930_AERO
    )
    assert not force.any() and not moment.any()


def drift(gap_m: float):
    """Half a second of level hover beside the wall (facing east: the tool along the wall)."""
    north = -(X930_AERO.rotor_tip_radius_m + gap_m)
    sim = VehicleSim(
        VEHICLE, paper_lab(), seed=0, initial_position_ned=(north, 0, -2), initial_yaw=math.pi / 2
    )
    level = RotorCommand(0, 0, math.pi / 2, HOVER_N)
    return [sim.step(level, (0, 0, 0, 0)) for _ in range(250)]


def test_a_free_hover_is_drawn_to_the_wall_close_in_and_pushed_off_further_out():
    close, far = drift(0.06), drift(0.6)
    assert close[-1].velocity_ned[0] > 0  # towards the wall (north)
    assert far[-1].velocity_ned[0] < 0
    # The moment rolls it left, towards the wall, before the rate loop's integrator cancels it:
    # about M / (J k_rate) * tau_att = 0.14 / (0.12 * 50) * 0.1 rad, i.e. ~0.1 degree.
    assert not any(s.contact for s in close)
    dip = -min(s.attitude_rpy[0] for s in close)
    assert math.radians(0.02) < dip < math.radians(1.0)


def test_wind_turbulence_statistics_and_determinism():
    params = WindParams(turbulence_sigma_mps=0.3, turbulence_time_s=1.0)
    wind = Wind(params, rng_for(4, "wind"))
    samples = np.array([wind.step(i * 0.01, 0.01) for i in range(60000)])
    # 600 s of a 1 s correlation time: ~300 independent samples, sigma known to ~5 %.
    assert np.std(samples[:, 0]) == pytest.approx(0.3, rel=0.15)
    assert abs(np.mean(samples[:, 0])) < 0.1
    again = Wind(params, rng_for(4, "wind"))
    assert np.array_equal(samples[:100], [again.step(i * 0.01, 0.01) for i in range(100)])


def test_gusts_have_the_one_minus_cosine_shape():
    assert one_minus_cosine(0.0, 3.0) == 0.0
    assert one_minus_cosine(1.5, 3.0) == pytest.approx(1.0)
    assert one_minus_cosine(3.5, 3.0) == 0.0
    params = WindParams(gust_rate_per_s=0.1, gust_amplitude_mps=2.0, gust_duration_s=2.0)
    wind = Wind(params, rng_for(1, "wind"))
    speeds = np.array([np.linalg.norm(wind.step(i * 0.01, 0.01)) for i in range(20000)])
    # Poisson gusts, 0.1 /s lasting 2 s: gusty ~20 % of the time; peaks 1-2 m/s each.
    assert 0.08 < np.mean(speeds > 0) < 0.35
    assert 1.0 < np.max(speeds) < 2 * 2.0  # two may overlap
    assert speeds.min() == 0.0  # calm between gusts: no turbulence configured


def test_steady_wind_pushes_by_the_drag_of_the_air_relative_speed():
    wind = WindParams(steady_ned_mps=(0.0, 1.0, 0.0))
    sim = VehicleSim(VEHICLE, outdoor(), seed=0, initial_position_ned=(0, 0, -20), wind=wind)
    for _ in range(50):
        state = sim.step(RotorCommand(0, 0, 0, HOVER_N), (0, 0, 0, 0))
    # At rest in a 1 m/s wind: 0.5 * 1 + 0.4 * 1^2 = 0.9 N, so 0.2 m/s^2 for 0.1 s.
    assert state.velocity_ned[1] == pytest.approx(0.9 / VEHICLE.mass_kg * 0.1, rel=0.02)
