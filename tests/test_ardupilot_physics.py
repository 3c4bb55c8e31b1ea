"""The project's simulator as ArduCopter's physics (sim/firmware/ardupilot_physics.py, SITL's
JSON interface): the servo frames SITL sends and what is not one (dropped and counted, never
a crash), the PWM as rotor outputs and thruster commands, the JSON line SITL's parser reads,
the lockstep (a step a frame, a resend answered unchanged, a restarted SITL's clock from 0),
the parameter overlay against the simulated X930; and on the real ArduCopter 4.7 SITL the
companion's thruster flight (`nwps sitl ardupilot --physics nwps --scenario hold_near_wall`,
about 60 s), asserted against the simulator's truth. The real-SITL test starts ArduCopter
from ../shared/sitl (NWPS_SITL_DIR) on INSTANCE 6 (NWPS_JSON_INSTANCE) in its own RUNDIR, and
is skipped only when that folder is absent.
"""

from __future__ import annotations

import json
import math
import os
import re
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.config import load_config
from companion.param_files import load_param_file
from sensors.geometry import GRAVITY_MPS2
from sim.firmware.ardupilot_physics import (
    MAGIC_16,
    MAGIC_32,
    THRUSTER_CHANNELS,
    ArduPilotJsonPhysics,
    ServoFrame,
    parse_servo_frame,
    servo_frame_bytes,
    split_pwm,
    state_line,
)
from sim.firmware.autopilots import ArduPilotNwpsPhysics
from sim.firmware.command import run_firmware
from sim.firmware.physics import x930_quad
from sim.physics.vehicle import VehicleSim
from sim.physics.world import paper_lab
from sim.summary import read_csv

CONFIGS = Path(__file__).resolve().parent.parent / "sitl_configs"
CONFIG = load_config(CONFIGS / "x930_ardupilot.toml")
UNIT_INSTANCE = 17  # UDP 9172: the unit tests' socket, no firmware behind it
FLIGHT_INSTANCE = int(os.environ.get("NWPS_JSON_INSTANCE", "6"))
# ArduCopter's defaults the overlay leaves alone (AP_MotorsMulticopter: MOT_SPIN_MIN 0.15,
# MOT_SPIN_MAX 0.95): its thrust 0..1 spans these fractions of the output.
SPIN_MIN, SPIN_MAX = 0.15, 0.95
SIGMA_RANGE_M = CONFIG.estimator.sigma_range_m


def idle_pwm(motors_us: int = 1000, thrusters_us: int = 1500, channels: int = 16) -> list[int]:
    pwm = [0] * channels
    pwm[0:4] = [motors_us] * 4
    for c in THRUSTER_CHANNELS:
        pwm[c] = thrusters_us
    return pwm


@pytest.fixture
def physics():
    vehicle = VehicleSim(CONFIG.vehicle, paper_lab(), seed=1, dt=0.0025)
    p = ArduPilotJsonPhysics(vehicle, x930_quad(), instance=UNIT_INSTANCE, seed=1)
    yield p
    p.stop()


# --- servo frames ---------------------------------------------------------------------------


@pytest.mark.parametrize("channels", [16, 32])
def test_a_servo_frame_of_16_or_32_channels_parses(channels):
    pwm = [1000 + i for i in range(channels)]
    data = struct.pack(f"<HHI{channels}H", MAGIC_16 if channels == 16 else MAGIC_32, 400, 7, *pwm)
    assert len(data) == 8 + 2 * channels  # SIM_JSON.h's servo_packet_16 / _32
    assert parse_servo_frame(data) == ServoFrame(400, 7, tuple(pwm))
    assert servo_frame_bytes(pwm, 7) == data


