"""ArduPilot support: the companion's flavour (config, thruster command, mode decoding), the
mock ArduCopter over real loopback MAVLink driven by pymavlink in simulated time, and the whole
companion against it in real-time SITL (marked sitl).

Tolerances: vision noise 2 cm (1 sigma) in the simulated-time tests, as in
tests/test_mock_autopilot.py; the barometer's 5 cm noise sets the altitude-hold checks; the
SITL checks are tests/test_sitl.py's (2 cm RMS hold, exact zero thruster commands, timeouts
plus a second of slack for the 1 Hz heartbeat that carries the mode).
"""

from __future__ import annotations

import asyncio
import math
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink
from test_mock_autopilot import TICK_S, Client, SimTime, vision_feed
from test_sitl import FAULT_T, SLACK_S, fly

from companion import ardupilot, px4
from companion.config import load_config, load_config_with, parse_config, read_toml
from companion.core import CompanionCore
from companion.link import AutopilotLink, LinkError, rc_receiver_health, receiver_verdict
from companion.thruster_output import px4_actuator_command
from sensors.config import ConfigError
from sensors.geometry import GRAVITY_MPS2
from sim.mocks.ardupilot import (
    SCALED_IMU_NOISE_MPS2,
    CopterMode,
    MockArduPilot,
    ardupilot_for_vehicle,
)
from sim.mocks.estimation import IMU_BIAS_MPS2
from sim.mocks.px4_modes import Px4Mode
from sim.physics.vehicle import VehicleSim
from sim.physics.world import paper_lab
from sim.scenario import Fault

CONFIGS = Path(__file__).resolve().parent.parent / "sitl_configs"
ARDUPILOT_CONFIG = CONFIGS / "x930_ardupilot.toml"
GUIDED_NOGPS, LOITER, ALT_HOLD = 20, 5, 2
SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
# as ardupilot_nwps.parm: the thruster script drives SERVO9-12 (functions Script 1-4)
THRUSTER_PARAMS = {"SCR_ENABLE": 1, **{f"SERVO{9 + k}_FUNCTION": 94 + k for k in range(4)}}
ORIGIN = (int(43.3336e7), int(-8.4115e7), 0)


# ---------------------------------------------------------------------- the companion's side


def test_the_ardupilot_vehicle_config_selects_the_flavour():
    config = load_config(ARDUPILOT_CONFIG)
    link = config.link
    assert link.flavour.offboard_mode == "GUIDED_NOGPS" and link.autopilot_system_id == 1
    assert config.thruster_output.backend == "ardupilot_lua"
    core = CompanionCore(config)
    assert core.pilot_mode == "LOITER"
    assert core.restore_mode_if_offboard("GUIDED_NOGPS") == "LOITER"
    assert core.restore_mode_if_offboard("OFFBOARD") == ""  # a PX4 name means nothing here


def test_px4_actuators_on_ardupilot_is_one_error_naming_the_key():
    with pytest.raises(ConfigError) as error:
        load_config_with(ARDUPILOT_CONFIG, thruster_output={"backend": "px4_actuator"})
    assert len(error.value.problems) == 1  # one line
    assert "[thruster_output].backend" in str(error.value) and "ardupilot" in str(error.value)
    with pytest.raises(ConfigError, match=r"\[thruster_output\]\.backend"):  # and the reverse
        load_config_with(thruster_output={"backend": "ardupilot_lua"})


def test_ardupilot_needs_its_ekf_origin_and_px4_may_have_one():
    data = read_toml(ARDUPILOT_CONFIG)
    del data["link"]["ekf_origin"]
    with pytest.raises(ConfigError, match=r"\[link\]\.ekf_origin: missing"):
        parse_config(data, str(ARDUPILOT_CONFIG))
    with pytest.raises(ConfigError, match=r"\[link\]\.ekf_origin"):
        load_config_with(ARDUPILOT_CONFIG, link={"ekf_origin": [95.0, 0.0, 0.0]})
    px4 = load_config_with(link={"ekf_origin": [43.0, -8.0, 0.0]}).link
    assert px4.ekf_origin == (43.0, -8.0, 0.0)  # PX4 without GNSS needs one too
    assert load_config().link.ekf_origin is None  # with GNSS it must not
    # the companion no longer poses as the ground station: no id of its own to give
    with pytest.raises(ConfigError, match=r"\[link\]\.gcs_system_id: unknown key"):
        load_config_with(ARDUPILOT_CONFIG, link={"gcs_system_id": 255})


