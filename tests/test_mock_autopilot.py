"""The mock PX4 autopilot: over real loopback UDP, driven in simulated time by pymavlink, and
in real time against the real MAVSDK 4.x binding (connect, arm, offboard, vision).

Simulated-time tests tick the mock at 100 Hz and wait for each datagram we send to arrive
before ticking, so they are deterministic. Tolerances come from the sensor models: vision
noise 2 cm (1 sigma) in these tests, baro 5 cm, rangefinder 2 cm (sim/mocks/estimation.py).
"""

from __future__ import annotations

import asyncio
import math
import socket
import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from companion.config import load_config
from sensors.geometry import GRAVITY_MPS2
from sim.interfaces import TruthState
from sim.mocks.estimation import IMU_BIAS_MPS2, Estimator
from sim.mocks.parameters import DEFAULT_PARAMS, int_to_param_float, param_float_to_int
from sim.mocks.px4 import MockPx4, for_vehicle
from sim.mocks.px4_modes import Px4Mode
from sim.mocks.telemetry import HIGHRES_IMU_NOISE_MPS2
from sim.physics.vehicle import VehicleSim
from sim.physics.world import paper_lab

TICK_S = 0.01
VISION_NOISE_M = 0.02
START_NED = (-2.5, 0.0)  # where VehicleSim puts the vehicle by default


