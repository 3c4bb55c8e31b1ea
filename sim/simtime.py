"""The companion's core against the mock PX4 in simulated time: deterministic, load-proof.

`nwps sim` runs the whole companion in real time, so on a loaded machine its figures carry
the host's stalls (missed MPC deadlines, RC gaps). This runs the same core (companion.core.
CompanionCore: estimator, modes, MPC, tilt conversion, altitude hold) against the mock PX4
(sim.mocks.px4, flying sim.physics.vehicle) with the scenario's pilot and ground-station
actions, on one simulated clock, as fast as the host allows:

- the sensors as the companion's drivers deliver them: TFMini frames (sim.physics.sensor_models ->
  sensors.tfmini's parser) at 100 Hz, the Pozyx solution at [uwb].rate_hz, the autopilot's
  ATTITUDE at 50 Hz (the mock's estimate, with its error) and its accelerometer at PX4's
  imu_rate_hz, averaged as the link does (sensors.readings.AccelMean);
- the mock with the real PX4 SIH's attitude-estimate error and accelerometer noise
  (PX4_SIH_ATTITUDE_ERROR, PX4_SIH_ACCEL_NOISE_MPS2);
- the companion's sends as MAVLink to the mock's socket: SET_ATTITUDE_TARGET as MAVSDK's
  set_attitude (type_mask 7), VISION_POSITION_ESTIMATE, DO_SET_MODE, and the thruster
  commands as the px4_actuator backend's DO_SET_ACTUATOR on every tick; the scenario's
  arm / take-off as a ground station's COMMAND_LONG. Each datagram is read by the mock's next
  tick, without link delay (the identified dead time is the autopilot's, sim.physics.vehicle).

A world without a wall (the airfield) gives UWB fixes without multipath and no LIDAR returns.
Frames: world NED, body FRD, SI units. Returns per-tick rows: truth, the pilot's inputs and
the companion's own.
"""

from __future__ import annotations

import dataclasses
import math
import socket
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.config import CompanionConfig
from companion.core import CompanionCore, LinkInputs
from companion.settings import FLAVOURS
from companion.thruster_output import px4_actuator_command
from flight_modes.modes import Request
from sensors.geometry import rotation_from_rpy
from sensors.readings import ACCEL_WINDOW_S, AccelMean, AccelSample, AttitudeSample, UwbFix
from sensors.tfmini import TfminiParser, encode_frame
from sim.mocks.attitude_error import PX4_SIH_ATTITUDE_ERROR
from sim.mocks.link import REF_ALT_M, euler_to_quaternion
from sim.mocks.px4 import for_vehicle
from sim.mocks.px4_modes import Px4Mode
from sim.mocks.telemetry import PX4_SIH_ACCEL_NOISE_MPS2
from sim.physics.aero import X930_AERO, AeroParams
from sim.physics.sensor_models import TfminiModel, UwbModel
from sim.physics.vehicle import VehicleSim, rng_for
from sim.scenario import Scenario

mav = mavlink2
LIDAR_PERIOD_S, TICK_S, ATTITUDE_PERIOD_S = 0.01, 0.02, 0.02
COMPANION_COMPONENT = 195  # MAVSDK's companion component id
UNLIMITED_DEADLINE_S = 10.0


@dataclass
class SimTimeRun:
    rows: list[dict] = field(default_factory=list)  # one per companion tick
    mode_history: list = field(default_factory=list)
    statustexts: list = field(default_factory=list)