def test_mode_tables_of_companion_and_mocks_agree():
    # Independent tables on purpose (a wrong number must show up as a refused mode); the
    # modes both sides name must carry the same numbers.
    for mode in CopterMode:
        assert ardupilot.mode_name(mode.number) == mode.name
    assert ardupilot.mode_name(3) == "UNKNOWN"  # AUTO: not a mode the companion uses
    for mode in Px4Mode:
        name = {"AUTO_LOITER": "HOLD", "AUTO_TAKEOFF": "TAKEOFF", "AUTO_LAND": "LAND"}
        assert px4.mode_name(mode.custom_mode) == name.get(mode.name, mode.name)


# ---------------------------------------------------------------------- the mock ArduCopter


@pytest.fixture
def vehicle():
    return VehicleSim(load_config().vehicle, paper_lab(), seed=3)


def _rig(vehicle, **params):
    mock = ardupilot_for_vehicle(
        vehicle, listen_port=0, seed=3, params={**THRUSTER_PARAMS, "VISO_TYPE": 1,
                                                "EK3_SRC1_POSXY": 6, **params}
    )  # fmt: skip
    client = Client(mock.port)
    client.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    return SimTime(mock, client)


@pytest.fixture
def rig(vehicle):
    sim = _rig(vehicle, GUID_OPTIONS=8, GUID_TIMEOUT=1.0)
    yield sim, vehicle, np.random.default_rng(3)
    sim.client.close()
    sim.mock.close()


def _mode(sim) -> int:
    return sim.client.of("HEARTBEAT")[-1].custom_mode


def _set_mode(sim, number: int, feed=None) -> int:
    sim.client.inbox.clear()
    sim.client.command(SET_MODE, CUSTOM, number)
    sim.run(0.05, feed)
    return sim.client.ack(SET_MODE)


def _origin(sim) -> None:
    sim.client.mav.set_gps_global_origin_send(1, *ORIGIN)


def test_heartbeat_is_arducopter_with_its_mode_numbers(rig):
    sim, _, _ = rig
    sim.run(1.1)
    hb = sim.client.of("HEARTBEAT")[-1]
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == LOITER and hb.base_mode & CUSTOM
    assert _set_mode(sim, ALT_HOLD) == mavlink.MAV_RESULT_ACCEPTED
    sim.run(1.0)
    assert _mode(sim) == ALT_HOLD
    assert _set_mode(sim, 3) == mavlink.MAV_RESULT_FAILED  # AUTO is not flown


def test_parameters_travel_as_c_cast_floats(rig):
    sim, _, _ = rig
    sim.client.mav.param_request_read_send(1, 1, b"SYSID_MYGCS", -1)
    sim.client.mav.param_set_send(1, 1, b"RC_OVERRIDE_TIME", 0.7, mavlink.MAV_PARAM_TYPE_REAL32)
    sim.run(0.05)
    values = {m.param_id: m for m in sim.client.of("PARAM_VALUE")}
    assert values["SYSID_MYGCS"].param_value == 255.0
    assert values["SYSID_MYGCS"].param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert values["RC_OVERRIDE_TIME"].param_value == pytest.approx(0.7)


