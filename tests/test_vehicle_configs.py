"""The vehicle configurations in sitl_configs/: the paper's X930 and a small quad.

Every file loads through every section parser the companion uses; the quad differs from the
X930 where a smaller vehicle must (mass, thrusters, drag, tool) and keeps the same sensors;
its thrust and drag are physically plausible by bounds derived below; its MPC builds and
flies an approach against a plant that is not its model.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bench.mpc_plant import PlantVariation, WallPlant
from companion.config import load_config
from mpc.controller import MpcMode, MpcReference, ThrusterMpc
from mpc.model import ThrusterModel
from sensors.config import Config, Vehicle
from sensors.geometry import GRAVITY_MPS2

CONFIGS = Path(__file__).resolve().parent.parent / "sitl_configs"
TOML_FILES = sorted(CONFIGS.glob("*.toml"))


def terminal_speed(vehicle: Vehicle, axis: int, reverse: bool = False) -> float:
    """Steady speed (m/s) along body axis 0 (x) or 1 (y) at full thrust: drag = thrust."""
    thrust = sum(
        t.max_reverse_n if reverse else t.max_forward_n
        for t in vehicle.thrusters
        if abs(t.axis[axis]) > 0.99
    )
    c, q = vehicle.drag_linear_n_s_per_m[axis], vehicle.drag_quadratic_n_s2_per_m2[axis]
    return (-c + math.sqrt(c * c + 4 * q * thrust)) / (2 * q)


def axis_thrust(vehicle: Vehicle, axis: int) -> float:
    """The weaker (reverse) full thrust along a body axis, N."""
    return sum(t.max_reverse_n for t in vehicle.thrusters if abs(t.axis[axis]) > 0.99)


def drag(vehicle: Vehicle, axis: int, speed: float) -> float:
    return (
        vehicle.drag_linear_n_s_per_m[axis] * speed
        + vehicle.drag_quadratic_n_s2_per_m2[axis] * speed**2
    )


@pytest.fixture(scope="module")
def quad() -> Config:
    return load_config(CONFIGS / "small_quad.toml")


@pytest.fixture(scope="module")
def x930() -> Config:
    return load_config(CONFIGS / "x930.toml")


def test_both_vehicles_are_there():
    assert {p.name for p in TOML_FILES} >= {"x930.toml", "small_quad.toml"}


@pytest.mark.parametrize("path", TOML_FILES, ids=lambda p: p.name)
def test_every_section_parser_accepts_it(path):
    load_config(path)  # every section: raises ConfigError naming the key otherwise


def test_quad_is_smaller_where_a_quad_must_be(quad, x930):
    q, x = quad.vehicle, x930.vehicle
    assert q.mass_kg < x.mass_kg
    pairs = list(zip(q.thrusters, x.thrusters, strict=True))
    assert all(t.max_forward_n < u.max_forward_n for t, u in pairs)
    assert all(t.max_reverse_n < u.max_reverse_n for t, u in pairs)
    for mine, theirs in (
        (q.drag_linear_n_s_per_m, x.drag_linear_n_s_per_m),
        (q.drag_quadratic_n_s2_per_m2, x.drag_quadratic_n_s2_per_m2),
    ):
        assert all(a < b for a, b in zip(mine, theirs, strict=True))
    assert q.tool_tip_m[0] < x.tool_tip_m[0]
    span = max(abs(c) for t in q.thrusters for c in t.position_m)
    assert span < max(abs(c) for t in x.thrusters for c in t.position_m)


def test_quad_keeps_the_same_sensors_and_layout(quad, x930):
    assert [m.model for m in quad.lidars] == [m.model for m in x930.lidars]
    assert all(m.direction == (1.0, 0.0, 0.0) for m in quad.lidars)
    # the same corner order s1..s4 (left/right, top/bottom signs) on a smaller rectangle
    signs = [tuple(np.sign(m.position_m)) for m in quad.lidars]
    assert signs == [tuple(np.sign(m.position_m)) for m in x930.lidars]
    assert [t.axis for t in quad.vehicle.thrusters] == [t.axis for t in x930.vehicle.thrusters]
    assert quad.uwb.anchors == x930.uwb.anchors  # the same lab survey
    assert quad.vehicle.propulsion == "thrusters"


def test_x930_model_reproduces_the_papers_measured_speeds(x930):
    """Paper section 5.4: 2.87 m/s out and 2.8 m/s back at full thrust (GPS-measured). The
    tolerance, 0.15 m/s, is GPS speed accuracy (~0.1 m/s) plus the paper's rounding."""
    assert terminal_speed(x930.vehicle, 0) == pytest.approx(2.87, abs=0.15)
    assert terminal_speed(x930.vehicle, 0, reverse=True) == pytest.approx(2.8, abs=0.15)


@pytest.mark.parametrize("path", TOML_FILES, ids=lambda p: p.name)
def test_thrust_and_drag_are_plausible(path):
    config = load_config(path)
    v, mpc = config.vehicle, config.mpc
    modes = config.modes
    for axis in (0, 1):
        thrust = axis_thrust(v, axis)
        # Control authority: at the MPC's speed limit drag takes at most half the weaker
        # thrust, the rest is left for the wall effect, gusts and braking.
        assert drag(v, axis, mpc.max_speed_mps) <= 0.5 * thrust
        # Braking: the approach envelope allows speed = approach_gain x gap, so holding to it
        # needs a deceleration of approach_gain x speed; at the speed limit, without the help
        # of drag, the thrusters alone must give it.
        assert thrust / v.mass_kg >= mpc.approach_gain_per_s * mpc.max_speed_mps
        # Comparability with propulsion = "tilt": tilting within max_tilt_deg must produce
        # the thrusters' full force, else the tilt mode (SITLs, the paper's comparison) could
        # not fly the same manoeuvres.
        assert thrust / (v.mass_kg * GRAVITY_MPS2) <= math.tan(modes.max_tilt_rad)
        # And the speed limit is reachable with thrust to spare (the bound above implies it).
        assert terminal_speed(v, axis, reverse=True) > mpc.max_speed_mps


def test_quad_mpc_builds_and_holds_against_a_wrong_plant(quad):
    """Approach from 2.0 m, hold 0.9 m (tool tip 0.4 m from the wall) on a plant with 20 %
    more mass, twice the drag and a wall attraction (0.2 N, scaled from the X930 tests'
    0.5 N by mass): offset-free control must settle to 1 mm, never passing the clearance."""
    settings = replace(quad.mpc, deadline_s=3600.0)  # no wall-clock dependence
    mpc = ThrusterMpc.from_config(quad, settings)
    model = ThrusterModel.from_vehicle(quad.vehicle)
    variation = PlantVariation(mass_scale=1.2, drag_scale=2.0, wall_attraction_n=0.2)
    plant = WallPlant(model, variation, 2.0, 0.0, -math.radians(10.0))
    reference = MpcReference(MpcMode.HOLD, 0.9)
    gaps, distances = [], []
    for _ in range(round(10.0 / settings.tick_s)):
        state = plant.state()
        command = mpc.step(state, reference)
        assert not command.fallback_used, command.status_text
        forces = np.asarray(command.forces_n)
        assert np.all(forces <= model.max_forward_n + 1e-6)
        assert np.all(forces >= -model.max_reverse_n - 1e-6)
        plant.advance(command.forces_n, settings.tick_s)
        gaps.append(state.distance_m - model.tool_reach(state.relative_yaw_rad))
        distances.append(state.distance_m)
    assert min(gaps) >= settings.clearance_m - 1e-3
    assert all(abs(d - 0.9) < 1e-3 for d in distances[-25:])
