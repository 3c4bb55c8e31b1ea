"""The vehicle physics against hand calculations (config: sitl_configs/x930.toml)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.config import load_config
from sensors.geometry import GRAVITY_MPS2
from sim.interfaces import RotorCommand
from sim.physics.aero import wall_normal_force
from sim.physics.vehicle import VehicleSim, command_to_force, force_to_command
from sim.physics.world import outdoor, paper_lab

CONFIG = load_config()
VEHICLE = CONFIG.vehicle
HOVER_N = VEHICLE.mass_kg * GRAVITY_MPS2
LEVEL = RotorCommand(0.0, 0.0, 0.0, HOVER_N)


def fly(sim: VehicleSim, seconds: float, rotor=LEVEL, thrusters=(0, 0, 0, 0)):
    for _ in range(round(seconds / sim.dt)):
        state = sim.step(rotor, thrusters)
    return state


def test_hover_thrust_equal_to_weight_holds_altitude():
    sim = VehicleSim(VEHICLE, outdoor(), seed=0, initial_position_ned=(0, 0, -20))
    state = fly(sim, 5.0)
    # No wind; 20 m up the ground effect adds (R/4z)^2 = 4e-6 of thrust: < 1 mm in 5 s.
    assert state.position_ned[2] == pytest.approx(-20.0, abs=1e-3)
    assert np.linalg.norm(state.velocity_ned) < 1e-3


def terminal_speed(force_n: float) -> float:
    """Root of 0.4 v^2 + 0.5 v = F (the config's drag)."""
    (c1,), (c2,) = VEHICLE.drag_linear_n_s_per_m[:1], VEHICLE.drag_quadratic_n_s2_per_m2[:1]
    return (-c1 + math.sqrt(c1 * c1 + 4 * c2 * force_n)) / (2 * c2)


@pytest.mark.parametrize(("command", "force"), [(1.0, 5.0), (-1.0, 4.6)])
def test_terminal_speed_with_full_x_thrust(command, force):
    sim = VehicleSim(VEHICLE, outdoor(), seed=0, initial_position_ned=(0, 0, -10))
    state = fly(sim, 20.0, thrusters=(command, command, 0, 0))
    expected = terminal_speed(force)  # 2.97 m/s forward, 2.82 m/s back
    assert math.copysign(1, command) * state.velocity_ned[0] == pytest.approx(expected, rel=0.02)
    # Tilt-free translation: the thrusters act in the plane of the centre of mass.
    assert max(abs(a) for a in state.attitude_rpy) < math.radians(0.1)


@given(st.floats(0.01, 1.0))
def test_thruster_curve_is_weaker_in_reverse_and_invertible(u):
    thruster = VEHICLE.thrusters[0]
    assert -command_to_force(-u, thruster) < command_to_force(u, thruster)
    assert command_to_force(u, thruster) <= thruster.max_forward_n
    for s in (u, -u):
        assert force_to_command(command_to_force(s, thruster), thruster) == pytest.approx(s)


def test_thruster_step_reaches_63_percent_at_its_time_constant():
    thruster = VEHICLE.thrusters[0]
    sim = VehicleSim(VEHICLE, outdoor(), seed=0, initial_position_ned=(0, 0, -10))
    command = 0.5  # a small step: the slew limit (40 N/s) stays inactive
    target = command_to_force(command, thruster)
    assert target / thruster.time_constant_s < thruster.max_rate_n_per_s
    state = fly(sim, thruster.time_constant_s, thrusters=(command, 0, 0, 0))
    assert state.thruster_forces_n[0] / target == pytest.approx(1 - math.exp(-1), abs=0.01)


def test_tool_contact_records_speed_and_settles_at_force_over_stiffness():
    sim = VehicleSim(VEHICLE, paper_lab(), seed=0, initial_position_ned=(-1.5, 0, -2))
    state = sim.state
    while not state.contact:
        before = state
        state = sim.step(LEVEL, (1, 1, 0, 0))
    # The tip moves with the body (no rotation): its speed into the wall is the body's.
    assert state.contact_speed_mps == pytest.approx(before.velocity_ned[0], rel=0.02)
    assert state.contact_speed_mps > 1.0
    state = fly(sim, 8.0, thrusters=(1, 1, 0, 0))
    assert state.contact
    # Full thrust 5 N against a 2000 N/m tool: 2.5 mm in, at rest (friction holds height).
    assert state.tool_tip_ned[0] == pytest.approx(5.0 / 2000.0, rel=0.1)
    assert state.contact_force_n == pytest.approx(5.0, rel=0.05)


def test_rotors_touching_a_side_wall_are_a_stiff_contact():
    # Full sideways thrust into the lab's east wall (east = 2.5 m): the rotor tips touch.
    sim = VehicleSim(VEHICLE, paper_lab(), seed=0, initial_position_ned=(-2.0, 1.2, -2))
    state = fly(sim, 6.0, thrusters=(0, 0, 1, 1))
    assert state.contact and {c.part for c in sim.contacts} == {"rotors"}
    # 5 N of thrust plus the wall's attraction at zero gap, on 20 kN/m: ~0.3 mm deep.
    push = 5.0 + wall_normal_force(0.0, 0.0, HOVER_N, sim.aero)
    penetration = state.position_ned[1] + sim.aero.rotor_tip_radius_m - 2.5
    assert penetration == pytest.approx(
        push / sim.airframe.rotor_contact.stiffness_n_per_m, rel=0.05
    )


def test_differential_thrust_yaw_moment_is_resisted_by_the_yaw_loop():
    sim = VehicleSim(VEHICLE, outdoor(), seed=0, initial_position_ned=(0, 0, -20))
    state = fly(sim, 1.0, thrusters=(1, -1, 0, 0))
    # Net 2.5 - 2.3 = 0.2 N forward for ~1 s (less the 0.05 s lag); drag at these < 0.05 m/s
    # is < 0.03 N, so the speed is 0.2 / 4.5 * 0.95 within 15 %.
    assert state.velocity_ned[0] == pytest.approx(0.2 / VEHICLE.mass_kg * 0.95, rel=0.15)
    peak = max(abs(fly(sim, 0.002, thrusters=(1, -1, 0, 0)).attitude_rpy[2]) for _ in range(2000))
    # 0.3 m * (2.5 + 2.3) N = 1.44 N m, within the 1.5 N m of rotor yaw torque: the P rate
    # loop alone would leave M / (Izz k_rate) * tau_att = 1.44 / (0.23 * 50) * 0.1 rad (0.7
    # degree); the integrator takes it back to zero.
    assert peak < math.radians(0.7)
    assert abs(sim.state.attitude_rpy[2]) < math.radians(0.01)