@pytest.mark.parametrize(
    ("data", "reason"),
    [
        (b"", "short"),
        (b"\x1a\x48", "short"),  # the magic alone
        (servo_frame_bytes(idle_pwm(), 3)[:-2], "short"),  # a channel missing
        (servo_frame_bytes(idle_pwm(), 3) + b"\0\0", "long"),
        (struct.pack("<HHI16H", 12345, 400, 3, *idle_pwm()), "bad magic"),
        (struct.pack("<HHI16H", MAGIC_32, 400, 3, *idle_pwm()), "short"),  # 32 announced
    ],
)
def test_what_is_not_a_servo_frame_is_dropped_and_counted_never_answered(physics, data, reason):
    assert parse_servo_frame(data) == reason
    assert physics.on_datagram(data) is None
    assert physics.stats.dropped == {reason: 1}
    assert physics.stats.steps == 0 and physics.vehicle.t == 0.0


@given(st.binary(max_size=100))
def test_any_datagram_is_a_step_or_a_counted_drop(data):
    vehicle = VehicleSim(CONFIG.vehicle, paper_lab(), seed=1, dt=0.0025)
    p = ArduPilotJsonPhysics(vehicle, x930_quad(), instance=UNIT_INSTANCE + 1, seed=1)
    try:
        answer = p.on_datagram(data)
        assert (answer is None) == (sum(p.stats.dropped.values()) == 1)
        assert p.stats.steps == (0 if answer is None else 1)
    finally:
        p.stop()


def test_pwm_is_rotor_output_and_thruster_command_and_no_pulse_is_nothing():
    pwm = idle_pwm()
    pwm[0:4] = [1000, 1500, 2000, 2100]
    pwm[8:12] = [1500, 2000, 1000, 1375]
    motors, thrusters = split_pwm(pwm)
    assert motors == [0.0, 0.5, 1.0, 1.0] and thrusters == [0.0, 1.0, -1.0, -0.25]
    assert split_pwm([0] * 16) == ([0.0] * 4, [0.0] * 4)  # SITL before its outputs start


# --- the JSON line --------------------------------------------------------------------------


def test_the_answer_is_one_compact_json_line_with_every_field_sitl_requires():
    line = state_line(1.0025, [0.1, 0, 0], [0, 0, -GRAVITY_MPS2], [-2.5, 0, -0.3], [0, 0, 0],
                      [1, 0, 0, 0])  # fmt: skip
    assert line.startswith(b"\n") and line.endswith(b"\n") and line.count(b"\n") == 2
    text = line.decode().strip()
    assert " " not in text  # SIM_JSON.cpp reads each value right after `"key":`
    message = json.loads(text)
    assert message["timestamp"] == 1.0025
    assert message["imu"] == {"gyro": [0.1, 0.0, 0.0], "accel_body": [0.0, 0.0, -GRAVITY_MPS2]}
    assert message["position"] == [-2.5, 0.0, -0.3] and message["quaternion"] == [1, 0, 0, 0]
    for key, n in (("gyro", 3), ("accel_body", 3), ("position", 3), ("velocity", 3),
                   ("quaternion", 4)):  # fmt: skip
        assert re.search(rf'"{key}":\[' + ",".join([r"-?[0-9.e+-]+"] * n) + r"\]", text), key
    with pytest.raises(ValueError):
        state_line(math.nan, [0] * 3, [0] * 3, [0] * 3, [0] * 3, [1, 0, 0, 0])


# --- the lockstep ---------------------------------------------------------------------------


def test_one_step_a_frame_a_resend_unchanged_and_a_restart_from_time_zero(physics):
    first = physics.on_datagram(servo_frame_bytes(idle_pwm(), 0))
    second = physics.on_datagram(servo_frame_bytes(idle_pwm(), 1))
    assert json.loads(first)["timestamp"] == pytest.approx(0.0025)
    assert json.loads(second)["timestamp"] == pytest.approx(0.005)
    assert physics.on_datagram(servo_frame_bytes(idle_pwm(), 1)) == second  # SITL's resend
    assert physics.stats.steps == 2 and physics.stats.resent == 1
    for count in range(2, 40):  # 0.1 s more
        physics.on_datagram(servo_frame_bytes(idle_pwm(), count))
    again = physics.on_datagram(servo_frame_bytes(idle_pwm(), 0))  # SITL restarted
    assert json.loads(again)["timestamp"] == pytest.approx(0.0025)
    assert physics.stats.connections == 2 and physics.vehicle.t == pytest.approx(41 * 0.0025)