def test_guided_nogps_is_accepted_on_the_ground_as_arducopter_does_and_the_origin_set_once(rig):
    """As ArduCopter 4.7 (measured on its SITL): GUIDED_NOGPS is accepted disarmed, on the
    ground, before the vision and the origin; it only holds there. The companion's own guard
    keeps it from asking (test_the_companions_guard_keeps_guided_nogps_off_the_ground)."""
    sim, vehicle, rng = rig
    feed = vision_feed(sim.client, lambda: vehicle.state, rng)
    sim.run(0.5, feed)
    assert sim.mock.dropped["vision before the EKF origin"] > 0
    start = vehicle.state.position_ned
    assert _set_mode(sim, GUIDED_NOGPS, feed) == mavlink.MAV_RESULT_ACCEPTED
    sim.run(1.0, feed)
    assert _mode(sim) == GUIDED_NOGPS and not sim.mock.armed
    assert vehicle.state.position_ned == pytest.approx(start, abs=1e-3)  # it stays put
    assert not sim.client.of("LOCAL_POSITION_NED")
    _origin(sim)
    sim.run(0.5, feed)
    assert len(sim.client.of("GPS_GLOBAL_ORIGIN")) == 1
    assert sim.mock.origin == pytest.approx((43.3336, -8.4115, 0.0))
    local = sim.client.of("LOCAL_POSITION_NED")[-1]
    truth = vehicle.state.position_ned
    assert math.hypot(local.x - truth[0], local.y - truth[1]) < 5 * 0.02  # 5 sigma of vision
    sim.client.mav.set_gps_global_origin_send(1, 0, 0, 0)  # a later origin is ignored
    sim.run(0.2, feed)
    assert len(sim.client.of("GPS_GLOBAL_ORIGIN")) == 1  # no second answer
    assert sim.mock.origin == pytest.approx((43.3336, -8.4115, 0.0))
    assert _set_mode(sim, LOITER, feed) == mavlink.MAV_RESULT_ACCEPTED
    _take_off(sim, feed)
    assert _set_mode(sim, GUIDED_NOGPS, feed) == mavlink.MAV_RESULT_ACCEPTED


def test_vision_with_nan_angles_or_other_odometry_frames_is_dropped(rig):
    # ArduPilot would raise an internal error (NaN angles or angle variances) or ignore it.
    sim, vehicle, _ = rig
    c = sim.client
    _origin(sim)
    sim.run(0.1)
    cov = [0.0004 if i in (0, 6, 11) else 0.0 for i in range(21)]
    c.mav.vision_position_estimate_send(1, -2.5, 0.0, -0.3, math.nan, math.nan, 0.0, cov, 0)
    px4_style = [math.nan if i == 15 else v for i, v in enumerate(cov)]  # "angles unknown"
    c.mav.vision_position_estimate_send(1, -2.5, 0.0, -0.3, 0.0, 0.0, 0.0, px4_style, 0)
    odometry = (1, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, -2.5, 0.0, -0.3,
                [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, cov, [math.nan] * 21)  # fmt: skip
    c.mav.odometry_send(*odometry)
    sim.run(0.1)
    assert sim.mock.dropped["VISION_POSITION_ESTIMATE angle not finite"] == 1
    assert sim.mock.dropped["ODOMETRY frame (LOCAL_FRD / BODY_FRD only)"] == 1
    assert sim.mock.dropped["vision covariance NaN (ArduPilot: constraining_nan error)"] == 1
    assert not sim.mock.estimator.xy_valid
    frd = (odometry[0], mavlink.MAV_FRAME_LOCAL_FRD) + odometry[2:]
    c.mav.odometry_send(*frd)
    sim.run(0.1)
    assert sim.mock.estimator.xy_valid


def _take_off(sim, feed) -> None:
    _origin(sim)
    sim.run(1.0, feed)
    sim.client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    sim.run(0.1, feed)
    sim.client.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 1.5)
    sim.run(5.0, feed)
    assert sim.mock.armed and sim.mock.mode_name == "LOITER"


