"""The project's simulator as PX4's physics (sim/firmware/px4_physics.py): the mixer geometry
and PX4's conventions, the HIL messages' contents, and on the real PX4 v1.16 SITL a hover
on our physics with a thruster command (MAV_CMD_DO_SET_ACTUATOR) acting in the simulated
state, and the companion's thruster flight (`nwps sitl px4 --physics nwps`, hold_near_wall,
about 45 s). The real-SITL tests start PX4 from ../shared/sitl (NWPS_SITL_DIR) on INSTANCE
8 and 9 in their own RUNDIRs, and are skipped only when that folder is absent.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from companion.config import load_config
from sensors.geometry import GRAVITY_MPS2
from sim.firmware import launch
from sim.firmware.command import run_firmware
from sim.firmware.gcs import Gcs, mav
from sim.firmware.px4_physics import (
    MAG_FIELD_NED_GAUSS,
    Px4Physics,
    airframe_params,
    ned_to_global,
    pressure_hpa,
    split_controls,
    x930_quad,
)
from sim.physics.sensor_models import ImuModel
from sim.physics.vehicle import VehicleSim, command_to_force, rng_for
from sim.physics.world import paper_lab

CONFIG = load_config()
INSTANCE, FLIGHT_INSTANCE = 8, 9
THRUSTER_OUTPUTS = (4, 5, 6, 7)  # MAIN 5-8


def hovering(position=(-2.0, 0.0, -1.5)) -> VehicleSim:
    return VehicleSim(CONFIG.vehicle, paper_lab(), seed=1, dt=0.004, initial_position_ned=position)


def hover_output() -> float:
    layout = x930_quad()
    return CONFIG.vehicle.mass_kg * GRAVITY_MPS2 / (layout.max_thrust_n * len(layout.rotors))


def test_the_mixer_parameters_are_the_simulated_rotors_and_the_thrusters_are_actuator_sets():
    layout = x930_quad()
    params = airframe_params(layout, CONFIG.vehicle.mass_kg, THRUSTER_OUTPUTS, gnss=False)
    for i, rotor in enumerate(layout.rotors):
        assert float(params[f"PX4_PARAM_CA_ROTOR{i}_PX"]) == pytest.approx(rotor.x_m)
        assert float(params[f"PX4_PARAM_CA_ROTOR{i}_PY"]) == pytest.approx(rotor.y_m)
        assert float(params[f"PX4_PARAM_CA_ROTOR{i}_KM"]) == rotor.km
        assert params[f"PX4_PARAM_PWM_MAIN_FUNC{i + 1}"] == str(101 + i)  # Motor 1-4
    assert [params[f"PX4_PARAM_PWM_MAIN_FUNC{n}"] for n in (5, 6, 7, 8)] == [
        "301", "302", "303", "304",
    ]  # fmt: skip
    assert float(params["PX4_PARAM_MPC_THR_HOVER"]) == pytest.approx(hover_output(), abs=1e-3)
    assert params["PX4_PARAM_EKF2_GPS_CTRL"] == "0"


def test_px4s_quad_x_order_and_spin_directions():
    """PX4's quad X: 1 front right CCW, 2 rear left CCW, 3 front left CW, 4 rear right CW; a CCW
    propeller's drag turns the body clockwise seen from above: +yaw in FRD (CA_ROTORn_KM > 0)."""
    rotors = x930_quad().rotors
    quadrants = [(np.sign(r.x_m), np.sign(r.y_m), np.sign(r.km)) for r in rotors]
    assert quadrants == [(1, 1, 1), (-1, -1, 1), (1, -1, -1), (-1, 1, -1)]