def test_the_thruster_channels_push_the_simulated_vehicle(physics):
    pwm = idle_pwm(thrusters_us=1500)
    pwm[10] = pwm[11] = 1800  # the two y thrusters at +0.6: no net yaw moment
    for count in range(80):  # 0.2 s
        physics.on_datagram(servo_frame_bytes(pwm, count))
    assert physics.thrusters == [0.0, 0.0, pytest.approx(0.6), pytest.approx(0.6)]
    forces = physics.vehicle.state.thruster_forces_n
    assert forces[0] == forces[1] == 0.0 and forces[2] > 0.5 and forces[3] > 0.5


def test_the_hover_pwm_holds_the_height_and_the_imu_is_the_truth_within_its_noise():
    vehicle = VehicleSim(CONFIG.vehicle, paper_lab(), seed=1, dt=0.0025,
                         initial_position_ned=(-2.0, 0.0, -1.5))  # fmt: skip
    physics = ArduPilotJsonPhysics(vehicle, x930_quad(), instance=UNIT_INSTANCE + 2, seed=1)
    layout = x930_quad()
    hover = CONFIG.vehicle.mass_kg * GRAVITY_MPS2 / (layout.max_thrust_n * len(layout.rotors))
    pwm = idle_pwm(motors_us=round(1000 + 1000 * hover))
    try:
        answers = [json.loads(physics.on_datagram(servo_frame_bytes(pwm, n))) for n in range(400)]
    finally:
        physics.stop()
    assert answers[-1]["timestamp"] == pytest.approx(1.0)
    assert answers[-1]["position"][2] == pytest.approx(-1.5, abs=0.01)
    accels = np.array([a["imu"]["accel_body"] for a in answers])
    assert accels.mean(axis=0) == pytest.approx([0, 0, -GRAVITY_MPS2], abs=0.02)
    assert accels.std(axis=0) == pytest.approx([physics.imu.accel_sigma_mps2] * 3, rel=0.2)
    assert answers[-1]["quaternion"] == pytest.approx([1, 0, 0, 0], abs=1e-3)


# --- the parameter overlay ------------------------------------------------------------------


def _values(name: str) -> dict[str, float]:
    return {p.name: p.value for p in load_param_file(CONFIGS / name)}


def test_the_overlay_makes_arducopters_mixer_and_motors_the_simulated_x930():
    """ArduCopter's quad X (AP_MotorsMatrix, FRAME_TYPE 1): motor 1 at 45 deg CCW, 2 at -135
    CCW, 3 at -45 CW, 4 at 135 CW; a CCW propeller turns the body clockwise from above (+yaw
    FRD, the Rotor's km > 0). Linear thrust, no voltage scaling, the hover the mass needs."""
    overlay = _values("ardupilot_nwps_physics.parm")
    assert overlay["FRAME_TYPE"] == 1 and overlay["MOT_THST_EXPO"] == 0
    assert overlay["MOT_BAT_VOLT_MAX"] == 0
    angles = [math.degrees(math.atan2(r.y_m, r.x_m)) for r in x930_quad().rotors]
    assert angles == pytest.approx([45, -135, -45, 135])
    assert [np.sign(r.km) for r in x930_quad().rotors] == [1, 1, -1, -1]
    layout = x930_quad()
    output = CONFIG.vehicle.mass_kg * GRAVITY_MPS2 / (layout.max_thrust_n * len(layout.rotors))
    assert overlay["MOT_THST_HOVER"] == pytest.approx(
        (output - SPIN_MIN) / (SPIN_MAX - SPIN_MIN), abs=1e-3
    )
    assert 1 / overlay["SIM_RATE_HZ"] == pytest.approx(0.0025)  # JSON_PHYSICS_DT_S
    assert overlay["SIM_RATE_HZ"] >= 1.8 * overlay["SCHED_LOOP_RATE"]  # ArduCopter's pre-arm
    assert ArduPilotNwpsPhysics.param_files[-1].name == "ardupilot_nwps_physics.parm"