def run_simtime(
    scenario: Scenario,
    config: CompanionConfig,
    *,
    aero: AeroParams = X930_AERO,
    autopilot_params: Mapping[str, float] | None = None,
) -> SimTimeRun:
    """Fly the scenario (its pilot and actions) to its end; see the module docstring. The
    MPC's deadline (a wall-clock guard) is lifted: simulated time waits for every solve, so
    the host's speed and load never change the flight (it is measured in bench/mpc.py).
    aero: the vehicle's aerodynamics (the wall effect scaled, sim.campaigns.evaluate);
    autopilot_params: the mock's parameters that differ from its defaults."""
    mpc = dataclasses.replace(config.mpc, deadline_s=UNLIMITED_DEADLINE_S)
    config = dataclasses.replace(config, mpc=mpc)
    vehicle = VehicleSim(
        config.vehicle, scenario.world, seed=scenario.seed,
        initial_position_ned=scenario.initial_position_ned,
        initial_yaw=scenario.initial_yaw_rad, wind=scenario.wind, aero=aero,
    )  # fmt: skip
    mock = for_vehicle(
        vehicle,
        listen_port=0,
        seed=scenario.seed,
        attitude_error=PX4_SIH_ATTITUDE_ERROR,
        accel_noise_mps2=PX4_SIH_ACCEL_NOISE_MPS2,
        params=autopilot_params,
    )
    output = config.thruster_output
    if output.backend != "px4_actuator":
        raise ValueError(f"run_simtime sends the thrusters as px4_actuator, not {output.backend}")
    link = _Sender(mock.port, 1, COMPANION_COMPONENT)
    gcs = _Sender(mock.port, 255, 190)
    sensors = _Sensors(config, scenario)
    core = CompanionCore(config)
    run = SimTimeRun()
    actions = sorted(scenario.actions, key=lambda a: a.t)
    imu_rate_hz = FLAVOURS["px4"].imu_rate_hz
    accel = AccelMean(ACCEL_WINDOW_S, imu_rate_hz)
    t, next_tick, next_attitude, next_lidar, next_imu = 0.0, 0.0, 0.0, 0.0, 0.0
    try:
        while t < scenario.duration_s:
            channels = scenario.pilot.channels_at(t)
            mock.set_rc_channels(t, channels)
            while actions and actions[0].t <= t:
                _send_action(gcs, actions.pop(0))
            if t >= next_lidar - 1e-9:
                next_lidar += LIDAR_PERIOD_S
                for sample in sensors.lidars(vehicle.state, t):
                    core.on_lidar(sample)
                fix = sensors.uwb(vehicle.state, t)
                if fix is not None:
                    core.on_uwb(fix)
            if t >= next_attitude - 1e-9:
                next_attitude += ATTITUDE_PERIOD_S
                core.on_attitude(AttitudeSample(t, *mock.attitude_estimate))
            if t >= next_imu - 1e-9:
                next_imu += 1.0 / imu_rate_hz
                if accel.add(t, tuple(float(a) for a in mock._accel_message_frd())):
                    core.on_accel(AccelSample(t, accel.value))
            if t >= next_tick - 1e-9:
                next_tick += TICK_S
                result = core.tick(_inputs(mock, t, channels))
                _apply(link, result, core, output.px4_first_actuator)
                run.rows.append(_row(result, vehicle, mock, t, scenario.pilot.inputs_at(t)))
            if link.pending or gcs.pending:  # on its way over loopback: let it arrive
                mock.wait(0.05)
                link.pending = gcs.pending = False
            t = round(t + mock.dt, 9)
            mock.tick(t)
        run.mode_history = list(mock.mode_history)
        run.statustexts = list(mock.statustexts)
    finally:
        link.close()
        gcs.close()
        mock.close()
    return run