@pytest.mark.parametrize(
    ("delta", "axis", "sign"),
    [
        ((-1, 1, 1, -1), 0, 1),  # more thrust on the left rotors (2, 3): roll right (+p)
        ((1, -1, 1, -1), 1, 1),  # more on the front rotors (1, 3): pitch up (+q)
        ((1, 1, -1, -1), 2, 1),  # more on the CCW rotors (1, 2): yaw right (+r)
    ],
)
def test_differential_outputs_turn_the_body_as_px4s_mixer_expects(delta, axis, sign):
    vehicle, layout = hovering(), x930_quad()
    outputs = [hover_output() + 0.05 * d for d in delta]
    for _ in range(50):  # 0.2 s: the rotor lag (0.05 s) has settled
        vehicle.step_motors(layout, outputs, [0.0] * 4)
    rates = np.array(vehicle.state.rates_frd)
    assert np.sign(rates[axis]) == sign and abs(rates[axis]) > 0.05
    assert np.all(np.abs(np.delete(rates, axis)) < 0.01 * abs(rates[axis]))


def test_the_hover_output_holds_the_height_and_the_accelerometer_reads_minus_g():
    vehicle, layout = hovering(), x930_quad()
    for _ in range(250):  # 1 s
        vehicle.step_motors(layout, [hover_output()] * 4, [0.0] * 4)
    assert vehicle.state.position_ned[2] == pytest.approx(-1.5, abs=0.01)
    assert vehicle.specific_force_frd == pytest.approx([0.0, 0.0, -GRAVITY_MPS2], abs=0.02)


def test_controls_split_into_rotors_and_thrusters_with_px4s_unset_values_as_zero():
    controls = [0.5, 0.6, 0.7, 0.8, -1.0, 0.25, math.nan, 1.0] + [0.0] * 8
    motors, thrusters = split_controls(controls, 4, THRUSTER_OUTPUTS)
    assert motors == [0.5, 0.6, 0.7, 0.8] and thrusters == [-1.0, 0.25, 0.0, 1.0]


def test_barometer_and_position_helpers():
    assert pressure_hpa(0.0) == pytest.approx(1013.25)
    assert pressure_hpa(500.0) == pytest.approx(954.61, abs=0.05)  # the ISA table
    lat, lon, alt = ned_to_global((111.32, 0.0, -2.0), (47.0, 8.0, 400.0))
    assert (lat - 47.0) * 111_320 == pytest.approx(111.32, rel=2e-3)
    assert lon == 8.0 and alt == 402.0


def test_imu_noise_is_the_datasheets_around_the_truth():
    imu = ImuModel(rng_for(3, "imu"))
    at_rest = ((0, 0, -GRAVITY_MPS2), (0, 0, 0), MAG_FIELD_NED_GAUSS, 955.0)
    samples = np.array([imu.sample(*at_rest)[0] for _ in range(4000)])
    assert samples.mean(axis=0) == pytest.approx(
        [0, 0, -GRAVITY_MPS2], abs=5 * imu.accel_sigma_mps2 / 60
    )
    assert samples.std(axis=0) == pytest.approx([imu.accel_sigma_mps2] * 3, rel=0.1)


# --- on the real PX4 ------------------------------------------------------------------------


