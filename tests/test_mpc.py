"""The thruster MPC in closed loop against a plant that is not its model (bench.mpc_plant).

The plant state is fed back exactly (no sensor noise), so steady-state tolerances are set by
what offset-free control promises (no bias once the disturbance observer has converged:
1 mm, 5 mm/s) rather than by sensor specs; transient ones by the physics (a 0.5 N gust on
5.4 kg moves the vehicle a few mm before the controller catches it).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.mpc_plant import PlantVariation, WallPlant
from companion.config import load_config, parse_config
from mpc.controller import MpcMode, MpcReference, MpcState, MpcStatus, ThrusterMpc
from mpc.fallback import allocate, allocation_inverse, pd_forces, saturate
from mpc.model import ThrusterModel
from mpc.qp import QpSolution
from mpc.settings import MpcSettings
from sensors.config import ConfigError
from sensors.geometry import Frame

CONFIG = load_config()
MODEL = ThrusterModel.from_vehicle(CONFIG.vehicle)
TICK = MpcSettings().tick_s
BOUND_TOL = 1e-6  # N: the QP's own feasibility tolerance
WRONG = PlantVariation(
    mass_scale=1.2, drag_scale=2.0, wall_attraction_n=0.5, gust_n=(0.5, -0.3), gust_start_s=7.0
)


@pytest.fixture(scope="module")
def shared_qp():
    """One QP for the tests with default settings (building it is the slow part)."""
    return ThrusterMpc.from_config(CONFIG, CONFIG.mpc).qp


def run(controller, plant, reference, seconds, on_tick=None):
    """Closed loop; returns the commands and the plant states seen by the controller."""
    commands, states = [], []
    for k in range(round(seconds / TICK)):
        state = plant.state()
        ref = reference(k * TICK) if callable(reference) else reference
        command = controller.step(state, ref)
        if on_tick:
            on_tick(k, command)
        plant.advance(command.forces_n, TICK)
        commands.append(command)
        states.append(state)
    return commands, states


def within_bounds(forces) -> bool:
    forces = np.asarray(forces)
    return bool(
        np.all(forces <= MODEL.max_forward_n + BOUND_TOL)
        and np.all(forces >= -MODEL.max_reverse_n - BOUND_TOL)
    )


# Tests never depend on how fast this (shared) machine is: no deadline unless under test.
UNTIMED = replace(MpcSettings(), deadline_s=3600.0)


def controller(shared_qp, **changes) -> ThrusterMpc:
    return ThrusterMpc(MODEL, replace(UNTIMED, **changes), qp=shared_qp)


@pytest.mark.parametrize("mass_scale", [0.8, 1.2])
@pytest.mark.parametrize("yaw_deg", [0.0, 20.0])
def test_approach_and_hold_against_a_wrong_plant(shared_qp, mass_scale, yaw_deg):
    mpc = controller(shared_qp)
    plant = WallPlant(
        MODEL, replace(WRONG, mass_scale=mass_scale), 2.5, 0.0, -math.radians(yaw_deg)
    )
    clearance = MpcSettings().clearance_m
    commands, states = run(mpc, plant, MpcReference(MpcMode.HOLD, 1.0), 12.0)
    gaps = [s.distance_m - MODEL.tool_reach(s.relative_yaw_rad) for s in states]
    assert all(within_bounds(c.forces_n) for c in commands)
    assert min(gaps) >= clearance - 1e-3  # soft constraint: at most 1 mm inside under a gust
    assert not any(c.fallback_used for c in commands)
    final = states[-25:]  # the last half second, 5 s after the gust
    assert all(abs(s.distance_m - 1.0) < 1e-3 for s in final)
    assert all(abs(s.vy_mps) < 5e-3 for s in final)
    # Zero yaw moment from the thrusters in every tick.
    assert max(abs(np.dot(c.forces_n, MODEL.moment_arm)) for c in commands) < 1e-6


def test_sideways_traverse_holds_speed_and_distance(shared_qp):
    mpc = controller(shared_qp)
    plant = WallPlant(MODEL, replace(WRONG, gust_start_s=math.inf), 1.0)
    _, states = run(mpc, plant, MpcReference(MpcMode.HOLD, 1.0, along_speed_mps=0.3), 8.0)
    final = states[-50:]
    assert all(abs(s.vy_mps - 0.3) < 5e-3 for s in final)
    assert all(abs(s.distance_m - 1.0) < 1e-3 for s in final)


def test_velocity_mode_in_body_frame_stops_at_the_clearance(shared_qp):
    """Sticks push 0.5 m/s forward (towards the wall at 20 degrees): the tool must stop."""
    mpc = controller(shared_qp)
    yaw = math.radians(20.0)
    plant = WallPlant(MODEL, WRONG, 3.0, 0.0, -yaw)  # the wall 20 degrees to the left
    ref = MpcReference(MpcMode.VELOCITY, velocity_mps=(0.5, 0.0), frame=Frame.BODY)
    commands, states = run(mpc, plant, ref, 10.0)
    gaps = [s.distance_m - MODEL.tool_reach(-yaw) for s in states]
    assert min(gaps) >= MpcSettings().clearance_m - 1e-3
    # Early on it follows the request: body-x speed 0.5 m/s in the wall frame's terms.
    early = states[100]
    assert early.vx_mps == pytest.approx(0.5 * math.cos(yaw), abs=0.02)
    assert early.vy_mps == pytest.approx(0.5 * math.sin(yaw), abs=0.02)
    assert all(within_bounds(c.forces_n) for c in commands)


def test_contact_sub_mode_touches_slowly(shared_qp):
    mpc = controller(shared_qp)
    plant = WallPlant(MODEL, PlantVariation(wall_attraction_n=0.5), 1.2)
    ref = MpcReference(MpcMode.HOLD, 0.0, contact=True)  # inside the wall: clipped to touching
    touch_speeds = []

    def watch(k, command):
        if plant.tool_gap_m() <= 0.0 and not touch_speeds:
            touch_speeds.append(plant.velocity[0])

    commands, _ = run(mpc, plant, ref, 6.0, watch)
    assert commands[-1].reference_clipped
    assert touch_speeds, "the tool never reached the wall"
    # The plant lags the model (thruster lag, attraction): allow 0.02 m/s over the bound.
    assert touch_speeds[0] <= MpcSettings().contact_speed_mps + 0.02


def test_failed_thruster_uses_the_other_three(shared_qp):
    mpc = controller(shared_qp)
    mpc.set_thruster_failed(0)
    plant = WallPlant(MODEL, replace(WRONG, stuck_thrusters=(0,)), 2.0)
    commands, states = run(mpc, plant, MpcReference(MpcMode.HOLD, 1.2, along_speed_mps=0.1), 12.0)
    assert all(c.forces_n[0] == 0.0 and c.failed_thrusters == (0,) for c in commands)
    assert all(within_bounds(c.forces_n) for c in commands)
    final = states[-25:]
    assert all(abs(s.distance_m - 1.2) < 2e-3 for s in final)
    assert all(abs(s.vy_mps - 0.1) < 5e-3 for s in final)
    # x_right alone pushes off-centre: the y pair must cancel its moment.
    assert max(abs(np.dot(c.forces_n, MODEL.moment_arm)) for c in commands) < 1e-6


def test_infeasible_references_are_clipped(shared_qp):
    mpc = controller(shared_qp)
    plant = WallPlant(MODEL, PlantVariation(), 1.5)
    inside = MpcReference(MpcMode.HOLD, 0.5, along_speed_mps=5.0)  # tool 0.3 m inside the wall
    commands, states = run(mpc, plant, inside, 8.0)
    assert all(c.reference_clipped for c in commands)
    boundary = MODEL.tool_reach(0.0) + MpcSettings().clearance_m
    assert states[-1].distance_m == pytest.approx(boundary, abs=5e-3)
    assert abs(states[-1].vy_mps) <= MpcSettings().max_speed_mps + 5e-3


class FailingQp:
    def __init__(self, qp, fail_every: int):
        self.qp, self.fail_every, self.calls = qp, fail_every, 0

    def solve(self, problem):
        self.calls += 1
        solution = self.qp.solve(problem)
        if self.calls % self.fail_every:
            return solution
        return QpSolution(False, "injected failure", solution.u, solution.x)


def test_solver_failure_falls_back_and_is_counted(shared_qp):
    mpc = ThrusterMpc(MODEL, UNTIMED, qp=FailingQp(shared_qp, fail_every=3))
    plant = WallPlant(MODEL, replace(WRONG, gust_start_s=math.inf), 2.5)
    commands, states = run(mpc, plant, MpcReference(MpcMode.HOLD, 1.0), 10.0)
    failed = [c for c in commands if c.fallback_used]
    assert len(failed) == mpc.fallback_count == len(commands) // 3
    assert all(c.status is MpcStatus.SOLVER_FAILED for c in failed)
    assert all("injected failure" in c.status_text and c.predicted_states.size == 0 for c in failed)
    assert all(within_bounds(c.forces_n) for c in commands)
    assert abs(states[-1].distance_m - 1.0) < 5e-3


def test_deadline_miss_falls_back(shared_qp):
    mpc = controller(shared_qp, deadline_s=1e-9)  # no solve is ever this fast
    plant = WallPlant(MODEL, PlantVariation(), 2.0)
    commands, _ = run(mpc, plant, MpcReference(MpcMode.HOLD, 1.5), 0.2)
    assert mpc.fallback_count == len(commands)
    assert all(c.status is MpcStatus.DEADLINE_MISSED for c in commands)
    assert all(c.status_text.startswith("fallback: deadline missed (") for c in commands)
    assert all(c.deadline_missed and c.fallback_used for c in commands)


def test_invalid_state_turns_thrusters_off(shared_qp):
    mpc = controller(shared_qp)
    bad = MpcState(math.nan, 0.0, 0.0, 0.0, 0.0, (0.0,) * 4)
    command = mpc.step(bad, MpcReference())
    assert command.fallback_used and command.forces_n == (0.0,) * 4
    with pytest.raises(ValueError, match="thruster_forces_n"):
        mpc.step(replace(bad, distance_m=1.0, thruster_forces_n=(0.0,)), MpcReference())
    with pytest.raises(ValueError, match="mode"):
        MpcReference("orbit")


def test_predicted_trajectory_follows_the_model(shared_qp):
    mpc = controller(shared_qp)
    state = MpcState(2.0, 0.0, 0.3, 0.1, -0.2, (0.5, 0.5, 0.0, 0.0))
    command = mpc.step(state, MpcReference(MpcMode.HOLD, 1.0))
    settings = MpcSettings()
    assert command.predicted_states.shape == (settings.horizon_stages + 1, 4)
    assert command.predicted_forces.shape == (settings.horizon_stages, 4)
    assert command.predicted_states[0] == pytest.approx([2.0, 0.0, 0.3, 0.1])
    assert np.allclose(command.predicted_forces[0], command.forces_n)
    # Integrating the plant (nominal, no disturbance) with the plan gives the prediction
    # to within the drag linearisation error over 1 s (a few cm).
    plant = WallPlant(MODEL, PlantVariation(), 2.0, 0.0, -0.2)
    plant.velocity[:] = (0.3, 0.1)
    plant.forces[:] = (0.5, 0.5, 0.0, 0.0)
    for forces in command.predicted_forces:
        plant.advance(forces, settings.stage_dt_s)
    predicted_end = command.predicted_states[-1]
    assert plant.distance_m == pytest.approx(predicted_end[0], abs=0.03)
    assert plant.along_m == pytest.approx(predicted_end[1], abs=0.03)
    assert within_bounds(command.predicted_forces)


@settings(max_examples=200, deadline=None)
@given(
    d_err=st.floats(-3, 3),
    velocity=st.tuples(st.floats(-3, 3), st.floats(-3, 3)),
    psi=st.floats(-1.0, 1.0),
    dist=st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
    previous_force=st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
    failed=st.sampled_from([(), (0,), (2,), (1, 3)]),
)
def test_pd_fallback_is_saturated(d_err, velocity, psi, dist, previous_force, failed):
    """Within bounds and rate limits, zero moment, from any previous command the controller
    could have sent (within bounds, zero moment, failed thrusters at zero)."""
    mask = np.isin(np.arange(4), failed)
    inverse = allocation_inverse(MODEL, mask)
    unbounded = allocate(inverse, np.array(previous_force), psi)
    previous = saturate(MODEL, unbounded, np.zeros(4), np.full(4, np.inf))
    step_limit = MODEL.max_rate_n_per_s * TICK
    forces = pd_forces(
        MODEL,
        distance_error=d_err,
        velocity=np.array(velocity),
        velocity_ref=np.zeros(2),
        psi=psi,
        disturbance_w=np.array(dist),
        kp=4.0,
        kd=4.0,
        previous=previous,
        max_step_n=step_limit,
        inverse=inverse,
    )
    assert within_bounds(forces)
    assert np.all(np.abs(forces - previous) <= step_limit + 1e-9)
    assert np.all(forces[mask] == 0.0)
    assert abs(np.dot(forces, MODEL.moment_arm)) < 1e-9


def test_settings_from_the_config_name_bad_keys():
    assert CONFIG.mpc == MpcSettings(**_file_settings())
    data = _raw_config()
    data["mpc"] = {"clearance_m": -1, "solvr": "daqp", "move_blocks": 99}
    with pytest.raises(ConfigError) as info:
        parse_config(data, "x.toml")
    message = str(info.value)
    assert "[mpc].clearance_m" in message and "[mpc].solvr: unknown key" in message
    assert "[mpc].move_blocks" in message


def test_input_blocks_cover_the_horizon():
    for blocks, stages in [(10, 25), (1, 25), (25, 25), (7, 50)]:
        b = MpcSettings(move_blocks=blocks, horizon_stages=stages).input_blocks
        assert sum(b) == stages and len(b) == blocks and min(b) >= 1


def _raw_config() -> dict:
    return tomllib.loads(Path(CONFIG.source).read_text())


def _file_settings() -> dict:
    return dict(_raw_config()["mpc"])