def test_guided_nogps_flies_the_attitude_then_levels_and_holds_when_it_stops(rig):
    sim, vehicle, rng = rig
    c = sim.client
    feed = vision_feed(c, lambda: vehicle.state, rng)
    _take_off(sim, feed)
    assert -vehicle.state.position_ned[2] == pytest.approx(0.3 + 1.5, abs=0.15)  # above home
    pitch = {"value": math.radians(-2.0)}  # nose down first: towards the wall (north)

    def stream(t):
        feed(t)
        if round(t / TICK_S) % 5 == 0:  # 20 Hz, as MAVSDK repeats it
            p = pitch["value"]
            q = [math.cos(p / 2), 0.0, math.sin(p / 2), 0.0]
            hover = 0.5 / math.cos(p)  # MOT_THST_HOVER 0.5, tilted (GUID_OPTIONS bit 3)
            c.mav.set_attitude_target_send(int(t * 1e3), 1, 1, 0b00000111, q, 0, 0, 0, hover)

    sim.run(0.2, stream)
    assert _set_mode(sim, GUIDED_NOGPS, stream) == mavlink.MAV_RESULT_ACCEPTED
    start = vehicle.state.velocity_ned[0]
    sim.run(0.6, stream)
    assert vehicle.state.attitude_rpy[1] == pytest.approx(pitch["value"], abs=math.radians(0.3))
    assert vehicle.state.velocity_ned[0] - start > 0.1  # g tan(2 deg) = 0.34 m/s^2, less lag
    pitch["value"] = math.radians(2.0)  # brake; the last setpoint streamed is a tilted one
    sim.run(0.6, stream)
    height = vehicle.state.position_ned[2]
    sim.run(0.9, feed)  # inside GUID_TIMEOUT (1 s): the last setpoint still holds
    assert vehicle.state.attitude_rpy[1] == pytest.approx(pitch["value"], abs=math.radians(0.3))
    sim.run(0.8, feed)  # past it: levelled, climb rate zero
    assert sim.mock.mode_name == "GUIDED_NOGPS"  # ArduCopter does not leave the mode
    assert abs(vehicle.state.attitude_rpy[1]) < math.radians(0.5)
    assert vehicle.state.position_ned[2] == pytest.approx(height, abs=0.15)  # 3 x baro noise
    assert _mode(sim) == GUIDED_NOGPS


def test_without_guid_options_bit_3_the_thrust_field_is_a_climb_rate(vehicle):
    sim = _rig(vehicle, GUID_OPTIONS=0)
    rng, c = np.random.default_rng(4), sim.client
    feed = vision_feed(c, lambda: vehicle.state, rng)
    thrust = {"value": 0.5}

    def stream(t):
        feed(t)
        if round(t / TICK_S) % 5 == 0:
            c.mav.set_attitude_target_send(
                int(t * 1e3), 1, 1, 0b00000111, [1, 0, 0, 0], 0, 0, 0, thrust["value"]
            )

    try:
        _take_off(sim, feed)
        assert _set_mode(sim, GUIDED_NOGPS, stream) == mavlink.MAV_RESULT_ACCEPTED
        height = vehicle.state.position_ned[2]
        sim.run(1.0, stream)  # 0.5: hold (with bit 3 it would be half of full thrust)
        assert vehicle.state.position_ned[2] == pytest.approx(height, abs=0.15)  # 3 x baro
        thrust["value"] = 0.75  # half the climb rate up
        sim.run(1.0, stream)
        assert vehicle.state.velocity_ned[2] < -0.3
    finally:
        c.close()
        sim.mock.close()


def _actuators(sim, values) -> None:
    sim.client.mav.srcComponent = 191  # the companion: MAV_COMP_ID_ONBOARD_COMPUTER
    sim.client.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_ACTUATOR, 0, *values, 0, 0, 0)


def test_the_thruster_script_drives_the_outputs_and_stops_them_200_ms_after(rig):
    sim, _, _ = rig
    _actuators(sim, (0.5, -0.5, 0.0, 1.0))
    sim.run(0.05)
    assert sim.mock.thruster_commands == pytest.approx([0.5, -0.5, 0.0, 1.0])
    assert sim.mock.script_commands == 1
    assert mavlink.MAV_CMD_DO_SET_ACTUATOR not in [a[1] for a in sim.mock.acks]  # blocked
    sim.run(0.14)  # 0.19 s since the command: still held
    assert sim.mock.thruster_commands == pytest.approx([0.5, -0.5, 0.0, 1.0])
    sim.run(0.02)  # past the script's 200 ms: the trim, stopped
    assert sim.mock.thruster_commands == [0.0] * 4