class Client:
    """A ground-station-like pymavlink peer on its own UDP socket (sysid 245)."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.target = ("127.0.0.1", port)
        self.mav = mavlink.MAVLink(self, srcSystem=245, srcComponent=190)
        self.mav.robust_parsing = True
        self.inbox: list = []
        self.sent = False

    def write(self, buf: bytes) -> None:
        self.sock.sendto(buf, self.target)
        self.sent = True

    def poll(self) -> None:
        while True:
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                return
            self.inbox += self.mav.parse_buffer(data) or []

    def of(self, name: str) -> list:
        return [m for m in self.inbox if m.get_type() == name]

    def command(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(1, 1, command, 0, *p)

    def ack(self, command: int):
        acks = [m for m in self.of("COMMAND_ACK") if m.command == command]
        return acks[-1].result if acks else None

    def close(self) -> None:
        self.sock.close()


class SimTime:
    """Drives a mock and its client in simulated time."""

    def __init__(self, mock: MockPx4, client: Client):
        self.mock, self.client, self.t = mock, client, 0.0

    def run(self, seconds: float, each=None) -> None:
        for _ in range(round(seconds / TICK_S)):
            self.t += TICK_S
            if each is not None:
                each(self.t)
            if self.client.sent:  # loopback delivers at once; never tick ahead of a datagram
                self.mock.wait(0.2)
                self.client.sent = False
            self.mock.tick(self.t)
            self.client.poll()


def vision_feed(client: Client, truth, rng, *, noise=VISION_NOISE_M, offset=(0.0, 0.0, 0.0)):
    """VISION_POSITION_ESTIMATE of the truth (+ noise, + offset) at ~33 Hz, MAVSDK-style."""
    variance = noise**2
    covariance = [variance if i in (0, 6, 11) else 0.0 for i in range(21)]

    def send(t: float) -> None:
        if round(t / TICK_S) % 3:
            return
        p = np.array(truth().position_ned) + offset + rng.normal(0.0, noise, 3)
        client.mav.vision_position_estimate_send(int(t * 1e6), *p, 0.0, 0.0, 0.0, covariance, 0)

    return send


@pytest.fixture
def vehicle():
    return VehicleSim(load_config().vehicle, paper_lab(), seed=3)


@pytest.fixture
def rig(vehicle):
    mock = for_vehicle(vehicle, listen_port=0, seed=3)
    client = Client(mock.port)
    client.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    sim = SimTime(mock, client)
    yield sim, vehicle, np.random.default_rng(3)
    client.close()
    mock.close()


@pytest.fixture
def link_only():
    mock = MockPx4(vehicle_step=None, listen_port=0)
    client = Client(mock.port)
    client.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    yield SimTime(mock, client)
    client.close()
    mock.close()


# ---------------------------------------------------------------------- encodings


def test_custom_modes_are_px4s_numbers():
    # Published values: QGroundControl/MAVSDK docs quote OFFBOARD as 393216 (6 << 16);
    # AUTO.LOITER is main 4, sub 3 in bytes 2 and 3.
    assert Px4Mode.OFFBOARD.custom_mode == 393216
    assert Px4Mode.AUTO_LOITER.custom_mode == 4 * 65536 + 3 * 16777216
    assert Px4Mode.from_main_sub(3, 5) == Px4Mode.POSCTL  # sub mode only matters for AUTO
    assert Px4Mode.from_main_sub(4, 4) is None  # AUTO.MISSION is not flown


@given(st.sampled_from(list(Px4Mode)), st.integers(0, 0xFFFF))
def test_custom_mode_round_trip_ignores_reserved_bytes(mode, reserved):
    assert Px4Mode.from_custom_mode(mode.custom_mode | reserved) == mode


@given(st.integers(-(2**31), 2**31 - 1))
def test_int_params_travel_as_their_raw_bytes(value):
    encoded = int_to_param_float(value)
    if math.isfinite(encoded):  # bit patterns of NaN need not survive a float round trip
        assert param_float_to_int(encoded) == value


# ---------------------------------------------------------------------- link


def test_heartbeat_announces_px4_with_custom_modes(link_only):
    link_only.run(1.5)
    beats = link_only.client.of("HEARTBEAT")
    assert len(beats) == 2  # 1 Hz over 1.5 s (sent at 0 and 1 s)
    hb = beats[-1]
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert hb.type == mavlink.MAV_TYPE_OCTOROTOR
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert (hb.custom_mode >> 16) & 0xFF == 3  # POSCTL


def test_answers_what_mavsdk_asks_at_connection(link_only):
    c = link_only.client
    c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    c.command(31000)  # MAV_CMD_USER_1: nothing PX4 knows
    link_only.run(0.1)
    version = c.of("AUTOPILOT_VERSION")[0]
    for bit in (
        mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
        mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
        mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
    ):
        assert version.capabilities & bit
    assert len(c.of("HOME_POSITION")) == 1
    assert c.ack(mavlink.MAV_CMD_REQUEST_MESSAGE) == mavlink.MAV_RESULT_ACCEPTED
    assert c.ack(31000) == mavlink.MAV_RESULT_UNSUPPORTED


def test_message_interval_changes_a_stream_rate(link_only):
    c = link_only.client
    c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 100_000)
    link_only.run(0.1)
    start = len(c.of("ATTITUDE"))
    link_only.run(2.0)
    assert c.ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL) == mavlink.MAV_RESULT_ACCEPTED
    assert len(c.of("ATTITUDE")) - start == 20  # 10 Hz for 2 s of simulated time


def test_parameters_list_read_and_set_like_px4(link_only):
    c = link_only.client
    c.mav.param_request_list_send(1, 1)
    c.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 0.5, mavlink.MAV_PARAM_TYPE_REAL32)
    c.mav.param_set_send(
        1, 1, b"EKF2_EV_CTRL", int_to_param_float(15), mavlink.MAV_PARAM_TYPE_INT32
    )
    c.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
    link_only.run(0.1)
    values = {m.param_id: m for m in c.of("PARAM_VALUE")}
    assert set(values) == set(DEFAULT_PARAMS)
    assert all(m.param_count == len(DEFAULT_PARAMS) for m in values.values())
    rc_act = c.of("PARAM_VALUE")[list(DEFAULT_PARAMS).index("COM_OBL_RC_ACT")]
    assert rc_act.param_type == mavlink.MAV_PARAM_TYPE_INT32
    echoes = [m for m in c.of("PARAM_VALUE") if m.param_id == "EKF2_EV_CTRL"]
    assert param_float_to_int(echoes[-1].param_value) == 15
    assert link_only.mock.params["COM_OF_LOSS_T"] == 0.5
    assert link_only.mock.dropped["unknown parameter"] == 1


def test_corrupt_datagrams_are_counted_and_the_link_survives(link_only):
    c = link_only.client
    c.write(b"\xfd\x09garbage that is not mavlink")
    c.write(bytes(range(256)))
    link_only.run(0.1)
    c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    link_only.run(0.1)
    assert sum(link_only.mock.dropped.values()) >= 2
    assert c.ack(mavlink.MAV_CMD_REQUEST_MESSAGE) == mavlink.MAV_RESULT_ACCEPTED


# ---------------------------------------------------------------------- estimator


def test_vision_creates_the_local_position_and_its_loss_removes_it(rig):
    sim, vehicle, rng = rig
    c = sim.client
    sim.run(1.0)
    assert not c.of("LOCAL_POSITION_NED")  # no GNSS, no vision: no horizontal position
    c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    sim.run(0.1)
    assert c.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == mavlink.MAV_RESULT_DENIED

    offset = np.array([0.4, -0.3, 0.0])  # vision's frame may differ from the truth's
    sim.run(2.0, vision_feed(c, lambda: vehicle.state, rng, offset=offset))
    positions = c.of("LOCAL_POSITION_NED")
    assert 50 <= len(positions) <= 61  # 30 Hz once the first vision sample arrived
    last = positions[-1]
    expected = np.array(vehicle.state.position_ned) + offset
    # alpha-beta filter at alpha 0.3 averages ~3 samples of 2 cm noise: 4 sigma < 5 cm
    assert np.allclose([last.x, last.y, last.z], expected, atol=0.05)

    count = len(c.of("LOCAL_POSITION_NED"))
    sim.run(0.9)  # vision stops: dead reckoning for EKF2_NOAID_TOUT (1 s), then invalid
    assert sim.mock.estimator.xy_valid
    sim.run(0.2)
    assert len(c.of("LOCAL_POSITION_NED")) - count <= 31  # 30 Hz for 1 s, then none
    assert not sim.mock.estimator.xy_valid


@given(
    st.lists(st.floats(-50, 50), min_size=3, max_size=3),
    st.floats(0.0, 1.0),
    st.integers(0, 3),
)
def test_estimator_converges_to_a_steady_vision_position(target, variance, ev_ctrl):
    est = Estimator()
    alpha = 0.3 * 0.01 / (0.01 + np.full(3, variance))
    for k in range(100):  # 3 s at 33 Hz, at rest
        est.fuse_vision(k * 0.03, np.array(target), alpha, 0, ev_ctrl)
    used = [i for i, on in ((0, ev_ctrl & 1), (1, ev_ctrl & 1), (2, ev_ctrl & 2)) if on]
    assert np.allclose(est.position[used], np.array(target)[used], atol=1e-3)
    assert est.xy_valid == bool(ev_ctrl & 1)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.binary(min_size=1, max_size=300), min_size=1, max_size=4))
def test_any_bytes_are_dropped_without_breaking_the_link(datagrams):
    with MockPx4(vehicle_step=None, listen_port=0) as mock:
        client = Client(mock.port)
        sim = SimTime(mock, client)
        for data in datagrams:
            client.write(data)
            sim.run(TICK_S)
        client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        sim.run(TICK_S)
        client.close()
    assert client.ack(mavlink.MAV_CMD_REQUEST_MESSAGE) == mavlink.MAV_RESULT_ACCEPTED


def test_vision_covariance_weights_the_correction():
    def step_after_jump(variance: float) -> float:
        est = Estimator()
        alpha = 0.3 * 0.01 / (0.01 + np.full(3, variance))  # the mock's weighting
        for k in range(30):
            est.fuse_vision(k * 0.03, np.zeros(3), alpha, 0, 3)
        est.fuse_vision(0.93, np.array([1.0, 0.0, 0.0]), alpha, 0, 3)
        return float(est.position[0])

    assert step_after_jump(0.0001) > step_after_jump(1.0) > 0.0


# ---------------------------------------------------------------------- modes and commands


def test_arming_without_position_is_allowed_in_manual_only(rig):
    sim, _, _ = rig
    c = sim.client
    c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 3)  # POSCTL
    c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    sim.run(0.1)
    assert c.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == mavlink.MAV_RESULT_DENIED
    c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 1)  # MANUAL
    c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    sim.run(1.2)
    assert c.ack(mavlink.MAV_CMD_DO_SET_MODE) == mavlink.MAV_RESULT_ACCEPTED
    assert c.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == mavlink.MAV_RESULT_ACCEPTED
    hb = c.of("HEARTBEAT")[-1]
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert (hb.custom_mode >> 16) & 0xFF == 1


def test_do_set_actuator_reaches_the_thrusters(rig):
    sim, vehicle, _ = rig
    c = sim.client
    c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 1)
    c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    sim.run(0.1)
    set_actuator = mavlink.MAV_CMD_DO_SET_ACTUATOR

    def stream(values):
        return lambda t: c.command(set_actuator, *values) if round(t / TICK_S) % 2 else None

    sim.run(0.5, stream((0.3, 0.3, 0.3, 0.3)))
    sim.run(0.5, stream((0.8, -0.8, math.nan, math.nan)))  # NaN: leave as it is
    assert sim.mock.thruster_commands == pytest.approx([0.8, -0.8, 0.3, 0.3])  # float32
    forces = vehicle.state.thruster_forces_n
    assert forces[0] > forces[2] > 0.0 > forces[1]  # 0.5 s = 10 thruster time constants
    c.command(set_actuator, 1.5)
    sim.run(0.1)
    assert c.ack(set_actuator) == mavlink.MAV_RESULT_DENIED
    assert sim.mock.received["COMMAND_LONG"] >= 50


def _take_off(sim, feed) -> None:
    c = sim.client
    sim.run(1.0, feed)
    c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    sim.run(0.1, feed)
    c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    sim.run(5.0, feed)
    assert c.ack(mavlink.MAV_CMD_NAV_TAKEOFF) == mavlink.MAV_RESULT_ACCEPTED
    assert sim.mock.mode == Px4Mode.AUTO_LOITER


def test_offboard_needs_a_setpoint_stream_and_falls_back_when_it_stops(rig):
    sim, vehicle, rng = rig
    c = sim.client
    feed = vision_feed(c, lambda: vehicle.state, rng)
    _take_off(sim, feed)
    hover = vehicle.state.position_ned

    def setpoints(t):
        feed(t)
        if round(t / TICK_S) % 5 == 0:  # 20 Hz, like MAVSDK
            c.mav.set_position_target_local_ned_send(
                int(t * 1e3), 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b110111111000, *hover,
                0, 0, 0, 0, 0, 0, 0, 0,
            )  # fmt: skip

    sim.run(0.5, setpoints)
    c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6)
    sim.run(0.1, setpoints)
    assert c.ack(mavlink.MAV_CMD_DO_SET_MODE) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    sim.run(0.6, setpoints)  # now > 1 s of stream
    c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6)
    sim.run(1.0, setpoints)
    assert c.ack(mavlink.MAV_CMD_DO_SET_MODE) == mavlink.MAV_RESULT_ACCEPTED
    assert sim.mock.mode == Px4Mode.OFFBOARD
    stopped = sim.t
    sim.run(1.5, feed)
    t_fallback, mode = sim.mock.mode_history[-1]
    # COM_OBL_RC_ACT 1 (px4_nwps.params): Altitude, though it has a position estimate
    assert mode == Px4Mode.ALTCTL
    # the last setpoint was sent at most one 20 Hz period before the stop
    loss_s = DEFAULT_PARAMS["COM_OF_LOSS_T"]
    assert stopped - 0.05 + loss_s <= t_fallback <= stopped + loss_s + 0.06
    assert any("Offboard signal lost" in m.text for m in c.of("STATUSTEXT"))


def test_posctl_holds_position_by_tilting_and_follows_the_sticks(rig):
    sim, vehicle, rng = rig
    mock, c = sim.mock, sim.client
    feed = vision_feed(c, lambda: vehicle.state, rng)
    _take_off(sim, feed)
    c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 3)
    sim.run(1.0, feed)
    hold = np.array(vehicle.state.position_ned)

    # a steady push from the x thrusters: POSCTL must lean against it with the rotors
    c.command(mavlink.MAV_CMD_DO_SET_ACTUATOR, 0.6, 0.6, 0.0, 0.0)
    pitch, drift = [], []
    sim.run(16.0, lambda t: (feed(t), pitch.append(vehicle.state.attitude_rpy[1]))[0])
    drift = np.array(vehicle.state.position_ned) - hold
    # the PI velocity loop removes the steady error; vision noise (2 cm) sets the floor. The
    # estimate's heading error (PX4_SIH_ATTITUDE_ERROR, ~7.5 deg) turns the lean by as much, so
    # the push leaks into the other axis for a while: 16 s, not 8, to settle (8 s: 16 cm)
    assert np.linalg.norm(drift) < 0.10
    assert np.mean(pitch[-100:]) > math.radians(1.0)  # nose up: thrust tilted backwards
    assert max(abs(p) for p in pitch) <= math.radians(20.5)  # MPC_TILTMAX_AIR + overshoot
    c.command(mavlink.MAV_CMD_DO_SET_ACTUATOR, 0.0, 0.0, 0.0, 0.0)

    # half roll stick right: 0.44 of MPC_VEL_MANUAL (2 m/s) past the 10 % dead zone; east,
    # because the wall is 2.5 m ahead and the side walls are 2.5 m away
    sticks = [1750, 1500, 1500, 1500] + [65535] * 14
    start = np.array(vehicle.state.position_ned)

    def pilot(t):
        feed(t)
        mock.set_rc_channels(t, sticks)

    sim.run(2.0, pilot)
    assert vehicle.state.velocity_ned[1] == pytest.approx(2.0 * (0.5 - 0.1) / 0.9, abs=0.15)
    assert vehicle.state.position_ned[1] > start[1] + 1.0  # less the ~0.5 s to reach speed
    assert len(c.of("RC_CHANNELS")) >= 35  # 20 Hz while the transmitter delivers
    sticks[0] = 1500
    # 5 s to settle: with the attitude response identified on the real PX4 (45 ms, then 63 %
    # at 0.19 s) the braking overshoots for longer than with the old 0.1 s loop (3 s: 14 cm)
    sim.run(5.0, pilot)
    stop = np.array(vehicle.state.position_ned)
    sim.run(2.0, pilot)
    assert np.linalg.norm(np.array(vehicle.state.position_ned) - stop) < 0.10
    assert stop[1] < 2.5 - 0.6  # braked before the east wall (rotor disc ~0.45 m)


def test_land_then_auto_disarm(rig):
    sim, vehicle, rng = rig
    feed = vision_feed(sim.client, lambda: vehicle.state, rng)
    _take_off(sim, feed)
    sim.client.command(mavlink.MAV_CMD_NAV_LAND)
    sim.run(7.0, feed)
    assert not sim.mock.armed
    assert vehicle.on_ground
    landed = [m.landed_state for m in sim.client.of("EXTENDED_SYS_STATE")]
    assert mavlink.MAV_LANDED_STATE_LANDING in landed
    assert landed[-1] == mavlink.MAV_LANDED_STATE_ON_GROUND


# ---------------------------------------------------------------------- real MAVSDK


def test_real_mavsdk_connects_arms_and_starts_offboard_on_vision(vehicle):
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
    from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync, MavlinkMessage
    from mavsdk.asyncio.plugins.mocap import (
        AngleBody,
        Covariance,
        MocapAsync,
        PositionBody,
        VisionPositionEstimate,
    )
    from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync, OffboardError
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    mock = for_vehicle(vehicle, listen_port=0)
    stop = threading.Event()
    loop_thread = threading.Thread(target=mock.run_realtime, args=(stop,), daemon=True)
    loop_thread.start()

    async def until(check, timeout_s=5.0):
        for _ in range(round(timeout_s / 0.05)):
            if await check():
                return True
            await asyncio.sleep(0.05)
        return False

    async def scenario():
        cfg = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        async with Mavsdk(cfg) as mavsdk:
            await mavsdk.add_any_connection(f"udpout://127.0.0.1:{mock.port}")
            system = await mavsdk.first_autopilot(timeout_s=10.0)
            assert system is not None
            telemetry, action = TelemetryAsync(system), ActionAsync(system)
            direct, mocap = MavlinkDirectAsync(system), MocapAsync(system)
            assert await until(lambda: _is(telemetry.flight_mode(), FlightMode.POSCTL))

            with pytest.raises(ActionError):  # Position mode without a position
                await action.arm()
            ack = await direct.send_command(
                MavlinkMessage(
                    message_name="COMMAND_LONG",
                    target_system_id=1,
                    target_component_id=1,
                    fields_json='{"target_system":1,"target_component":1,"command":176,'
                    '"param1":1,"param2":1}',
                )
            )
            assert '"result":0' in ack.fields_json.replace(" ", "")
            await action.arm()
            assert await until(telemetry.armed)
            await action.disarm()

            vision = [1.0, -0.5, -0.3]  # deliberately not the truth: the mock fuses what it gets

            async def send_vision():
                while True:
                    estimate = VisionPositionEstimate(
                        0,
                        PositionBody(*vision),
                        AngleBody(0.0, 0.0, 0.0),
                        Covariance([math.nan]),
                        0,
                    )
                    await mocap.set_vision_position_estimate(estimate)
                    await asyncio.sleep(1 / 30)

            vision_task = asyncio.create_task(send_vision())

            async def near(north, east):
                p = (await telemetry.position_velocity_ned()).position
                return abs(p.north_m - north) < 0.02 and abs(p.east_m - east) < 0.02

            assert await until(lambda: near(1.0, -0.5))
            vision[0] = 1.5  # the estimate follows the vision source
            assert await until(lambda: near(1.5, -0.5))

            await action.arm()  # Position mode is armable now
            offboard = OffboardAsync(system)
            await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.2))
            with pytest.raises(OffboardError):  # stream younger than PX4's 1 s
                await offboard.start()
            await asyncio.sleep(1.3)
            await offboard.start()
            assert await until(lambda: _is(telemetry.flight_mode(), FlightMode.OFFBOARD))
            await offboard.stop()
            vision_task.cancel()

    try:
        asyncio.run(asyncio.wait_for(scenario(), 40.0))
    finally:
        stop.set()
        loop_thread.join(5.0)
        mock.close()
    assert mock.received["VISION_POSITION_ESTIMATE"] > 30
    assert mock.received["SET_ATTITUDE_TARGET"] > 20
    assert [m for _, m in mock.mode_history][-2:] == [Px4Mode.OFFBOARD, Px4Mode.AUTO_LOITER]


async def _is(value_coroutine, expected) -> bool:
    return await value_coroutine == expected


def test_odometry_rc_override_and_command_int(link_only):
    c = link_only.client
    unknown = [math.nan] + [0.0] * 20
    odometry = (0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0, 0, 0, unknown, unknown, 0)
    gps, frd = mavlink.MAV_ESTIMATOR_TYPE_GPS, mavlink.MAV_FRAME_LOCAL_FRD
    c.mav.odometry_send(0, frd, mavlink.MAV_FRAME_BODY_FRD, 1.0, 2.0, -1.0, *odometry[3:], gps)
    link_only.run(0.1)
    assert not link_only.mock.estimator.xy_valid  # PX4 takes only vision-like odometry
    vision = mavlink.MAV_ESTIMATOR_TYPE_VISION
    c.mav.odometry_send(0, frd, mavlink.MAV_FRAME_BODY_FRD, 1.0, 2.0, -1.0, *odometry[3:], vision)
    c.mav.rc_channels_override_send(1, 1, 1750, 1500, 1000, 1500, *[65535] * 14)
    c.mav.command_int_send(1, 1, 0, mavlink.MAV_CMD_DO_SET_MODE, 0, 0, 1, 2, 0, 0, 0, 0, 0.0)
    link_only.run(0.2)
    assert link_only.mock.estimator.xy_valid
    # within what 0.2 s of IMU bias and noise integrate to (sim/mocks/estimation.py IMU_*)
    assert link_only.mock.estimator.position[:2] == pytest.approx([1.0, 2.0], abs=5e-3)
    assert link_only.mock.dropped["ODOMETRY frame or estimator type"] == 1
    rc = c.of("RC_CHANNELS")[-1]
    assert (rc.chan1_raw, rc.chan3_raw) == (1750, 1000)
    assert c.ack(mavlink.MAV_CMD_DO_SET_MODE) == mavlink.MAV_RESULT_ACCEPTED
    assert link_only.mock.mode == Px4Mode.ALTCTL


def test_companion_port_is_talked_to_before_it_speaks():
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))  # like MAVSDK on udpin://0.0.0.0:14540
    listener.settimeout(2.0)
    with MockPx4(
        vehicle_step=None, listen_port=0, companion_port=listener.getsockname()[1]
    ) as mock:
        mock.tick(0.01)
        data = listener.recv(65535)
    listener.close()
    messages = mavlink.MAVLink(None).parse_buffer(data)
    assert messages[0].get_type() == "HEARTBEAT"
    assert messages[0].autopilot == mavlink.MAV_AUTOPILOT_PX4


# ---------------------------------------------------------------------- the accelerometer
# The streamed accelerometer is the truth's specific force + the IMU's bias (IMU_BIAS_MPS2,
# 1 sigma per axis) + white noise (HIGHRES_IMU_NOISE_MPS2 per message): a mean of N messages
# lies within 5 sigma of the bias and 5 sigma / sqrt(N) of the noise of the truth's.


def _accel_bound(n: int) -> float:
    return 5 * IMU_BIAS_MPS2 + 5 * HIGHRES_IMU_NOISE_MPS2 / math.sqrt(n)


def test_highres_imu_streams_at_50_hz_the_specific_force_at_rest(link_only):
    c = link_only.client
    link_only.run(0.5)
    start = len(c.of("HIGHRES_IMU"))
    link_only.run(2.0)
    imu = c.of("HIGHRES_IMU")[start:]
    assert abs(len(imu) - 100) <= 1  # 50 Hz for 2 s of simulated time
    accel = np.array([(m.xacc, m.yacc, m.zacc) for m in imu])
    assert accel.mean(axis=0) == pytest.approx(
        [0.0, 0.0, -GRAVITY_MPS2], abs=_accel_bound(len(imu))
    )
    # the noise per message as modelled: the std of 100 draws is within 30 % (4 sigma)
    assert accel.std(axis=0) == pytest.approx([HIGHRES_IMU_NOISE_MPS2] * 3, rel=0.3)
    assert all(m.fields_updated & 0b111111 == 0b111111 for m in imu)  # accelerometer and gyro
    assert all(b.time_usec > a.time_usec for a, b in zip(imu, imu[1:], strict=False))


def _scripted(attitude_rpy, accel_ned, dt: float = 0.002):
    """A vehicle held at attitude_rpy (rad) accelerating at accel_ned (m/s^2, world NED)."""
    clock = [0.0]

    def step(_rotor, _thrusters) -> TruthState:
        clock[0] += dt
        velocity = tuple(a * clock[0] for a in accel_ned)
        zero = (0.0, 0.0, 0.0)
        return TruthState(
            clock[0], zero, velocity, attitude_rpy, zero, (0.0,) * 4, zero, False, 0.0, 0.0
        )

    return step


@pytest.mark.parametrize(
    "attitude_deg, accel_ned, expected_frd",
    [
        # Facing east (yaw 90), nose up 10 deg, accelerating east at 1 m/s^2: f_ned = (0, 1, -g);
        # in the heading frame (1, 0, -g); pitched: x = cos10 * 1 + sin10 * g = 2.688,
        # z = sin10 * 1 - cos10 * g = -9.484 (nose up: gravity's reaction is along +x).
        ((0.0, 10.0, 90.0), (0.0, 1.0, 0.0), (2.688, 0.0, -9.484)),
        # At rest, rolled right 20 deg (right side down): y = -g sin20 = -3.354,
        # z = -g cos20 = -9.215.
        ((20.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, -3.354, -9.215)),
    ],
)
def test_highres_imu_rotates_the_specific_force_into_the_body(
    attitude_deg, accel_ned, expected_frd
):
    attitude = tuple(math.radians(a) for a in attitude_deg)
    mock = MockPx4(vehicle_step=_scripted(attitude, accel_ned), listen_port=0)
    client = Client(mock.port)
    client.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    try:
        SimTime(mock, client).run(1.0)
        imu = client.of("HIGHRES_IMU")
        accel = np.array([(m.xacc, m.yacc, m.zacc) for m in imu])
        bound = _accel_bound(len(imu)) + 0.001  # + the hand-worked figures' rounding
        assert accel.mean(axis=0) == pytest.approx(expected_frd, abs=bound)
    finally:
        client.close()
        mock.close()