class _Sender:
    """MAVLink 2 (the common dialect, as MAVSDK speaks it) to the mock's UDP port."""

    def __init__(self, port: int, system: int, component: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.address = ("127.0.0.1", port)
        self.mav = mavlink2.MAVLink(self, srcSystem=system, srcComponent=component)

    def write(self, buf: bytes) -> None:
        self.sock.sendto(buf, self.address)
        self.pending = True

    pending = False  # sent since the mock last read

    def close(self) -> None:
        self.sock.close()


class _Sensors:
    """The LIDARs and the Pozyx tag in the scenario's world, as the drivers deliver them."""

    def __init__(self, config: CompanionConfig, scenario: Scenario):
        self.world, self.wall = scenario.world, scenario.world.find("wall")  # None outdoors
        seed = scenario.seed
        self.models = [TfminiModel(rng_for(seed, f"lidar{i}")) for i in range(len(config.lidars))]
        self.parsers = [TfminiParser(m.model, i) for i, m in enumerate(config.lidars)]
        self.mounts = [(np.array(m.position_m), np.array(m.direction)) for m in config.lidars]
        self.uwb_model = UwbModel(rng_for(seed, "uwb"))
        self.uwb_period = 1.0 / config.uwb.rate_hz
        self.tag = np.array(config.uwb.tag_offset_m)
        self.next_uwb = 0.0

    def lidars(self, truth, t: float) -> list:
        rotation = rotation_from_rpy(*truth.attitude_rpy)
        p = np.array(truth.position_ned)
        samples = []
        for (s, a), model, parser in zip(self.mounts, self.models, self.parsers, strict=True):
            hit = self.world.raycast(p + rotation @ s, rotation @ a)
            true_range, cos_incidence = (hit.range_m, hit.cos_incidence) if hit else (math.inf, 0.0)
            samples += parser.feed(encode_frame(*model.measure(true_range, cos_incidence)), t)
        return samples

    def uwb(self, truth, t: float) -> UwbFix | None:
        if t < self.next_uwb - 1e-9:
            return None
        self.next_uwb += self.uwb_period
        rotation = rotation_from_rpy(*truth.attitude_rpy)
        tag = np.array(truth.position_ned) + rotation @ self.tag
        fix = self.uwb_model.measure(tag, self.wall, t)
        return None if fix is None else UwbFix(t, tuple(float(v) for v in fix))


def _inputs(mock, t: float, channels) -> LinkInputs:
    local = None
    if mock.estimator.xy_valid:
        local = (*map(float, mock.estimator.position), *map(float, mock.estimator.velocity))
    return LinkInputs(
        t=t, flight_mode=mock.mode_name, armed=mock.armed, in_air=not mock.landed,
        heartbeat_t=t, rc_channels=tuple(channels), rc_t=t, rc_receiver_ok=True,
        local_ned=local, local_t=t,
    )  # fmt: skip


def _send_action(gcs, action) -> None:
    nan = math.nan
    if action.command == "arm":
        gcs.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    elif action.command == "disarm":
        gcs.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
    elif action.command == "takeoff":  # param7 AMSL: the mock's local down 0 is REF_ALT_M
        altitude = REF_ALT_M + action.altitude_m
        gcs.mav.command_long_send(
            1, 1, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, nan, nan, nan, altitude
        )
    elif action.command == "land":
        gcs.mav.command_long_send(1, 1, mav.MAV_CMD_NAV_LAND, 0, 0, 0, 0, nan, 0, 0, 0)


def _apply(link, result, core: CompanionCore, first_actuator: int) -> None:
    """What companion/app.py's _apply sends, as the messages MAVSDK would put on the wire,
    and the thruster commands as companion/outputs.py's px4_actuator backend streams them."""
    link.mav.command_long_send(**px4_actuator_command(result.thruster_commands, first_actuator))
    roll, pitch, yaw, thrust = result.attitude_setpoint
    q = euler_to_quaternion(roll, pitch, yaw)
    link.mav.set_attitude_target_send(0, 1, 1, 7, q, 0.0, 0.0, 0.0, float(thrust))
    e = result.estimate
    if result.vision_ok:
        cov = [float(e.covariance_ned[i][j]) for i in range(3) for j in range(i, 3)]
        upper = [cov[0], cov[1], cov[2], 0, 0, 0, cov[3], cov[4], 0, 0, 0, cov[5]] + [0.0] * 9
        link.mav.vision_position_estimate_send(
            int(e.t * 1e6), *map(float, e.position_ned), math.nan, math.nan, float(e.yaw_rad),
            upper, e.reset_counter % 256,
        )  # fmt: skip
    if result.request is not None:
        kind, restore = result.request
        mode = core.link.flavour.offboard_mode if kind == Request.ENTER_OFFBOARD else restore
        main, sub = core.link.flavour.modes.get(mode, Px4Mode.ALTCTL.value)
        link.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, main, sub, 0, 0, 0, 0)


def _row(result, vehicle: VehicleSim, mock, t: float, pilot) -> dict:
    s = vehicle.state
    return {
        "t": t,
        "mode": result.mode.value,
        "px4_mode": mock.mode_name,
        "position_ned": s.position_ned,
        "velocity_ned": s.velocity_ned,
        "attitude_rpy": s.attitude_rpy,
        "tool_tip_ned": s.tool_tip_ned,
        "contact": s.contact,
        "pilot": pilot,  # sim.pilot.PilotInputs: the switch and sticks the transmitter sends
        "setpoint": result.attitude_setpoint,
        "estimate_distance_m": result.estimate.wall_distance_m,
        **{k: result.log_row.get(k) for k in ("ref_distance_m", "mpc_status", "ref_kind")},
    }