def test_the_thruster_script_hands_guided_nogps_to_loiter_when_the_companion_goes(rig):
    sim, vehicle, rng = rig
    c = sim.client
    feed = vision_feed(c, lambda: vehicle.state, rng)
    _origin(sim)
    _take_off(sim, feed)
    alive = {"value": True}

    def companion(t):
        feed(t)
        if round(t / TICK_S) % 5 == 0:  # 20 Hz
            hover = [1, 0, 0, 0]
            c.mav.set_attitude_target_send(int(t * 1e3), 1, 1, 0b00000111, hover, 0, 0, 0, 0.5)
            if alive["value"]:
                _actuators(sim, (0.0,) * 4)

    sim.run(0.2, companion)
    assert _set_mode(sim, GUIDED_NOGPS, companion) == mavlink.MAV_RESULT_ACCEPTED
    sim.run(2.0, companion)
    assert sim.mock.mode_name == "GUIDED_NOGPS"
    alive["value"] = False  # its commands stop (the attitude stream would stop too)
    sim.run(1.4, companion)
    assert sim.mock.mode_name == "GUIDED_NOGPS"
    sim.run(0.2, companion)  # 1.5 s after the last command
    assert sim.mock.mode_name == "LOITER"


def test_without_the_script_the_outputs_stay_at_trim(vehicle):
    sim = _rig(vehicle, SCR_ENABLE=0)  # DO_SET_ACTUATOR is then ArduPilot's, which lacks it
    try:
        _actuators(sim, (0.5, -0.5, 0.0, 1.0))
        sim.run(0.05)
        assert sim.mock.thruster_commands == [0.0] * 4
        assert sim.client.ack(mavlink.MAV_CMD_DO_SET_ACTUATOR) != mavlink.MAV_RESULT_ACCEPTED
    finally:
        sim.client.close()
        sim.mock.close()


@settings(max_examples=40)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), min_size=4, max_size=4))
def test_any_script_command_gives_a_bounded_output(values):
    mock = MockArduPilot(vehicle_step=None, listen_port=0, params=THRUSTER_PARAMS)
    client = Client(mock.port)
    sim = SimTime(mock, client)
    try:
        _actuators(sim, values)
        sim.run(0.02)
        for value, u in zip(values, mock.thruster_commands, strict=True):
            assert u == (max(-1.0, min(1.0, value)) if math.isfinite(value) else 0.0)
    finally:
        client.close()
        mock.close()


def test_scaled_imu_comes_only_when_asked_in_milli_g():
    """ArduCopter streams SCALED_IMU in no SRn_ group: SET_MESSAGE_INTERVAL starts it (here
    at 50 Hz) and stops it (-1). Level at rest it reads (0, 0, -1000) mG within 5 sigma of the
    IMU's bias and of the mean's noise (sim/mocks/ardupilot.py), plus 1 mG for the int16 cast."""
    mock = MockArduPilot(vehicle_step=None, listen_port=0)
    client = Client(mock.port)
    client.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    sim = SimTime(mock, client)
    interval = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    try:
        sim.run(1.0)
        assert not client.of("SCALED_IMU") and not client.of("HIGHRES_IMU")
        client.command(interval, mavlink.MAVLINK_MSG_ID_SCALED_IMU, 20_000)
        sim.run(2.0)
        imu = client.of("SCALED_IMU")
        assert client.ack(interval) == mavlink.MAV_RESULT_ACCEPTED
        assert abs(len(imu) - 100) <= 1
        milli_g = np.array([(m.xacc, m.yacc, m.zacc) for m in imu])
        sigma_mg = (
            5 * IMU_BIAS_MPS2 + 5 * SCALED_IMU_NOISE_MPS2 / math.sqrt(len(imu))
        ) / GRAVITY_MPS2
        assert milli_g.mean(axis=0) == pytest.approx([0, 0, -1000], abs=1000 * sigma_mg + 1)
        client.command(interval, mavlink.MAVLINK_MSG_ID_SCALED_IMU, -1)
        sim.run(0.1)
        stopped = len(client.of("SCALED_IMU"))
        sim.run(1.0)
        assert len(client.of("SCALED_IMU")) == stopped
    finally:
        client.close()
        mock.close()


# ---------------------------------------------------------------------- the real link