def _wait(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"{what}: not within {timeout_s:.0f} s"
        time.sleep(0.05)


@pytest.mark.real_sitl
def test_px4_hovers_on_our_physics_and_a_thruster_command_pushes_the_vehicle(tmp_path):
    """GNSS on (HIL_GPS): the thruster path without the companion. PX4 arms, takes off and
    holds on our physics; DO_SET_ACTUATOR on Actuator Set 3-4 (the two y thrusters, no net
    yaw moment) reaches HIL_ACTUATOR_CONTROLS 7-8 and, through the thrusters' curve and lag,
    pushes the simulated vehicle east before PX4's position hold can answer it."""
    vehicle, layout = hovering(position=(-2.5, 0.0, -0.30)), x930_quad()
    physics = Px4Physics(vehicle, layout, instance=INSTANCE, seed=2, gnss=True).start()
    env = airframe_params(layout, CONFIG.vehicle.mass_kg, THRUSTER_OUTPUTS, gnss=True)
    env |= {"PX4_SIM_MODEL": "none_iris", "PX4_PARAM_MIS_TAKEOFF_ALT": "1.5"}
    firmware = launch.px4(launch.default_sitl_dir(), tmp_path / "px4", INSTANCE, **env)
    gcs = None
    try:
        firmware.start()
        gcs = Gcs(firmware.gcs_url, bytewise_params=True, target_system=firmware.system_id)

        def ready() -> bool:
            status = gcs.newest("SYS_STATUS", 2.0)
            return status is not None and bool(
                status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK
            )

        _wait(ready, 40.0, "PX4's pre-arm checks on our sensors")
        assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        nan = math.nan
        assert gcs.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan) == 0
        _wait(lambda: vehicle.state.position_ned[2] < -1.6, 20.0, "climb to 1.5 m")
        time.sleep(2.0)  # the take-off's end: PX4 holds
        assert physics.stats.armed and physics.error is None
        tilt = max(abs(a) for a in vehicle.state.attitude_rpy[:2])
        assert tilt < math.radians(3), "a steady hover"
        east0 = vehicle.state.position_ned[1]

        assert gcs.command(187, nan, nan, 0.6, 0.6, nan, nan, 0) == mav.MAV_RESULT_ACCEPTED
        time.sleep(0.6)
        assert physics.thrusters == [0.0, 0.0, pytest.approx(0.6), pytest.approx(0.6)]
        y_thruster = CONFIG.vehicle.thrusters[2]
        force = command_to_force(0.6, y_thruster, vehicle.airframe.thrust_curve_exponent)
        assert vehicle.state.thruster_forces_n[2:] == pytest.approx([force, force], rel=0.01)
        # 2 x 2.3 N on 4.5 kg: 0.52 m/s^2, 9 cm in the first 0.6 s; PX4's hold only starts
        # to lean against it once the position error has grown.
        assert vehicle.state.position_ned[1] - east0 > 0.04

        assert gcs.command(187, nan, nan, 0.0, 0.0, nan, nan, 0) == mav.MAV_RESULT_ACCEPTED
        time.sleep(0.5)
        assert vehicle.state.thruster_forces_n == pytest.approx([0.0] * 4, abs=0.01)
        assert physics.stats.lockstep_misses <= physics.stats.steps // 100
    finally:
        if gcs is not None:
            gcs.close()
        firmware.stop()
        physics.stop()


@pytest.fixture(scope="module")
def thruster_flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("px4_thrusters")
    return run_firmware("px4", "hold_near_wall", out, instance=FLIGHT_INSTANCE, physics="nwps")


@pytest.mark.real_sitl
def test_the_companion_flies_its_thrusters_on_the_real_px4_without_gnss(thruster_flight):
    """The paper's propulsion on the real firmware: GNSS off, EKF2 on the companion's vision,
    Auto-horizontal in OFFBOARD with the MPC's forces through DO_SET_ACTUATOR; the hold
    within issue 12's targets (RMS 2 cm, max 6 cm), the tool outside its clearance."""
    s = thruster_flight
    assert s["physics"] == "nwps" and s["autopilot_firmware"] == "px4 1.16.0"
    assert s["modes"] == ["manual", "auto_horizontal", "manual"]
    assert "OFFBOARD" in s["autopilot_modes"]
    assert s["ekf_vision_fused_fraction"] >= 0.95
    assert s["hold_distance_error_m"]["samples"] > 0
    assert s["hold_distance_error_m"]["rms"] <= 0.02 and s["hold_distance_error_m"]["max"] <= 0.06
    assert s["thruster_force_n"]["max"] > 0.5  # the MPC pushed with them
    assert s["min_tool_clearance_m"] > 0.15  # [mpc].clearance_m
    assert s["disarmed_at_end"] and s["companion_exit_code"] == 0
    assert s["lockstep"]["misses"] <= s["lockstep"]["samples"] // 100