def test_the_thruster_channels_are_the_scripts_outputs():
    nwps = _values("ardupilot_nwps.parm")
    assert [nwps[f"SERVO{c + 1}_FUNCTION"] for c in THRUSTER_CHANNELS] == [94, 95, 96, 97]
    assert all(nwps[f"SERVO{c + 1}_TRIM"] == 1500 for c in THRUSTER_CHANNELS)
    script = (CONFIGS / "scripts" / "nwps_thrusters.lua").read_text()
    assert "local FIRST_OUTPUT = 9" in script and "TRIM_US, RANGE_US = 1500, 500" in script


# --- on the real ArduCopter -----------------------------------------------------------------


@pytest.fixture(scope="module")
def thruster_flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("ardupilot_thrusters")
    summary = run_firmware("ardupilot", "hold_near_wall", out, instance=FLIGHT_INSTANCE,
                           physics="nwps")  # fmt: skip
    return summary, out


@pytest.mark.real_sitl
def test_the_companion_flies_its_thrusters_on_the_real_arducopter(thruster_flight):
    """The paper's propulsion on the real ArduCopter: GNSS off, EKF3 on the companion's
    vision, Auto-horizontal in GUIDED_NOGPS with the MPC's forces through the Lua script's
    SERVO9-12, all against the simulator's truth. The hold's tolerance is the TFMini's: no
    error beyond its +-6 cm, an RMS within one beam's sigma ([estimator].sigma_range_m, 2.5
    cm; the fit averages four). Thrusters pushing in the hold, at 1500 us after it."""
    s, out = thruster_flight
    assert s["physics"] == "nwps" and s["autopilot_firmware"] == "ardupilot 4.7.0"
    assert s["modes"] == ["manual", "auto_horizontal", "manual"]
    assert {"LOITER", "GUIDED_NOGPS", "LAND"} <= set(s["autopilot_modes"])
    autopilot = read_csv(out / "autopilot.csv")
    assert autopilot["armed"].astype(bool).any()
    assert s["airborne_s"] > 10.0 and s["disarmed_at_end"] and s["companion_exit_code"] == 0
    texts = (out / "statustext.log").read_text()
    assert "EKF3 IMU0 is using external nav data" in texts
    assert s["ekf_vision_fused_fraction"] >= 0.95

    truth = read_csv(out / "truth.csv")
    modes = np.array(truth["mode"])
    hold = modes == "GUIDED_NOGPS"
    assert np.all(truth["d"][hold] < -1.0)  # flying, from the simulator's own state
    assert s["hold_distance_error_m"]["samples"] > 100
    assert s["hold_distance_error_m"]["max"] <= 0.06  # the TFMini's +-6 cm
    assert s["hold_distance_error_m"]["rms"] <= SIGMA_RANGE_M
    assert s["min_tool_clearance_m"] > 0.15  # [mpc].clearance_m
    commands = np.column_stack([truth[f"u{i}"] for i in range(1, 5)])
    assert np.abs(commands[hold]).max() > 0.1 and s["thruster_force_n"]["max"] > 0.5
    landing = np.flatnonzero(modes == "LAND")
    after = truth["t_mono"] > truth["t_mono"][landing[0]] + 0.3  # the script's 200 ms
    assert after.any() and np.all(commands[after] == 0.0)
    assert s["thruster_pwm_end_us"] == [1500] * 4  # SITL's last frame: trim, not no pulse
    overlay = json.loads((out / "params.json").read_text())[-1]  # the second pass's report
    assert overlay["source"] == "ardupilot_nwps_physics.parm"
    assert sorted(overlay["unchanged"]) == sorted(_values(overlay["source"]))  # all held
    assert not overlay["unknown"] and not overlay["refused"]
    lockstep = s["lockstep"]
    assert lockstep["connections"] == 2 and lockstep["dropped"] == {}  # the restart, no junk
    assert lockstep["samples"] >= 0.95 * s["simulated_s"] / 0.0025