def test_the_link_talks_to_ardupilot_as_its_onboard_computer(against_mock):
    """The companion's AutopilotLink (real MAVSDK 4.1) against the mock in real time: mode from
    the heartbeat, the EKF origin confirmed, thruster commands taken by the script, all from
    the vehicle's own system id as component 191; GUIDED_NOGPS taken on the ground without
    vision, as ArduCopter 4.7 takes it, and a refusal (injected: the mock refuses every mode)
    an error, not a hang."""
    settings = load_config(ARDUPILOT_CONFIG).link
    mock = MockArduPilot(vehicle_step=None, listen_port=0, params=THRUSTER_PARAMS)
    slow = ("ATTITUDE", "LOCAL_POSITION_NED", "RC_CHANNELS")
    for name in slow:  # as an ArduPilot whose SRn_ rates are low: the link must ask
        mock._stream_period[name] = 1.0

    async def session():
        link = AutopilotLink(f"udpout://127.0.0.1:{mock.port}", settings=settings)
        await link.connect(10.0)
        try:
            for _ in range(60):  # up to 3 s: the origin and the first heartbeat after it
                link.keep_ekf_origin(time.monotonic())
                link.send_actuators(px4_actuator_command((0.5, 0.0, 0.0, -1.0)))
                if link.state.origin_set and link.state.flight_mode == "LOITER":
                    break
                await asyncio.sleep(0.05)
            await link.start_offboard()  # on the ground, no vision: as ArduCopter 4.7
            accepted = mock.mode_name
            mock._request_mode = lambda mode, now: mavlink.MAV_RESULT_FAILED  # a refusal
            with pytest.raises(LinkError, match="GUIDED_NOGPS refused"):
                await link.start_offboard()
            return link.state, accepted
        finally:
            await link.close()

    state, accepted = against_mock(mock, session)
    assert accepted == "GUIDED_NOGPS"
    assert state.origin_set and mock.origin == pytest.approx(settings.ekf_origin)
    rates = [1 / mock._stream_period[name] for name in slow]
    assert rates == pytest.approx([50.0, 30.0, 20.0])
    assert not state.armed
    assert mock.script_commands > 0
    assert mock.thruster_commands == pytest.approx([0.5, 0.0, 0.0, -1.0])
    assert mock.senders == {(1, 191)}
    acks = [(a[1], a[2]) for a in mock.acks]
    assert (SET_MODE, mavlink.MAV_RESULT_ACCEPTED) in acks
    assert (SET_MODE, mavlink.MAV_RESULT_FAILED) in acks


# ---------------------------------------------------------------------- real-time SITL

ARDUPILOT = {
    section: tomllib.loads(ARDUPILOT_CONFIG.read_text())[section]
    for section in ("link", "thruster_output")
}


def _hold_then_hand_back(tmp_path: Path) -> Path:
    """hold_near_wall, 18 s, with the switch back to Manual at 15 s (a hand-back to see)."""
    text = (CONFIGS.parent / "sim" / "scenarios" / "hold_near_wall.toml").read_text()
    text = text.replace("duration_s = 15.0", "duration_s = 18.0")
    text += '\n[[pilot.keyframes]]\nt = 15.0\nmode_switch = "manual"\n'
    path = tmp_path / "hold_then_manual.toml"
    path.write_text(text)
    return path


@pytest.mark.sitl
def test_sitl_auto_horizontal_holds_at_the_wall_on_ardupilot(tmp_path):
    run = fly(tmp_path, str(_hold_then_hand_back(tmp_path)), config=ARDUPILOT)
    s = run.summary
    assert s["companion_exit_code"] == 0
    assert s["modes"][:3] == ["manual", "auto_horizontal", "manual"]
    assert set(run.failsafes()) <= {"deadline_missed"}
    assert s["hold_distance_error_m"]["rms"] <= 0.02
    assert s["hold_distance_error_m"]["samples"] > 100  # ~11-15 s at 50 Hz, settled
    t = run.truth["t"]
    horizontal = (t >= 5.0 + SLACK_S) & (t < 15.0)
    assert run.autopilot_modes(horizontal) == {"GUIDED_NOGPS"}
    assert run.max_thruster_command(horizontal) > 0.05  # driven through the thruster script
    tilt = np.degrees(np.hypot(run.truth["roll"], run.truth["pitch"]))
    assert tilt[(t >= 5.5 + SLACK_S) & (t < 15.0)].max() <= 1.0  # thrusters, not tilting
    after = run.truth_after(15.0 + SLACK_S)
    assert run.autopilot_modes(after) == {"LOITER"}  # handed back to the pilot's mode
    assert run.max_thruster_command(after) < 1e-9


GROUND_SWITCH = """
description = "armed on the ground, the switch to Auto-horizontal before any take-off"
duration_s = 6.0
seed = 5

[world]
kind = "paper_lab"

[initial]
position_ned_m = [-2.5, 0.0, -0.30]
yaw_deg = 0.0

[[actions]]
t = 0.5
command = "arm"

[pilot]
interpolation = "hold"

[[pilot.keyframes]]
t = 0.0
mode_switch = "manual"
throttle = 0.0

[[pilot.keyframes]]
t = 2.0
mode_switch = "auto_horizontal"
"""


@pytest.mark.sitl
def test_the_companions_guard_keeps_guided_nogps_off_the_ground(tmp_path):
    """The mock takes GUIDED_NOGPS on the ground as ArduCopter 4.7 does, so only the
    companion's own guard (flight_modes: flying = armed and in the air) keeps the vehicle out
    of it: armed on its gear with the switch at Auto-horizontal, the companion refuses,
    says so, and never asks; the vehicle stays on the ground in LOITER, thrusters off."""
    path = tmp_path / "ground_switch.toml"
    path.write_text(GROUND_SWITCH)
    run = fly(tmp_path, str(path), config=ARDUPILOT)
    assert run.summary["companion_exit_code"] == 0
    assert run.summary["modes"] == ["manual"]
    refusals = [e["t"] for e in run.events
                if e["kind"] == "statustext" and "refused, not flying" in e["text"]]  # fmt: skip
    assert refusals
    ticks_before = run.ticks["t"] <= refusals[0]  # companion ticks: monotonic time
    assert run.ticks["armed"][ticks_before][-1] == 1  # it came armed, on the ground
    t = run.truth["t"]
    assert run.autopilot_modes(t >= 0.0) == {"LOITER"}  # never GUIDED_NOGPS
    assert run.max_thruster_command(t >= 0.0) < 1e-9
    assert np.all(run.truth["d"] > -0.35)  # on its gear throughout


@pytest.mark.sitl
def test_sitl_rc_lost_on_ardupilot_zeroes_the_thrusters_and_leaves_guided_nogps(tmp_path):
    run = fly(tmp_path, "hold_near_wall", faults=[Fault(FAULT_T, "rc_lost")], config=ARDUPILOT)
    assert "rc_lost" in run.failsafes()
    before = run.truth_after(FAULT_T - 2.0) & ~run.truth_after(FAULT_T)
    assert run.autopilot_modes(before) == {"GUIDED_NOGPS"}
    after = run.truth_after(FAULT_T + 0.5 + SLACK_S)  # RC timeout 0.5 s
    assert run.max_thruster_command(after) < 1e-9
    assert "GUIDED_NOGPS" not in run.autopilot_modes(after)


def test_rc_receiver_health_is_read_from_sys_status_only_when_reported():
    rc = mavlink.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    gyro = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO

    def fields(present, enabled, health):
        return {
            "onboard_control_sensors_present": present,
            "onboard_control_sensors_enabled": enabled,
            "onboard_control_sensors_health": health,
        }

    assert rc_receiver_health(fields(rc | gyro, rc | gyro, rc | gyro)) is True
    assert rc_receiver_health(fields(rc | gyro, rc | gyro, gyro)) is False  # lost
    assert rc_receiver_health(fields(gyro, gyro, gyro)) is None  # no receiver reported
    assert rc_receiver_health(fields(rc, 0, 0)) is None  # present, not enabled
    assert rc_receiver_health({}) is None
    # lost only when two reports in a row say so (4.7 flickered once on the ground)
    assert receiver_verdict(False, True) is None and receiver_verdict(False, None) is None
    assert receiver_verdict(False, False) is False
    assert receiver_verdict(True, False) is True and receiver_verdict(None, False) is None
